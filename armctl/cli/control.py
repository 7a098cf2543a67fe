"""`armctl move X Y`, `armctl home`, `armctl teleop`, `armctl demo`: commands that drive the arm.

Each takes ``--config`` (default: the arm shipped in the package, on simulated servos) and
``--port`` (a device path, or ``sim``). All of them run through `armctl.control.session`, so the
safety policy (port lock, SIGTERM, exit state) is the same everywhere.
"""

from __future__ import annotations

import argparse
import math
import sys

import numpy as np

from armctl.config import SIM_PORT, ArmConfig, calibration_note, default_config, load_config
from armctl.errors import InputError


def add_arm_options(parser: argparse.ArgumentParser, *, log: bool = True,
                    realtime: bool = True) -> None:
    parser.add_argument("--config", metavar="FILE",
                        help="arm config (default: the packaged 3-link arm on simulated servos)")
    parser.add_argument("--port", metavar="PORT",
                        help="serial device such as /dev/ttyUSB0, or 'sim' (default: the config's)")
    if log:
        parser.add_argument("--log", metavar="FILE",
                            help="append every cycle as JSON lines, or CSV for a .csv path "
                            "(default: control.log)")
    if realtime:
        parser.add_argument("--realtime", action="store_true",
                            help="on the simulated arm, run at wall-clock speed (default: as "
                            "fast as it computes)")


def arm_config(args: argparse.Namespace) -> ArmConfig:
    """The config of ``--config`` on ``--port``: its calibration is required only on hardware,
    and a missing one on the simulated bus gets a note instead."""
    if not args.config:
        config = default_config().with_port(args.port)
        if not config.bus.is_sim:
            raise InputError(f"--port {args.port}: the packaged arm is a simulated example; for "
                             "real servos describe your arm in a config (copy "
                             "config/xl430_3link.yaml), calibrate it and pass --config")
        return config
    sim = args.port == SIM_PORT
    config = load_config(args.config, require_calibration=False if sim else None)
    note = calibration_note(config.with_port(args.port))
    if note:
        print(f"armctl {args.command}: {note}", file=sys.stderr)
    return config


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("move", help="move the tip to X Y (metres) and wait until settled")
    p.add_argument("x", type=float, help="target x (m)")
    p.add_argument("y", type=float, help="target y (m)")
    p.add_argument("--orientation", type=float, metavar="DEG",
                   help="also turn the last link to this absolute angle (degrees)")
    p.add_argument("--timeout", type=float, default=30.0, metavar="S",
                   help="give up after this many seconds (default 30)")
    add_arm_options(p)
    p.set_defaults(func=cmd_move)

    p = sub.add_parser("home", help="move to the configured home pose (control.home)")
    p.add_argument("--timeout", type=float, default=30.0, metavar="S",
                   help="give up after this many seconds (default 30)")
    add_arm_options(p)
    p.set_defaults(func=cmd_home)

    p = sub.add_parser("teleop", help="drive the tip from the keyboard (curses; works over SSH)")
    add_arm_options(p, realtime=False)  # always at wall-clock speed
    p.set_defaults(func=cmd_teleop)

    p = sub.add_parser("demo", help="a scripted tour around the obstacles on the simulated arm")
    add_arm_options(p)
    p.add_argument("--out", default="demo.png", metavar="PNG",
                   help="picture of the path (default demo.png; 'none' to skip)")
    p.set_defaults(func=cmd_demo)


# A target farther than this many reaches from the base is not a position for this arm but a
# typo or millimetres typed for metres: refused before anything moves (a merely unreachable one,
# within it, stretches the arm toward it and exits 1).
FAR_TARGET_REACHES = 10.0


def _finite(args: argparse.Namespace, *names: str) -> None:
    for name in names:
        value = getattr(args, name)
        if value is not None and not math.isfinite(value):
            raise InputError(f"{name} must be a finite number, got {value}")
    timeout = getattr(args, "timeout", 1.0)
    if not (math.isfinite(timeout) and timeout > 0):  # nan would mean "never give up"
        raise InputError(f"--timeout must be a finite number of seconds > 0, got {timeout}")


def _near_enough(config: ArmConfig, x: float, y: float) -> None:
    bx, by = config.arm.base
    far = math.hypot(x - bx, y - by)
    if far > FAR_TARGET_REACHES * config.arm.reach:
        raise InputError(f"target ({x:g}, {y:g}) is {far:.3g} m from the base, more than "
                         f"{FAR_TARGET_REACHES:g}x the arm's {config.arm.reach:.3f} m reach; X Y "
                         "are metres (0.15 for 150 mm)")


