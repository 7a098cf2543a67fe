"""`armctl scan` and `armctl calibrate`: find the servos on a bus, calibrate an arm.

Both take ``--config`` (default: the packaged arm) and ``--port`` (a device path or ``sim``; on
``sim`` the servos of the config are simulated). ``calibrate`` prompts on stdin, so a script can
pipe the answers in.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

from armctl.config import ArmConfig, default_config, load_config
from armctl.errors import InputError

MAX_ID = 252  # 253 is reserved, 254 broadcast (e-manual, Protocol 2.0 "Packet ID")


def _config(args: argparse.Namespace) -> ArmConfig:
    config = load_config(args.config, require_calibration=False) if args.config \
        else default_config()
    return config.with_port(args.port)


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("scan", help="list the servos on a bus (ID, model, firmware)")
    p.add_argument("--config", metavar="FILE",
                   help="arm config (default: the packaged arm; on --port sim its servos answer)")
    p.add_argument("--port", metavar="PORT", help="serial device, or 'sim' (default: the config's)")
    p.add_argument("--baud", metavar="B", type=int, nargs="+", action="extend",
                   help="baud rate(s) to scan at, e.g. --baud 57600 1000000 (default: the "
                        "config's)")
    p.add_argument("--reboot", metavar="ID", type=int, action="append",
                   help="reboot this servo first (clears a hardware error); repeatable")
    p.set_defaults(func=cmd_scan)

    p = sub.add_parser("calibrate", help="record zero pose, safe range and direction per joint")
    p.add_argument("--config", metavar="FILE", help="arm config (default: the packaged arm)")
    p.add_argument("--port", metavar="PORT", help="serial device, or 'sim' (default: the config's)")
    p.add_argument("--out", metavar="FILE",
                   help="where to write it (default: the config's calibration path, else "
                        "calib/<arm>.yaml)")
    p.set_defaults(func=cmd_calibrate)


def _sim_servos(config: ArmConfig) -> list[tuple[int, str]]:
    return [(s.id, s.model.name) for s in config.servos]


def _writable(out: Path) -> None:
    """The calibration file can be written where ``out`` says (its directory made if need be),
    or a one-line InputError."""
    if out.is_dir():
        raise InputError(f"--out {out}: is a directory; name the calibration file, e.g. "
                         f"{out / 'arm.yaml'}")
    if any(p.exists() and not p.is_dir() for p in out.parents):
        raise InputError(f"--out {out}: a part of its directory is a file, not a directory")
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise InputError(f"--out {out}: cannot make its directory {out.parent} "
                         f"({exc.strerror})") from None
    if not os.access(out.parent, os.W_OK):
        raise InputError(f"--out {out}: the directory {out.parent} is not writable")


def cmd_scan(args: argparse.Namespace) -> int:
    from armctl.hal.port import open_locked
    from armctl.hal.protocol1 import make_bus

    config = _config(args)
    for sid in args.reboot or ():
        if not 0 <= sid <= MAX_ID:
            raise InputError(f"--reboot {sid}: a servo ID is 0..{MAX_ID}")
    bus_cfg = config.bus
    bauds = args.baud or [bus_cfg.baudrate]
    port = open_locked(bus_cfg.port, bus_cfg.baudrate, latency_timer_ms=bus_cfg.latency_timer_ms,
                       timeout_ms=bus_cfg.timeout_ms, servos=_sim_servos(config),
                       protocol=bus_cfg.protocol)
    try:
        bus = make_bus(bus_cfg.protocol, port, retries=bus_cfg.retries)
        where = f"simulated servos of {config.name}" if bus_cfg.is_sim else bus_cfg.port
        rows = []
        for baud in bauds:
            if not port.setBaudRate(baud):
                raise InputError(f"--baud {baud}: not a baud rate this port supports")
            for sid in args.reboot or ():
                bus.reboot(sid)
                print(f"rebooted servo ID {sid} at {baud} baud")
            rows += [(baud, found) for found in bus.scan(expected=config.ids)]
        print(f"scanned {where} at {', '.join(str(b) for b in bauds)} baud: "
              f"{len(rows)} servo{'s' if len(rows) != 1 else ''}")
        if rows:
            print(f"{'baud':>8}  {'ID':>3}  {'model':<14} {'number':>6}  {'firmware':>8}")
            for baud, found in rows:
                print(f"{baud:>8}  {found.id:>3}  {found.model_name:<14} {found.model_number:>6}  "
                      f"{found.firmware if found.firmware is not None else '-':>8}")
        if not rows:
            print(f"armctl scan: no servo answered on {where}; check power and cabling, and try "
                  "other bauds (--baud 57600 --baud 1000000 ...)", file=sys.stderr)
            return 1
        missing = sorted(set(config.ids) - {found.id for _, found in rows})
        if missing:
            print(f"armctl scan: {config.where} expects servo ID {', '.join(map(str, missing))}, "
                  "which did not answer; check its cable, power, ID and baud rate",
                  file=sys.stderr)
            return 1
        return 0
    finally:
        port.closePort()


def _ask(prompt: str) -> str:
    print(prompt, end="", flush=True)
    line = sys.stdin.readline()
    if not line:
        raise EOFError
    if not sys.stdin.isatty():
        print()  # a piped answer is not echoed; keep the transcript one prompt a line
    return line.rstrip("\n")


def cmd_calibrate(args: argparse.Namespace) -> int:
    from armctl.control.safety import ending
    from armctl.hal.arm import connect, nominal_for
    from armctl.hal.calibrate import calibrate
    from armctl.hal.calibration import calibration_to_dict, save_calibration

    config = _config(args)
    if args.out:
        out = Path(args.out)
    elif config.calibration is not None:
        out = config.calibration
    else:
        out = Path("calib") / f"{config.name}.yaml"
    _writable(out)  # before the user walks the arm through its range, not after
    arm = connect(config, calibration=nominal_for(config), quiet=True)  # takes the port's lock
    try:
        # The one shutdown path, as for every command that enables torque: SIGINT, SIGTERM,
        # SIGHUP or an error leave every servo torque-off, without a traceback.
        with ending(arm, "torque_off"):
            live = (lambda text: print(f"\r{text}   ", end="", flush=True)) \
                if sys.stdout.isatty() else None
            result = calibrate(arm, _ask, print, show=live)
    finally:
        arm.close(on_exit="torque_off")
    try:
        path = save_calibration(result, out)
    except OSError as exc:
        raise InputError(f"calibration {out}: cannot write it ({exc.strerror}); the "
                         "calibration is lost, run it again with --out elsewhere") from None
    print(f"wrote {path}")
    for joint in calibration_to_dict(result)["joints"]:
        print(f"  {joint['link']:<8} ID {joint['id']:>3}  zero {joint['zero_tick']:>5}  "
              f"direction {joint['direction']:+d}  range {joint['min_tick']}..{joint['max_tick']}"
              f" ticks ({joint['min_rad']:+.3f}..{joint['max_rad']:+.3f} rad)")
    return 0
