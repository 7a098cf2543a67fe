"""Pictures of a scene: the arm's link capsules, obstacles, targets and the joint-space path.

matplotlib is an optional extra (`pip install 'armctl[plot]'`); it is imported only when a
picture is drawn, so the controller never pays for it. The draw functions take an Axes, so the
demo (or a notebook) can compose them: `draw_scene(ax, arm, q, obstacles, targets, path)`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from armctl.errors import InputError
from armctl.kinematics.fk import forward
from armctl.kinematics.model import Arm
from armctl.kinematics.obstacles import Circle, HalfPlane, Obstacle, Segment
from armctl.kinematics.targets import Target

if TYPE_CHECKING:
    from armctl.kinematics.solve import Problem, Result

OBSTACLE_COLOR = "#c0504d"
ARM_COLOR = "#1f4e79"
GHOST_COLOR = "#7f9fbf"
PATH_COLOR = "#f39c12"
TARGET_COLOR = "#2e8b57"
MISSED_COLOR = "#d62728"


def require_matplotlib() -> Any:
    """The pyplot module with the non-interactive Agg backend, or a clear InputError."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        raise InputError("rendering needs matplotlib: install armctl[plot] "
                         "(pip install 'armctl[plot]')") from None
    return plt


# What matplotlib's Agg backend writes; the suffix picks the format (no suffix: a silent .png).
IMAGE_SUFFIXES = (".png", ".svg", ".pdf", ".jpg", ".jpeg")


def check_image_path(out: str | Path) -> Path:
    """``--out`` as an image path that can be written, or a one-line InputError. Checked before
    the work (a demo tour, every solve), not found out at its end."""
    path = Path(out)
    if path.suffix.lower() not in IMAGE_SUFFIXES:
        raise InputError(f"--out {out}: name an image file ending in "
                         f"{', '.join(IMAGE_SUFFIXES)}; the suffix picks the format")
    if path.is_dir():
        raise InputError(f"--out {out}: is a directory; name an image file")
    if not path.parent.is_dir():
        raise InputError(f"--out {out}: {path.parent} is not an existing directory")
    return path


def save_figure(fig: Any, out: str | Path, **kwargs: Any) -> None:
    """``fig.savefig`` with a write failure (no permission, disk full, bad format) as one
    InputError line; closes the figure either way."""
    import matplotlib.pyplot as plt

    try:
        fig.savefig(out, **kwargs)
    except (OSError, ValueError) as exc:
        raise InputError(f"--out {out}: cannot write the image ({exc})") from None
    finally:
        plt.close(fig)


def capsule_outline(a: np.ndarray, b: np.ndarray, radius: float, points: int = 12) -> np.ndarray:
    """The outline of segment a-b swept by a disc of `radius`: two half circles joined."""
    d = b - a
    angle = math.atan2(d[1], d[0]) if np.any(d) else 0.0
    right = np.linspace(angle - math.pi / 2, angle + math.pi / 2, points)
    left = right + math.pi
    ring = [b + radius * np.array([math.cos(t), math.sin(t)]) for t in right]
    ring += [a + radius * np.array([math.cos(t), math.sin(t)]) for t in left]
    return np.array(ring)


def draw_obstacles(ax: Any, obstacles: Sequence[Obstacle], view: tuple[float, ...],
                   margin: float | None = None) -> None:
    """Circles, thick segments and half-planes (shaded to the edge of `view`: x0, x1, y0, y1);
    with `margin`, a dashed outline where the margin ends."""
    from matplotlib.patches import Circle as CirclePatch
    from matplotlib.patches import Polygon

    for ob in obstacles:
        if isinstance(ob, Circle):
            ax.add_patch(CirclePatch(ob.center, ob.radius, color=OBSTACLE_COLOR, alpha=0.8))
            if margin:
                ax.add_patch(CirclePatch(ob.center, ob.radius + margin, fill=False, ls="--",
                                         ec=OBSTACLE_COLOR, lw=0.8, alpha=0.6))
        elif isinstance(ob, Segment):
            outline = capsule_outline(np.array(ob.start), np.array(ob.end), max(ob.radius, 1e-4))
            ax.add_patch(Polygon(outline, closed=True, color=OBSTACLE_COLOR, alpha=0.8))
        elif isinstance(ob, HalfPlane):
            ax.add_patch(Polygon(_half_plane_polygon(ob, view), closed=True,
                                 color=OBSTACLE_COLOR, alpha=0.35))
        if ob.velocity != (0.0, 0.0):
            anchor = _anchor(ob)
            ax.annotate("", xy=(anchor[0] + ob.velocity[0], anchor[1] + ob.velocity[1]),
                        xytext=anchor, arrowprops={"arrowstyle": "->", "color": OBSTACLE_COLOR})


