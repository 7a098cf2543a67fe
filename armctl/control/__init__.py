"""Driving the arm: the fixed-rate loop, its safety policy, the cycle log, teleop and the demo.

Kinematics and the HAL meet here and nowhere else (docs/architecture.md, layers). The usual
entry point is `session(config, port)`, which yields a running `Controller`.
"""

from __future__ import annotations

from armctl.control.limits import MotionLimits
from armctl.control.log import CycleLog, read_log
from armctl.control.loop import Controller, Cycle, LoopStats, MoveResult
from armctl.control.session import session

__all__ = ["Controller", "Cycle", "CycleLog", "LoopStats", "MotionLimits", "MoveResult",
           "read_log", "session"]
