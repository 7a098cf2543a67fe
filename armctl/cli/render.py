"""`armctl render FILE --out x.png [--path]`: draw a problem file's problems, solved, or plot a
cycle log over time (docs/reference.md describes both formats)."""

from __future__ import annotations

import argparse
import sys

from armctl.cli.solve import add_scene_options
from armctl.errors import InputError
from armctl.problem import load_problems


def register(sub: argparse._SubParsersAction) -> None:
    parser = sub.add_parser(
        "render",
        help="draw a problem file (solved) or plot a cycle log (--log) to an image",
        description="Two kinds of FILE. A problem file or A2 scene: each problem is solved and "
                    "drawn (link capsules, obstacles with their margin dashed, targets, the start "
                    "pose faint and the result bold, a legend; --path adds the path). A cycle log "
                    "written by --log or control.log (.jsonl or .csv): joint angles, speeds and "
                    "accelerations against their limits, the tip error and the clearance against "
                    "the margin, over time, with the loop's events marked. Needs matplotlib "
                    "(pip install 'armctl[plot]').",
    )
    parser.add_argument("file", metavar="FILE",
                        help="problem file (YAML/JSON), A2 scene JSON, or cycle log (.jsonl/.csv)")
    parser.add_argument("--out", required=True, metavar="IMAGE",
                        help="the image to write (.png, .svg, .pdf)")
    parser.add_argument("--path", action="store_true",
                        help="also draw the path: the tip's trace and faint poses along it")
    parser.add_argument("--config", metavar="FILE",
                        help="for a log: the run's arm config, whose control.max_speed, "
                        "max_accel and margin are drawn where the log does not record them")
    add_scene_options(parser)
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from armctl.render import check_image_path, render_problems, require_matplotlib

    require_matplotlib()  # fail before solving anything
    check_image_path(args.out)
    from armctl.control.plot_log import is_cycle_log, plot_log

    if is_cycle_log(args.file):  # a controller's cycle log (--log): plot it over time
        limits = None
        if args.config:
            from armctl.config import load_config

            control = load_config(args.config, require_calibration=False).control
            limits = {"max_speed": control.max_speed, "max_accel": control.max_accel,
                      "margin": control.margin}
        print(plot_log(args.file, args.out, limits))
        return 0
    if args.config:
        raise InputError(f"--config applies to cycle logs; {args.file} is a problem file, "
                         "which carries its own arm")
    to = None if args.to is None else (args.to[0], args.to[1])
    problems = load_problems(args.file, drag=args.drag, to=to, scale=args.scale,
                             on_note=lambda note: print(note, file=sys.stderr))
    results = render_problems(problems, args.out, show_path=args.path)
    statuses = ", ".join(f"{p.name}: {r.status}" for p, r in zip(problems, results, strict=True))
    print(f"wrote {args.out} ({statuses})")
    return 0
