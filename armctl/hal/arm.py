"""The joint-level arm: radians in link order, the interface the controller builds on.

Why: the controller thinks in link angles; servos think in ticks and registers. `JointArm` is
the seam: every cycle one GroupSyncRead of Present Position and one GroupSyncWrite of Goal
Position (the protocol minimum, issue 4), every goal clamped to the calibrated range in radians
and again in ticks before it is sent, and the servos' own Min/Max Position Limit set from the same
calibration as a second guard (a servo refuses an out-of-range goal itself, e-manual "Goal
Position (116)").

`connect(config)` takes any `ArmSetup` (an `armctl.config.ArmConfig` is one; the HAL imports
neither it nor the kinematics it carries) and opens the port, pings every servo, checks the
calibration against what answered, and returns a JointArm with torque off. `enable()` makes
the jump-free start: goal := present first, then torque on.
"""

from __future__ import annotations

import logging
import math
import sys
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol

import numpy as np
from dynamixel_sdk import PortHandler, Protocol2PacketHandler

from armctl.clock import Clock, WallClock
from armctl.errors import ArmctlError, CommError, ConfigError, InputError, SafetyStop
from armctl.hal.bus import Bus, decode, decode_hardware_error, to_signed
from armctl.hal.calibration import (
    Calibration,
    JointCalibration,
    check_against,
    load_calibration,
    nominal_calibration,
)
from armctl.hal.port import PortLock, open_locked
from armctl.servo_models import ControlItem, ServoModel

# e-manual (X series) units that the SDK's model files do not carry:
PROFILE_ACCEL_RAD_S2 = 214.577 * 2 * math.pi / 3600.0  # Profile Acceleration (108): 214.577 rpm^2
WATCHDOG_UNIT_S = 0.020  # Bus Watchdog (98): 20 ms per unit, 1..127; 0 disables
POSITION_CONTROL_MODE = 3  # Operating Mode (11): position control (one turn)
VOLTAGE_UNIT_V = 0.1  # Present Input Voltage (144)
LOAD_UNIT_PERCENT = 0.1  # Present Load (126), XL430 family
CURRENT_UNIT_MA = 1.0  # Present Current (126), XL330 family (the SDK's unit info: 1.0 raw)
PROFILE_MAX_UNITS = 32767  # Profile Velocity (112) / Acceleration (108): 0..32767
REBOOT_WAIT_S = 2.0  # how long a rebooted servo may take to answer again

log = logging.getLogger(__name__)


class ServoSetup(Protocol):
    link: str
    id: int
    model: ServoModel


class BusSetup(Protocol):
    port: str
    baudrate: int
    latency_timer_ms: float
    timeout_ms: float
    retries: int
    fast_sync_read: bool  # read the cycle's positions with FAST SYNC READ where it is answered

    @property
    def is_sim(self) -> bool: ...


class MotionSetup(Protocol):
    max_speed: float  # rad/s: the servos' profile when torque comes on
    max_accel: float  # rad/s^2
    on_exit: str  # "hold" or "torque_off"


class ArmSetup(Protocol):
    """All the HAL reads of an arm config (`armctl.config.ArmConfig` is one): servos, bus
    settings, motion limits and exit state, the calibration file, the joint ranges a nominal
    calibration needs. No kinematic model: the HAL knows nothing of IK (docs/architecture.md)."""

    name: str
    servos: Sequence[ServoSetup]
    bus: BusSetup
    control: MotionSetup
    calibration: Path | None

    @property
    def where(self) -> str: ...
    @property
    def ids(self) -> tuple[int, ...]: ...
    @property
    def joint_ranges(self) -> tuple[tuple[float, float], ...]: ...
    def with_port(self, port: str | None) -> ArmSetup: ...


@dataclass(frozen=True)
class ServoStatus:
    """One servo's health, read by `JointArm.status()` (not every cycle)."""

    id: int
    link: str
    temperature_c: float
    voltage_v: float
    load_percent: float | None  # models with Present Load (XL430 ...)
    current_ma: float | None  # models with Present Current (XL330 ...)
    hardware_errors: tuple[str, ...]
    moving: bool
    torque_on: bool


