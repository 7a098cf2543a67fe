"""`armctl ui`: serve a page that shows, drives and teaches the arm from a browser."""

from __future__ import annotations

import argparse
import sys

from armctl.cli.control import add_arm_options, arm_config
from armctl.errors import InputError


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "ui", help="drive and teach the arm from a browser (a local web page)",
        description="Serve a page that shows the arm live and drives it with the mouse and "
        "teleop's keys (Stop, Hold, Home, torque), and teaches IK as the COMP 477 A2 framework "
        "does (locks, methods, obstacles, A2 scenes and problem files). Prints the address to "
        "open; Stop in the page or Ctrl-C ends it, the arm in control.on_exit state.",
        epilog="examples:\n  armctl ui\n  armctl ui --config config/xl430_3link.yaml --port "
        "/dev/ttyUSB0\n  armctl ui --host 192.168.1.20 --http-port 8477   # prints a token",
        formatter_class=argparse.RawDescriptionHelpFormatter)
    add_arm_options(p, realtime=False)  # always at wall-clock speed: a person watches it
    p.add_argument("--host", default="127.0.0.1",
                   help="address to serve on (default 127.0.0.1; any other needs the printed "
                   "token)")
    p.add_argument("--http-port", type=int, default=8477, metavar="N",
                   help="TCP port of the page (default 8477; 0 picks a free one)")
    p.set_defaults(func=cmd_ui)


def cmd_ui(args: argparse.Namespace) -> int:
    from armctl.ui.server import run_ui

    if not 0 <= args.http_port <= 65535:
        raise InputError(f"--http-port must be 0..65535, got {args.http_port}")
    config = arm_config(args)

    def ready(server, hub, _live, _scene) -> None:
        print(f"armctl ui: open {server.url} (Ctrl-C or the page's Stop ends it)", flush=True)
        if hub.token:
            print("armctl ui: this address is not 127.0.0.1, so the page needs the token in that "
                  "link", file=sys.stderr, flush=True)

    reason = run_ui(config, args.port, host=args.host, http_port=args.http_port,
                    log_path=args.log, on_ready=ready)
    print(f"armctl ui: stopped ({reason}); the arm is in its on_exit state "
          f"({config.control.on_exit})")
    return 0
