"""`armctl solve FILE`: solve every problem in a problem file (or an A2 scene) and report.

Exit code: 0 when every problem is `reached`, 1 when any ends otherwise (unreachable, blocked,
stalled, infeasible: a geometric outcome, reported in full, not an error), 2 for bad input.
"""

from __future__ import annotations

import argparse
import json
import math
import sys

from armctl.kinematics.records import Result
from armctl.kinematics.solve import solve
from armctl.problem import DEFAULT_SCALE, load_problems


def register(sub: argparse._SubParsersAction) -> None:
    parser = sub.add_parser(
        "solve",
        help="solve IK problems from a YAML/JSON problem file or an A2 scene",
        description="Solve each problem in FILE. Exit 0 if all are reached, 1 if any is not "
                    "(unreachable, blocked, stalled, infeasible), 2 for bad input.",
    )
    parser.add_argument("file", metavar="FILE", help="problem file (YAML/JSON) or A2 scene JSON")
    parser.add_argument("--json", action="store_true",
                        help="print one JSON object per problem (one per line)")
    parser.add_argument("--path", action="store_true",
                        help="include the joint-space path (waypoints from start to q)")
    add_scene_options(parser)
    parser.set_defaults(func=run)


def add_scene_options(parser: argparse.ArgumentParser) -> None:
    """``--drag``, ``--to``, ``--scale``: how an A2 scene becomes a problem (solve, render)."""
    parser.add_argument("--drag", metavar="JOINT_ID", help="A2 scene: the joint to drag")
    parser.add_argument("--to", nargs=2, type=float, metavar=("X", "Y"),
                        help="A2 scene: where to drag it, in the scene's pixels")
    parser.add_argument("--scale", type=float, default=DEFAULT_SCALE,
                        help="A2 scene: metres per pixel (default %(default)g: 1 px = 1 mm)")


def run(args: argparse.Namespace) -> int:
    to = None if args.to is None else (args.to[0], args.to[1])
    problems = load_problems(args.file, drag=args.drag, to=to, scale=args.scale,
                             on_note=lambda note: print(note, file=sys.stderr))
    results = [solve(p, path=args.path) for p in problems]
    if args.json:
        for r in results:
            print(json.dumps(r.to_json()))
    else:
        print(format_table(results, show_path=args.path))
        for r in results:
            if r.detail:
                print(f"{r.name or 'problem'}: {r.status}: {r.detail}")
    return 0 if all(r.status == "reached" for r in results) else 1


def _mm(x: float | None) -> str:
    return "-" if x is None else f"{x * 1e3:.3f}"


def format_table(results: list[Result], show_path: bool = False) -> str:
    """One row per problem: lengths in mm, angles in degrees, for a human reading a terminal."""
    angles = any(r.orientation_error is not None for r in results)
    header = ("problem", "status", "error mm", *(("angle mrad",) if angles else ()), "iters",
              "clearance mm", "time ms", "q deg")
    rows = [header]
    for r in results:
        q = " ".join(f"{math.degrees(v):.1f}" for v in r.q)
        angle = ("-" if r.orientation_error is None else f"{r.orientation_error * 1e3:.3f}",)
        rows.append((r.name, r.status, _mm(r.error), *(angle if angles else ()),
                     str(r.iterations), _mm(r.min_clearance), f"{r.time_ms:.3f}", q))
    widths = [max(len(row[c]) for row in rows) for c in range(len(header) - 1)]
    lines = ["  ".join(cell.ljust(w) for cell, w in zip(row[:-1], widths, strict=True))
             + "  " + row[-1] for row in rows]
    if show_path:
        for r in results:
            if r.path is not None:
                lines.append(f"\npath of {r.name} ({len(r.path)} waypoints, degrees):")
                lines += ["  " + " ".join(f"{math.degrees(v):8.2f}" for v in w) for w in r.path]
    return "\n".join(lines)
