"""Pure numerics of a planar arm: the model, FK, Jacobians, IK, obstacles, avoidance, planning.

Nothing here does I/O or knows about servos (docs/architecture.md, layers).
"""
