"""`armctl bench ik|avoid|bus|control`: speed and quality goals, measured, never asserted in tests.

Each module in `armctl.bench` named in `_BENCHES` exposes ``register(subparsers)`` for its own
sub-subcommand.
"""

from __future__ import annotations

import argparse
import importlib

_BENCHES: tuple[str, ...] = ("ik", "bus", "avoid", "control", "ui")


def register(sub: argparse._SubParsersAction) -> None:
    parser = sub.add_parser("bench", help="measure speed and quality (ik, avoid, bus, control)")
    benches = parser.add_subparsers(dest="bench", metavar="BENCH")
    benches.required = True
    for name in _BENCHES:
        importlib.import_module(f"armctl.bench.{name}").register(benches)
