"""`armctl sim serve`: simulated servos on a pseudo-terminal, for any Dynamixel tool.

The first line printed is ``serving N servos on /dev/pts/K`` (flushed), so a script can read the
device path and connect; the server runs until SIGINT or SIGTERM and then exits 0.
"""

from __future__ import annotations

import argparse
import math
import signal
import sys
from types import FrameType

from armctl.errors import InputError


def register(sub: argparse._SubParsersAction) -> None:
    parser = sub.add_parser("sim", help="simulated Dynamixel servos (Protocol 2.0)")
    cmds = parser.add_subparsers(dest="sim_command", metavar="SIM_COMMAND")
    cmds.required = True
    serve = cmds.add_parser(
        "serve",
        help="serve simulated servos on a pseudo-terminal until interrupted",
        description="Serve simulated servos on /dev/pts/K; the first line printed names it.",
    )
    serve.add_argument("--config", help="arm config whose servos to simulate "
                       "(default: the packaged default arm)")
    serve.add_argument("--servos", metavar="ID:MODEL,...",
                       help="servos to simulate instead of a config's, "
                       "e.g. 1:XL430-W250,2:XL330-M288")
    serve.add_argument("--baud", type=int, metavar="BPS",
                       help="the servos' Baud Rate (default: the config's bus.baudrate, or "
                       "1000000 with --servos)")
    serve.add_argument("--drop", type=float, default=0.0, metavar="FRACTION",
                       help="fraction of status packets to drop (fault injection)")
    serve.add_argument("--corrupt", type=float, default=0.0, metavar="FRACTION",
                       help="fraction of status packets to corrupt")
    serve.add_argument("--latency-ms", type=float, default=0.0,
                       help="extra delay before every status packet")
    serve.add_argument("--seed", type=int, default=0, help="seed for dropped/corrupted packets")
    serve.set_defaults(func=_serve)


def parse_servos(text: str) -> list[tuple[int, str]]:
    """``"1:XL430-W250,2:XL430-W250"`` -> ``[(1, "XL430-W250"), (2, "XL430-W250")]``."""
    from armctl.servo_models import model_by_name

    out: list[tuple[int, str]] = []
    for part in (p.strip() for p in text.split(",")):
        if not part:
            continue
        sid, sep, model = part.partition(":")
        if not sep or not sid.strip().isdigit():
            raise InputError(f"--servos: expected ID:MODEL like 1:XL430-W250, got {part!r}")
        number = int(sid)
        if not 0 <= number <= 252:
            raise InputError(f"--servos: servo ID {number} is outside 0..252")
        if number in {i for i, _ in out}:
            raise InputError(f"--servos: servo ID {number} appears twice")
        out.append((number, model_by_name(model.strip()).name))
    if not out:
        raise InputError("--servos: name at least one servo, e.g. 1:XL430-W250")
    return out


def _servos_from_config(path: str | None) -> tuple[list[tuple[int, str]], int]:
    from armctl import config as config_module

    if path is None:
        cfg = config_module.default_config()
    else:
        cfg = config_module.load_config(path, require_calibration=False)
    return [(s.id, s.model.name) for s in cfg.servos], cfg.bus.baudrate


def _serve(args: argparse.Namespace) -> int:
    from armctl.sim.chain import SimChain
    from armctl.sim.clock import WallClock
    from armctl.sim.faults import Faults
    from armctl.sim.pty_server import PtyServer

    if args.servos:
        servos, baudrate = parse_servos(args.servos), 1_000_000
    else:
        servos, baudrate = _servos_from_config(args.config)
    if args.baud is not None:
        baudrate = args.baud
    for flag, value in (("--drop", args.drop), ("--corrupt", args.corrupt)):
        if not 0.0 <= value <= 1.0:
            raise InputError(f"{flag} is a fraction of status packets, 0..1; got {value}")
    if not 0.0 <= args.latency_ms < math.inf:
        raise InputError(f"--latency-ms must be a finite number >= 0, got {args.latency_ms}")
    try:
        faults = Faults(drop_status=args.drop, corrupt_status=args.corrupt,
                        latency_s=args.latency_ms / 1000.0, seed=args.seed)
    except ValueError as exc:
        raise InputError(str(exc)) from None
    try:
        chain = SimChain.from_servos(servos, clock=WallClock(), baudrate=baudrate, faults=faults)
    except ValueError as exc:
        raise InputError(str(exc)) from None
    server = PtyServer(chain)

    def _stop(signum: int, frame: FrameType | None) -> None:
        server.stop()

    signal.signal(signal.SIGINT, _stop)
    signal.signal(signal.SIGTERM, _stop)
    names = ", ".join(f"{sid}:{model}" for sid, model in servos)
    print(f"serving {len(servos)} servos on {server.path}", flush=True)
    print(f"  {names}; Ctrl-C to stop", file=sys.stderr, flush=True)
    server.serve_forever()
    return 0
