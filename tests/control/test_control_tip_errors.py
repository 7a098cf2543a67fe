"""The loop's scalar tip/error code gives the numbers the kinematics package gives: the position
error in metres and the orientation error in radians, apart (`free.split_errors`)."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from armctl.control.loop import tip_errors
from armctl.kinematics.fk import forward
from armctl.kinematics.free import split_errors
from armctl.kinematics.model import Arm, Link
from armctl.kinematics.targets import Target

TREE = Arm((Link("a", 0.1), Link("b", 0.08, 0), Link("c", 0.05, 1), Link("d", 0.07, 0)),
           base=(0.02, -0.01))


@settings(max_examples=100, deadline=None)
@given(st.lists(st.floats(-3, 3), min_size=4, max_size=4),
       st.floats(-0.3, 0.3), st.floats(-0.3, 0.3), st.floats(-4, 4))
def test_matches_forward_and_target_errors(q, x, y, angle):
    q = np.array(q)
    targets = [Target(2, (x, y)), Target(3, (y, x), angle)]
    position, orientation, tip = tip_errors(TREE, q, targets)
    want_position, want_orientation = split_errors(TREE, q, targets)
    assert np.isclose(position, want_position, rtol=0, atol=1e-12)
    assert np.isclose(orientation, want_orientation, rtol=0, atol=1e-12)
    np.testing.assert_allclose(tip, forward(TREE, q).tips[2], atol=1e-12)
    assert tip_errors(TREE, q, [])[:2] == (0.0, 0.0)
