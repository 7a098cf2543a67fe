"""The simulated control table: the SDK's addresses and sizes plus the rules its files lack.

Addresses and sizes come from `armctl.servo_models` (the SDK's ``.model`` files). What those files
do not say — access (R / RW), EEPROM vs RAM, initial values, value ranges — is kept here as data,
by item name, from the e-manual's X-series control tables (XL430-W250 / XM430-W210 pages,
"Control Table of EEPROM Area" and "... of RAM Area"). EEPROM is every item below Torque Enable
(address 64 on X series); it is writable only with torque off (Access Error otherwise).

Range checks answer Data Range Error (0x04); Goal Position outside Min/Max Position Limit answers
Data Limit Error (0x06), as the e-manual's status-packet error table describes.

Protocol 1.0 models (AX-12A/AX-18A and the MX "-P1" tables) have their own rules (`RULES_P1`,
from the AX-12A / MX-28 e-manual pages): the EEPROM is everything below Torque Enable (24) too,
but it is locked by Lock (47), not by torque; Goal Position outside CW/CCW Angle Limit (6, 8)
is refused with the Angle Limit error bit. `ALIASES_P1` names the Protocol 1.0 item that plays
each role the servo model asks for by its X-series name (CW Angle Limit is the Min Position
Limit, Moving Speed the Profile Velocity, ...).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from functools import cache
from types import MappingProxyType

from armctl.servo_models import (
    PROTOCOL2_BAUD_RATES,
    ControlItem,
    ServoModel,
    protocol1_baud_register,
)

Bound = int | str | None  # a number, an item name ("PWM Limit"), or "-" + item name


@dataclass(frozen=True)
class ItemRule:
    """What a servo does with one item: writable?, initial value, allowed range, signedness.

    ``lo``/``hi`` may name another item whose present value is the bound ("-Velocity Limit").
    ``limit_error``: out of range answers Data Limit Error instead of Data Range Error.
    """

    writable: bool = True
    default: int = 0
    lo: Bound = None
    hi: Bound = None
    signed: bool = False
    limit_error: bool = False


def _ro(signed: bool = False, default: int = 0) -> ItemRule:
    return ItemRule(writable=False, default=default, signed=signed)


# X-series rules (XL430-W250 e-manual values); `_FAMILY_OVERRIDES` adjusts other families.
RULES: Mapping[str, ItemRule] = MappingProxyType({
    # EEPROM area
    "Model Number": _ro(),
    "Model Information": _ro(),
    "Firmware Version": _ro(),
    "ID": ItemRule(default=1, lo=0, hi=252),
    "Baud Rate": ItemRule(default=1, lo=0, hi=7),
    "Return Delay Time": ItemRule(default=250, lo=0, hi=254),
    "Drive Mode": ItemRule(default=0, lo=0, hi=13),
    "Operating Mode": ItemRule(default=3, lo=0, hi=16),
    "Secondary(Shadow) ID": ItemRule(default=255, lo=0, hi=255),
    "Protocol Type": ItemRule(default=2, lo=1, hi=2),
    "Homing Offset": ItemRule(default=0, lo=-1_044_479, hi=1_044_479, signed=True),
    "Moving Threshold": ItemRule(default=10, lo=0, hi=1023),
    "Temperature Limit": ItemRule(default=72, lo=0, hi=100),
    "Max Voltage Limit": ItemRule(default=140, lo=60, hi=140),
    "Min Voltage Limit": ItemRule(default=60, lo=60, hi=140),
    "PWM Limit": ItemRule(default=885, lo=0, hi=885),
    "Current Limit": ItemRule(default=1193, lo=0, hi=1193),
    "Velocity Limit": ItemRule(default=265, lo=0, hi=1023),
    "Max Position Limit": ItemRule(default=4095, lo=0, hi=4095),
    "Min Position Limit": ItemRule(default=0, lo=0, hi=4095),
    "Startup Configuration": ItemRule(default=0, lo=0, hi=3),
    "PWM Slope": ItemRule(default=140, lo=1, hi=255),
    "Shutdown": ItemRule(default=52, lo=0, hi=255),
    # RAM area
    "Torque Enable": ItemRule(default=0, lo=0, hi=1),
    "LED": ItemRule(default=0, lo=0, hi=1),
    "Status Return Level": ItemRule(default=2, lo=0, hi=2),
    "Registered Instruction": _ro(),
    "Hardware Error Status": _ro(),
    "Velocity I Gain": ItemRule(default=1000, lo=0, hi=16383),
    "Velocity P Gain": ItemRule(default=100, lo=0, hi=16383),
    "Position D Gain": ItemRule(default=4000, lo=0, hi=16383),
    "Position I Gain": ItemRule(default=0, lo=0, hi=16383),
    "Position P Gain": ItemRule(default=640, lo=0, hi=16383),
    "Feedforward 2nd Gain": ItemRule(default=0, lo=0, hi=16383),
    "Feedforward 1st Gain": ItemRule(default=0, lo=0, hi=16383),
    # -1 is the Bus Watchdog Error state; only the servo sets it.
    "Bus Watchdog": ItemRule(default=0, lo=0, hi=127, signed=True),
    "Goal PWM": ItemRule(default=0, lo="-PWM Limit", hi="PWM Limit", signed=True),
    "Goal Current": ItemRule(default=0, lo="-Current Limit", hi="Current Limit", signed=True),
    "Goal Velocity": ItemRule(default=0, lo="-Velocity Limit", hi="Velocity Limit", signed=True),
    "Profile Acceleration": ItemRule(default=0, lo=0, hi=32767),
    "Profile Velocity": ItemRule(default=0, lo=0, hi=32767),
    "Goal Position": ItemRule(
        default=0, lo="Min Position Limit", hi="Max Position Limit", signed=True,
        limit_error=True,
    ),
    "Realtime Tick": _ro(),
    "Moving": _ro(),
    "Moving Status": _ro(),
    "Present PWM": _ro(signed=True),
    "Present Load": _ro(signed=True),
    "Present Current": _ro(signed=True),
    "Present Velocity": _ro(signed=True),
    "Present Position": _ro(signed=True),
    "Velocity Trajectory": _ro(signed=True),
    "Position Trajectory": _ro(signed=True),
    "Present Input Voltage": _ro(),
    "Present Temperature": _ro(),
    "Backup Ready": _ro(),
})

# Protocol 1.0 rules (AX-12A e-manual; MX-28 page for the MX items; `_P1_FAMILY` adjusts).
RULES_P1: Mapping[str, ItemRule] = MappingProxyType({
    # EEPROM area
    "Model Number": _ro(),
    "Firmware Version": _ro(),
    "ID": ItemRule(default=1, lo=0, hi=253),
    "Baud Rate": ItemRule(default=1, lo=0, hi=254),
    "Return Delay Time": ItemRule(default=250, lo=0, hi=254),
    "Drive Mode": ItemRule(default=0, lo=0, hi=3),
    "Temperature Limit": ItemRule(default=70, lo=0, hi=150),
    "Min Voltage Limit": ItemRule(default=60, lo=50, hi=250),
    "Max Voltage Limit": ItemRule(default=140, lo=50, hi=250),
    "Max Torque": ItemRule(default=1023, lo=0, hi=1023),
    "Status Return Level": ItemRule(default=2, lo=0, hi=2),
    "Alarm LED": ItemRule(default=36, lo=0, hi=127),
    "Shutdown": ItemRule(default=36, lo=0, hi=127),
    "Multi Turn Offset": ItemRule(default=0, lo=-24576, hi=24576, signed=True),
    "Resolution Divider": ItemRule(default=1, lo=1, hi=4),
    # RAM area
    "Torque Enable": ItemRule(default=0, lo=0, hi=1),
    "LED": ItemRule(default=0, lo=0, hi=1),
    "CW Compliance Margin": ItemRule(default=1, lo=0, hi=255),
    "CCW Compliance Margin": ItemRule(default=1, lo=0, hi=255),
    "CW Compliance Slope": ItemRule(default=32, lo=0, hi=254),
    "CCW Compliance Slope": ItemRule(default=32, lo=0, hi=254),
    "D Gain": ItemRule(default=0, lo=0, hi=254),
    "I Gain": ItemRule(default=0, lo=0, hi=254),
    "P Gain": ItemRule(default=32, lo=0, hi=254),
    "Goal Position": ItemRule(default=0, lo="Min Position Limit", hi="Max Position Limit",
                              limit_error=True),
    "Moving Speed": ItemRule(default=0, lo=0, hi=2047),
    "Torque Limit": ItemRule(default=1023, lo=0, hi=1023),  # powers up at Max Torque
    "Present Position": _ro(),
    "Present Speed": _ro(),
    "Present Load": _ro(),
    "Present Voltage": _ro(),
    "Present Temperature": _ro(),
    "Registered": _ro(),
    "Moving": _ro(),
    "Lock": ItemRule(default=0, lo=0, hi=1),
    "Punch": ItemRule(default=32, lo=0, hi=1023),
    "Realtime Tick": _ro(),
    "Current": _ro(default=2048),
    "Torque Ctrl Mode Enable": ItemRule(default=0, lo=0, hi=1),
    "Goal Torque": ItemRule(default=0, lo=0, hi=2047),
    "Goal Acceleration": ItemRule(default=0, lo=0, hi=254),
})
_P1_FAMILY: tuple[tuple[tuple[str, ...], Mapping[str, Mapping[str, int]]], ...] = (
    (("AX-18A",), {"Temperature Limit": {"default": 75}, "Max Torque": {"default": 983}}),
    (("MX-",), {"Baud Rate": {"default": 34, "hi": 252}, "Temperature Limit": {"default": 80},
                "Max Voltage Limit": {"default": 160}, "Punch": {"default": 0}}),
)
# The Protocol 1.0 item that plays the role SimServo asks for by its X-series name.
ALIASES_P1: Mapping[str, str] = MappingProxyType({
    "Min Position Limit": "CW Angle Limit",
    "Max Position Limit": "CCW Angle Limit",
    "Profile Velocity": "Moving Speed",
    "Profile Acceleration": "Goal Acceleration",
    "Registered Instruction": "Registered",
})

# Family differences the e-manual lists per model (name prefix -> item -> rule changes).
_HIGH_VOLTAGE = {  # XM/XH/XD: 12 V parts with the wider voltage limits (XM430-W210 e-manual)
    "Max Voltage Limit": {"default": 160, "lo": 95, "hi": 160},
    "Min Voltage Limit": {"default": 95, "lo": 95, "hi": 160},
    "Temperature Limit": {"default": 80},
    "Velocity Limit": {"default": 330},
    "Position D Gain": {"default": 0},
    "Position P Gain": {"default": 800},
    "Velocity I Gain": {"default": 1920},
    "Drive Mode": {"hi": 5},
}
_FIVE_VOLT = {  # XL330 / XC330-M: 5 V parts (XL330-M288 e-manual)
    "Max Voltage Limit": {"default": 70, "lo": 31, "hi": 70},
    "Min Voltage Limit": {"default": 35, "lo": 31, "hi": 70},
    "Temperature Limit": {"default": 70},
    "Current Limit": {"default": 1750, "hi": 1750},
    "Velocity Limit": {"default": 445, "hi": 2047},
    "Position D Gain": {"default": 0},
    "Position P Gain": {"default": 400},
    "Velocity I Gain": {"default": 1600},
    "Velocity P Gain": {"default": 180},
    "Shutdown": {"default": 53},  # input voltage errors switch torque off too
    "Baud Rate": {"hi": 6},
    "Drive Mode": {"hi": 5},
}
_FAMILY_OVERRIDES: tuple[tuple[tuple[str, ...], Mapping[str, Mapping[str, int]]], ...] = (
    (("XM", "XH", "XD"), _HIGH_VOLTAGE),
    (("XL330", "XC330-M"), _FIVE_VOLT),
)

# Supply voltage the simulated bench provides (0.1 V units), by name prefix.
_SUPPLY_DECIVOLTS: tuple[tuple[tuple[str, ...], int], ...] = (
    (("XL330", "XC330-M"), 50),
)
DEFAULT_SUPPLY_DECIVOLTS = 120

# Baud Rate register value -> bits per second (X-series e-manual, "Baud Rate (8)").
BAUD_RATES: Mapping[int, int] = PROTOCOL2_BAUD_RATES


def baud_register(baudrate: int) -> int:
    """The Baud Rate register value for ``baudrate`` bit/s (ValueError if the servo has none)."""
    for value, rate in BAUD_RATES.items():
        if rate == baudrate:
            return value
    raise ValueError(f"no Dynamixel baud-rate register value for {baudrate} bit/s; "
                     f"choose one of {sorted(BAUD_RATES.values())}")


def baud_register_for(model: ServoModel, baudrate: int) -> int:
    """The Baud Rate register value ``model`` uses for ``baudrate`` (Protocol 1.0: 2 Mbps/(v+1))."""
    if model.protocol == 1.0:
        return protocol1_baud_register(baudrate)
    return baud_register(baudrate)


def supply_decivolts(model: ServoModel) -> int:
    for prefixes, value in _SUPPLY_DECIVOLTS:
        if model.name.startswith(prefixes):
            return value
    return DEFAULT_SUPPLY_DECIVOLTS


@dataclass(frozen=True)
class TableItem:
    """One item of a servo's simulated table: where it is and how it behaves."""

    name: str
    address: int
    size: int
    rule: ItemRule
    eeprom: bool


