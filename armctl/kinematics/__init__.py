"""Pure numerics of a planar arm: the model, FK, Jacobians, IK, obstacles, avoidance, planning.

Nothing here does I/O or knows about servos (docs/architecture.md, layers).
"""

from armctl.kinematics import _cache_dir  # noqa: F401  (sets NUMBA_CACHE_DIR before numba loads)
