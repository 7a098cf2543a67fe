"""The A2 mode: an arm, circle obstacles and locked joints, solved by IK one iteration at a time.

This is the COMP 477 A2 framework's interaction on armctl's own IK: drag any joint's tip and
the others follow by `armctl.kinematics.ik.ik_step` (with the chosen method, damping λ and
avoidance as a step filter); locked joints are hold targets (task priority, so they stay put);
obstacles can be added, moved, resized and deleted. Nothing here moves servos. Scenes load from
and save to A2 scene JSON (`armctl.problem.scene_problem` reads them) and armctl problem files.
"""

from __future__ import annotations

import json
import math
import tempfile
from collections.abc import Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from armctl.errors import InputError
from armctl.kinematics.clearance import clearance_at, geometry
from armctl.kinematics.fk import forward
from armctl.kinematics.model import BASE, Arm
from armctl.kinematics.obstacles import Circle, HalfPlane, Obstacle
from armctl.kinematics.settings import AVOIDANCE_MODES, METHODS, SolverSettings
from armctl.kinematics.targets import Target, target_errors

A2_SCALE = 0.001  # m per pixel in saved A2 scenes, as `armctl solve` reads them by default


def arm_json(arm: Arm) -> dict[str, Any]:
    return {"base": list(arm.base),
            "links": [{"name": ln.name, "length": ln.length, "parent": ln.parent,
                       "lower": ln.lower if math.isfinite(ln.lower) else None,
                       "upper": ln.upper if math.isfinite(ln.upper) else None,
                       "radius": ln.radius} for ln in arm.links],
            "reach": arm.reach,
            "inner": _inner_reach(arm)}


def pose_json(arm: Arm, q: Any) -> list[list[float]]:
    """Each link as [start x, start y, tip x, tip y] (m): the page draws, it never computes
    kinematics."""
    pose = forward(arm, np.asarray(q, dtype=float))
    return [[round(float(v), 6) for v in (*s, *t)] for s, t in zip(pose.starts, pose.tips,
                                                                     strict=True)]


def _inner_reach(arm: Arm) -> float:
    """The radius of the hole in the last tip's reachable annulus (joint limits ignored)."""
    lengths = arm.lengths[arm.ancestors[-1]]
    return max(0.0, 2 * float(lengths.max()) - float(lengths.sum()))


def obstacles_json(obstacles: Sequence[Obstacle]) -> list[dict[str, Any]]:
    out: list[dict[str, Any]] = []
    for ob in obstacles:
        if isinstance(ob, Circle):
            out.append({"kind": "circle", "center": list(ob.center), "radius": ob.radius})
        elif isinstance(ob, HalfPlane):
            out.append({"kind": "halfplane", "point": list(ob.point), "normal": list(ob.normal)})
        else:
            out.append({"kind": "segment", "from": list(ob.start), "to": list(ob.end),
                        "radius": ob.radius})
    return out


def _problem_obstacle(ob: Obstacle) -> dict[str, Any]:
    """An obstacle as a problem file writes it (what `armctl.problem` reads back)."""
    if isinstance(ob, Circle):
        return {"center": list(ob.center), "radius": ob.radius}
    if isinstance(ob, HalfPlane):
        return {"point": list(ob.point), "normal": list(ob.normal)}
    return {"from": list(ob.start), "to": list(ob.end), "radius": ob.radius}


@dataclass(frozen=True)
class Drag:
    """The joint being dragged (its link's tip) and where to."""

    link: int
    position: tuple[float, float]