def _anchor(ob: Obstacle) -> tuple[float, float]:
    if isinstance(ob, Circle):
        return ob.center
    if isinstance(ob, HalfPlane):
        return ob.point
    return ((ob.start[0] + ob.end[0]) / 2, (ob.start[1] + ob.end[1]) / 2)


def _half_plane_polygon(ob: HalfPlane, view: tuple[float, ...]) -> np.ndarray:
    """The blocked side of the line, as a big quadrilateral that covers the view."""
    x0, x1, y0, y1 = view
    size = 4 * max(x1 - x0, y1 - y0)
    p, n = np.array(ob.point), np.array(ob.normal)
    t = np.array([-n[1], n[0]])
    return np.array([p + t * size, p - t * size, p - t * size - n * size,
                     p + t * size - n * size])


def draw_arm(ax: Any, arm: Arm, q: np.ndarray, *, color: str = ARM_COLOR, alpha: float = 1.0,
             capsules: bool = True, zorder: int = 3) -> None:
    """The links as capsules (their radius) with a centre line, the joints as dots."""
    from matplotlib.patches import Polygon

    pose = forward(arm, np.asarray(q, dtype=float))
    for i in range(arm.n):
        a, b = pose.starts[i], pose.tips[i]
        if capsules and arm.radii[i] > 0:
            ax.add_patch(Polygon(capsule_outline(a, b, arm.radii[i]), closed=True, fc=color,
                                 ec=color, alpha=0.35 * alpha, zorder=zorder))
        ax.plot([a[0], b[0]], [a[1], b[1]], color=color, lw=2, alpha=alpha, zorder=zorder,
                solid_capstyle="round")
    ax.plot(pose.starts[:, 0], pose.starts[:, 1], "o", color=color, ms=4, alpha=alpha,
            zorder=zorder + 1)
    ax.plot([arm.base[0]], [arm.base[1]], "s", color="black", ms=7, zorder=zorder + 1)


def draw_targets(ax: Any, arm: Arm, start: np.ndarray, targets: Sequence[Target],
                 reached: Sequence[bool] | None = None) -> None:
    """Targets as crosses; a hold (locked tip) as a square where that tip starts. With
    `reached` (one flag per target), a target that was not reached is a red ringed cross, so a
    missed waypoint never looks like a reached one."""
    tips = forward(arm, np.asarray(start, dtype=float)).tips
    for i, t in enumerate(targets):
        missed = reached is not None and not reached[i]
        color = MISSED_COLOR if missed else TARGET_COLOR
        if t.position is None:
            ax.plot(*tips[t.link], "s", mfc="none", mec=color, ms=10, mew=2, zorder=5)
        else:
            ax.plot(*t.position, "x", color=color, ms=10, mew=2.5, zorder=5)
            if missed:
                ax.plot(*t.position, "o", mfc="none", mec=color, ms=14, mew=1.5, zorder=5)