@dataclass(frozen=True)
class ControlTableLayout:
    """All items of one model, with a byte-to-item map for validating reads and writes."""

    model: ServoModel
    items: Mapping[str, TableItem]
    size: int
    owner: tuple[str | None, ...] = field(repr=False)  # item name covering each byte
    indirect: Mapping[int, int] = field(repr=False)  # Indirect Data address -> its Address item

    def item(self, name: str) -> TableItem:
        return self.items[name]


def _rule_for(model: ServoModel, name: str, ram: tuple[int, int]) -> ItemRule:
    if name.startswith("Indirect Address"):
        # An indirect address may name any RAM byte (X series: 64..661), never the EEPROM.
        return ItemRule(default=0, lo=ram[0], hi=ram[1])
    if name.startswith("Indirect Data"):
        return ItemRule(default=0, lo=0, hi=255)
    if name in ("Max Position Limit", "Min Position Limit", "CW Angle Limit", "CCW Angle Limit"):
        # The SDK's [type info] tick range is the position range (X series: 0..4095).
        default = model.max_tick if name.startswith(("Max", "CCW")) else model.min_tick
        return ItemRule(default=default, lo=model.min_tick, hi=model.max_tick,
                        signed=model.protocol != 1.0)
    p1 = model.protocol == 1.0
    rule = (RULES_P1 if p1 else RULES).get(name, ItemRule())
    for prefixes, overrides in (_P1_FAMILY if p1 else _FAMILY_OVERRIDES):
        if model.name.startswith(prefixes) and name in overrides:
            rule = ItemRule(**{**rule.__dict__, **overrides[name]})
    return rule


