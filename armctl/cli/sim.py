"""`armctl sim serve`: simulated servos on a pseudo-terminal, for any Dynamixel tool.

The first line printed is ``serving N servos on /dev/pts/K`` (flushed), so a script can read the
device path and connect; the server runs until SIGINT or SIGTERM and then exits 0.

``--protocol 1.0`` (or Protocol 1.0 models such as AX-12A) serves Protocol 1.0. ``--factory-fresh``
serves the servos as they come out of the box (all ID 1 at their factory baud rate), and with
``--commands`` the lines ``connect N``, ``disconnect N``, ``only N[,M...]`` and ``all`` on stdin
plug the servos (places 1.. in the order given) in and out while it serves, as a person does
during a motor setup. ``--hand`` moves limp joints for a calibration; ``--pace`` makes the bytes
take as long as on a real wire.
"""

from __future__ import annotations

import argparse
import math
import signal
import sys
import threading
from types import FrameType

from armctl.errors import InputError


def register(sub: argparse._SubParsersAction) -> None:
    parser = sub.add_parser("sim", help="simulated Dynamixel servos (Protocol 1.0 and 2.0)")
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
                       "e.g. 1:XL430-W250,2:XL330-M288 or 1:AX-12A,2:AX-12A")
    serve.add_argument("--protocol", type=float, choices=(1.0, 2.0),
                       help="protocol of the bus (default: the models'; 1.0 picks the "
                       "Protocol 1.0 table of MX-28/64/106)")
    serve.add_argument("--baud", type=int, metavar="BPS",
                       help="the servos' Baud Rate (default: the config's bus.baudrate, or "
                       "1000000 with --servos)")
    serve.add_argument("--factory-fresh", action="store_true",
                       help="servos straight from the box: every one ID 1 at its factory baud "
                       "rate (57600; AX: 1000000)")
    serve.add_argument("--connected", metavar="N,...",
                       help="places (1.. in --servos/config order) plugged in at the start "
                       "(default: all)")
    serve.add_argument("--commands", action="store_true",
                       help="read 'connect N', 'disconnect N', 'only N,...' and 'all' lines "
                       "from stdin to plug servos in and out")
    serve.add_argument("--hand", type=float, nargs="?", const=60.0, metavar="DEG",
                       help="a scripted hand swings every limp joint DEG either side "
                       "(default 60) after it has been limp for --hand-delay seconds")
    serve.add_argument("--hand-period", type=float, default=4.0, metavar="S",
                       help="seconds per swing of --hand (default 4)")
    serve.add_argument("--hand-delay", type=float, default=1.0, metavar="S",
                       help="seconds a joint is limp before --hand moves it (default 1)")
    serve.add_argument("--pace", action="store_true",
                       help="deliver status bytes no faster than the baud rate and Return "
                       "Delay Time allow on a real wire")
    serve.add_argument("--return-delay-us", type=int, metavar="US",
                       help="set every servo's Return Delay Time (2 us units; 0..508 us) "
                       "(default: the factory 500 us)")
    serve.add_argument("--temperature", metavar="ID:CELSIUS,...",
                       help="start these servos this hot (they cool toward 25 C over minutes)")
    serve.add_argument("--voltage", type=float, metavar="VOLTS",
                       help="the supply voltage every servo measures (default: 12 V; 5 V for "
                       "XL330)")
    serve.add_argument("--drop", type=float, default=0.0, metavar="FRACTION",
                       help="fraction of status packets to drop (fault injection)")
    serve.add_argument("--corrupt", type=float, default=0.0, metavar="FRACTION",
                       help="fraction of status packets to corrupt")
    serve.add_argument("--latency-ms", type=float, default=0.0,
                       help="extra delay before every status packet")
    serve.add_argument("--seed", type=int, default=0, help="seed for dropped/corrupted packets")
    serve.set_defaults(func=_serve)


def parse_servos(text: str, protocol: float | None = None,
                 shared_ids: bool = False) -> list[tuple[int, str]]:
    """``"1:XL430-W250,2:XL430-W250"`` -> ``[(1, "XL430-W250"), (2, "XL430-W250")]``.

    ``protocol`` resolves names the SDK also uses for Protocol 2.0 ("MX-28" with 1.0 is
    "MX-28-P1"); ``shared_ids`` allows an ID twice (factory-fresh servos are all ID 1 anyway).
    """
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
        if number in {i for i, _ in out} and not shared_ids:
            raise InputError(f"--servos: servo ID {number} appears twice")
        out.append((number, model_by_name(model.strip(), protocol).name))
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


def _places(text: str, count: int, flag: str) -> list[int]:
    """``"1,3"`` -> ``[0, 2]`` (places are 1-based for people, 0-based for SimChain)."""
    out = []
    for part in (p.strip() for p in text.split(",") if p.strip()):
        if not part.isdigit() or not 1 <= int(part) <= count:
            raise InputError(f"{flag}: expected places 1..{count} separated by commas, "
                             f"got {part!r}")
        out.append(int(part) - 1)
    return out


def _temperatures(text: str) -> list[tuple[int, float]]:
    """``"2:80,3:75"`` -> ``[(2, 80.0), (3, 75.0)]``."""
    out = []
    for part in (p.strip() for p in text.split(",") if p.strip()):
        sid, sep, value = part.partition(":")
        try:
            out.append((int(sid), float(value)))
        except ValueError:
            raise InputError(f"--temperature: expected ID:CELSIUS like 2:80, got {part!r}") \
                from None
        if not sep or not -40.0 <= out[-1][1] <= 200.0:
            raise InputError(f"--temperature: expected ID:CELSIUS like 2:80, got {part!r}")
    return out


