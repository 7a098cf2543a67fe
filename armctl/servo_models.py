"""Servo model facts, parsed from the control tables that dynamixel-sdk ships.

Why: nothing the SDK already knows is retyped by hand (docs/architecture.md). The SDK's
``dynamixel_easy_sdk/control_table/dynamixel.model`` maps model numbers to files; each
``<model>.model`` file carries a ``[type info]`` section (tick of the zero / min / max position and
the radian range), a ``[unit info]`` section (velocity scale) and a ``[control table]`` section
(address, size, data name). This module reads them through importlib.resources and exposes one
frozen `ServoModel` per position-controlled model (one that has Goal Position and Present
Position). Facts the files do not carry (access rights, EEPROM vs RAM, defaults, value ranges) live
in the simulator's control table (`armctl.sim.control_table`), not here.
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
_TABLE_DIR = "control_table"
_INDEX_FILE = "dynamixel.model"
_REQUIRED_ITEMS = ("Goal Position", "Present Position", "Torque Enable")


@dataclass(frozen=True)
class ControlItem:
    """One register of a control table: its byte address and size in bytes (1, 2 or 4)."""

    address: int
    size: int


@dataclass(frozen=True)
class ServoModel:
    """A Dynamixel model as the SDK's control-table files describe it.

    ``rad_per_tick`` is ``(max_rad - min_rad) / (max_tick - min_tick)`` exactly as the SDK's
    ``[type info]`` gives the range (X series: 2*pi / 4095). ``velocity_rad_s_per_unit`` is the
    SDK's ``[unit info]`` scale of Present/Goal Velocity, or None where the file has none.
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
    items: Mapping[str, ControlItem] = field(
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


def _read_sdk_file(name: str) -> str:
    return (resources.files(_SDK_PACKAGE) / _TABLE_DIR / name).read_text(encoding="utf-8")


def _sections(text: str) -> dict[str, list[list[str]]]:
    """Split a .model file into its ``[section]`` rows of tab-separated fields, headers dropped."""
    out: dict[str, list[list[str]]] = {}
    current: list[list[str]] | None = None
    header_pending = False
    for raw in text.splitlines():
        line = raw.strip()
        if not line:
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


def _parse_model(number: int, file_name: str) -> ServoModel | None:
    """One model file -> ServoModel, or None when it is not a position-controlled model."""
    sections = _sections(_read_sdk_file(file_name))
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
    velocity_scale = None
    for row in sections.get("unit info", []):
        if len(row) >= 2 and row[0] == "Present Velocity":
            try:
                velocity_scale = float(row[1])
            except ValueError:
                velocity_scale = None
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
        velocity_rad_s_per_unit=velocity_scale,
        items=MappingProxyType(items),
    )


@lru_cache(maxsize=1)
def _all_models() -> tuple[ServoModel, ...]:
    models = []
    for row in _index_rows():
        if len(row) >= 2 and row[0].isdigit():
            model = _parse_model(int(row[0]), row[1])
            if model is not None:
                models.append(model)
    return tuple(sorted(models, key=lambda m: m.number))


def _index_rows() -> list[list[str]]:
    """dynamixel.model has no section header: a column header row, then "number<TAB>file"."""
    lines = _read_sdk_file(_INDEX_FILE).splitlines()[1:]
    return [[p.strip() for p in line.split("\t")] for line in lines if line.strip()]


@lru_cache(maxsize=1)
def _by_key() -> dict[str, ServoModel]:
    return {_normalise(m.name): m for m in _all_models()}


def known_models() -> tuple[ServoModel, ...]:
    """Every position-controlled model the installed SDK describes, by model number."""
    return _all_models()


def model_by_name(name: str) -> ServoModel:
    """Look a model up by name, case- and separator-insensitively ("xl430_w250" = "XL430-W250")."""
    key = _normalise(str(name))
    model = _by_key().get(key)
    if model is not None:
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
