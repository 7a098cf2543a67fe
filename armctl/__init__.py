"""armctl: a controller for planar robot arms built from ROBOTIS Dynamixel servos.

The public Python API mirrors `armctl solve`: ``load_problems(path)`` reads a problem file,
``solve(problem)`` returns a result with the same fields as ``armctl solve --json``, and
``solve_batch(arm, targets, q0)`` solves many targets for one arm at once.

The names are loaded on first use (PEP 562), so importing a layer that only needs
``armctl.errors`` (the simulator, the HAL) does not pull in the kinematics and its compiled kernels.
"""

from __future__ import annotations

import importlib
from typing import Any

from armctl.errors import ArmctlError, ConfigError, HardwareError, InputError

__version__ = "0.1.0"

_LAZY = {
    "BatchResult": "armctl.kinematics.batch",
    "solve_batch": "armctl.kinematics.batch",
    "Problem": "armctl.kinematics.records",
    "Result": "armctl.kinematics.records",
    "solve": "armctl.kinematics.solve",
    "load_problems": "armctl.problem",
}

__all__ = ["ArmctlError", "ConfigError", "HardwareError", "InputError", "__version__", *_LAZY]


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        value = getattr(importlib.import_module(_LAZY[name]), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'armctl' has no attribute {name!r}")