def _report(verb: str, result, target: str, stats, oriented: bool = False) -> int:
    tip = result.tip
    clear = (f", clearance {result.min_clearance * 1000:.1f} mm"
             if math.isfinite(result.min_clearance) else "")
    turn = (f", orientation error {result.orientation_error * 1000:.2f} mrad"
            if oriented else "")
    print(f"{verb} {target}: tip ({tip[0]:.4f}, {tip[1]:.4f}) m, error "
          f"{result.error * 1000:.2f} mm{turn}{clear}, {result.cycles} cycles, "
          f"{result.elapsed_s:.2f} s")
    bound = f", {stats.bus_bound} bus-bound" if stats.bus_bound else ""
    stalled = f", {stats.stalled} stalled" if stats.stalled else ""
    print(f"loop: {stats.rate_hz:.1f} Hz achieved, worst cycle {stats.worst_cycle_s * 1000:.2f} ms "
          f"(host), {stats.overruns} overruns{bound}{stalled}")
    if stats.cycles and stats.overruns > 0.05 * stats.cycles:
        print(f"armctl {verb}: the host made {stats.overruns} of {stats.cycles} cycles late; "
              "lower control.rate_hz, or give the loop a processor (control.realtime_priority)",
              file=sys.stderr)
    if stats.cycles and stats.stalled > 0.05 * stats.cycles:
        print(f"armctl {verb}: the loop was kept off the processor in {stats.stalled} of "
              f"{stats.cycles} cycles (another program, or a virtual machine's host, had it); "
              "give the loop a processor of its own (control.realtime_priority, a quieter "
              "machine, not a busy virtual machine)", file=sys.stderr)
    if stats.cycles and stats.bus_bound > 0.05 * stats.cycles:
        print(f"armctl {verb}: the bus set the rate in {stats.bus_bound} of {stats.cycles} "
              "cycles (their statuses came in too late for control.rate_hz); lower "
              "control.rate_hz, raise the baud rate, or set the USB adapter's latency timer to "
              "1 ms (and bus.latency_timer_ms to match)", file=sys.stderr)
    if result.reached:
        return 0
    print(f"armctl {verb}: not reached: {result.reason}", file=sys.stderr)
    return 1


def cmd_move(args: argparse.Namespace) -> int:
    from armctl.control.session import session
    from armctl.kinematics.targets import Target

    _finite(args, "x", "y", "orientation")
    config = arm_config(args)
    _near_enough(config, args.x, args.y)
    # Wrapped in degrees first (math.remainder is exact): radians(1e20) wrapped later in float
    # is no angle at all, and the arm chased an orientation error of a thousand "mm".
    orient = (math.radians(math.remainder(args.orientation, 360.0))
              if args.orientation is not None else None)
    with session(config, args.port, log_path=args.log, realtime=args.realtime) as ctl:
        target = Target(config.arm.n - 1, (args.x, args.y), orient)
        result = ctl.move_to([target], config.control.tolerance, timeout_s=args.timeout)
        stats = ctl.stats()
    return _report("move", result, f"({args.x:.4f}, {args.y:.4f})", stats,
                   oriented=orient is not None)


def cmd_home(args: argparse.Namespace) -> int:
    from armctl.control.session import session

    _finite(args)
    config = arm_config(args)
    home = np.asarray(config.home(), dtype=float)
    with session(config, args.port, log_path=args.log, realtime=args.realtime) as ctl:
        result = ctl.home(home, config.control.tolerance, timeout_s=args.timeout)
        stats = ctl.stats()
    degrees = ", ".join(f"{math.degrees(a):.1f}" for a in home)
    return _report("home", result, f"[{degrees}]°", stats)


def cmd_teleop(args: argparse.Namespace) -> int:
    from armctl.control.teleop_curses import run_curses

    if not (sys.stdin.isatty() and sys.stdout.isatty()):
        raise InputError("teleop needs an interactive terminal; run it in one (over SSH: ssh -t)")
    return run_curses(arm_config(args), args.port, log_path=args.log)


def cmd_demo(args: argparse.Namespace) -> int:
    from armctl.control.demo import run_demo
    from armctl.render import check_image_path

    out = None if args.out.lower() == "none" else args.out
    if out is not None:
        check_image_path(out)  # before the tour, not after it
    return run_demo(arm_config(args), args.port, out=out, log_path=args.log,
                    realtime=args.realtime)