def _indirect_items(model: ServoModel) -> dict[str, ControlItem]:
    """Expand the SDK's first Indirect Address/Data entries into whole blocks.

    The SDK files list only the first entry of each block ("Indirect Address 1" / "Indirect
    Data 1"; the second block as "... Read"). A block's address items are 2 bytes each and its
    data items 1 byte each; a block runs until the next item the SDK lists (X series: 168..223
    and 224..251, 28 entries), so the expansion never overlaps a real item.
    """
    out: dict[str, ControlItem] = {}
    listed = sorted({it.address for it in model.items.values()})

    def span(start: int) -> float:
        later = [a for a in listed if a > start]
        return (later[0] - start) if later else math.inf

    first_number = 1
    for addr_name, data_name in (
        ("Indirect Address 1", "Indirect Data 1"),
        ("Indirect Address Read", "Indirect Data Read"),
    ):
        if addr_name not in model.items or data_name not in model.items:
            continue
        addr_base = model.items[addr_name].address
        data_base = model.items[data_name].address
        count = min(span(addr_base) // 2, span(data_base))
        if not 0 < count < math.inf:
            continue
        for k in range(int(count)):
            n = first_number + k
            out[f"Indirect Address {n}"] = ControlItem(addr_base + 2 * k, 2)
            out[f"Indirect Data {n}"] = ControlItem(data_base + k, 1)
        first_number += int(count)
    return out


# Items the e-manual lists that the SDK's files leave out, by name prefix (X series: "Backup
# Ready (147)", from firmware v45, XL430-W250 e-manual); added only where the bytes are free.
_EXTRA_ITEMS: tuple[tuple[tuple[str, ...], Mapping[str, ControlItem]], ...] = (
    (("XL", "XC", "XM", "XH", "XD", "XW", "2X"), {"Backup Ready": ControlItem(147, 1)}),
)


def _extra_items(model: ServoModel) -> dict[str, ControlItem]:
    taken = {a for it in model.items.values() for a in range(it.address, it.address + it.size)}
    out: dict[str, ControlItem] = {}
    for prefixes, items in _EXTRA_ITEMS:
        if model.protocol == 2.0 and model.name.startswith(prefixes):
            for name, it in items.items():
                span = set(range(it.address, it.address + it.size))
                if name not in model.items and not span & taken:
                    out[name] = it
    return out


@cache
def layout_for(model: ServoModel) -> ControlTableLayout:
    """The simulated table of ``model`` (cached: one per model)."""
    raw: dict[str, ControlItem] = {}
    seen_addresses: set[int] = set()
    indirect = _indirect_items(model)
    for name, item in (list(indirect.items()) + list(model.items.items())
                       + list(_extra_items(model).items())):
        if item.address in seen_addresses:
            continue  # an alias (e.g. "Indirect Address Write" = "Indirect Address 1")
        seen_addresses.add(item.address)
        raw[name] = item
    torque = model.items["Torque Enable"].address
    ram = (torque, max(it.address + it.size for it in raw.values()) - 1)
    items = {
        name: TableItem(name, it.address, it.size, _rule_for(model, name, ram), it.address < torque)
        for name, it in sorted(raw.items(), key=lambda kv: kv[1].address)
    }
    # Initial Indirect Address n points at Indirect Data n itself (e-manual initial values).
    data_by_number = {n.split()[-1]: it for n, it in items.items() if n.startswith("Indirect Data")}
    for name, it in list(items.items()):
        if name.startswith("Indirect Address") and name.split()[-1] in data_by_number:
            target = data_by_number[name.split()[-1]].address
            items[name] = TableItem(name, it.address, it.size,
                                    ItemRule(**{**it.rule.__dict__, "default": target}), it.eeprom)
    size = max(it.address + it.size for it in items.values())
    owner: list[str | None] = [None] * size
    for it in items.values():
        for a in range(it.address, it.address + it.size):
            if owner[a] is None:
                owner[a] = it.name
    indirect_map = {
        items[f"Indirect Data {n}"].address: items[f"Indirect Address {n}"].address
        for n in data_by_number
        if f"Indirect Address {n}" in items
    }
    return ControlTableLayout(
        model=model,
        items=MappingProxyType(items),
        size=size,
        owner=tuple(owner),
        indirect=MappingProxyType(indirect_map),
    )