def legend_handles(*, obstacles: Sequence[Obstacle] = (), margin: float | None = None,
                   targets: Sequence[Target] = (), reached: Sequence[bool] | None = None,
                   start: bool = False, path: bool = False,
                   result_label: str = "result") -> list[Any]:
    """Legend entries for what `draw_scene` drew, only for what is in the picture."""
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    handles: list[Any] = [Line2D([], [], color=ARM_COLOR, lw=2, marker="o", ms=4,
                                 label=result_label)]
    if start:
        handles.append(Line2D([], [], color=GHOST_COLOR, lw=2, alpha=0.6,
                              label="start pose" + ("; faint: along the path" if path else "")))
    if path:
        handles.append(Line2D([], [], color=PATH_COLOR, lw=1.5, label="tip path"))
    if obstacles:
        handles.append(Patch(color=OBSTACLE_COLOR, alpha=0.8, label="obstacle"))
        if margin and any(isinstance(ob, Circle) for ob in obstacles):
            handles.append(Line2D([], [], color=OBSTACLE_COLOR, ls="--", lw=0.8,
                                  label=f"margin {margin * 1e3:g} mm"))
        if any(ob.velocity != (0.0, 0.0) for ob in obstacles):
            handles.append(Line2D([], [], color=OBSTACLE_COLOR, marker=r"$\rightarrow$",
                                  ls="none", ms=12, label="obstacle velocity (1 s)"))
    flags = list(reached) if reached is not None else [True] * len(targets)
    moving = [f for t, f in zip(targets, flags, strict=True) if t.position is not None]
    if any(moving):
        handles.append(Line2D([], [], color=TARGET_COLOR, marker="x", ls="none", mew=2.5,
                              ms=8, label="target" if reached is None else "target, reached"))
    if not all(moving):
        handles.append(Line2D([], [], color=MISSED_COLOR, marker="x", ls="none", mew=2.5,
                              ms=8, label="target, not reached"))
    if any(t.position is None for t in targets):
        handles.append(Line2D([], [], color=TARGET_COLOR, marker="s", mfc="none", ls="none",
                              mew=2, ms=8, label="held tip"))
    return handles


def draw_path(ax: Any, arm: Arm, path: np.ndarray, links: Sequence[int], ghosts: int = 6,
              samples: int = 20) -> None:
    """The tips of `links` along the straight joint-space segments between waypoints, and a few
    faint poses along the way."""
    path = np.atleast_2d(np.asarray(path, dtype=float))
    dense = [path[0]]
    for a, b in zip(path[:-1], path[1:], strict=True):
        dense += [a + s * (b - a) for s in np.linspace(0, 1, samples + 1)[1:]]
    dense_arr = np.array(dense)
    for link in links:
        tips = np.array([forward(arm, q).tips[link] for q in dense_arr])
        ax.plot(tips[:, 0], tips[:, 1], "-", color=PATH_COLOR, lw=1.5, zorder=4)
    if ghosts > 0 and len(dense_arr) > 2:
        for k in np.linspace(0, len(dense_arr) - 1, ghosts + 2)[1:-1].astype(int):
            draw_arm(ax, arm, dense_arr[k], color=GHOST_COLOR, alpha=0.35, capsules=False,
                     zorder=2)


def scene_view(arm: Arm, targets: Sequence[Target] = (), obstacles: Sequence[Obstacle] = (),
               margin: float | None = None) -> tuple[float, float, float, float]:
    """A square around the base out to the arm's reach, grown to show every target and every
    circle and segment whole (with its margin, and where its velocity arrow ends), but never
    past a few reaches: an obstacle far away is not worth shrinking the arm to a dot."""
    bx, by = arm.base
    reach = arm.reach
    r = reach
    for t in targets:
        if t.position is not None:
            r = max(r, abs(t.position[0] - bx), abs(t.position[1] - by))
    pad = margin or 0.0
    for ob in obstacles:
        if isinstance(ob, Circle):
            points, size = [ob.center], ob.radius + pad
        elif isinstance(ob, Segment):
            points, size = [ob.start, ob.end], ob.radius + pad
        else:
            continue
        tip = _anchor(ob)
        points = [*points, (tip[0] + ob.velocity[0], tip[1] + ob.velocity[1])]
        for x, y in points:
            r = max(r, min(abs(x - bx) + size, 3 * reach), min(abs(y - by) + size, 3 * reach))
    r *= 1.15
    return (bx - r, bx + r, by - r, by + r)