class JointArm:
    """An arm of servos on one bus, in link order, in radians.

    ``bus_class`` and ``synced_items`` are the protocol seam: `armctl.hal.protocol1.Protocol1Arm`
    overrides them (and the few methods whose registers Protocol 1.0 lacks)."""

    bus_class: type[Bus] = Bus
    fast_reads: bool = True  # the protocol has FAST SYNC READ (Protocol 2.0)
    synced_items: tuple[str, ...] = ("Present Position", "Goal Position", "Torque Enable",
                                     "Bus Watchdog")

    def __init__(self, config: ArmSetup, port: PortHandler, calibration: Calibration,
                 clock: Clock | None = None, handler: Protocol2PacketHandler | None = None
                 ) -> None:
        self.config = config
        self.port: PortHandler | None = port
        self.calibration = calibration
        self.clock: Clock = clock if clock is not None else WallClock()
        self.ids = calibration.ids
        self.links = tuple(j.link for j in calibration.joints)
        self.models = {j.id: j.model for j in calibration.joints}
        self.bus = self.bus_class(port, retries=config.bus.retries, handler=handler,
                       labels={j.id: f"joint {j.link!r}" for j in calibration.joints},
                       models=self.models)
        self._present = self.bus.sync_reader(self._shared("Present Position"), self.ids)
        self._goal = self.bus.sync_writer(self._shared("Goal Position"), self.ids)
        self.enabled = False
        self.watchdog_s: float | None = None
        self.last_goal_ticks: np.ndarray | None = None  # what the last goal write sent
        self.last_present_ticks: np.ndarray | None = None  # what the last position read got
        self._prepared: list[int] = []  # the goal ticks of the last `prepare_goals`

    @property
    def fast_read(self) -> bool:
        """Whether the cycle reads the positions with FAST SYNC READ (`use_fast_read`)."""
        return bool(getattr(self._present, "fast", False))

    def use_fast_read(self) -> bool:
        """Read the cycle's positions with FAST SYNC READ from now on if every servo answers
        one; returns whether they did (else the plain SYNC READ stays).

        Why: the cycle's statuses are most of its wire time, and a fast read's one status
        carries every servo's part without a header of its own: at 1 Mbaud three servos'
        statuses take 320 µs instead of 450, 13 % of a 1 kHz cycle's 91 bytes."""
        if not self.fast_reads:
            return False
        reader = self.bus.sync_reader(self._shared("Present Position"), self.ids, fast=True)
        if not reader.fast_answers(self.clock.sleep):
            return False
        self._present = reader
        return True

    # ---- registers shared by all servos -------------------------------------------------

    def _shared(self, name: str) -> ControlItem:
        """The item called ``name`` at the same address on every servo (needed for sync I/O)."""
        return shared_item([self.models[i] for i in self.ids], name, self.config.where)

    @property
    def lower(self) -> np.ndarray:
        """Calibrated lower joint limits (rad), link order."""
        return self.calibration.lower

    @property
    def upper(self) -> np.ndarray:
        return self.calibration.upper

    @property
    def n(self) -> int:
        return len(self.ids)

    @property
    def bus_wait_s(self) -> float:
        """Seconds the port has spent blocked waiting for the bus, on the arm's clock (wall
        time on a serial port, simulated on ``sim``), over its life: a cycle that was late
        only because of it was bus-bound, not late by the host (`armctl.control.rate`)."""
        return float(getattr(self.port, "bus_wait_s", 0.0))

    # ---- the control cycle --------------------------------------------------------------

    def read_ticks(self) -> np.ndarray:
        self._present.send()
        return self._received_ticks()

    def _received_ticks(self) -> np.ndarray:
        ticks = np.array(self._present.receive("a read of Present Position", signed=True),
                         dtype=np.int64)
        self.last_present_ticks = ticks
        return ticks

    def read_positions(self) -> np.ndarray:
        """Present joint angles (rad, link order): one GroupSyncRead."""
        return self.calibration.to_rad(self.read_ticks())

    def request_positions(self) -> None:
        """The first half of `read_positions`: the sync read instruction goes out and the
        servos' statuses travel while the caller computes; `collect_positions` reads them.
        Nothing else may use the bus in between."""
        self._present.send()

    def collect_positions(self) -> np.ndarray:
        """The second half of `read_positions`: the statuses of `request_positions` (retried
        per servo, alerts raised) as present joint angles (rad, link order)."""
        return self.calibration.to_rad(self._received_ticks())

    def ticks(self, q) -> np.ndarray:
        """The goal ticks ``q`` (rad) would be sent as (clamped), for display."""
        return self.calibration.goal_ticks(q)

    def write_goals(self, q) -> np.ndarray:
        """Send goal angles (rad, link order), clamped to the calibrated range: one
        GroupSyncWrite. Returns the angles actually sent. NaN raises SafetyStop, nothing sent."""
        sent = self.prepare_goals(q)
        self.send_goals()
        return sent

    def prepare_goals(self, q) -> np.ndarray:
        """The first half of `write_goals`: the goals clamped and encoded, nothing sent yet
        (`send_goals` sends them); returns the angles they stand for. The controller prepares
        while the statuses it must check first are still on the wire."""
        ticks, sent = self.calibration.goal(q)
        self._goal.prepare(ticks)
        self._prepared = ticks
        return np.array(sent)

    def send_goals(self) -> None:
        """The second half of `write_goals`: the GroupSyncWrite of the goals last prepared."""
        self._goal.send()
        self.last_goal_ticks = np.array(self._prepared, dtype=np.int64)

    # ---- torque -------------------------------------------------------------------------

    def eeprom_changes(self) -> list[tuple[int, str, int]]:
        """(ID, register, value) of the EEPROM settings that differ from what the calibration
        needs: position control mode, Return Delay Time 0, Min/Max Position Limit."""
        changes = []
        for j in self.calibration.joints:
            m = j.model
            for name, value in self.eeprom_wanted(j):
                if m.has_item(name) and self.bus.read(j.id, m.item(name), f"a read of {name}") \
                        != value:
                    changes.append((j.id, name, value))
        return changes

    def eeprom_wanted(self, j: JointCalibration) -> list[tuple[str, int]]:
        """The EEPROM values joint ``j``'s servo must hold (register name, value)."""
        return [("Operating Mode", POSITION_CONTROL_MODE), ("Return Delay Time", 0),
                ("Min Position Limit", j.min_tick), ("Max Position Limit", j.max_tick)]

    def configure(self) -> None:
        """Write the EEPROM settings that differ (sparing the EEPROM the rest). EEPROM is
        writable only with torque off (e-manual), so a servo that needs a change is let go
        first; its goal is re-set to present before torque comes back in `enable`."""
        changes = self.eeprom_changes()
        torque = self._shared("Torque Enable")
        for sid in sorted({sid for sid, _, _ in changes}):
            if self.bus.read(sid, torque, "a read of Torque Enable"):
                self.bus.write(sid, torque, 0, "a write of Torque Enable")
        for sid, name, value in changes:
            self.bus.write(sid, self.models[sid].item(name), value, f"a write of {name}")

    def set_profile(self, max_speed: float, max_accel: float) -> None:
        """Profile Velocity/Acceleration (rad/s, rad/s^2 -> register units, rounded up so the
        servo never lags the controller's own limits, and capped at the register's range: a
        limit beyond it (the controller asks for 20x its own) is no limit the servo can give)."""
        for j in self.calibration.joints:
            m = j.model
            if m.velocity_rad_s_per_unit and m.has_item("Profile Velocity"):
                units = _profile_units(max_speed / m.velocity_rad_s_per_unit)
                self.bus.write(j.id, m.item("Profile Velocity"), units, "a write of Profile "
                               "Velocity")
            if m.has_item("Profile Acceleration"):
                units = _profile_units(max_accel / PROFILE_ACCEL_RAD_S2)
                self.bus.write(j.id, m.item("Profile Acceleration"), units, "a write of Profile "
                               "Acceleration")

    def enable(self) -> np.ndarray:
        """Torque on without a jump; returns the angles it holds.

        Refuses (SafetyStop, torque stays off) when any joint is outside its calibrated range,
        naming the joint and where it is.
        """
        torque = self._shared("Torque Enable")
        self.configure()
        self._clear_watchdog()  # a tripped watchdog makes the servo refuse goals (e-manual 98)
        ticks = self.read_ticks()
        outside = self.calibration.outside(ticks)
        if outside:
            raise SafetyStop(f"{outside[0]}; torque stays off: move it into range by hand or "
                             "recalibrate (`armctl calibrate`)")
        self.set_profile(self.config.control.max_speed, self.config.control.max_accel)
        self._goal.write(ticks)  # goal := present, so enabling torque moves nothing
        self.last_goal_ticks = ticks
        for sid in self.ids:
            self.bus.write(sid, torque, 1, "a write of Torque Enable")
        self.enabled = True
        return self.calibration.to_rad(ticks)

    def disable(self) -> None:
        """Torque off on every servo (they go limp)."""
        self._write_each(self._shared("Torque Enable"), 0, "a write of Torque Enable")
        self.enabled = False

    # ---- safety and health --------------------------------------------------------------

    def arm_watchdog(self, timeout_s: float) -> None:
        """Arm the Bus Watchdog (98): each servo stops if no instruction arrives for
        ``timeout_s`` (20 ms units, 20 ms .. 2.54 s). A tripped watchdog (-1) is cleared first."""
        if not (math.isfinite(timeout_s) and WATCHDOG_UNIT_S <= timeout_s <= 127 * WATCHDOG_UNIT_S):
            raise InputError(f"watchdog timeout {timeout_s!r} s must be within 0.02..2.54 s")
        units = max(1, min(127, round(timeout_s / WATCHDOG_UNIT_S)))
        item = self._shared("Bus Watchdog")
        self._clear_watchdog()
        for sid in self.ids:
            self.bus.write(sid, item, units, "a write of Bus Watchdog")
        self.watchdog_s = units * WATCHDOG_UNIT_S

    def _clear_watchdog(self) -> None:
        item = self._shared("Bus Watchdog")
        for sid in self.ids:
            if self.bus.read(sid, item, "a read of Bus Watchdog") != 0:
                self.bus.write(sid, item, 0, "a write of Bus Watchdog")
        self.watchdog_s = None

    def disarm_watchdog(self) -> None:
        self._write_each(self._shared("Bus Watchdog"), 0, "a write of Bus Watchdog")
        self.watchdog_s = None

    def _write_each(self, item: ControlItem, value: int, what: str) -> None:
        """Write ``value`` to every servo, each one even when an earlier one fails, then raise
        the first failure: a servo in alarm must not keep the healthy ones from letting go (or
        from having their watchdog disarmed) on the way out."""
        first: ArmctlError | None = None
        for sid in self.ids:
            try:
                self.bus.write(sid, item, value, what)
            except ArmctlError as exc:
                first = first or exc
        if first is not None:
            raise first

    def watchdog_tripped(self) -> tuple[int, ...]:
        """IDs whose Bus Watchdog has fired (it reads -1 until cleared)."""
        item = self._shared("Bus Watchdog")
        return tuple(sid for sid in self.ids
                     if to_signed(self.bus.read(sid, item, "a read of Bus Watchdog"), 1) < 0)

    def reboot(self, servo_id: int) -> None:
        """REBOOT one servo: clears its hardware error; it comes back with torque off."""
        if servo_id not in self.ids:
            raise InputError(f"servo ID {servo_id} is not part of this arm (IDs {self.ids})")
        self.bus.reboot(servo_id)
        self.enabled = False
        deadline = self.clock.now() + REBOOT_WAIT_S
        while True:  # it does not answer while it boots
            try:
                self.bus.ping(servo_id)
                return
            except CommError:
                if self.clock.now() > deadline:
                    raise
                self.clock.sleep(0.05)

    def status(self) -> tuple[ServoStatus, ...]:
        """Temperature, voltage, load/current, hardware errors, moving and torque per servo.

        One READ per servo of the span holding all of them (64..146 on the X series): teleop
        asks every second, and six round trips a servo (up to a 16 ms USB latency each) stalled
        the loop for a third of a second, close to the 0.5 s bus watchdog."""
        out = []
        for j in self.calibration.joints:
            m, sid = j.model, j.id
            items = {name: m.item(name) for name in STATUS_ITEMS if m.has_item(name)}
            start = min(it.address for it in items.values())
            end = max(it.address + it.size for it in items.values())
            block = self.bus.read_bytes(sid, start, end - start, "a read of the servo status",
                                        check=False)

            def get(name: str, signed: bool = False, _items=items, _block=block,
                    _start=start) -> int | None:
                it = _items.get(name)
                return None if it is None else decode(_block, it.address - _start, it.size,
                                                      signed)

            load = get("Present Load", signed=True)
            current = get("Present Current", signed=True)
            out.append(ServoStatus(
                id=sid,
                link=j.link,
                temperature_c=float(get("Present Temperature") or 0),
                voltage_v=float(get("Present Input Voltage") or 0) * VOLTAGE_UNIT_V,
                load_percent=None if load is None else load * LOAD_UNIT_PERCENT,
                current_ma=None if current is None else current * CURRENT_UNIT_MA,
                hardware_errors=decode_hardware_error(get("Hardware Error Status") or 0),
                moving=bool(get("Moving")),
                torque_on=bool(get("Torque Enable")),
            ))
        return tuple(out)

    # ---- the end ------------------------------------------------------------------------

    def close(self, on_exit: str | None = None) -> None:
        """Leave the arm as ``on_exit`` says (config default): "hold" keeps torque on and
        disarms the watchdog so the servos keep holding; "torque_off" lets go. Then closes the
        port. Safe to call twice; a bus that is already gone is not an error here.

        A failure here never raises (it must not mask the error that got us here). It is printed
        as one line only when no exception is on its way out: otherwise it is that same failure
        (the servo in alarm, the unplugged bus), which its handler already reports."""
        if self.port is None:
            return
        mode = on_exit or self.config.control.on_exit
        unwinding = sys.exc_info()[1] is not None
        try:
            if self.watchdog_s is not None:
                self.disarm_watchdog()
            if mode == "torque_off" and self.enabled:
                self.disable()
        except Exception as exc:  # noqa: BLE001 - closing must not mask the original failure
            if not unwinding:
                log.warning("while closing the arm: %s", exc)
        finally:
            try:
                self.port.closePort()
            except Exception:  # noqa: BLE001
                pass
            self.port = None

    def __enter__(self) -> JointArm:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _profile_units(units: float) -> int:
    return max(1, min(PROFILE_MAX_UNITS, math.ceil(units)))