class TeachScene:
    """The A2 scene's state; every change goes through a method (one thread calls them)."""

    def __init__(self, arm: Arm, q: Sequence[float], obstacles: Sequence[Obstacle] = (),
                 settings: SolverSettings | None = None, locks: Sequence[int] = ()) -> None:
        self.arm = arm
        self.q = arm.clamp(np.asarray(q, dtype=float))
        self.obstacles: tuple[Obstacle, ...] = tuple(obstacles)
        self.settings = settings if settings is not None else SolverSettings()
        tips = forward(arm, self.q).tips
        # locked link -> where its tip stays (fixed when locked, so a drag never creeps it)
        self.locks: dict[int, tuple[float, float]] = {
            i: (float(tips[i, 0]), float(tips[i, 1])) for i in locks}
        self.drag: Drag | None = None
        self.iterations = 0
        self.status = "idle"
        self.running = True  # iterate on every tick; False: only on `step`
        self._targets: tuple[Target, ...] = ()
        self._filter: Any = None
        self._geo: Any = None
        self.message = ""
        self.saved: dict[str, Any] | None = None  # the last save: kind, text, a counter
        self._initial = (arm, tuple(self.q), self.obstacles, self.settings, tuple(locks))
        self._rebuild()

    def warm_up(self) -> None:
        """Compile the kernels a drag will need (one step toward a point near the tip, undone),
        before the controller runs: a compile inside a control cycle would starve the bus
        watchdog and stall the arm."""
        q, drag, settings = self.q.copy(), self.drag, self.settings
        tip = forward(self.arm, q).tips[-1]
        self.set_drag(self.arm.n - 1, float(tip[0]) - 0.01, float(tip[1]))
        for method in METHODS:  # the page switches methods; pinv's and sdls's kernels are their own
            self.settings = replace(settings, method=method)
            self._rebuild()
            self.q = q.copy()
            self.step(1)
        self.settings = settings
        self._rebuild()
        self.snapshot()
        self.q, self.drag, self.iterations = q, drag, 0
        self._retarget()

    def note(self, message: str) -> None:
        """A line for the page (why an edit was refused)."""
        self.message = message

    def reset(self) -> None:
        """Back to the scene it started as (the config's arm, home pose, obstacles)."""
        self._take(TeachScene(*self._initial))
        self.message = "scene reset"

    def load(self, text: str, filename: str) -> None:
        """Replace the scene with one read from a file's text (A2 JSON or a problem file)."""
        self._take(load_scene(text, filename))
        self.message = f"loaded {filename}"

    def save(self, kind: str) -> None:
        """Write the scene as `kind` (a2 or problem) into `saved`, for the page to download."""
        data = self.to_a2() if kind == "a2" else self.to_problem()
        n = (self.saved or {}).get("n", 0) + 1
        self.saved = {"kind": kind, "text": dump(data, kind), "n": n,
                      "name": "scene.json" if kind == "a2" else "scene.yaml"}

    def _take(self, other: TeachScene) -> None:
        initial, saved = self._initial, self.saved
        self.__dict__.update(other.__dict__)
        self._initial, self.saved = initial, saved

    # --- edits -------------------------------------------------------------------------------

    def set_drag(self, link: int, x: float, y: float) -> None:
        if not (0 <= link < self.arm.n and math.isfinite(x) and math.isfinite(y)):
            raise InputError(f"drag: link {link} at ({x}, {y}) is not a link tip and a point")
        self.drag = Drag(link, (float(x), float(y)))
        self._retarget()

    def release(self) -> None:
        self.drag = None
        self._retarget()

    def toggle_lock(self, link: int) -> None:
        if not 0 <= link < self.arm.n:
            return
        if link in self.locks:
            del self.locks[link]
        else:
            tip = forward(self.arm, self.q).tips[link]
            self.locks[link] = (float(tip[0]), float(tip[1]))
        self._retarget()

    def set_settings(self, method: str | None = None, avoidance: str | None = None,
                     damping: float | None = None, margin: float | None = None) -> None:
        changes: dict[str, Any] = {}
        if method in METHODS:
            changes["method"] = method
        if avoidance in AVOIDANCE_MODES:
            changes["avoidance"] = avoidance
        if damping is not None and math.isfinite(damping) and damping >= 0:
            changes["damping"] = float(damping)
        if margin is not None and math.isfinite(margin) and margin >= 0:
            changes["margin"] = float(margin)
        self.settings = replace(self.settings, **changes)
        self._rebuild()

    def add_circle(self, x: float, y: float, radius: float) -> int:
        self.obstacles = (*self.obstacles, _circle(x, y, radius))
        self._rebuild()
        return len(self.obstacles) - 1

    def move_obstacle(self, index: int, x: float, y: float, radius: float | None = None) -> None:
        ob = self.obstacles[index]
        if not isinstance(ob, Circle):
            raise InputError(f"obstacle {index} is not a circle; only circles move in the page")
        r = ob.radius if radius is None else radius
        self.obstacles = (*self.obstacles[:index], _circle(x, y, r), *self.obstacles[index + 1:])
        self._rebuild()

    def delete_obstacle(self, index: int) -> None:
        if 0 <= index < len(self.obstacles):
            self.obstacles = self.obstacles[:index] + self.obstacles[index + 1:]
            self._rebuild()

    # --- iterations -------------------------------------------------------------------------------

    def step(self, n: int = 1) -> None:
        """`n` iterations of `ik_step` toward the drag (with the locks held and avoidance on)."""
        from armctl.kinematics.ik import ik_step

        if self.drag is None:
            return
        for _ in range(n):
            q = ik_step(self.arm, self.q, self._targets, self.settings, self._filter)
            moved = float(np.max(np.abs(q - self.q)))
            self.q = q
            self.iterations += 1
            worst = float(np.max(target_errors(forward(self.arm, q), self._targets)))
            if worst <= self.settings.tolerance:
                self.status = "reached"
            elif moved < self.settings.rest_step:
                self.status = "at rest"
            else:
                self.status = "iterating"
            if self.status != "iterating":
                return

    def tick(self, iterations: int) -> None:
        if self.running and self.status == "iterating":
            self.step(iterations)

    # --- state -----------------------------------------------------------------------------

    def _rebuild(self) -> None:
        """The step filter and clearance geometry for the current obstacles and settings."""
        from armctl.kinematics.avoidance import make_step_filter

        self._filter = (make_step_filter(self.arm, self.obstacles, self.settings)
                        if self.obstacles and self.settings.avoidance != "none" else None)
        self._geo = geometry(self.arm, self.obstacles) if self.obstacles else None
        self._retarget()

    def _retarget(self) -> None:
        """The drag and the locks (position targets where each joint was locked), as IK
        targets: A2's locked joints hold their position."""
        if self.drag is None:
            self._targets = ()
            self.status = "idle"
            return
        targets = [Target(self.drag.link, self.drag.position)]
        targets += [Target(i, p, hold=True) for i, p in sorted(self.locks.items())
                    if i != self.drag.link]
        self._targets = tuple(targets)
        self.status = "iterating"

    def clearance(self) -> float | None:
        return None if self._geo is None else float(clearance_at(self._geo, self.q))

    def snapshot(self) -> dict[str, Any]:
        worst = (float(np.max(target_errors(forward(self.arm, self.q), self._targets)))
                 if self._targets else None)
        return {"arm": arm_json(self.arm), "q": [float(a) for a in self.q],
                "pose": pose_json(self.arm, self.q),
                "obstacles": obstacles_json(self.obstacles), "locks": sorted(self.locks),
                "drag": None if self.drag is None else {"link": self.drag.link,
                                                        "position": list(self.drag.position)},
                "iterations": self.iterations, "status": self.status, "error": worst,
                "clearance": self.clearance(), "running": self.running,
                "method": self.settings.method, "avoidance": self.settings.avoidance,
                "damping": self.settings.damping, "margin": self.settings.margin,
                "message": self.message, "saved": self.saved}

    # --- files -------------------------------------------------------------------------------

    def to_a2(self, scale: float = A2_SCALE) -> dict[str, Any]:
        """The scene as the A2 framework saves it: pixels (1 px = `scale` m), y down. A2 has
        one obstacle size (20 px) and no limits, half-planes or segments: those are dropped."""
        tips = forward(self.arm, self.q).tips

        def px(p: Any) -> tuple[float, float]:
            return (round(float(p[0]) / scale, 3), round(-float(p[1]) / scale, 3))

        bx, by = px(self.arm.base)
        joints = [{"id": "base", "pos_x": bx, "pos_y": by, "locked": False}]
        links = []
        for i, link in enumerate(self.arm.links):
            x, y = px(tips[i])
            joints.append({"id": link.name, "pos_x": x, "pos_y": y, "locked": i in self.locks})
            parent = "base" if link.parent == BASE else self.arm.links[link.parent].name
            links.append({"id": link.name, "first_joint_id": parent,
                          "second_joint_id": link.name})
        obstacles = [{"id": str(k), "pos_x": px(ob.center)[0], "pos_y": px(ob.center)[1]}
                     for k, ob in enumerate(self.obstacles) if isinstance(ob, Circle)]
        return {"joints": joints, "links": links, "obstacles": obstacles}

    def to_problem(self) -> dict[str, Any]:
        """The scene as an armctl problem file (`armctl solve` reads it): the drag and the locks
        as targets."""
        links = []
        for link in self.arm.links:
            item: dict[str, Any] = {"name": link.name, "length": link.length}
            if link.parent != BASE:
                item["parent"] = self.arm.links[link.parent].name
            if math.isfinite(link.lower) and math.isfinite(link.upper):
                item["limits"] = [link.lower, link.upper]
            if link.radius:
                item["radius"] = link.radius
            links.append(item)
        targets: list[dict[str, Any]] = []
        if self.drag is not None:
            targets.append({"link": self.arm.links[self.drag.link].name,
                            "position": list(self.drag.position)})
        targets += [{"link": self.arm.links[i].name, "position": "hold"}
                    for i in sorted(self.locks) if self.drag is None or i != self.drag.link]
        s = self.settings
        return {"name": "armctl ui scene",
                "arm": {"base": list(self.arm.base), "links": links},
                "obstacles": [_problem_obstacle(ob) for ob in self.obstacles],
                "start": [float(a) for a in self.q], "targets": targets,
                "solver": {"method": s.method, "damping": s.damping, "avoidance": s.avoidance,
                           "margin": s.margin}}


