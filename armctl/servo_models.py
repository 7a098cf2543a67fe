"""Servo model facts, parsed from the control tables that dynamixel-sdk ships.

Why: nothing the SDK already knows is retyped by hand (docs/architecture.md). The SDK's
``dynamixel_easy_sdk/control_table/dynamixel.model`` maps model numbers to files; each
``<model>.model`` file carries a ``[type info]`` section (tick of the zero / min / max position and
the radian range), a ``[unit info]`` section (velocity scale) and a ``[control table]`` section
(address, size, data name). This module reads them through importlib.resources and exposes one
frozen `ServoModel` per position-controlled model (one that has Goal Position and Present
Position). Facts the files do not carry (access rights, EEPROM vs RAM, defaults, value ranges) live
in the simulator's control table (`armctl.sim.control_table`), not here.

The SDK ships no Protocol 1.0 tables (AX-12A, AX-18A, MX-28/64/106 in Protocol 1.0; its
``mx_28.model`` etc. are the Protocol 2.0 firmware). Those come from the ROBOTIS e-manual into
``armctl/data/control_table/*.model`` files of the same shape (each cites its e-manual page),
with a ``protocol_version 1.0`` row in ``[type info]``, and are read by the same parser. Their
names carry a ``-P1`` suffix where the SDK already uses the plain name ("MX-28-P1"); with
``protocol=1.0``, `model_by_name` also finds them by the plain name ("MX-28").

Protocol 1.0 facts the HAL and the simulator share live here too: the status packet's error bits
(`PROTOCOL1_ERROR_BITS`, `protocol1_error_names`), the 10-bit direction-bit encoding of Present
Speed / Present Load / Moving Speed in wheel mode (`decode_direction_bit`, `encode_direction_bit`)
and the Baud Rate register (`protocol1_baud_rate`, `protocol1_baud_register`).
"""

from __future__ import annotations

import difflib
import re
from collections.abc import Mapping
from dataclasses import dataclass, field
from functools import lru_cache
from importlib import resources
from types import MappingProxyType

from armctl.errors import ConfigError

_SDK_PACKAGE = "dynamixel_easy_sdk"
_OWN_PACKAGE = "armctl.data"  # the Protocol 1.0 tables transcribed from the e-manual
_TABLE_DIR = "control_table"
_INDEX_FILE = "dynamixel.model"
_REQUIRED_ITEMS = ("Goal Position", "Present Position", "Torque Enable")


@dataclass(frozen=True)
class ControlItem:
    """One register of a control table: its byte address and size in bytes (1, 2 or 4)."""

    address: int
    size: int


@dataclass(frozen=True)
class Unit:
    """One ``[unit info]`` row: a register's scale (SI or %), unit name and sign convention.

    ``sign`` is "signed", "unsigned" or "direction bit 10" (Protocol 1.0: bit 10 set means the CW
    direction, the lower 10 bits the magnitude; see `decode_direction_bit`).
    """

    scale: float
    unit: str
    sign: str


