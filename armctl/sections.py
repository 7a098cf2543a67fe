"""The `arm:` and `obstacles:` sections shared by problem files and arm configs.

Their format is documented in docs/reference.md ("The arm section", "Obstacles").

Parsed from plain dicts/lists (already loaded from YAML or JSON) into the kinematics dataclasses.
Every error is a ConfigError that starts with ``where`` (file and key) and says what to fix.
"""

from __future__ import annotations

import difflib
import math
from collections.abc import Iterable, Mapping
from typing import Any

from armctl.errors import ConfigError, InputError
from armctl.kinematics.model import BASE, MAX_LINKS, Arm, Link
from armctl.kinematics.obstacles import Circle, HalfPlane, Obstacle, Segment

# Size limits, checked on the raw list before any link or obstacle is built. The arm's own
# limit (model.MAX_LINKS: self-collision pairs grow with the square of the links) is the one
# number for files and for the Python API alike; obstacles are checked against every link.
MAX_OBSTACLES = 100


def fail(where: str, message: str) -> ConfigError:
    return ConfigError(f"{where}: {message}")


def check_keys(data: Mapping[str, Any], allowed: Iterable[str], where: str) -> None:
    """Reject unknown keys, suggesting the closest allowed one (a typo is the usual cause)."""
    allowed = tuple(allowed)
    for key in data:
        if key not in allowed:
            close = difflib.get_close_matches(str(key), allowed, n=1)
            hint = f"; did you mean {close[0]!r}?" if close else f"; allowed: {', '.join(allowed)}"
            raise fail(where, f"unknown key {key!r}{hint}")


def mapping(value: Any, where: str) -> Mapping[str, Any]:
    if not isinstance(value, Mapping):
        raise fail(where, f"expected a mapping of keys, got {type(value).__name__}")
    return value