STATUS_ITEMS = ("Torque Enable", "Hardware Error Status", "Moving", "Present Load",
                "Present Current", "Present Input Voltage", "Present Temperature")
SYNCED_ITEMS = JointArm.synced_items


def shared_item(models, name: str, where: str) -> ControlItem:
    """One register of every model in ``models``, which must sit at one address and size: a
    GroupSyncRead/Write addresses all servos with the same start address and length."""
    lacking = sorted({m.name for m in models if not m.has_item(name)})
    if lacking:
        raise ConfigError(f"{where}: servos: {', '.join(lacking)} has no {name!r} register, "
                          "which armctl needs; use X-series (or newer) servos")
    items = {m.item(name) for m in models}
    if len(items) != 1:
        names = ", ".join(sorted({m.name for m in models}))
        raise ConfigError(f"{where}: servos: {name!r} sits at different addresses on {names}; "
                          "use models that share one control-table layout in one arm")
    return items.pop()


def calibration_for(config: ArmSetup) -> Calibration:
    """The arm's calibration file, or on the simulated bus without one the nominal calibration
    (and a note on stderr saying so)."""
    if config.calibration is not None and config.calibration.is_file():
        return load_calibration(config.calibration)
    if not config.bus.is_sim:
        where = f"{config.where}: calibration"
        if config.calibration is None:
            raise ConfigError(f"{where}: real hardware needs a calibration file; run `armctl "
                              f"calibrate --config {config.where}`")
        raise ConfigError(f"{where}: file {config.calibration} not found; run `armctl calibrate "
                          f"--config {config.where}`")
    return nominal_for(config)