@dataclass(frozen=True)
class ServoModel:
    """A Dynamixel model as the SDK's control-table files describe it.

    ``rad_per_tick`` is ``(max_rad - min_rad) / (max_tick - min_tick)`` exactly as the SDK's
    ``[type info]`` gives the range (X series: 2*pi / 4095; AX: 300 deg / 1023).
    ``velocity_rad_s_per_unit`` is the ``[unit info]`` scale of Present Velocity (Protocol 2.0)
    or Present Speed (Protocol 1.0), or None where the file has none. ``protocol`` is 1.0 for the
    e-manual tables in armctl/data, 2.0 for the SDK's; ``no_load_speed_rad_s`` is the
    e-manual's no-load speed at 12 V where the table gives it (Protocol 1.0: Moving Speed 0
    means "as fast as it goes"). ``units`` holds every ``[unit info]`` row by data name.
    Equality and hashing use the number and the scalar facts, so a model can sit in a frozen
    config dataclass or a set.
    """

    number: int
    name: str
    file_name: str
    zero_tick: int
    min_tick: int
    max_tick: int
    min_rad: float
    max_rad: float
    rad_per_tick: float
    velocity_rad_s_per_unit: float | None = None
    protocol: float = 2.0
    no_load_speed_rad_s: float | None = None
    items: Mapping[str, ControlItem] = field(
        default_factory=lambda: MappingProxyType({}), compare=False, repr=False
    )
    units: Mapping[str, Unit] = field(
        default_factory=lambda: MappingProxyType({}), compare=False, repr=False
    )

    def item(self, name: str) -> ControlItem:
        """The register called ``name`` (the SDK's data name, e.g. "Goal Position")."""
        try:
            return self.items[name]
        except KeyError:
            close = difflib.get_close_matches(name, list(self.items), n=3, cutoff=0.5)
            hint = f"; did you mean {', '.join(repr(c) for c in close)}?" if close else ""
            raise ConfigError(
                f"{self.name} has no control-table item {name!r}{hint}"
            ) from None

    def has_item(self, name: str) -> bool:
        return name in self.items


def _normalise(name: str) -> str:
    """Key for lookups: "XL430-W250", "xl430_w250" and "xl430 w250" are the same model."""
    return re.sub(r"[-_\s]", "", name.strip()).upper().removesuffix(".MODEL")


def _display_name(file_name: str) -> str:
    """The SDK file stem in ROBOTIS' spelling: "xl430_w250.model" -> "XL430-W250"."""
    return file_name.removesuffix(".model").replace("_", "-").upper()


def _read_table_file(name: str, package: str = _SDK_PACKAGE) -> str:
    return (resources.files(package) / _TABLE_DIR / name).read_text(encoding="utf-8")


def _sections(text: str) -> dict[str, list[list[str]]]:
    """Split a .model file into its ``[section]`` rows of tab-separated fields, headers dropped."""
    out: dict[str, list[list[str]]] = {}
    current: list[list[str]] | None = None
    header_pending = False
    for raw in text.splitlines():
        line = raw.strip()
        if not line or line.startswith("#"):
            continue
        if line.startswith("[") and line.endswith("]"):
            current = out.setdefault(line[1:-1].strip().lower(), [])
            header_pending = True
            continue
        if current is None:
            continue
        if header_pending:  # each section's first row names its columns
            header_pending = False
            continue
        current.append([part.strip() for part in line.split("\t")])
    return out


def _parse_model(number: int, file_name: str, package: str = _SDK_PACKAGE) -> ServoModel | None:
    """One model file -> ServoModel, or None when it is not a position-controlled model."""
    sections = _sections(_read_table_file(file_name, package))
    items: dict[str, ControlItem] = {}
    for row in sections.get("control table", []):
        if len(row) >= 3 and row[0].isdigit() and row[1].isdigit():
            # Some files alias one address under two names; the first spelling wins for a name.
            items.setdefault(row[2], ControlItem(int(row[0]), int(row[1])))
    if any(name not in items for name in _REQUIRED_ITEMS):
        return None
    info = {row[0]: row[1] for row in sections.get("type info", []) if len(row) >= 2}
    try:
        zero = int(info["value_of_zero_radian_position"])
        hi = int(info["value_of_max_radian_position"])
        lo = int(info["value_of_min_radian_position"])
        min_rad = float(info["min_radian"])
        max_rad = float(info["max_radian"])
    except (KeyError, ValueError):
        return None
    if hi <= lo or max_rad <= min_rad:
        return None
    units: dict[str, Unit] = {}
    for row in sections.get("unit info", []):
        if len(row) >= 2:
            try:
                units[row[0]] = Unit(float(row[1]), row[2] if len(row) > 2 else "",
                                     row[3] if len(row) > 3 else "unsigned")
            except ValueError:
                continue
    speed = units.get("Present Velocity") or units.get("Present Speed")
    try:
        protocol = float(info.get("protocol_version", "2.0"))
        no_load = float(info["no_load_speed"]) if "no_load_speed" in info else None
    except ValueError:
        return None
    return ServoModel(
        number=number,
        name=_display_name(file_name),
        file_name=file_name,
        zero_tick=zero,
        min_tick=lo,
        max_tick=hi,
        min_rad=min_rad,
        max_rad=max_rad,
        rad_per_tick=(max_rad - min_rad) / (hi - lo),
        velocity_rad_s_per_unit=speed.scale if speed is not None else None,
        protocol=protocol,
        no_load_speed_rad_s=no_load,
        items=MappingProxyType(items),
        units=MappingProxyType(units),
    )


