"""`armctl` command line: argparse subcommands, errors turned into one line and an exit code.

Each command group lives in its own module here and exposes ``register(subparsers)``, which adds
its subparsers and sets ``func`` (a callable taking the parsed args, returning an exit code).
Expected errors (`ArmctlError`) print one line and exit 2 (bad input) or 1 (runtime failure).
"""

from __future__ import annotations

import argparse
import importlib
import logging
import sys
from collections.abc import Sequence
from typing import NoReturn

from armctl.errors import ArmctlError

# Command-group modules under armctl.cli, in help order.
_GROUPS: tuple[str, ...] = ("bench", "solve", "control", "hardware", "sim", "render", "ui")


class _Parser(argparse.ArgumentParser):
    """argparse with the CLI's error shape: one line naming the command, exit 2 (argparse's
    default prints the whole usage block first, several lines for one bad flag)."""

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog}: {message} (see {self.prog} --help)\n")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="armctl",
        description="Drive a planar Dynamixel arm: IK, obstacle avoidance, teleop, simulation.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    for name in _GROUPS:
        importlib.import_module(f"armctl.cli.{name}").register(sub)
    return parser


class _OneLine(logging.Handler):
    """The library's warnings (`logging`) as ``armctl: message`` lines on the stderr of the
    moment (a test's captured one included)."""

    def emit(self, record: logging.LogRecord) -> None:
        try:
            print(f"armctl: {record.getMessage()}", file=sys.stderr, flush=True)
        except OSError:  # a terminal that hung up (SIGHUP): nobody to tell
            pass


def _log_to_stderr() -> None:
    root = logging.getLogger("armctl")
    if not any(isinstance(h, _OneLine) for h in root.handlers):
        root.addHandler(_OneLine(logging.WARNING))
        root.propagate = False


def main(argv: Sequence[str] | None = None) -> int:
    _log_to_stderr()
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except ArmctlError as exc:
        _say(f"armctl {args.command}: {exc}")
        return exc.exit_code
    except KeyboardInterrupt:
        _say(f"armctl {args.command}: interrupted")
        return 130
    except BrokenPipeError:
        return 0



def _say(line: str) -> None:
    """The one line of an error; a terminal gone with SIGHUP must not turn it into a traceback."""
    try:
        print(line, file=sys.stderr, flush=True)
    except OSError:
        pass
