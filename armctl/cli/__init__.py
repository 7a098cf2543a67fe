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
_GROUPS: tuple[str, ...] = ("bench", "solve", "control", "hardware", "bringup", "sim", "render",
                            "ui")


class _Parser(argparse.ArgumentParser):
    """argparse with the CLI's error shape: one line naming the command, exit 2 (argparse's
    default prints the whole usage block first, several lines for one bad flag)."""

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog}: {message} (see {self.prog} --help)\n")

    def _parse_optional(self, arg_string: str):  # type: ignore[override]
        # argparse takes anything starting with '-' for a flag unless it looks like -1 or -.5:
        # `move -inf 0` and `move -1e-2 0.1` ended "the following arguments are required: y".
        if arg_string not in self._option_string_actions and _is_number(arg_string):
            return None
        return super()._parse_optional(arg_string)


def _is_number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


# What each command's --help says beyond its flags: a description (why and what it prints) and
# examples to copy. Keyed by the command as typed; the docs/ pages hold the full reference.
HELP: dict[str, tuple[str, str]] = {
    "solve": ("", "armctl solve config/problems/reach.yaml\n"
                  "armctl solve config/problems/avoid_around.yaml --json --path\n"
                  "armctl solve config/problems/a2-scene.json --drag 4 --to 560 320"),
    "render": ("", "armctl render config/problems/avoid_around.yaml --out avoid.png --path\n"
                   "armctl move 0.05 0.15 --log run.jsonl\n"
                   "armctl render run.jsonl --out run.png"),
    "move": ("Move the tip to X Y (metres, in the arm's base frame) through the fixed-rate "
             "controller, bending around the config's obstacles, and wait until it settles. "
             "Prints the final tip, its error and the loop's rate; exit 0 when the tip is within "
             "control.tolerance, 1 when not (out of reach, blocked, timed out: the reason is "
             "printed), 2 for bad input.",
             "armctl move 0.05 0.15\n"
             "armctl move -0.1 0.12 --orientation 90 --log run.jsonl\n"
             "armctl move 0.12 0.10 --config config/xl430_3link.yaml --port /dev/ttyUSB0"),
    "home": ("Move the arm to its home pose (control.home; all zeros by default), every link tip "
             "pinned so the IK bends around obstacles on the way. Exit 0 when settled, 1 when "
             "not, 2 for bad input.",
             "armctl home\narmctl home --config config/xl430_3link.yaml --port /dev/ttyUSB0"),
    "teleop": ("Drive the tip from the keyboard in this terminal (curses: works over SSH and on "
               "a bare console). Keys: arrows or w a s d move the target by the step; + and - "
               "change the step (1..50 mm); [ and ] turn the tip (arms with a spare joint); space "
               "holds and resumes; h homes; m cycles the IK method; o toggles obstacle "
               "avoidance; t toggles torque (move the arm by hand); q quits cleanly.",
               "armctl teleop\narmctl teleop --config config/xl430_3link.yaml --port /dev/ttyUSB0"),
    "demo": ("The scripted tour of `make demo`: the packaged arm on simulated servos (or your "
             "config's) visits points on two rings around the obstacles, over the real protocol "
             "path. One line per waypoint, a summary, and a picture of the path (--out).",
             "armctl demo\narmctl demo --out none --log demo.jsonl"),
    "scan": ("Ping every servo ID at the given baud rates and list what answers (ID, model, "
             "model number, firmware). Exit 1 when nothing answers. With --port sim the config's "
             "servos are simulated.",
             "armctl scan --port /dev/ttyUSB0 --baud 57600 1000000\n"
             "armctl scan --port sim --config config/xl330_3link.yaml"),
    "calibrate": ("Record, per joint, the tick of the zero pose, the direction and the safe range "
                  "by hand (torque off), then write the calibration file atomically. Prompts on "
                  "stdin, so answers can be piped in. Exit 1 when a joint was not moved through "
                  "its range. See docs/hardware.md.",
                  "armctl calibrate --config my_arm.yaml --port /dev/ttyUSB0\n"
                  "armctl calibrate --config my_arm.yaml --out calib/my_arm.yaml"),
    "setup": ("Give new servos their IDs and the bus's baud rate, one servo at a time, as the "
              "config lists them (see docs/hardware.md).",
              "armctl setup --config my_arm.yaml --port /dev/ttyUSB0\n"
              "armctl setup --config my_arm.yaml --port sim"),
    "doctor": ("Check the host (port permissions, the adapter's latency timer), the bus and "
               "every servo against the config, with a fix for each problem found.",
               "armctl doctor --config my_arm.yaml --port /dev/ttyUSB0\n"
               "armctl doctor --port sim"),
    "sim": ("Simulated Dynamixel servos that speak Protocol 2.0 byte for byte, for any tool "
            "that talks to a serial port (`armctl scan`, Dynamixel Wizard, your own scripts).",
            "armctl sim serve\narmctl sim serve --servos 1:XL430-W250,2:XL330-M288"),
    "sim serve": ("", "armctl sim serve --config config/xl330_3link.yaml\n"
                      "armctl sim serve --servos 1:XL430-W250,2:XL430-W250 --drop 0.05 --seed 1"),
    "bench": ("Measure the speed and quality goals; nothing here is asserted by the tests.",
              "armctl bench ik\narmctl bench avoid --json\narmctl bench bus --servos 1 3 6"),
    "bench ik": ("IK success rate and time per call for each method on 3, 6 and 12 links, and "
                 "the batch solver's rate.", "armctl bench ik\narmctl bench ik --json --seed 1"),
    "bench avoid": ("Seeded avoidance scenes in six classes: reach, collisions, clearance and "
                    "solve time per avoidance mode.",
                    "armctl bench avoid\narmctl bench avoid --classes trap --modes constraint"),
    "bench bus": ("Bytes on the wire per control cycle against the protocol minimum, and the "
                  "host's cost of a sync read + sync write.",
                  "armctl bench bus\narmctl bench bus --servos 1 3 6 --json"),
    "bench control": ("Host time of a control cycle and its parts, teleop rates, and a random "
                      "key storm.", "armctl bench control\narmctl bench control --json"),
}


def _document(parser: argparse.ArgumentParser, path: str = "") -> None:
    """Give every subcommand in HELP its description and examples (raw text, kept as written)."""
    import textwrap

    for action in parser._actions:
        if not isinstance(action, argparse._SubParsersAction):
            continue
        for name, child in action.choices.items():
            command = f"{path} {name}".strip()
            description, examples = HELP.get(command, ("", ""))
            if description and not child.description:
                child.description = description
            if child.description:  # the raw formatter keeps lines as given: wrap them here
                child.description = textwrap.fill(" ".join(child.description.split()), 78)
            if examples:
                child.epilog = "examples:\n" + "\n".join(
                    f"  {line}" for line in examples.splitlines())
                child.formatter_class = argparse.RawDescriptionHelpFormatter
            _document(child, command)


def _version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("armctl")
    except PackageNotFoundError:  # running from a checkout that was never installed
        from armctl import __version__

        return __version__


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="armctl",
        description="Drive a planar Dynamixel arm: IK, obstacle avoidance, teleop, simulation.",
        epilog="Every command exits 2 for bad input and 1 for a runtime outcome (a servo, the "
               "bus, a safety stop, a target not reached). Reference: docs/ in the source "
               "repository; `armctl COMMAND --help` for each command.",
    )
    parser.add_argument("--version", action="version", version=f"armctl {_version()}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    for name in _GROUPS:
        importlib.import_module(f"armctl.cli.{name}").register(sub)
    _document(parser)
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
