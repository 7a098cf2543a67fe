"""One simulated servo: its control table memory, access rules, motion, watchdog and errors.

Behaviour follows the e-manual's X-series pages: Torque Enable (64) locks the EEPROM area;
Goal Position is limited by Min/Max Position Limit (48, 52); the present position follows the
goal with the velocity-based trapezoidal profile of Profile Velocity (112, 0.229 rev/min) and
Profile Acceleration (108, 214.577 rev/min^2), 0 meaning "no limit" (then the Velocity Limit (44)
caps the speed, as the servo's own maximum); Bus Watchdog (98, 20 ms units) stops the servo and
reads -1 when no instruction arrives in time while torque is on, after which goal writes answer
Data Range Error until 0 is written; Hardware Error Status (70) bits named in Shutdown (63)
switch torque off, and every status packet then carries the alert bit (0x80). As a real X-series
servo does, Present Position wraps back into one turn (0..4095) at a reboot, when torque goes on
in Position mode and when Operating Mode changes to Position (the absolute encoder knows only the
angle within a turn); a Homing Offset outside +-1024 is ignored in Position mode (e-manual,
"Homing Offset (20)"); Goal PWM (100) powers up at PWM Limit (36) and caps the output, so the
speed, in every mode but PWM; Control Table Backup keeps the EEPROM, gains, profile and indirect
addresses apart and brings them back. Torque-off joints can be moved by a scripted `Hand`.

Protocol 1.0 models (AX, MX "-P1") run the same motion behind their own table: CW/CCW Angle Limit
(6, 8) bound Goal Position (30), Moving Speed (32, 0 = the no-load speed) caps the speed, Goal
Acceleration (73, MX, 8.583 deg/s^2, 0 = no limit) the acceleration, both Angle Limits 0 is wheel
mode (Moving Speed with its direction bit 10 is the speed); Lock (47) locks the EEPROM until a
reset, torque does not; an Alarm Shutdown error sets Torque Limit (34) to 0 instead of switching
torque off (AX-12A e-manual, "Alarm LED / Alarm Shutdown"); the error bits are live conditions.
Multi-turn mode and the MX-64/106 torque control mode are not simulated (the servo holds still).

Motion is integrated lazily up to the clock's ``now()`` whenever the servo is touched.
"""

from __future__ import annotations

import math

from armctl.servo_models import (
    ServoModel,
    decode_direction_bit,
    encode_direction_bit,
    protocol1_baud_matches,
    protocol1_baud_rate,
)
from armctl.sim.clock import Clock
from armctl.sim.control_table import (
    ALIASES_P1,
    BAUD_RATES,
    ControlTableLayout,
    TableItem,
    baud_register_for,
    layout_for,
    supply_decivolts,
)
from armctl.sim.hand import Hand
from armctl.sim.protocol import ALERT_BIT, ErrorCode
from armctl.sim.protocol1 import protocol1_error_byte

_STEP_S = 0.001  # integration step while accelerating (1 ms)
_RPM_PER_UNIT = 0.229  # Profile Velocity / Velocity Limit unit
_RPM2_PER_UNIT = 214.577  # Profile Acceleration unit (velocity-based profile)
_P1_DEG_S2_PER_UNIT = 8.583  # MX Goal Acceleration unit (MX-28 e-manual, "Goal Acceleration")
_P1_CONDITION_BITS = 0x05  # input voltage, overheating: live conditions in Protocol 1.0
_AMBIENT_C = 25.0
_THERMAL_TAU_S = 120.0
_GOAL_ITEMS = ("Goal PWM", "Goal Current", "Goal Velocity", "Goal Position")
_POSITION_MODES = (3, 4, 5)  # position, extended position, current-based position
_VELOCITY_MODE = 1
# Read-only items the servo computes from its physical state on every read.
_LIVE_ITEMS = frozenset({
    "Present Position", "Position Trajectory", "Present Velocity", "Velocity Trajectory",
    "Present Load", "Present Current", "Present PWM", "Present Input Voltage",
    "Present Temperature", "Moving", "Moving Status", "Realtime Tick", "Hardware Error Status",
    "Present Speed", "Present Voltage", "Current",  # Protocol 1.0 names
})


def _decode(data: bytes | bytearray, signed: bool) -> int:
    return int.from_bytes(bytes(data), "little", signed=signed)


def _encode(value: int, size: int, signed: bool) -> bytes:
    if signed:
        lo, hi = -(1 << (8 * size - 1)), (1 << (8 * size - 1)) - 1
    else:
        lo, hi = 0, (1 << (8 * size)) - 1
    value = max(lo, min(hi, int(value)))
    return value.to_bytes(size, "little", signed=signed)