@lru_cache(maxsize=1)
def _all_models() -> tuple[ServoModel, ...]:
    models = []
    for package in (_SDK_PACKAGE, _OWN_PACKAGE):
        for row in _index_rows(package):
            if len(row) >= 2 and row[0].isdigit():
                model = _parse_model(int(row[0]), row[1], package)
                if model is not None:
                    models.append(model)
    return tuple(sorted(models, key=lambda m: m.number))


def _index_rows(package: str) -> list[list[str]]:
    """dynamixel.model has no section header: a column header row, then "number<TAB>file"."""
    lines = _read_table_file(_INDEX_FILE, package).splitlines()
    return [[p.strip() for p in line.split("\t")] for line in lines
            if line.strip() and not line.startswith("#")]


@lru_cache(maxsize=1)
def _by_key() -> dict[str, ServoModel]:
    return {_normalise(m.name): m for m in _all_models()}


def known_models() -> tuple[ServoModel, ...]:
    """Every position-controlled model the installed SDK describes, by model number."""
    return _all_models()


def model_by_name(name: str, protocol: float | None = None) -> ServoModel:
    """Look a model up by name, case- and separator-insensitively ("xl430_w250" = "XL430-W250").

    With ``protocol=1.0`` the Protocol 1.0 table of a model the SDK also ships for 2.0 is found
    by its plain name ("MX-28" -> "MX-28-P1"); with ``protocol=2.0`` a "-P1" table is refused.
    """
    key = _normalise(str(name))
    if protocol is not None and float(protocol) == 1.0 and not key.endswith("P1"):
        model = _by_key().get(key + "P1")
        if model is not None:
            return model
    model = _by_key().get(key)
    if model is not None:
        if protocol is not None and model.protocol != float(protocol):
            raise ConfigError(
                f"{model.name} speaks Protocol {model.protocol:g}, not {float(protocol):g}; "
                f"set bus.protocol to {model.protocol:g} or choose a "
                f"Protocol {float(protocol):g} model"
            )
        return model
    names = {_normalise(m.name): m.name for m in _all_models()}
    close = [names[k] for k in difflib.get_close_matches(key, list(names), n=4, cutoff=0.6)]
    hint = f"; close matches: {', '.join(close)}" if close else ""
    raise ConfigError(
        f"unknown Dynamixel model {name!r}{hint}; known: {', '.join(m.name for m in _all_models())}"
    )


def model_by_number(number: int) -> ServoModel:
    """Look a model up by its Model Number register value (e.g. 1060 for XL430-W250)."""
    for model in _all_models():
        if model.number == number:
            return model
    numbers = sorted(m.number for m in _all_models())
    close = sorted(numbers, key=lambda n: abs(n - number))[:3]
    raise ConfigError(
        f"unknown Dynamixel model number {number}; closest known: "
        f"{', '.join(f'{n} ({model_by_number(n).name})' for n in close)}"
    )


# Protocol 1.0 status packet Error byte (e-manual "Protocol 1.0", Status Packet, "Error").
PROTOCOL1_ERROR_BITS: Mapping[str, int] = MappingProxyType({
    "input voltage": 0x01,
    "angle limit": 0x02,
    "overheating": 0x04,
    "range": 0x08,
    "checksum": 0x10,
    "overload": 0x20,
    "instruction": 0x40,
})