def number(value: Any, where: str, *, positive: bool = False, nonneg: bool = False) -> float:
    """A finite real number (bools are not numbers here)."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise fail(where, f"expected a number, got {value!r}")
    x = float(value)
    if not math.isfinite(x):
        raise fail(where, f"must be a finite number, got {value!r}")
    if positive and x <= 0:
        raise fail(where, f"must be > 0, got {value!r}")
    if nonneg and x < 0:
        raise fail(where, f"must be >= 0, got {value!r}")
    return x


def vector(value: Any, where: str, size: int = 2) -> tuple[float, ...]:
    if not isinstance(value, (list, tuple)) or len(value) != size:
        raise fail(where, f"expected a list of {size} numbers, got {value!r}")
    return tuple(number(v, f"{where}[{i}]") for i, v in enumerate(value))


def parse_arm(data: Any, where: str) -> Arm:
    """`arm: {base: [x, y], links: [...]}`; links are lengths (a serial chain) or mappings."""
    data = mapping(data, where)
    check_keys(data, ("base", "links"), where)
    base = vector(data.get("base", [0.0, 0.0]), f"{where}.base")
    raw = data.get("links")
    if not isinstance(raw, list) or not raw:
        raise fail(f"{where}.links", "expected a non-empty list of links (lengths or mappings)")
    if len(raw) > MAX_LINKS:
        raise fail(f"{where}.links", f"{len(raw)} links; armctl handles at most {MAX_LINKS} "
                   "(self-collision pairs grow with the square of the links)")
    links: list[Link] = []
    names: dict[str, int] = {}
    for i, item in enumerate(raw):
        at = f"{where}.links[{i}]"
        if not isinstance(item, Mapping):
            item = {"length": item}
        check_keys(item, ("name", "length", "parent", "limits", "radius"), at)
        name = item.get("name", f"link{i + 1}")
        if not isinstance(name, str) or not name:
            raise fail(f"{at}.name", f"expected a non-empty string, got {name!r}")
        if name in names:
            raise fail(f"{at}.name", f"link name {name!r} is used twice; names must be unique")
        if "length" not in item:
            raise fail(at, "missing key 'length' (metres)")
        length = number(item["length"], f"{at}.length", positive=True)
        parent = _parent(item.get("parent", i - 1 if i else None), names, raw, name, f"{at}.parent")
        lower, upper = -math.inf, math.inf
        if item.get("limits") is not None:
            lower, upper = vector(item["limits"], f"{at}.limits")
            if lower > upper:
                raise fail(f"{at}.limits", f"lower {lower} is above upper {upper}; swap them")
        radius = number(item.get("radius", 0.0), f"{at}.radius", nonneg=True)
        names[name] = i
        links.append(Link(name, length, parent, lower, upper, radius))
    try:
        return Arm(tuple(links), (base[0], base[1]))
    except InputError as exc:
        raise fail(where, str(exc)) from None


def _parent(value: Any, names: Mapping[str, int], raw: list, child: str, where: str) -> int:
    if value is None or value == "base":
        return BASE
    if isinstance(value, int) and not isinstance(value, bool):
        if 0 <= value < len(names):
            return value
        raise fail(where, f"parent index {value} must name a link listed before {child!r}")
    if not isinstance(value, str):
        raise fail(where, f"expected a link name or 'base', got {value!r}")
    if value in names:
        return names[value]
    if value == child:
        raise fail(where, f"link {child!r} cannot be its own parent; name an earlier link or "
                   "'base'")
    cycle = _cycle(value, child, raw)
    if cycle:
        raise fail(where, f"the parents form a loop ({' -> '.join(cycle)}); an arm is a tree: "
                   "one link hangs from the base and every parent is listed before its children")
    later = [
        item.get("name") for item in raw if isinstance(item, Mapping) and item.get("name") == value
    ]
    if later:
        raise fail(where, f"parent {value!r} is listed after {child!r}; list parents first")
    raise fail(where, f"no link named {value!r} before {child!r}; known: {', '.join(names) or '-'}")


def _cycle(parent: str, child: str, raw: list) -> list[str]:
    """The loop ``child -> parent -> ... -> child`` when following the listed parents by name
    leads back to ``child`` (an unlisted default parent is the previous link), else []."""
    parents: dict[str, Any] = {}
    for i, item in enumerate(raw):
        if isinstance(item, Mapping) and isinstance(item.get("name"), str):
            previous = raw[i - 1] if i else None
            default = previous.get("name") if isinstance(previous, Mapping) else None
            parents.setdefault(item["name"], item.get("parent", default))
    chain, at = [child], parent
    while isinstance(at, str) and at not in chain and len(chain) <= len(raw):
        chain.append(at)
        at = parents.get(at)
    return chain + [child] if at == child else []


def parse_obstacles(data: Any, where: str) -> tuple[Obstacle, ...]:
    """A list of circles (`center`, `radius`), half-planes (`point`, `normal`) and thick segments
    (`from`, `to`, `radius`), each with an optional `velocity`."""
    if data is None:
        return ()
    if not isinstance(data, list):
        raise fail(where, "expected a list of obstacles")
    if len(data) > MAX_OBSTACLES:
        raise fail(where, f"{len(data)} obstacles; armctl handles at most {MAX_OBSTACLES} "
                   "(every link is checked against every obstacle, every cycle)")
    out: list[Obstacle] = []
    for i, item in enumerate(data):
        at = f"{where}[{i}]"
        item = mapping(item, at)
        velocity = vector(item.get("velocity", [0.0, 0.0]), f"{at}.velocity")
        if "center" in item:
            check_keys(item, ("center", "radius", "velocity"), at)
            if "radius" not in item:
                raise fail(at, "a circle needs 'radius' (metres)")
            out.append(Circle(vector(item["center"], f"{at}.center"),
                              number(item["radius"], f"{at}.radius", positive=True), velocity))
        elif "normal" in item or "point" in item:
            check_keys(item, ("point", "normal", "velocity"), at)
            if "point" not in item or "normal" not in item:
                raise fail(at, "a half-plane needs both 'point' and 'normal'")
            nx, ny = vector(item["normal"], f"{at}.normal")
            norm = math.hypot(nx, ny)
            if norm < 1e-12:
                raise fail(f"{at}.normal", "must not be zero; it points to the free side")
            out.append(HalfPlane(vector(item["point"], f"{at}.point"), (nx / norm, ny / norm),
                                 velocity))
        elif "from" in item or "to" in item:
            check_keys(item, ("from", "to", "radius", "velocity"), at)
            if "from" not in item or "to" not in item:
                raise fail(at, "a segment needs both 'from' and 'to'")
            out.append(Segment(vector(item["from"], f"{at}.from"), vector(item["to"], f"{at}.to"),
                               number(item.get("radius", 0.0), f"{at}.radius", nonneg=True),
                               velocity))
        else:
            raise fail(at, "an obstacle needs 'center'+'radius' (circle), 'point'+'normal' "
                           "(half-plane) or 'from'+'to' (segment)")
    return tuple(out)