def run_command(chain, line: str) -> str:
    """Apply one --commands line to ``chain``; returns what happened (raises InputError)."""
    words = line.split()
    count = len(chain.servos)
    if not words:
        return ""
    verb, rest = words[0].lower(), " ".join(words[1:])
    if verb == "all" and not rest:
        chain.connect_only(*range(count))
    elif verb in ("connect", "disconnect", "only") and rest:
        places = _places(rest, count, verb)
        if verb == "only":
            chain.connect_only(*places)
        for place in places if verb != "only" else ():
            (chain.connect if verb == "connect" else chain.disconnect)(place)
    else:
        raise InputError(f"unknown command {line.strip()!r}; use 'connect N', "
                         "'disconnect N', 'only N,...' or 'all'")
    plugged = [str(k + 1) for k, s in enumerate(chain.servos) if s.connected]
    return f"plugged in: {', '.join(plugged) or 'none'}"


def _read_commands(server, chain) -> None:
    for line in sys.stdin:
        try:
            with server.lock:
                said = run_command(chain, line)
        except InputError as exc:
            said = f"armctl sim: {exc}"
        if said:
            print(said, file=sys.stderr, flush=True)


def _serve(args: argparse.Namespace) -> int:
    from armctl.sim.chain import SimChain
    from armctl.sim.clock import WallClock
    from armctl.sim.faults import Faults
    from armctl.sim.hand import Hand
    from armctl.sim.pty_server import PtyServer

    if args.servos:
        servos = parse_servos(args.servos, args.protocol, shared_ids=args.factory_fresh)
        baudrate = 1_000_000
    else:
        servos, baudrate = _servos_from_config(args.config)
        if args.protocol is not None:  # the config's names, read for that protocol
            servos = parse_servos(",".join(f"{i}:{m}" for i, m in servos), args.protocol,
                                  shared_ids=True)
    if args.baud is not None:
        if args.factory_fresh:
            raise InputError("--baud and --factory-fresh: factory-fresh servos run at their "
                             "factory baud rate; leave out --baud")
        baudrate = args.baud
    for flag, value in (("--drop", args.drop), ("--corrupt", args.corrupt)):
        if not 0.0 <= value <= 1.0:
            raise InputError(f"{flag} is a fraction of status packets, 0..1; got {value}")
    if not 0.0 <= args.latency_ms < math.inf:
        raise InputError(f"--latency-ms must be a finite number >= 0, got {args.latency_ms}")
    if args.return_delay_us is not None and not 0 <= args.return_delay_us <= 508:
        raise InputError(f"--return-delay-us must be 0..508, got {args.return_delay_us}")
    try:
        faults = Faults(drop_status=args.drop, corrupt_status=args.corrupt,
                        latency_s=args.latency_ms / 1000.0, seed=args.seed)
        hand = None if args.hand is None else Hand(math.radians(args.hand), args.hand_period,
                                                    args.hand_delay)
        if args.factory_fresh:
            chain = SimChain.factory_fresh([m for _, m in servos], clock=WallClock(),
                                           faults=faults, protocol=args.protocol)
            chain.set_hand(hand)
        else:
            chain = SimChain.from_servos(servos, clock=WallClock(), baudrate=baudrate,
                                         faults=faults, protocol=args.protocol, hand=hand)
    except ValueError as exc:
        raise InputError(str(exc)) from None
    if args.connected is not None:
        chain.connect_only(*_places(args.connected, len(servos), "--connected"))
    if args.return_delay_us is not None:
        for servo in chain.servos:
            servo.set_value("Return Delay Time", args.return_delay_us // 2)
    if args.voltage is not None:
        if not 0.0 <= args.voltage <= 25.0:
            raise InputError(f"--voltage must be 0..25 V, got {args.voltage}")
        for servo in chain.servos:
            servo.set_supply_voltage(args.voltage)
    for sid, celsius in _temperatures(args.temperature or ""):
        hot = [s for s in chain.servos if s.id == sid]
        if not hot:
            raise InputError(f"--temperature: no servo with ID {sid}")
        for servo in hot:
            servo.set_temperature(celsius)
    server = PtyServer(chain, pace=args.pace)

    def _stop(signum: int, frame: FrameType | None) -> None:
        server.stop()

    signal.signal(signal.SIGINT, _stop)
    signal.signal(signal.SIGTERM, _stop)
    names = ", ".join(f"{s.id}:{s.model.name}" for s in chain.servos)
    print(f"serving {len(servos)} servos on {server.path}", flush=True)
    extras = [f"Protocol {chain.protocol:g}", f"{chain.baudrate} baud"]
    extras += ["factory-fresh"] * args.factory_fresh + ["paced"] * args.pace
    extras += ["a hand moves limp joints"] * (hand is not None)
    print(f"  {names} ({'; '.join(extras)}); Ctrl-C to stop", file=sys.stderr, flush=True)
    if args.commands:
        threading.Thread(target=_read_commands, args=(server, chain), daemon=True,
                         name="sim-commands").start()
    server.serve_forever()
    return 0