def protocol1_error_names(error: int) -> tuple[str, ...]:
    """The names of the bits set in a Protocol 1.0 Error byte, low bit first (0x24 ->
    ("overheating", "overload"), the e-manual's example)."""
    return tuple(name for name, bit in PROTOCOL1_ERROR_BITS.items() if error & bit)


def decode_direction_bit(raw: int, bit: int = 10) -> int:
    """Protocol 1.0 Present Speed / Present Load: bit 10 set = CW (negative), low bits the size.

    e-manual AX-12A "Present Speed": 0..1023 CCW, 1024..2047 CW, "0 and 1024 are equal".
    """
    magnitude = raw & ((1 << bit) - 1)
    return -magnitude if raw & (1 << bit) else magnitude


def encode_direction_bit(value: int, bit: int = 10) -> int:
    """The inverse of `decode_direction_bit` (magnitude clipped to its 10 bits)."""
    magnitude = min(abs(int(value)), (1 << bit) - 1)
    return magnitude | (1 << bit) if value < 0 else magnitude


# Protocol 1.0 Baud Rate register: bps = 2,000,000 / (value + 1); MX adds 250..252 (e-manual
# AX-12A / MX-28 "Baud Rate (4)"). The e-manual's table of values for the usual rates:
_P1_BAUD_TABLE: Mapping[int, int] = MappingProxyType({
    1: 1_000_000, 3: 500_000, 4: 400_000, 7: 250_000, 9: 200_000, 16: 115_200, 34: 57_600,
    103: 19_200, 207: 9_600, 250: 2_250_000, 251: 2_500_000, 252: 3_000_000,
})
PROTOCOL1_BAUD_TOLERANCE = 0.03  # e-manual: "Less than 3% ... will not affect UART communication"


def protocol1_baud_rate(value: int) -> float:
    """The bit rate a Protocol 1.0 servo runs at for Baud Rate register ``value``."""
    special = {250: 2_250_000.0, 251: 2_500_000.0, 252: 3_000_000.0}
    if value in special:
        return special[value]
    return 2_000_000.0 / (int(value) + 1)


def protocol1_baud_register(baudrate: int) -> int:
    """The Baud Rate register value for ``baudrate`` bit/s (the e-manual table) or ConfigError."""
    for value, rate in _P1_BAUD_TABLE.items():
        if rate == baudrate:
            return value
    raise ConfigError(
        f"no Protocol 1.0 Baud Rate register value for {baudrate} bit/s; "
        f"choose one of {sorted(_P1_BAUD_TABLE.values())}"
    )


def protocol1_baud_matches(value: int, baudrate: float) -> bool:
    """Whether a servo with Baud Rate register ``value`` hears a bus at ``baudrate`` (within 3%)."""
    return abs(protocol1_baud_rate(value) - baudrate) <= PROTOCOL1_BAUD_TOLERANCE * baudrate


# Protocol 2.0 (X series) Baud Rate register value -> bit/s (e-manual X series "Baud Rate (8)").
PROTOCOL2_BAUD_RATES: Mapping[int, int] = MappingProxyType({
    0: 9600, 1: 57600, 2: 115200, 3: 1_000_000, 4: 2_000_000, 5: 3_000_000,
    6: 4_000_000, 7: 4_500_000,
})


def baud_register(model: ServoModel, baudrate: int) -> int:
    """The Baud Rate register value that makes ``model`` run at ``baudrate`` (ConfigError when
    it has none): what `armctl setup` writes."""
    if model.protocol == 1.0:
        return protocol1_baud_register(baudrate)
    for value, rate in PROTOCOL2_BAUD_RATES.items():
        if rate == baudrate:
            return value
    raise ConfigError(f"{model.name} has no Baud Rate register value for {baudrate} bit/s; "
                      f"choose one of {sorted(PROTOCOL2_BAUD_RATES.values())}")