def nominal_for(config: ArmSetup) -> Calibration:
    return nominal_calibration(
        config.name, [s.link for s in config.servos], [(s.id, s.model) for s in config.servos],
        list(config.joint_ranges))


def connect(config: ArmSetup, port: str | None = None, *, calibration: Calibration | None = None,
            quiet: bool = False, sim_positions=None,
            handler: Protocol2PacketHandler | None = None) -> JointArm:
    """Open the bus, ping every servo, check the calibration against them; torque stays off.

    ``port`` overrides the config's (``--port``). On "sim" the simulated servos start in the
    calibrated zero pose unless ``sim_positions`` (ticks) says otherwise. ``handler``: the
    Protocol 2.0 packet handler (default: `armctl.hal.stuffing.packet_handler()`).
    """
    config = config.with_port(port)
    cls = arm_class(config)
    for name in cls.synced_items:
        shared_item([s.model for s in config.servos], name, config.where)
    lock = PortLock(config.bus.port)  # first: a second armctl is told so before anything else
    try:
        return _connect(config, lock, calibration, quiet, sim_positions, handler)
    except BaseException:
        lock.release()
        raise


def _connect(config: ArmSetup, lock: PortLock, calibration: Calibration | None, quiet: bool,
             sim_positions: Sequence[int] | None,
             handler: Protocol2PacketHandler | None) -> JointArm:
    if calibration is None:
        calibration = calibration_for(config)
        if calibration.nominal and not quiet:
            log.warning("%s: no calibration file, using the nominal calibration (zero at each "
                        "model's zero tick, direction +1, range from the link limits)",
                        config.name)
    if [j.id for j in calibration.joints] != list(config.ids):
        raise ConfigError(f"{config.where}: servos: IDs {list(config.ids)} do not match the "
                          f"calibration's {[j.id for j in calibration.joints]}; recalibrate")
    bus = config.bus
    positions = sim_positions
    if bus.is_sim and positions is None:
        positions = [j.zero_tick if j.contains_tick(j.zero_tick) else (j.min_tick + j.max_tick) // 2
                     for j in calibration.joints]
    handle = open_locked(bus.port, bus.baudrate, lock=lock, latency_timer_ms=bus.latency_timer_ms,
                         timeout_ms=bus.timeout_ms,
                         servos=[(s.id, s.model.name) for s in config.servos],
                         positions=positions, protocol=getattr(bus, "protocol", 2.0))
    clock = _clock_of(handle)
    arm = arm_class(config)(config, handle, calibration, clock, handler)
    try:
        found = {sid: arm.bus.ping(sid).model_number for sid in config.ids}
        where = str(config.calibration) if config.calibration is not None else config.where
        check_against(calibration, [s.link for s in config.servos], found, where)
        if bus.fast_sync_read:
            arm.use_fast_read()
    except BaseException:
        arm.close(on_exit="hold")
        raise
    return arm


def arm_class(config: ArmSetup) -> type[JointArm]:
    """JointArm, or for ``bus.protocol: 1.0`` `armctl.hal.protocol1.Protocol1Arm`; every servo's
    model must speak the bus's protocol."""
    protocol = float(getattr(config.bus, "protocol", 2.0))
    from armctl.hal.protocol1 import PROTOCOL, Protocol1Arm, check_protocol

    check_protocol(config, protocol)
    return Protocol1Arm if protocol == PROTOCOL else JointArm


def _clock_of(port: PortHandler) -> Clock:
    clock = getattr(port, "clock", None)
    if clock is None:
        chain = getattr(port, "chain", None)
        clock = getattr(chain, "clock", None)
    return clock if clock is not None else WallClock()
