"""Problem files (docs/reference.md, `armctl solve`) and COMP 477 A2 scenes, read into `Problem`s.

A problem file is YAML or JSON: one problem, or a list under `problems:`. An A2 scene (the course
framework's saved JSON of `joints`, `links` and `obstacles`, in screen pixels with y down) becomes
one problem once a joint to drag and where to are given. Every error is a ConfigError naming the
file and key, raised before any solving starts.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

from armctl.errors import ConfigError, InputError
from armctl.kinematics.model import BASE, Arm, Link
from armctl.kinematics.obstacles import Circle
from armctl.kinematics.records import Problem
from armctl.kinematics.settings import RETIRED, SolverSettings
from armctl.kinematics.targets import Target
from armctl.loader import load_document
from armctl.sections import check_keys, fail, mapping, number, parse_arm, parse_obstacles, vector

PROBLEM_KEYS = ("name", "arm", "obstacles", "start", "targets", "solver")
TARGET_KEYS = ("link", "position", "orientation")
DEFAULT_SCALE = 0.001  # metres per pixel for A2 scenes: 1 px = 1 mm
A2_OBSTACLE_RADIUS_PX = 20.0  # the framework draws every obstacle as a circle of this radius
A2_JOINT_RADIUS_PX = 10.0  # ... and every joint with this radius: the links' thickness


def sub(where: str, key: str) -> str:
    """`file: key.subkey`: the first key after the file name follows ': ', the rest '.'."""
    return f"{where}.{key}" if ": " in where else f"{where}: {key}"


def read_document(path: str | Path) -> Any:
    """The file parsed as JSON (`.json`) or YAML (anything else), through the one loader."""
    data = load_document(path, what="a problem file")
    if data is None:
        raise ConfigError(f"{path}: the file is empty; write a problem (see docs/reference.md, "
                          "\"Problem files\")")
    return data


def is_a2_scene(data: Any) -> bool:
    return isinstance(data, Mapping) and "joints" in data and "links" in data and "arm" not in data


def load_problems(
    path: str | Path,
    *,
    drag: str | None = None,
    to: tuple[float, float] | None = None,
    scale: float = DEFAULT_SCALE,
    on_note: Callable[[str], None] | None = None,
) -> list[Problem]:
    """Every problem in the file. For an A2 scene `drag` (a joint id) and `to` (pixels, in the
    scene's own coordinates) are required; `on_note` hears how pixels were converted."""
    data = read_document(path)
    where = str(path)
    if is_a2_scene(data):
        if drag is None or to is None:
            raise InputError(f"{where}: an A2 scene needs --drag JOINT_ID --to X Y")
        if not (math.isfinite(scale) and scale > 0):
            raise InputError(f"--scale must be a positive number of metres per pixel, got {scale}")
        if on_note is not None:
            on_note(f"{where}: A2 scene: y flipped (screen y down -> y up), "
                    f"1 px = {scale:g} m (--scale)")
        return [scene_problem(data, where, str(drag), to, scale)]
    if drag is not None or to is not None:
        raise InputError(f"{where}: --drag/--to apply only to A2 scenes; this is a problem file")
    if not isinstance(data, Mapping):
        raise ConfigError(f"{where}: expected a problem (a mapping with arm, start, targets) "
                          f"or `problems:` list, got {type(data).__name__}")
    if "problems" in data:
        check_keys(data, ("problems",), where)
        items = data["problems"]
        if not isinstance(items, list) or not items:
            raise ConfigError(f"{where}: problems: expected a non-empty list of problems")
        return [parse_problem(item, f"{where}: problems[{i}]", f"problem {i + 1}")
                for i, item in enumerate(items)]
    return [parse_problem(data, where, Path(path).stem)]


def parse_problem(data: Any, where: str, default_name: str) -> Problem:
    """One problem mapping (docs/reference.md, "Problem files")."""
    data = mapping(data, where)
    check_keys(data, PROBLEM_KEYS, where)
    if "arm" not in data:
        raise fail(where, "missing key 'arm' (base and links)")
    name = data.get("name", default_name)
    if not isinstance(name, str):
        raise fail(sub(where, "name"), f"expected a string, got {name!r}")
    arm = parse_arm(data["arm"], sub(where, "arm"))
    obstacles = parse_obstacles(data.get("obstacles"), sub(where, "obstacles"))
    start = _start(data.get("start"), arm, sub(where, "start"))
    targets = _targets(data.get("targets"), arm, sub(where, "targets"))
    solver = parse_solver(data.get("solver"), sub(where, "solver"))
    try:
        return Problem(arm, start, targets, solver, obstacles, name)
    except InputError as exc:
        raise fail(where, str(exc)) from None


def _start(value: Any, arm: Arm, where: str) -> tuple[float, ...]:
    if value is None:
        start = (0.0,) * arm.n
    else:
        if not isinstance(value, list) or len(value) != arm.n:
            got = len(value) if isinstance(value, list) else repr(value)
            raise fail(where, f"expected {arm.n} angles (radians, one per link), got {got}")
        start = tuple(number(v, f"{where}[{i}]") for i, v in enumerate(value))
    for i, (a, link) in enumerate(zip(start, arm.links, strict=True)):
        if not (link.lower <= a <= link.upper):
            raise fail(f"{where}[{i}]", f"{a} rad is outside the limits [{link.lower}, "
                                        f"{link.upper}] of link {link.name!r}; move it inside")
    return start


def _link_ref(value: Any, arm: Arm, where: str) -> int:
    if isinstance(value, str):
        if value not in arm.names:
            raise fail(where, f"no link named {value!r}; the links are {', '.join(arm.names)}")
        return arm.index(value)
    if isinstance(value, int) and not isinstance(value, bool) and 0 <= value < arm.n:
        return value
    raise fail(where, f"expected a link name ({', '.join(arm.names)}), got {value!r}")


def _targets(value: Any, arm: Arm, where: str) -> tuple[Target, ...]:
    if not isinstance(value, list) or not value:
        raise fail(where, "expected a non-empty list of targets, e.g. "
                          "[{link: hand, position: [0.15, 0.1]}]")
    out: list[Target] = []
    for i, item in enumerate(value):
        at = f"{where}[{i}]"
        item = mapping(item, at)
        check_keys(item, TARGET_KEYS, at)
        link = _link_ref(item.get("link", arm.n - 1), arm, f"{at}.link")
        if "position" not in item:
            raise fail(at, "missing key 'position': [x, y] in metres, or hold")
        raw = item["position"]
        position = None if raw == "hold" else vector(raw, f"{at}.position")
        orientation = None
        if item.get("orientation") is not None:
            orientation = number(item["orientation"], f"{at}.orientation")
        out.append(Target(link, None if position is None else (position[0], position[1]),
                          orientation))
    return tuple(out)


def parse_solver(value: Any, where: str) -> SolverSettings:
    """The `solver:` mapping; its keys are SolverSettings' fields."""
    if value is None:
        return SolverSettings()
    value = mapping(value, where)
    for key in value:
        if key in RETIRED:
            raise ConfigError(f"{where}.{key}: {RETIRED[key]}")
    check_keys(value, SolverSettings.keys(), where)
    try:
        return SolverSettings(**value)
    except InputError as exc:
        raise ConfigError(f"{where}.{str(exc).removeprefix('solver.')}") from None


def scene_problem(data: Mapping[str, Any], where: str, drag: str, to: tuple[float, float],
                  scale: float) -> Problem:
    """An A2 scene as a problem: the parentless joint is the base, each link one joint, locked
    joints hold, the dragged joint goes to `to` (pixels); y flipped, pixels times `scale`."""
    check_keys(data, ("joints", "links", "obstacles"), where)
    joints = _scene_joints(data.get("joints"), sub(where, "joints"))
    raw_links = data.get("links")
    if not isinstance(raw_links, list) or not raw_links:
        raise fail(sub(where, "links"), "expected a non-empty list of links")
    parent_of: dict[str, tuple[str, str]] = {}  # child joint -> (link id, parent joint)
    for i, item in enumerate(raw_links):
        at = sub(where, f"links[{i}]")
        item = mapping(item, at)
        check_keys(item, ("id", "first_joint_id", "second_joint_id"), at)
        a, b = str(item.get("first_joint_id")), str(item.get("second_joint_id"))
        for key, jid in (("first_joint_id", a), ("second_joint_id", b)):
            if jid not in joints:
                raise fail(f"{at}.{key}", f"no joint with id {jid!r}")
        if a == b:
            raise fail(at, "a link must join two different joints")
        if b in parent_of:
            raise fail(at, f"joint {b!r} is the second joint of two links; a scene is a tree")
        parent_of[b] = (str(item.get("id", i)), a)
    roots = [j for j in joints if j not in parent_of]
    if len(roots) != 1:
        raise fail(sub(where, "links"), f"expected exactly one joint without a parent link (the "
                                     f"base), found {len(roots)}: {', '.join(roots) or 'none'}")
    base = roots[0]
    # parents first: breadth-first from the base over child joints
    order: list[str] = []
    frontier = [base]
    children: dict[str, list[str]] = {}
    for child, (_, parent) in parent_of.items():
        children.setdefault(parent, []).append(child)
    while frontier:
        nxt: list[str] = []
        for j in frontier:
            for c in children.get(j, []):
                order.append(c)
                nxt.append(c)
        frontier = nxt
    if len(order) != len(parent_of):
        raise fail(sub(where, "links"), "the links form a cycle; a scene must be a tree")

    def xy(jid: str) -> tuple[float, float]:
        px, py = joints[jid][0], joints[jid][1]
        return (px * scale, -py * scale)

    index: dict[str, int] = {}  # child joint -> link index
    links: list[Link] = []
    start: list[float] = []
    absolute: list[float] = []
    for jid in order:
        link_id, parent_joint = parent_of[jid]
        (x0, y0), (x1, y1) = xy(parent_joint), xy(jid)
        length = math.hypot(x1 - x0, y1 - y0)
        if length <= 0.0:
            raise fail(sub(where, "joints"), f"joints {parent_joint!r} and {jid!r} are at the same "
                                          "place; a link needs a length")
        parent = index.get(parent_joint, BASE)
        angle = math.atan2(y1 - y0, x1 - x0)
        start.append(angle - (absolute[parent] if parent != BASE else 0.0))
        absolute.append(angle)
        index[jid] = len(links)
        links.append(Link(f"link{link_id}", length, parent,
                          radius=A2_JOINT_RADIUS_PX * scale))
    arm = Arm(tuple(links), xy(base))
    if drag not in joints:
        raise InputError(f"--drag {drag}: no joint with that id; the joints are "
                         f"{', '.join(joints)}")
    if drag == base:
        raise InputError(f"--drag {drag}: that joint is the fixed base; drag another joint")
    if joints[drag][2]:
        raise InputError(f"--drag {drag}: that joint is locked; drag an unlocked joint")
    tx, ty = to
    if not (math.isfinite(tx) and math.isfinite(ty)):
        raise InputError("--to: X and Y must be finite numbers of pixels")
    targets = [Target(index[drag], (tx * scale, -ty * scale))]
    targets += [Target(index[j]) for j in order if joints[j][2]]
    obstacles = tuple(
        Circle(xy_px, A2_OBSTACLE_RADIUS_PX * scale)
        for xy_px in _scene_obstacles(data.get("obstacles"), sub(where, "obstacles"), scale)
    )
    name = f"drag {drag} to ({tx:g}, {ty:g}) px"
    return Problem(arm, tuple(start), tuple(targets), SolverSettings(), obstacles, name)


def _scene_joints(value: Any, where: str) -> dict[str, tuple[float, float, bool]]:
    if not isinstance(value, list) or not value:
        raise fail(where, "expected a non-empty list of joints")
    out: dict[str, tuple[float, float, bool]] = {}
    for i, item in enumerate(value):
        at = f"{where}[{i}]"
        item = mapping(item, at)
        check_keys(item, ("id", "pos_x", "pos_y", "locked"), at)
        if "id" not in item:
            raise fail(at, "missing key 'id'")
        jid = str(item["id"])
        if jid in out:
            raise fail(f"{at}.id", f"joint id {jid!r} is used twice")
        locked = item.get("locked", False)
        if not isinstance(locked, bool):
            raise fail(f"{at}.locked", f"expected true or false, got {locked!r}")
        out[jid] = (number(item.get("pos_x"), f"{at}.pos_x"),
                    number(item.get("pos_y"), f"{at}.pos_y"), locked)
    return out


def _scene_obstacles(value: Any, where: str, scale: float) -> list[tuple[float, float]]:
    if value is None:
        return []
    if not isinstance(value, list):
        raise fail(where, "expected a list of obstacles")
    out = []
    for i, item in enumerate(value):
        at = f"{where}[{i}]"
        item = mapping(item, at)
        check_keys(item, ("id", "pos_x", "pos_y"), at)
        out.append((number(item.get("pos_x"), f"{at}.pos_x") * scale,
                    -number(item.get("pos_y"), f"{at}.pos_y") * scale))
    return out
