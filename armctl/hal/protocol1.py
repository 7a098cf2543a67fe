"""Protocol 1.0 servos (AX-12A, AX-18A, MX-28/64/106 in Protocol 1.0) behind the same HAL.

Why: Protocol 1.0 and 2.0 are two framings of one servo model (docs/architecture.md), so the bus
policy (bounded retries, one-line errors naming the servo) and the joint-level arm (clamped goals,
goal := present before torque on, NaN refused, range check) are `armctl.hal.bus.Bus` and
`armctl.hal.arm.JointArm`; this module holds only what Protocol 1.0 does differently, through
the SDK's own `Protocol1PacketHandler`, `GroupSyncWrite` and `GroupBulkRead`:

- **The error byte** (e-manual Protocol 1.0 "Status Packet"): no alert bit and no Hardware
  Error Status register; every status carries seven flags, decoded by `decode_error`.
- **No SYNC READ**: Present Position is read with one BULK READ on MX servos and with one READ
  per servo on AX servos (which have no BULK READ), all in the same cycle. The SDK's
  GroupBulkRead passes Protocol 1.0's ``bulkReadTx`` one argument too many (dynamixel-sdk 4.1.0
  raises TypeError on every Protocol 1.0 bulk read); `_BulkRead` sends it with the handler's
  own signature and keeps each status's error byte, as `armctl.hal.bus._SyncRead` does.
- **No broadcast ping and no REBOOT**: a scan pings each ID in turn; an alarm is cleared by
  removing its cause and writing Torque Limit again (what the e-manual says re-arms a servo
  after an alarm shutdown), or by a power cycle.
- **No watchdog**: nothing stops a Protocol 1.0 servo when the host dies; it holds its last
  goal. What stands in for the watchdog is (1) the host's exit policy (`control.on_exit`, run
  on every exit, Ctrl-C and SIGTERM), (2) that every goal, including the last, is inside the
  calibrated range (clamped in radians and ticks, and the CW/CCW Angle Limits in EEPROM are the
  calibrated range, so the servo refuses anything else itself), and (3) the torque a holding
  servo can apply, bounded by Torque Limit (34), which `enable` sets from Max Torque (14):
  lower Max Torque in EEPROM to bound what a servo pushes with when nobody is watching.
- **Units per model** come from the model data (`armctl.servo_models`): AX 10 bits over 300°,
  MX 12 bits over 360°. Speed and load are sign-magnitude (bit 10 = clockwise), not two's
  complement; voltage is 0.1 V, temperature 1 °C.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from collections.abc import Iterable, Mapping, Sequence

import numpy as np
from dynamixel_sdk import (
    COMM_NOT_AVAILABLE,
    COMM_SUCCESS,
    INST_PING,
    GroupBulkRead,
    PortHandler,
    Protocol1PacketHandler,
)

from armctl.errors import CommError, ConfigError, HardwareError
from armctl.hal.arm import JointArm, ServoStatus
from armctl.hal.bus import (
    _PORT_ERRORS,
    Bus,
    PingResult,
    _model_or_none,
    decode,
    exchange,
    lost_port,
)
from armctl.hal.calibration import JointCalibration
from armctl.servo_models import (
    PROTOCOL1_ERROR_BITS,
    ControlItem,
    ServoModel,
    decode_direction_bit,
    protocol1_error_names,
)

PROTOCOL = 1.0
# Fixed on every Protocol 1.0 model (e-manual, each model's control table): the first bytes say
# what the servo is before its model (and so its table) is known.
MODEL_NUMBER = ControlItem(0, 2)
FIRMWARE_VERSION = ControlItem(2, 1)
MAX_ID = 253  # 0..253 answer; 254 (0xFE) is broadcast (e-manual Protocol 1.0 "Packet ID")

# The error flags that are the servo's own faults (the rest say an instruction was refused); the
# default Shutdown (18) turns torque off for overheating and overload (e-manual AX-12A).
HARDWARE_ERRORS = ("input voltage", "overheating", "overload")
_HARDWARE_MASK = sum(PROTOCOL1_ERROR_BITS[name] for name in HARDWARE_ERRORS)
VOLTAGE_UNIT_V = 0.1  # Present Voltage (42), also in the model data's [unit info]
MOVING_SPEED_MAX = 1023  # Moving Speed (32) in joint mode; 0 means "as fast as it can", no limit


def decode_error(error: int) -> tuple[str, ...]:
    """The status error byte -> names, e.g. 0x24 -> ("overheating", "overload")."""
    return protocol1_error_names(error) + (("unknown bit 0x80",) if error & 0x80 else ())


def uses_bulk_read(model: ServoModel) -> bool:
    """MX servos answer BULK READ; AX servos do not (e-manual Protocol 1.0 "Bulk Read": MX
    series only; the simulator's chain decides by the same name test)."""
    return model.name.upper().startswith("MX")


def item_named(model: ServoModel, *names: str) -> ControlItem | None:
    """The first of ``names`` the model's table has: the same register is called "Present Input
    Voltage" in Protocol 2.0 tables and "Present Voltage" in Protocol 1.0 ones."""
    for name in names:
        if model.has_item(name):
            return model.item(name)
    return None


class _BulkRead(GroupBulkRead):
    """The SDK's GroupBulkRead for Protocol 1.0, with its transmit fixed and each status's error
    byte kept (see the module docstring)."""

    def __init__(self, port: PortHandler, ph: Protocol1PacketHandler) -> None:
        super().__init__(port, ph)
        self.errors: dict[int, int] = {}
        self.failed_id: int | None = None

    def txPacket(self) -> int:  # noqa: N802 (SDK's name)
        if not self.data_dict:
            return COMM_NOT_AVAILABLE
        if self.is_param_changed or not self.param:
            self.makeParam()
        return self.ph.bulkReadTx(self.port, self.param, len(self.data_dict) * 3)

    def rxPacket(self) -> int:  # noqa: N802
        self.last_result = False
        self.errors = {}
        self.failed_id = None
        if not self.data_dict:
            return COMM_NOT_AVAILABLE
        for dxl_id, entry in self.data_dict.items():
            data, result, error = self.ph.readRx(self.port, dxl_id, entry[2])
            if result != COMM_SUCCESS:
                self.failed_id = dxl_id
                return result
            entry[0] = data
            self.errors[dxl_id] = error
        self.last_result = True
        return COMM_SUCCESS


class Protocol1Bus(Bus):
    """A `Bus` speaking Protocol 1.0: the same retries and messages, its own error byte."""

    protocol = PROTOCOL

    def __init__(self, port: PortHandler, *, retries: int = 3,
                 handler: Protocol1PacketHandler | None = None,
                 labels: Mapping[int, str] | None = None,
                 models: Mapping[int, ServoModel] | None = None) -> None:
        super().__init__(port, retries=retries,
                         handler=handler if handler is not None else Protocol1PacketHandler(),
                         labels=labels, models=models)

    def check_error(self, dxl_id: int, error: int, what: str) -> None:
        """Raise for a non-zero error byte: a hardware fault (voltage, overheating, overload)
        or a refusal (angle limit, range, checksum, instruction)."""
        if not error:
            return
        names = decode_error(error)
        if error & _HARDWARE_MASK:
            raise HardwareError(
                f"{self.name(dxl_id)} reports a hardware error: {', '.join(names)}; remove the "
                "cause (cool it, check the supply, free the joint); after an alarm shutdown "
                "torque comes back on the next enable, or power-cycle it")
        raise HardwareError(f"{self.name(dxl_id)} refused {what}: {', '.join(names)} error")

    def hardware_errors(self, dxl_id: int) -> tuple[str, ...]:
        """The error flags of a fresh status (Protocol 1.0 keeps them in every status, not in a
        register): one READ of the model number, its error byte decoded."""
        _, error = self.read_with_error(dxl_id, MODEL_NUMBER, "a read of Model Number")
        return decode_error(error)

    def read_bytes_with_error(self, dxl_id: int, address: int, length: int,
                              what: str) -> tuple[list[int], int]:
        """``length`` bytes from ``address`` and the status's error byte, unchecked: the
        per-servo reads of a cycle check it themselves, health reports decode it."""
        data, error = self._attempt(
            dxl_id, what, lambda: self.ph.readTxRx(self.port, dxl_id, address, length))
        return list(data), error

    def read_with_error(self, dxl_id: int, item: ControlItem, what: str) -> tuple[int, int]:
        """A register and the status's error byte, unchecked."""
        data, error = self.read_bytes_with_error(dxl_id, item.address, item.size, what)
        return decode(data, 0, item.size), error

    def ping(self, dxl_id: int) -> PingResult:
        """PING (the one instruction a servo answers at Status Return Level 0), then one READ
        of Model Number and Firmware Version (0..2): Protocol 1.0's PING status carries
        neither."""
        def exchange() -> tuple[None, int, int]:
            packet = [0] * 6
            packet[2], packet[3], packet[4] = dxl_id, 2, INST_PING
            _, result, error = self.ph.txRxPacket(self.port, packet)
            return None, result, error

        self._attempt(dxl_id, "a ping", exchange)
        span = FIRMWARE_VERSION.address + FIRMWARE_VERSION.size - MODEL_NUMBER.address
        data, _ = self.read_bytes_with_error(dxl_id, MODEL_NUMBER.address, span,
                                             "a read of Model Number")
        number = decode(data, 0, MODEL_NUMBER.size)
        firmware = decode(data, FIRMWARE_VERSION.address - MODEL_NUMBER.address, 1)
        return PingResult(dxl_id, number, firmware, _model_or_none(number))

    def scan(self, ids: Iterable[int] | None = None, *,
             expected: Iterable[int] = ()) -> tuple[PingResult, ...]:
        """Every servo that answers, by ID: one PING per ID (Protocol 1.0 has no broadcast
        ping), each ``expected`` ID with the bus's retries and every other with none (a missing
        ID is the rule there, not a lost status). A full scan costs 254 timeouts of
        ``2 x latency + timeout_ms``."""
        wanted = set(expected)
        found = []
        retries = self.retries
        try:
            for dxl_id in (range(MAX_ID + 1) if ids is None else ids):
                self.retries = retries if dxl_id in wanted else 0
                try:
                    found.append(self.ping(dxl_id))
                except CommError:
                    continue
        finally:
            self.retries = retries
        return tuple(found)

    def reboot(self, dxl_id: int) -> None:
        raise HardwareError(
            f"{self.name(dxl_id)} speaks Protocol 1.0, which has no REBOOT; remove the alarm's "
            "cause and enable torque again (Torque Limit is re-armed on enable), or power-cycle")

    def sync_reader(self, item: ControlItem, ids: Sequence[int]) -> Protocol1Reader:
        models = [self.models.get(i) for i in ids]
        bulk = all(m is not None and uses_bulk_read(m) for m in models)
        return (BulkReader if bulk else EachReader)(self, item, ids)


class Protocol1Reader(ABC):
    """One register from a fixed set of servos per call; the same interface as
    `armctl.hal.bus.SyncReader` (``read``, ``raw``, ``errors``). Subclasses say how the bytes
    are fetched (`EachReader`, `BulkReader`)."""

    def __init__(self, bus: Protocol1Bus, item: ControlItem, ids: Sequence[int]) -> None:
        self.bus = bus
        self.item = item
        self.ids = tuple(ids)
        self._errors: dict[int, int] = {}

    @abstractmethod
    def _fetch(self, what: str) -> dict[int, list[int]]:
        """ID -> the register's bytes, with ``self._errors`` set to each status's error byte."""

    def raw(self, what: str = "a read", *, check: bool = True) -> dict[int, list[int]]:
        data = self._fetch(what)
        if check:
            for dxl_id in self.ids:
                self.bus.check_error(dxl_id, self._errors.get(dxl_id, 0), what)
        return data

    def errors(self) -> dict[int, int]:
        return dict(self._errors)

    def read(self, what: str = "a read", *, signed: bool = False) -> list[int]:
        data = self.raw(what)
        return [decode(data[i], 0, self.item.size, signed) for i in self.ids]

    @abstractmethod
    def send(self) -> None:
        """Put the read's instruction on the bus ahead of `receive` (`SyncReader.send`'s seam).
        """

    def receive(self, what: str = "a read", *, signed: bool = False) -> list[int]:
        """`read`, after a `send` (`SyncReader.receive`'s seam)."""
        return self.read(what, signed=signed)


class EachReader(Protocol1Reader):
    """One READ per servo (AX servos have no BULK READ), each retried on its own."""

    def send(self) -> None:
        """Nothing goes ahead: each READ waits for its status before the next, so `receive`
        does the whole read."""
        return None

    def _fetch(self, what: str) -> dict[int, list[int]]:
        out = {}
        self._errors = {}
        for dxl_id in self.ids:
            out[dxl_id], self._errors[dxl_id] = self.bus.read_bytes_with_error(
                dxl_id, self.item.address, self.item.size, what)
        return out


class BulkReader(Protocol1Reader):
    """One BULK READ of the register from every servo (MX series), retried as a whole."""

    def __init__(self, bus: Protocol1Bus, item: ControlItem, ids: Sequence[int]) -> None:
        super().__init__(bus, item, ids)
        self.group = _BulkRead(bus.port, bus.ph)
        for dxl_id in self.ids:
            self.group.addParam(dxl_id, item.address, item.size)
        self._sent: int | None = None  # the result of a `send` whose statuses are not read yet

    def send(self) -> None:
        """The BULK READ instruction alone; `receive` reads the statuses (the controller computes
        while they travel, as with `armctl.hal.bus.SyncReader.send`)."""
        self._sent = exchange(self.bus.port, self.group.txPacket)

    def _fetch(self, what: str) -> dict[int, list[int]]:
        bus, group = self.bus, self.group
        result = COMM_SUCCESS
        sent, self._sent = self._sent, None
        for attempt in range(bus.retries + 1):
            try:
                if attempt == 0 and sent == COMM_SUCCESS:  # the statuses of `send`
                    result = group.rxPacket()
                else:
                    bus.port.is_using = False
                    result = group.txRxPacket()
            except _PORT_ERRORS as exc:
                raise lost_port(bus.port, exc) from None
            if result == COMM_SUCCESS:
                bus.retried += attempt
                break
        else:
            failed = group.failed_id if group.failed_id is not None else self.ids[0]
            raise bus._comm_error(failed, what, result, bus.retries + 1)
        self._errors = dict(group.errors)
        return {dxl_id: list(group.data_dict[dxl_id][0]) for dxl_id in self.ids}


def make_bus(protocol: float, port: PortHandler, **kwargs) -> Bus:
    """The bus for ``protocol`` (1.0 or 2.0) on ``port``; ``kwargs`` as for `Bus`."""
    if protocol == PROTOCOL:
        return Protocol1Bus(port, **kwargs)
    if protocol == 2.0:
        return Bus(port, **kwargs)
    raise ConfigError(f"bus.protocol: {protocol!r} is not 1.0 or 2.0")


def speed_units(model: ServoModel, rad_s: float) -> int:
    """Moving Speed (32) for ``rad_s``, rounded up so the servo never lags the controller, and
    at least 1 (0 would mean "as fast as it goes", no limit at all)."""
    unit = model.units.get("Moving Speed")
    scale = unit.scale if unit is not None else model.velocity_rad_s_per_unit
    if not scale:
        raise ConfigError(f"{model.name}: the model data has no Moving Speed unit")
    return max(1, min(MOVING_SPEED_MAX, math.ceil(rad_s / scale)))


def _scale(model: ServoModel, name: str, default: float) -> float:
    unit = model.units.get(name)
    return unit.scale if unit is not None else default


def check_protocol(config, protocol: float) -> None:
    """Every servo's model must be one whose table is for the bus's protocol."""
    for i, s in enumerate(config.servos):
        if s.model.protocol != protocol:
            raise ConfigError(
                f"{config.where}: servos[{i}].model: {s.model.name} speaks Protocol "
                f"{s.model.protocol:.1f} but bus.protocol is {protocol:.1f}; set bus.protocol to "
                f"{s.model.protocol:.1f} or change the servo's protocol with Dynamixel Wizard")


STATUS_ITEMS = ("Torque Enable", "Moving", "Present Load", "Present Voltage",
                "Present Temperature")


class Protocol1Arm(JointArm):
    """`JointArm` on Protocol 1.0 servos: the same cycle, clamps and checks; the EEPROM limits
    are the CW/CCW Angle Limits, the profile is Moving Speed, and there is no watchdog (see the
    module docstring for what stands in for it)."""

    bus_class = Protocol1Bus
    fast_reads = False
    synced_items = ("Present Position", "Goal Position", "Torque Enable")

    def eeprom_wanted(self, j: JointCalibration) -> list[tuple[str, int]]:
        """Return Delay Time 0 and the calibrated range as CW (low) / CCW (high) Angle Limit:
        a goal outside them is refused by the servo with an angle limit error (e-manual)."""
        return [("Return Delay Time", 0), ("CW Angle Limit", j.min_tick),
                ("CCW Angle Limit", j.max_tick)]

    def configure(self) -> None:
        """As `JointArm.configure`, first refusing a servo whose EEPROM is locked (Lock (47) is
        1 until a power cycle, e-manual) with that said, not as the bare refusal it answers."""
        changes = self.eeprom_changes()
        for sid in sorted({sid for sid, _, _ in changes}):
            m = self.models[sid]
            if m.has_item("Lock") and self.bus.read(sid, m.item("Lock"), "a read of Lock"):
                names = ", ".join(name for i, name, _ in changes if i == sid)
                raise HardwareError(
                    f"{self.bus.name(sid)} has its EEPROM locked (Lock is 1) and needs {names} "
                    "written; power-cycle it (the lock lasts until then) and start again")
        super().configure()

    def set_profile(self, max_speed: float, max_accel: float) -> None:
        """Moving Speed (32) from ``max_speed``; Protocol 1.0 servos take no acceleration limit
        (MX's Goal Acceleration aside), so the controller's own ``max_accel`` is the only one."""
        for j in self.calibration.joints:
            self.bus.write(j.id, j.model.item("Moving Speed"), speed_units(j.model, max_speed),
                           "a write of Moving Speed")

    def enable(self) -> np.ndarray:
        """As `JointArm.enable`, after setting Torque Limit (34) to Max Torque (14): an alarm
        shutdown leaves Torque Limit at 0 and the servo limp until it is written again
        (e-manual AX-12A "Torque Limit"), and Max Torque is the bound a user sets in EEPROM."""
        for j in self.calibration.joints:
            m = j.model
            limit = self.bus.read(j.id, m.item("Max Torque"), "a read of Max Torque")
            self.bus.write(j.id, m.item("Torque Limit"), limit, "a write of Torque Limit")
        return super().enable()

    # Protocol 1.0 has no Bus Watchdog: nothing to arm, clear or disarm.
    def arm_watchdog(self, timeout_s: float) -> None:
        """No watchdog exists in Protocol 1.0 (the module docstring says what stands in for
        it); ``watchdog_s`` stays None so the exit path has nothing to disarm."""
        self.watchdog_s = None

    def _clear_watchdog(self) -> None:
        self.watchdog_s = None

    def disarm_watchdog(self) -> None:
        self.watchdog_s = None

    def watchdog_tripped(self) -> tuple[int, ...]:
        return ()

    def status(self) -> tuple[ServoStatus, ...]:
        """One READ per servo of Torque Enable .. Moving (24..46 on AX and MX); its error byte
        is the hardware error status (Protocol 1.0 has no such register)."""
        out = []
        for j in self.calibration.joints:
            m, sid = j.model, j.id
            items = {name: m.item(name) for name in STATUS_ITEMS}
            start = min(it.address for it in items.values())
            end = max(it.address + it.size for it in items.values())
            block, error = self.bus.read_bytes_with_error(sid, start, end - start,
                                                          "a read of the servo status")

            def get(name: str, _block=block, _start=start, _items=items) -> int:
                it = _items[name]
                return decode(_block, it.address - _start, it.size)

            load = decode_direction_bit(get("Present Load"))
            out.append(ServoStatus(
                id=sid, link=j.link,
                temperature_c=float(get("Present Temperature")),
                voltage_v=get("Present Voltage") * _scale(m, "Present Voltage", VOLTAGE_UNIT_V),
                load_percent=load * _scale(m, "Present Load", 0.1),
                current_ma=None,
                hardware_errors=decode_error(error),
                moving=bool(get("Moving")),
                torque_on=bool(get("Torque Enable")),
            ))
        return tuple(out)