class SimServo:
    """A simulated Dynamixel. Protocol-facing methods return `ErrorCode` values (0 = fine)."""

    def __init__(
        self,
        servo_id: int,
        model: ServoModel,
        clock: Clock,
        *,
        position: int | None = None,
        firmware: int = 52,
        baudrate: int = 1_000_000,
    ) -> None:
        self.model = model
        self.p1 = model.protocol == 1.0
        self.connected = True  # False: unplugged from the bus (SimChain.disconnect)
        self.hand: Hand | None = None  # moves the shaft while it is limp (SimChain(hand=...))
        self._limp: tuple[float, float] | None = None  # (since, position then) for the hand
        self.layout: ControlTableLayout = layout_for(model)
        self.clock = clock
        self.firmware = firmware
        self.mem = bytearray(self.layout.size)
        self._cache: dict[str, int] = {}
        self._spans = {
            it.name: (it.address, it.address + it.size, it.rule.signed)
            for it in self.layout.items.values()
        }
        self._alias: dict[str, str] = {}
        if self.p1:
            self._alias = {x: p for x, p in ALIASES_P1.items() if p in self._spans}
            self._spans.update({x: self._spans[p] for x, p in self._alias.items()})
        # Live registers refreshed since the state last changed (refreshed on read, per item).
        self._fresh: set[str] = set()
        self._live_spans = tuple(
            (name, span) for name, span in self._spans.items() if name in _LIVE_ITEMS
        )
        self._move_limits: tuple[float, float] | None = None  # time-based profile of this move
        self._velocity_unit = (model.velocity_rad_s_per_unit
                               or _RPM_PER_UNIT * 2 * math.pi / 60.0) / model.rad_per_tick
        self.supply_decivolts = supply_decivolts(model)
        self.temperature_c = _AMBIENT_C
        self._hw_error = 0
        self._held_error = 0  # Protocol 1.0: bits raised from outside, held until a reset
        self._pos = float(model.zero_tick if position is None else position)  # raw ticks
        self._vel = 0.0  # raw ticks/s
        self._acc = 0.0  # last acceleration, ticks/s^2 (for the load estimate)
        self._t = clock.now()
        self._last_instruction = self._t
        self._torque_on_since = self._t
        self._registered: tuple[int, bytes] | None = None
        self._backup: dict[str, int] | None = None  # Control Table Backup (0x20)
        self.booting_until = -math.inf
        self._load_defaults(keep=())
        self.set_value("ID", servo_id)
        if "Baud Rate" in self.layout.items:
            self.set_value("Baud Rate", baud_register_for(model, baudrate))
        self._goal_to_present()
        self._fresh.clear()

    # ------------------------------------------------------------------ register helpers
    def value(self, name: str) -> int:
        """The current value of item ``name`` (motion integrated first)."""
        self.integrate()
        self._sync_live()
        return self._raw_value(name)

    def _raw_value(self, name: str) -> int:
        start, end, signed = self._spans[name]
        return int.from_bytes(self.mem[start:end], "little", signed=signed)

    def _get(self, name: str, default: int = 0) -> int:
        """A stored (not computed) register, through a cache emptied by every write."""
        value = self._cache.get(name)
        if value is None:
            span = self._spans.get(name)
            if span is None:
                return default
            value = int.from_bytes(self.mem[span[0] : span[1]], "little", signed=span[2])
            if name not in _LIVE_ITEMS:
                self._cache[name] = value
        return value

    def _sync_live(self, lo: int = 0, hi: int | None = None) -> None:
        """Bring the computed registers overlapping bytes lo..hi up to date."""
        hi = self.layout.size if hi is None else hi
        fresh = self._fresh
        stale = [(name, span) for name, span in self._live_spans
                 if name not in fresh and span[1] > lo and span[0] < hi]
        if not stale:
            return
        values = self._live_values()
        mem = self.mem
        for name, (start, end, signed) in stale:
            mem[start:end] = _encode(values[name], end - start, signed)
            fresh.add(name)

    def set_value(self, name: str, value: int) -> None:
        """Poke an item, bypassing access rules (test setup: "firmware 38", "return delay 0").

        Items the servo computes (Present *, Moving, ...) are not poked: use
        `set_present_ticks`, `set_temperature`, `set_supply_voltage`, `raise_hardware_error`.
        """
        if name in _LIVE_ITEMS:
            raise ValueError(f"{name!r} is computed by the simulated servo; use set_present_ticks, "
                             "set_temperature, set_supply_voltage or raise_hardware_error")
        item = self.layout.items[self._alias.get(name, name)]
        self._cache.clear()
        self.mem[item.address : item.address + item.size] = _encode(value, item.size,
                                                                    item.rule.signed)

    def _load_defaults(self, keep: tuple[str, ...]) -> None:
        saved = {name: self._raw_value(name) for name in keep if name in self.layout.items}
        self._cache.clear()
        for item in self.layout.items.values():
            self.mem[item.address : item.address + item.size] = _encode(
                item.rule.default, item.size, item.rule.signed
            )
        self.set_value("Model Number", self.model.number)
        if "Firmware Version" in self.layout.items:
            self.set_value("Firmware Version", self.firmware)
        for name, value in saved.items():
            self.set_value(name, value)
        if "Torque Limit" in self.layout.items and "Max Torque" in self.layout.items:
            self.set_value("Torque Limit", self._raw_value("Max Torque"))  # "ADD 14&15"
        if "Goal PWM" in self.layout.items and "PWM Limit" in self.layout.items:
            self.set_value("Goal PWM", self._raw_value("PWM Limit"))  # powers up at PWM Limit
        if self._backup is not None and "Backup Ready" in self.layout.items:
            self.set_value("Backup Ready", 1)  # the backup lives in its own flash area

    # ------------------------------------------------------------------ public inspection API
    @property
    def id(self) -> int:
        return self._get("ID")

    @property
    def baudrate(self) -> int | None:
        """The bit rate it listens at; None for models whose table has no "Baud Rate" item."""
        if "Baud Rate" not in self.layout.items:
            return None
        if self.p1:
            return round(protocol1_baud_rate(self._get("Baud Rate")))
        return BAUD_RATES.get(self._get("Baud Rate"), 0)

    def hears(self, baudrate: int | None) -> bool:
        """Whether it understands a bus at ``baudrate`` (None: unknown, assume yes).

        X series: the exact rate of its Baud Rate register; Protocol 1.0: within 3 % of
        2 Mbps / (value + 1) (e-manual: "Less than 3% ... will not affect UART communication").
        """
        if baudrate is None or "Baud Rate" not in self.layout.items:
            return True
        if self.p1:
            return protocol1_baud_matches(self._get("Baud Rate"), baudrate)
        return self.baudrate == baudrate

    @property
    def status_return_level(self) -> int:
        return self._get("Status Return Level", 2)

    @property
    def return_delay_s(self) -> float:
        return self._get("Return Delay Time") * 2e-6

    @property
    def torque_enabled(self) -> bool:
        return bool(self._get("Torque Enable"))

    @property
    def present_ticks(self) -> int:
        return self.value("Present Position")

    @property
    def goal_ticks(self) -> int:
        return self._get("Goal Position")

    @property
    def hardware_error(self) -> int:
        return self._hw_error

    @property
    def watchdog_tripped(self) -> bool:
        return self._get("Bus Watchdog") == -1

    def memory(self) -> bytes:
        """A copy of the whole control table as a host would read it."""
        self.integrate()
        self._sync_live()
        return bytes(self.mem)

    def set_present_ticks(self, ticks: int) -> None:
        """Move the output shaft from outside, as a hand does (with torque on it moves back)."""
        self.integrate()
        self._pos = float(ticks) - self._offset()
        self._vel = 0.0
        self._limp = None  # a hand that moves it starts again from here
        self._fresh.clear()

    def raise_hardware_error(self, bits: int) -> None:
        """Set Hardware Error Status bits now (a reboot clears them)."""
        self.integrate()
        self._hw_error |= bits & 0xFF
        self._held_error |= bits & 0xFF
        self._apply_shutdown()
        self._fresh.clear()

    def error_byte(self, code: int) -> int:
        """The status packet's Error field: the error number plus the alert bit (Protocol 2.0);
        the error bits of ``code`` and of the servo's present conditions (Protocol 1.0)."""
        if self.p1:
            return protocol1_error_byte(code, self._hw_error)
        return (int(code) & 0x7F) | (ALERT_BIT if self._hw_error else 0)

    # ------------------------------------------------------------------ protocol operations
    def heard_instruction(self) -> None:
        """Any instruction addressed to this servo restarts the Bus Watchdog interval."""
        self.integrate()
        self._last_instruction = self.clock.now()

    def read(self, address: int, length: int) -> tuple[int, bytes]:
        """READ: the bytes a host gets (gaps between items read as 0, past the end: Access)."""
        if length < 0 or address < 0 or address + length > self.layout.size:
            return ErrorCode.ACCESS, b""
        self.integrate()
        indirect = [a for a in range(address, address + length) if a in self.layout.indirect]
        redirected = {a: ref for a in indirect if (ref := self._raw_value_at_indirect(a)) != a}
        if redirected:
            self._sync_live()  # an indirect item may point at any computed register
        else:
            self._sync_live(address, address + length)
        out = bytearray(self.mem[address : address + length])
        for a, ref in redirected.items():
            if 0 <= ref < self.layout.size:
                out[a - address] = self.mem[ref]
        return ErrorCode.NONE, bytes(out)

    def _raw_value_at_indirect(self, data_address: int) -> int:
        addr_item = self.layout.indirect[data_address]
        return _decode(self.mem[addr_item : addr_item + 2], False)

    def check_write(self, address: int, data: bytes) -> int:
        """Validate a write without applying it (also used by REG WRITE)."""
        self.integrate()
        end = address + len(data)
        if not data or address < 0 or end > self.layout.size:
            return ErrorCode.ACCESS if data else ErrorCode.DATA_LENGTH
        items: list[TableItem] = []
        a = address
        while a < end:
            name = self.layout.owner[a]
            if name is None:
                return ErrorCode.ACCESS
            item = self.layout.items[name]
            if item.address != a or item.address + item.size > end:
                return ErrorCode.DATA_LENGTH
            items.append(item)
            a += item.size
        new_values = {
            it.name: _decode(data[it.address - address : it.address - address + it.size],
                             it.rule.signed)
            for it in items
        }
        if self.p1:  # Lock (47) locks the EEPROM until a reset, and cannot be undone by a write
            eeprom_locked = bool(self._get("Lock"))
            if eeprom_locked and new_values.get("Lock", 1) == 0:
                return ErrorCode.DATA_RANGE
        else:
            eeprom_locked = self.torque_enabled and new_values.get("Torque Enable", 1) != 0
        for it in items:
            if not it.rule.writable:
                return ErrorCode.ACCESS
            if it.eeprom and eeprom_locked:
                return ErrorCode.ACCESS
            if it.name.startswith("Indirect Data"):
                ref = self._raw_value_at_indirect(it.address)
                if ref != it.address and not self._indirect_target_writable(ref):
                    return ErrorCode.ACCESS
            if it.name in _GOAL_ITEMS and self.watchdog_tripped:
                return ErrorCode.DATA_RANGE
            value = new_values[it.name]
            if it.name == "Goal Position" and self._mode() == 4:
                lo, hi = -1_048_575, 1_048_575  # extended position mode ignores the limits
                if not lo <= value <= hi:
                    return ErrorCode.DATA_RANGE
                continue
            lo = self._bound(it.rule.lo, new_values)
            hi = self._bound(it.rule.hi, new_values)
            if (lo is not None and value < lo) or (hi is not None and value > hi):
                return ErrorCode.DATA_LIMIT if it.rule.limit_error else ErrorCode.DATA_RANGE
        return ErrorCode.NONE

    def _indirect_target_writable(self, address: int) -> bool:
        name = self.layout.owner[address] if 0 <= address < self.layout.size else None
        if name is None:
            return False
        item = self.layout.items[name]
        return item.rule.writable and not (item.eeprom and self.torque_enabled)

    def _bound(self, bound: int | str | None, pending: dict[str, int]) -> int | None:
        if bound is None or isinstance(bound, int):
            return bound
        negate = bound.startswith("-")
        name = bound[1:] if negate else bound
        name = self._alias.get(name, name)
        if name in pending:
            value = pending[name]
        elif name in self._spans:
            value = self._raw_value(name)
        else:
            return None
        return -value if negate else value

    def write(self, address: int, data: bytes) -> int:
        """WRITE: validate, store, apply side effects. Returns the error number."""
        error = self.check_write(address, data)
        if error:
            return error
        self._store(address, data)
        return ErrorCode.NONE

    def _store(self, address: int, data: bytes) -> None:
        before = {name: self._get(name) for name in ("Torque Enable", "Bus Watchdog")}
        before["mode"] = self._mode()
        self._cache.clear()
        touched: set[str | None] = set()
        for offset, byte in enumerate(data):
            a = address + offset
            if a in self.layout.indirect:
                ref = self._raw_value_at_indirect(a)
                if ref != a:  # written through to the item the indirect address names
                    self.mem[ref] = byte
                    touched.add(self.layout.owner[ref])
                    continue
            self.mem[a] = byte
            touched.add(self.layout.owner[a])
        self._after_write(touched, before)

    def _after_write(self, touched: set[str | None], before: dict[str, int]) -> None:
        now = self.clock.now()
        if "Torque Enable" in touched:
            on = self._get("Torque Enable")
            if on and self._hw_error & self._get("Shutdown"):
                self.set_value("Torque Enable", 0)  # a shutdown error keeps torque off
            elif on and not before["Torque Enable"]:
                self._torque_on_since = now
                if not self.p1 and self._mode() == 3:
                    self._wrap_one_turn()
            elif not on:
                self._vel = 0.0
        if "Operating Mode" in touched and self._mode() == 3 and before["mode"] != 3:
            self._wrap_one_turn()
            self._goal_to_present()
        if "Bus Watchdog" in touched:
            self._last_instruction = now
        if "Goal Position" in touched:
            self._plan_time_based_move()
        self._check_limits()
        self._fresh.clear()

    def reg_write(self, address: int, data: bytes) -> int:
        error = self.check_write(address, data)
        if error:
            return error
        self._registered = (address, bytes(data))
        self.set_value("Registered Instruction", 1)
        return ErrorCode.NONE

    def action(self) -> int:
        if self._registered is None:
            return ErrorCode.INSTRUCTION
        address, data = self._registered
        self._registered = None
        self.set_value("Registered Instruction", 0)
        return self.write(address, data)

    def reboot(self, boot_time_s: float = 0.0) -> None:
        """REBOOT: RAM back to its initial values, errors cleared, EEPROM and position kept."""
        self.integrate()
        eeprom = {it.name: self._raw_value(it.name) for it in self.layout.items.values()
                  if it.eeprom}
        self._restart(tuple(eeprom), boot_time_s)

    def factory_reset(self, option: int, boot_time_s: float = 0.0) -> int:
        """FACTORY RESET 0xFF all, 0x01 all but ID, 0x02 all but ID and baud rate."""
        keep = {0xFF: (), 0x01: ("ID",), 0x02: ("ID", "Baud Rate")}.get(option)
        if keep is None:
            return ErrorCode.DATA_RANGE
        self.integrate()
        self._restart(keep, boot_time_s)
        return ErrorCode.NONE

    def _restart(self, keep: tuple[str, ...], boot_time_s: float) -> None:
        """What REBOOT and FACTORY RESET share: defaults back (but ``keep``), errors cleared,
        standing still where it is, deaf for ``boot_time_s``."""
        self._load_defaults(keep=keep)
        self._hw_error = self._held_error = 0
        self._vel = 0.0
        self._registered = None
        self._limp = None
        self._wrap_one_turn()
        self._goal_to_present()
        self.booting_until = self.clock.now() + boot_time_s
        self._fresh.clear()

    @property
    def secondary_id(self) -> int | None:
        """Secondary(Shadow) ID (12) when active (0..252): packets to it are executed silently."""
        value = self._get("Secondary(Shadow) ID", 255)
        return value if value <= 252 else None

    _BACKUP_MAGIC = bytes((0x43, 0x54, 0x52, 0x4C))  # "CTRL"
    _BACKUP_RAM = ("Velocity I Gain", "Velocity P Gain", "Position D Gain", "Position I Gain",
                   "Position P Gain", "Feedforward 2nd Gain", "Feedforward 1st Gain",
                   "Profile Acceleration", "Profile Velocity")

    def check_backup(self, params: bytes) -> int:
        """Control Table Backup (0x20): P1 0x01 store / 0x02 restore, then "CTRL"; torque off
        only (e-manual Protocol 2.0, "Control Table Backup"). Returns the error number."""
        if len(params) != 5:
            return ErrorCode.DATA_LENGTH
        if params[0] not in (0x01, 0x02) or bytes(params[1:]) != self._BACKUP_MAGIC:
            return ErrorCode.DATA_RANGE
        if self.torque_enabled or (params[0] == 0x02 and self._backup is None):
            return ErrorCode.RESULT_FAIL
        return ErrorCode.NONE

    def backup(self, option: int, boot_time_s: float = 0.0) -> None:
        """Store (0x01) the EEPROM, gains, profile and Indirect Addresses to the backup area
        (Backup Ready := 1), or restore (0x02) them and reboot. Call after `check_backup`."""
        self.integrate()
        names = [it.name for it in self.layout.items.values()
                 if it.eeprom or it.name in self._BACKUP_RAM
                 or it.name.startswith("Indirect Address")]
        if option == 0x01:
            self._backup = {name: self._raw_value(name) for name in names
                            if name not in _LIVE_ITEMS and self.layout.items[name].rule.writable}
            self.set_value("Backup Ready", 1)
            self._fresh.clear()
            return
        saved = dict(self._backup or {})
        self.reboot(boot_time_s)
        for name, value in saved.items():
            self.set_value(name, value)
        self._goal_to_present()
        self._fresh.clear()

    def clear(self, params: bytes) -> int:
        """CLEAR 0x01 + 44 58 4C 22: present position back inside one turn; only at rest."""
        if len(params) != 5:
            return ErrorCode.DATA_LENGTH
        if params[0] != 0x01 or params[1:] != bytes((0x44, 0x58, 0x4C, 0x22)):
            return ErrorCode.DATA_RANGE
        self.integrate()
        if self._vel != 0.0:
            return ErrorCode.RESULT_FAIL
        self._wrap_one_turn()
        self._goal_to_present()
        self._fresh.clear()
        return ErrorCode.NONE

    # ------------------------------------------------------------------ motion
    def _mode(self) -> int:
        """The Operating Mode (X series); Protocol 1.0: wheel (1) when both Angle Limits are 0,
        0 (no position control) in torque control mode, else joint (3)."""
        if not self.p1:
            return self._get("Operating Mode", 3)
        if self._get("Torque Ctrl Mode Enable"):
            return 0
        if self._get("CW Angle Limit") == 0 and self._get("CCW Angle Limit") == 0:
            return _VELOCITY_MODE
        return 3

    def _drives(self) -> bool:
        """Whether the motor produces torque: Torque Enable, and (Protocol 1.0) a Torque Limit
        above 0 (an Alarm Shutdown sets it to 0)."""
        if not self.torque_enabled:
            return False
        return not self.p1 or self._get("Torque Limit", 1) > 0

    def _offset(self) -> int:
        """Homing Offset as applied: ignored (0) in Position mode when outside +-1024."""
        offset = self._get("Homing Offset")
        if abs(offset) > 1024 and self._mode() == 3:
            return 0
        return offset

    def _wrap_one_turn(self) -> None:
        """The shaft's angle within one turn, as the absolute encoder reports it after a
        restart (the turn count is lost)."""
        span = self.model.max_tick - self.model.min_tick + 1
        self._pos = math.fmod(self._pos, span)
        if self._pos < 0:
            self._pos += span

    def _pwm_fraction(self) -> float:
        """Goal PWM over the model's full PWM: the output's share, which caps the speed (in
        every mode but PWM, 16). 1 where the table has no Goal PWM (Protocol 1.0)."""
        if "Goal PWM" not in self.layout.items or "PWM Limit" not in self.layout.items:
            return 1.0
        full = self.layout.items["PWM Limit"].rule.hi or 885
        return min(1.0, abs(self._get("Goal PWM")) / full)

    def _pwm_speed_cap(self) -> float:
        """Ticks/s the output allows at the present Goal PWM (no-load speed: the model's
        default Velocity Limit, the e-manual's rated speed)."""
        if self._pwm_fraction() >= 1.0:
            return math.inf
        rule = self.layout.items["Velocity Limit"].rule if "Velocity Limit" in self.layout.items \
            else None
        rated = (rule.default if rule is not None and rule.default else 1023) * self._velocity_unit
        return self._pwm_fraction() * rated

    def _goal_to_present(self) -> None:
        self.set_value("Goal Position", round(self._pos) + self._offset())

    def _apply_shutdown(self) -> None:
        if self._hw_error & self._get("Shutdown") and self._drives():
            self.set_value("Torque Limit" if self.p1 else "Torque Enable", 0)
            self._vel = 0.0

    def _time_based(self) -> bool:
        """Drive Mode (10) bit 2: Profile Velocity/Acceleration are times in ms, not rates."""
        return not self.p1 and bool(self._get("Drive Mode") & 0x04)

    def _plan_time_based_move(self) -> None:
        """Time-based profile: the move takes Profile Velocity ms, ramps take Profile
        Acceleration ms (at most half of it), planned once from where the goal is written."""
        self._move_limits = None
        if not self._time_based():
            return
        total = self._get("Profile Velocity") / 1000.0
        ramp = min(self._get("Profile Acceleration") / 1000.0, total / 2)
        distance = abs(self._get("Goal Position") - self._offset() - self._pos)
        if total <= 0 or distance == 0:
            return
        if ramp <= 0:
            self._move_limits = (distance / total, math.inf)
        else:
            cruise = distance / (total - ramp)
            self._move_limits = (cruise, cruise / ramp)

    def _vmax(self) -> float:
        """Profile speed limit in raw ticks/s (Profile Velocity, else Velocity Limit)."""
        if self._time_based():
            return self._move_limits[0] if self._move_limits else self._velocity_limit_ticks()
        unit = self._velocity_unit
        if self.p1:  # Moving Speed, 0 meaning "as fast as it goes" (the no-load speed)
            top = (self.model.no_load_speed_rad_s or 1023 * unit * self.model.rad_per_tick) \
                / self.model.rad_per_tick
            units = self._get("Moving Speed") & 0x3FF
            return min(units * unit, top) if units else top
        limit = self._get("Velocity Limit")
        profile = self._get("Profile Velocity")
        units = min(profile, limit) if (profile and limit) else (profile or limit or 1023)
        return units * unit

    def _velocity_limit_ticks(self) -> float:
        return (self._get("Velocity Limit") or 1023) * self._velocity_unit

    def _amax(self) -> float:
        """Profile acceleration in raw ticks/s^2; infinity when Profile Acceleration is 0."""
        if self._time_based():
            return self._move_limits[1] if self._move_limits else math.inf
        units = self._get("Profile Acceleration")
        if units <= 0:
            return math.inf
        if self.p1:
            return math.radians(units * _P1_DEG_S2_PER_UNIT) / self.model.rad_per_tick
        rad_s2 = units * _RPM2_PER_UNIT * 2 * math.pi / 3600.0
        return rad_s2 / self.model.rad_per_tick

    def _watchdog_deadline(self) -> float | None:
        wd = self._get("Bus Watchdog")
        if wd <= 0 or not self.torque_enabled:
            return None
        return max(self._last_instruction, self._torque_on_since) + wd * 0.020

    def integrate(self) -> None:
        """Advance the motion from the last update to ``clock.now()``."""
        now = self.clock.now()
        if now <= self._t:
            return
        deadline = self._watchdog_deadline()
        if deadline is not None and deadline < now:
            self._advance(max(deadline, self._t))
            self.set_value("Bus Watchdog", -1)
            self._vel = 0.0
            self._goal_to_present()
        self._advance(now)
        self._check_limits()
        self._fresh.clear()

    def _advance(self, until: float) -> None:
        mode = self._mode()
        moving_mode = mode in _POSITION_MODES or mode == _VELOCITY_MODE
        dt_total = until - self._t
        if dt_total > 0:
            self._heat(dt_total)
        if not self._drives() or not moving_mode:
            self._vel = 0.0
            self._acc = 0.0
            if self._drives():
                self._limp = None  # held (a mode that does not move): a later limp starts anew
            elif self.hand is not None and self.hand.moves(self.id):
                if self._limp is None:
                    self._limp = (self._t, self._pos)
                since, start = self._limp
                self._pos = start + self.hand.displacement(until - since) / self.model.rad_per_tick
            self._t = until
            return
        self._limp = None
        vmax = min(self._vmax(), self._pwm_speed_cap())
        amax = self._amax()
        if vmax <= 0.0:  # Goal PWM 0: no output
            self._vel = self._acc = 0.0
            self._t = until
            return
        if mode == _VELOCITY_MODE:
            goal = decode_direction_bit(self._get("Moving Speed")) if self.p1 \
                else self._get("Goal Velocity")
            target_v = goal * self._velocity_unit
            cap = self._pwm_speed_cap()
            target_v = max(-cap, min(cap, target_v))
            while self._t < until:
                self._step_velocity(target_v, amax, until - self._t)
            return
        # Registers cannot change during one integration: read the goal once.
        target = float(self._get("Goal Position") - self._offset())
        while self._t < until:
            error = target - self._pos
            if error == 0.0 and self._vel == 0.0:
                self._acc = 0.0
                self._t = until
                return
            self._step_position(error, vmax, amax, until - self._t)

    def _step_velocity(self, target_v: float, amax: float, remaining: float) -> None:
        if self._vel == target_v or math.isinf(amax):
            self._acc = 0.0
            self._vel = target_v
            self._pos += target_v * remaining
            self._t += remaining
            return
        dt = min(_STEP_S, remaining)
        dv = max(-amax * dt, min(amax * dt, target_v - self._vel))
        self._acc = dv / dt
        self._vel += dv
        self._pos += self._vel * dt
        self._t += dt

    def _step_position(self, error: float, vmax: float, amax: float, remaining: float) -> None:
        direction = 1.0 if error > 0 else -1.0
        distance = abs(error)
        if math.isinf(amax):
            # Rectangular profile (or step): constant speed straight to the target.
            travel = vmax * remaining
            self._acc = 0.0
            if travel >= distance:
                self._pos += error
                self._vel = 0.0
                self._t += distance / vmax if vmax > 0 else remaining
                return
            self._vel = direction * vmax
            self._pos += direction * travel
            self._t += remaining
            return
        speed = self._vel * direction  # >0: moving toward the target
        stop_distance = speed * speed / (2 * amax) if speed > 0 else 0.0
        dt = min(_STEP_S, remaining)
        if speed >= vmax and distance - stop_distance - vmax * dt > vmax * _STEP_S:
            # Cruising: jump analytically to just before the deceleration starts.
            cruise_t = min((distance - stop_distance - vmax * dt) / vmax, remaining)
            self._acc = 0.0
            self._vel = direction * vmax
            self._pos += direction * vmax * cruise_t
            self._t += cruise_t
            return
        if speed > 0 and stop_distance + speed * dt >= distance:
            # Braking: the constant deceleration that lands exactly on the target (about amax).
            brake = speed * speed / (2 * distance)
            t_stop = 2 * distance / speed
            if t_stop <= dt:
                self._pos += error
                self._vel = 0.0
                self._acc = -direction * brake
                self._t += t_stop
                return
            new_speed = speed - brake * dt
            self._acc = -direction * brake
        elif speed > vmax:
            new_speed = max(vmax, speed - amax * dt)
            self._acc = -direction * amax
        else:
            new_speed = min(vmax, speed + amax * dt)
            self._acc = direction * amax
        self._pos += direction * 0.5 * (speed + new_speed) * dt
        self._vel = direction * new_speed
        self._t += dt

    def _heat(self, dt: float) -> None:
        load = abs(self._load_permille()) / 10.0  # percent
        steady = _AMBIENT_C + 0.3 * load
        alpha = 1.0 - math.exp(-dt / _THERMAL_TAU_S)
        self.temperature_c += (steady - self.temperature_c) * alpha

    def _load_permille(self) -> float:
        if not self._drives():
            return 0.0
        friction = 60.0 if self._vel else 0.0
        inertia = 0.02 * self._acc
        direction = 1.0 if (self._vel or self._acc) >= 0 else -1.0
        return max(-1000.0, min(1000.0, direction * friction + inertia))

    def _check_limits(self) -> None:
        """Overheating and input-voltage errors from the limits in the table (bits 2 and 0)."""
        if self.p1:  # Protocol 1.0 reports conditions as they are, not latched
            self._hw_error &= ~_P1_CONDITION_BITS | self._held_error
        if self.temperature_c > self._get("Temperature Limit", 255):
            self._hw_error |= 0x04
        volts = self.supply_decivolts
        if not self._get("Min Voltage Limit", 0) <= volts <= self._get("Max Voltage Limit", 10**6):
            self._hw_error |= 0x01
        self._apply_shutdown()

    def _live_values(self) -> dict[str, int]:
        """The computed registers' values from the physical state."""
        offset = self._offset()
        present = round(self._pos) + offset
        vel_units = round(self._vel / self._velocity_unit)
        load = round(self._load_permille())
        volts = self.supply_decivolts
        goal = self._get("Goal Position")
        # Moving (122): 1 while the profile runs, i.e. until the goal is reached and it stops.
        moving = self._vel != 0.0 or (
            self._drives()
            and self._mode() in _POSITION_MODES
            and goal != present
        )
        in_position = self.torque_enabled and abs(goal - present) <= 1
        profile_bits = 0
        if self._get("Profile Velocity"):
            profile_bits = 0x30 if self._get("Profile Acceleration") else 0x10
        moving_status = (0x01 if in_position else 0) | (0x02 if moving else 0) | profile_bits
        values: dict[str, int] = {
            "Present Position": present,
            "Position Trajectory": present,
            "Present Velocity": vel_units,
            "Velocity Trajectory": vel_units,
            "Present Load": load,
            "Present Current": round(load / 1000.0 * self._get("Current Limit", 1000)),
            "Present PWM": round(load * 0.885),
            "Present Input Voltage": volts,
            "Present Temperature": round(self.temperature_c),
            "Moving": 1 if moving else 0,
            "Moving Status": moving_status,
            "Realtime Tick": int(self.clock.now() * 1000) % 32768,
            "Hardware Error Status": self._hw_error,
        }
        # Protocol 1.0 style names (AX/MX, XL-320): direction-bit speed, 2048-centred Current.
        values["Present Speed"] = encode_direction_bit(vel_units)
        values["Present Voltage"] = volts
        values["Current"] = 2048 + values["Present Current"]
        if self.p1:
            values["Present Load"] = encode_direction_bit(load)
        return values

    def set_temperature(self, celsius: float) -> None:
        """Force the present temperature (it then relaxes toward its steady state)."""
        self.integrate()
        self.temperature_c = float(celsius)
        self._check_limits()
        self._fresh.clear()

    def set_supply_voltage(self, volts: float) -> None:
        """Set the supply voltage the servo measures (Present Input Voltage, 0.1 V units)."""
        self.integrate()
        self.supply_decivolts = round(volts * 10)
        self._check_limits()
        self._fresh.clear()

    def __repr__(self) -> str:
        return (f"SimServo(id={self.id}, model={self.model.name}, present={self.present_ticks}, "
                f"goal={self.goal_ticks}, torque={int(self.torque_enabled)})")

