"""Forward kinematics: link lengths, the angle convention, the swing-foot Jacobian."""

from __future__ import annotations

import numpy as np
import pytest

from conftest import random_states
from rabbit_model import state as st
from tolerances import assert_close

LINKS = [("stance_foot", "stance_knee", 0.4), ("stance_knee", "hip", 0.4),
         ("hip", "swing_knee", 0.4), ("swing_knee", "swing_foot", 0.4),
         ("hip", "torso_top", 0.625)]


def test_points_keys_and_stance_foot(robot):
    pts = robot.points(np.zeros(5))
    assert tuple(pts) == st.POINT_NAMES
    assert all(p.shape == (2,) and p.dtype == float for p in pts.values())
    assert np.array_equal(pts["stance_foot"], np.zeros(2))


@pytest.mark.parametrize("a, b, length", LINKS)
def test_link_lengths_at_random_configurations(robot, a, b, length):
    qs, _, _ = random_states(seed=21, n=100)
    for q in qs:
        pts = robot.points(q)
        assert np.linalg.norm(pts[b] - pts[a]) == pytest.approx(length, abs=1e-14)


def test_angle_convention(robot):
    """Zero is standing straight; forward pitch is positive (see rabbit_model.state)."""
    straight = robot.points(np.zeros(5))
    assert_close(straight["torso_top"], [0.0, 1.425], rtol=0, atol=1e-15, what="head")
    assert_close(straight["swing_foot"], [0.0, 0.0], rtol=0, atol=1e-15, what="feet together")
    lean = robot.points([0, 0, 0, 0, 0.2])  # torso pitched forward (q1..q4 = 0: rigid)
    assert lean["torso_top"][0] > lean["hip"][0]
    flexed = robot.points([0, -0.4, 0, 0, 0])  # swing hip flexion: knee in front of the hip
    assert flexed["swing_knee"][0] > flexed["hip"][0]
    bent = robot.points([0, 0, 0, 0.5, 0])  # swing knee flexion: foot behind the knee
    assert bent["swing_foot"][0] < bent["swing_knee"][0]


def test_swing_foot_matches_points_and_jacobian_matches_finite_difference(robot):
    """J dq equals a central difference of the swing-foot position along dq (tol. 1e-8)."""
    qs, dqs, _ = random_states(seed=22, n=50)
    h = 1e-6
    for q, dq in zip(qs, dqs):
        p, v, J = robot.swing_foot(q, dq)
        assert_close(p, robot.points(q)["swing_foot"], rtol=0, atol=1e-15, what="p_swing_foot")
        assert_close(v, J @ dq, rtol=1e-13, atol=1e-13, what="v_swing_foot")
        fd = (robot.points(q + h * dq)["swing_foot"] - robot.points(q - h * dq)["swing_foot"])
        assert_close(J @ dq, fd / (2 * h), rtol=0, atol=1e-8, what="J_swing_foot dq")