def draw_scene(ax: Any, arm: Arm, q: np.ndarray, obstacles: Sequence[Obstacle] = (),
               targets: Sequence[Target] = (), path: np.ndarray | None = None, *,
               start: np.ndarray | None = None, margin: float | None = None,
               title: str | None = None, reached: Sequence[bool] | None = None) -> None:
    """Everything in one Axes: obstacles (and their margin), the path, the arm at `q` (and,
    faint, at `start`), the targets (`reached`: one flag each, see `draw_targets`)."""
    view = scene_view(arm, targets, obstacles, margin)
    draw_obstacles(ax, obstacles, view, margin)
    start = np.asarray(q if start is None else start, dtype=float)
    if path is not None and len(path) > 1:
        links = sorted({t.link for t in targets if t.position is not None}) or [arm.n - 1]
        draw_path(ax, arm, path, links)
    if start is not q and not np.allclose(start, q):
        draw_arm(ax, arm, start, color=GHOST_COLOR, alpha=0.6, zorder=2)
    draw_arm(ax, arm, q)
    draw_targets(ax, arm, start, targets, reached)
    ax.set_xlim(view[0], view[1])
    ax.set_ylim(view[2], view[3])
    ax.set_aspect("equal")
    ax.grid(True, lw=0.3, alpha=0.5)
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    if title:
        ax.set_title(title, fontsize=9)


def render_problems(problems: Sequence[Problem], out: str | Path, *, show_path: bool = False,
                    columns: int = 3) -> list[Result]:
    """Solve each problem and draw it (start faint, result bold) into one image file."""
    from armctl.kinematics.solve import solve

    plt = require_matplotlib()
    results = [solve(p, path=True) for p in problems]
    cols = min(columns, len(problems))
    rows = math.ceil(len(problems) / cols)
    fig, axes = plt.subplots(rows, cols, figsize=(4.2 * cols, 4.6 * rows), squeeze=False)
    for ax in axes.flat[len(problems):]:
        ax.set_visible(False)
    for ax, p, r in zip(axes.flat, problems, results, strict=False):
        reached = targets_reached(p, r)
        margin = p.solver.margin if p.obstacles and p.solver.margin else None
        draw_scene(ax, p.arm, r.q, p.obstacles, p.targets, r.path if show_path else None,
                   start=np.asarray(p.start, dtype=float), margin=margin,
                   title=scene_title(p, r), reached=reached)
        moved = not np.allclose(np.asarray(p.start, dtype=float), r.q)
        ax.legend(handles=legend_handles(obstacles=p.obstacles, margin=margin,
                                         targets=p.targets, reached=reached, start=moved,
                                         path=show_path and r.path is not None
                                         and len(r.path) > 1),
                  loc="upper center", bbox_to_anchor=(0.5, -0.13), ncol=3, fontsize=7,
                  frameon=False)
    fig.tight_layout()
    save_figure(fig, out, dpi=110, bbox_inches="tight")
    return results


def scene_title(problem: Problem, result: Result) -> str:
    """Two short lines (a long one is clipped on a single panel): the name, then the outcome;
    the clearance only where there are obstacles to keep clear of."""
    outcome = f"{result.status}, error {result.error * 1e3:.2f} mm"
    if result.min_clearance is not None:
        outcome += f", clearance {result.min_clearance * 1e3:.1f} mm"
    return f"{problem.name}\n{outcome}"


def targets_reached(problem: Problem, result: Result) -> list[bool]:
    """Per target, whether the result's pose meets it within the solver's tolerance."""
    pose = forward(problem.arm, np.asarray(result.q, dtype=float))
    start = forward(problem.arm, np.asarray(problem.start, dtype=float))
    tol = problem.solver.tolerance * (1 + 1e-9)
    flags = []
    for t in problem.targets:
        goal = start.tips[t.link] if t.position is None else np.asarray(t.position)
        ok = float(np.hypot(*(pose.tips[t.link] - goal))) <= tol
        if t.orientation is not None:
            diff = math.remainder(float(pose.angles[t.link]) - t.orientation, 2 * math.pi)
            ok = ok and abs(diff) <= tol
        flags.append(ok)
    return flags
