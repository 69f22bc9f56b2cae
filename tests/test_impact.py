"""The rigid impact map and leg relabelling (extended 7-DOF model, plastic, no slip)."""

from __future__ import annotations

import numpy as np
import pytest

from conftest import random_states, walking_pre_impact_state
from tolerances import assert_close

PRE_IMPACT_STATES = [
    walking_pre_impact_state(),
    walking_pre_impact_state(step_length=0.30, knee=0.15, pitch_rate=0.8, swing_hip_rate=0.5),
    walking_pre_impact_state(step_length=0.60, knee=0.35, torso=-0.05, pitch_rate=1.6,
                             swing_hip_rate=-0.8),
]


def angular_momentum_about(robot, q, dq, point):
    """Angular momentum of the links about `point` (2,), forward pitch positive, kg m^2/s.

    Computed from the link COM kinematics, independently of the impact derivation (which used
    the extended mass matrix). The reflected rotor inertia carries no momentum under a rigid
    rotation of the whole robot, so it does not enter.
    """
    p_com, v_com, omega = robot.lib.com_kinematics(q, dq, robot.model_params)
    from rabbit_model import parameters as par
    links = (par.TORSO, par.FEMUR, par.TIBIA, par.FEMUR, par.TIBIA)
    total = 0.0
    for i, link in enumerate(links):
        r = p_com[:, i] - point
        v = v_com[:, i]
        total += link.mass * (r[1] * v[0] - r[0] * v[1]) + link.inertia * omega[i]
    return total


@pytest.mark.parametrize("q_minus, dq_minus", PRE_IMPACT_STATES)
def test_pre_impact_states_are_on_the_guard(robot, q_minus, dq_minus):
    p, v, _ = robot.swing_foot(q_minus, dq_minus)
    assert abs(p[1]) < 1e-12 and p[0] > 0.2, "swing foot on the ground, in front"
    assert v[1] < 0, "swing foot moving down"


@pytest.mark.parametrize("q_minus, dq_minus", PRE_IMPACT_STATES)
def test_new_stance_foot_is_at_rest(robot, q_minus, dq_minus):
    """After the impact the landing foot has zero velocity (tolerance 1e-12 m/s)."""
    _, _, _, dqe_plus = robot.lib.impact(q_minus, dq_minus, robot.model_params)
    _, J_e = robot.lib.extended_model(q_minus, robot.model_params)
    assert_close(J_e @ dqe_plus, np.zeros(2), rtol=0, atol=1e-12, what="landing-foot velocity")
    # Relabelled, the model pins the new stance foot; the old stance foot becomes the swing foot
    # and moves with the extended model's base velocity.
    post = robot.impact(q_minus, dq_minus)
    _, v_new_swing, _ = robot.swing_foot(post.q, post.dq)
    assert_close(v_new_swing, dqe_plus[5:7], rtol=1e-12, atol=1e-12, what="old stance foot v")


@pytest.mark.parametrize("q_minus, dq_minus", PRE_IMPACT_STATES)
def test_angular_momentum_about_impact_point_conserved(robot, q_minus, dq_minus):
    """The impulse acts at the impact point, so momentum about it is conserved (rel. 1e-10)."""
    p_swing, _, _ = robot.swing_foot(q_minus, dq_minus)
    before = angular_momentum_about(robot, q_minus, dq_minus, p_swing)
    post = robot.impact(q_minus, dq_minus)
    # After relabelling, the impact point is the new stance foot, at the origin.
    after = angular_momentum_about(robot, post.q, post.dq, np.zeros(2))
    assert abs(after - before) <= 1e-10 * abs(before), f"L before {before!r}, after {after!r}"
    assert abs(before) > 1.0


@pytest.mark.parametrize("q_minus, dq_minus", PRE_IMPACT_STATES)
def test_kinetic_energy_does_not_increase(robot, q_minus, dq_minus):
    kinetic_minus, _ = robot.energy(q_minus, dq_minus)
    post = robot.impact(q_minus, dq_minus)
    kinetic_plus, _ = robot.energy(post.q, post.dq)
    # Same energy from the extended model before relabelling (relabel preserves it).
    _, _, _, dqe_plus = robot.lib.impact(q_minus, dq_minus, robot.model_params)
    M_e, _ = robot.lib.extended_model(q_minus, robot.model_params)
    assert kinetic_plus == pytest.approx(0.5 * dqe_plus @ M_e @ dqe_plus, rel=1e-12)
    assert kinetic_plus < kinetic_minus, "a plastic impact loses kinetic energy"


@pytest.mark.parametrize("q_minus, dq_minus", PRE_IMPACT_STATES)
def test_normal_impulse_positive_for_walking_states(robot, q_minus, dq_minus):
    post = robot.impact(q_minus, dq_minus)
    tangential, normal = post.impulse
    assert normal > 0, f"the ground must push up: impulse {post.impulse}"
    assert post.impulse.shape == (2,)


def test_impact_is_plastic_in_the_impulse(robot):
    """Impulse = momentum change of the extended model: M_e (dqe+ - dqe-) = J_e^T F."""
    q_minus, dq_minus = PRE_IMPACT_STATES[0]
    _, _, impulse, dqe_plus = robot.lib.impact(q_minus, dq_minus, robot.model_params)
    M_e, J_e = robot.lib.extended_model(q_minus, robot.model_params)
    dqe_minus = np.concatenate([dq_minus, np.zeros(2)])
    assert_close(M_e @ (dqe_plus - dqe_minus), J_e.T @ impulse, rtol=1e-10, atol=1e-10,
                 what="M_e (dqe+ - dqe-)")


def test_relabel_swaps_legs_and_twice_is_identity(robot):
    qs, dqs, _ = random_states(seed=11, n=20)
    for q, dq in zip(qs, dqs):
        q_r, dq_r = robot.relabel(q, dq)
        assert_close(q_r, q[[1, 0, 3, 2, 4]], rtol=0, what="relabelled q")
        q_rr, dq_rr = robot.relabel(q_r, dq_r)
        assert_close(q_rr, q, rtol=0, what="q relabelled twice")
        assert_close(dq_rr, dq, rtol=0, what="dq relabelled twice")
        # Relabelling names the same physical configuration: swing foot <-> stance foot.
        p_swing = robot.points(q)["swing_foot"]
        p_new_swing = robot.points(q_r)["swing_foot"]
        assert_close(p_new_swing, -p_swing, rtol=0, atol=1e-12, what="feet swap")
