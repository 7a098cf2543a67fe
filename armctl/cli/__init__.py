"""`armctl` command line: argparse subcommands, errors turned into one line and an exit code.

Each command group lives in its own module here and exposes ``register(subparsers)``, which adds
its subparsers and sets ``func`` (a callable taking the parsed args, returning an exit code).
Expected errors (`ArmctlError`) print one line and exit 2 (bad input) or 1 (runtime failure).
"""

from __future__ import annotations

import argparse
import importlib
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


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except ArmctlError as exc:
        print(f"armctl {args.command}: {exc}", file=sys.stderr)
        return exc.exit_code
    except KeyboardInterrupt:
        print(f"armctl {args.command}: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        return 0