def _circle(x: float, y: float, radius: float) -> Circle:
    if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(radius) and radius > 0):
        raise InputError(f"a circle needs a finite centre and a radius > 0, got ({x}, {y}), "
                         f"{radius}")
    return Circle((float(x), float(y)), float(radius))


def dump(data: dict[str, Any], kind: str) -> str:
    """A saved file's text: A2 scenes are JSON; problem files YAML."""
    if kind == "a2":
        return json.dumps(data, indent=2) + "\n"
    return yaml.safe_dump(data, sort_keys=False)


def load_scene(text: str, filename: str) -> TeachScene:
    """A scene from an A2 scene JSON or an armctl problem file's text (its first problem),
    read by `armctl.problem` so every error names the file and key."""
    from armctl.problem import is_a2_scene, load_problems, read_document

    suffix = Path(filename).suffix.lower() if Path(filename).suffix else ".yaml"
    if suffix not in (".json", ".yaml", ".yml"):
        raise InputError(f"{filename}: load an A2 scene (.json) or a problem file (.yaml/.json)")
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / f"scene{suffix}"
        path.write_text(text, encoding="utf-8")
        data = read_document(path)
        if is_a2_scene(data):
            return _from_a2(data, Path(filename).name)
        problem = load_problems(path)[0]
    drag = next((Drag(t.link, t.position) for t in problem.targets if t.position is not None),
                None)
    locks = [t.link for t in problem.targets if t.position is None]
    scene = TeachScene(problem.arm, problem.start, problem.obstacles, problem.solver, locks)
    if drag is not None:
        scene.set_drag(drag.link, *drag.position)
    return scene


def _from_a2(data: dict[str, Any], where: str) -> TeachScene:
    from armctl.problem import scene_problem

    # scene_problem builds the arm from the scene and needs a joint to drag: any joint with a
    # parent, unlocked for the purpose, dragged to where it already is.
    joints = data.get("joints") or []
    children = {str(link.get("second_joint_id")) for link in data.get("links") or []
                if isinstance(link, dict)}
    drag = next((j for j in joints if isinstance(j, dict) and str(j.get("id")) in children), None)
    if drag is None:
        raise InputError(f"{where}: the scene has no link to move")
    free = dict(data, joints=[dict(j, locked=False) if j is drag else j for j in joints])
    problem = scene_problem(free, where, str(drag["id"]),
                            (float(drag["pos_x"]), float(drag["pos_y"])), A2_SCALE)
    names = {f"link{link.get('id')}": str(link.get("second_joint_id"))
             for link in data.get("links") if isinstance(link, dict)}
    locked = {str(j.get("id")) for j in joints if isinstance(j, dict) and j.get("locked")}
    locks = [i for i, name in enumerate(problem.arm.names) if names.get(name) in locked]
    return TeachScene(problem.arm, problem.start, problem.obstacles, problem.solver, locks)
