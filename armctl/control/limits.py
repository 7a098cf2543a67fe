"""Joint speed, acceleration and jerk limits of the commanded motion.

The IK step says *where* the joints should go; these say how fast they may get there: every
joint's commanded velocity stays within ``max_speed``, its acceleration within ``max_accel`` and
its jerk (the rate of change of acceleration: what makes gears buzz) within ``max_jerk``.
`armctl.control.motion` shapes the command to them with Ruckig.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from armctl.errors import InputError

DEFAULT_MAX_JERK = 50.0  # rad/s^3 (control.max_jerk)


@dataclass(frozen=True)
class MotionLimits:
    """Per-joint speed (rad/s), acceleration (rad/s²) and jerk (rad/s³) limits; scalars apply to
    every joint."""

    max_speed: np.ndarray
    max_accel: np.ndarray
    max_jerk: np.ndarray

    @classmethod
    def of(cls, n: int, max_speed: float | np.ndarray, max_accel: float | np.ndarray,
           max_jerk: float | np.ndarray = DEFAULT_MAX_JERK) -> MotionLimits:
        values = {name: np.broadcast_to(np.asarray(v, dtype=float), (n,)).copy()
                  for name, v in (("max_speed", max_speed), ("max_accel", max_accel),
                                  ("max_jerk", max_jerk))}
        for name, v in values.items():
            if not np.all(np.isfinite(v)) or np.any(v <= 0):
                raise InputError(f"control.{name}: must be finite and > 0, got {v.tolist()}")
        return cls(**values)

    def as_record(self) -> dict[str, list[float]]:
        """The limits as the log's start record carries them (per joint)."""
        return {"max_speed": self.max_speed.tolist(), "max_accel": self.max_accel.tolist(),
                "max_jerk": self.max_jerk.tolist()}
