"""Generated virtual-constraint terms, stance force and RK4 step against independent checks."""

from __future__ import annotations

import json

import numpy as np
import pytest

from conftest import random_states
from rabbit_cbf.control import VirtualConstraints
from rabbit_cbf.gaits.gait import GAITS_DIR, Gait
from tolerances import assert_close


@pytest.fixture(scope="module")
def gait():
    return Gait.load()


def test_outputs_vanish_on_the_bezier_curve(robot, gait):
    """q_a = y_d(s) and theta from q: y = 0 (tolerance 1e-12 rad)."""
    vc = VirtualConstraints(robot, gait)
    from math import comb

    for s in np.linspace(0, 1, 11):
        basis = np.array([comb(5, k) * s**k * (1 - s) ** (5 - k) for k in range(6)])
        qa = gait.alpha @ basis
        theta = gait.theta_bounds[0] + s * (gait.theta_bounds[1] - gait.theta_bounds[0])
        q = np.append(qa, theta - qa[0] - qa[2] / 2)
        out = vc.evaluate(q, np.zeros(5))
        assert_close(out["y"], np.zeros(4), rtol=0, atol=1e-12, what="y on the curve")
        assert out["s"][0] == pytest.approx(s, abs=1e-12)


def test_lie_derivatives_match_finite_differences(robot, gait):
    """ddy = Lf2_y + LgLf_y u equals a central difference of dy along the flow (tol 1e-6)."""
    vc = VirtualConstraints(robot, gait)
    qs, dqs, us = random_states(seed=31, n=20)
    h = 1e-6
    for q, dq, u in zip(qs * 0.4, dqs * 0.3, us):
        out = {k: v.copy() for k, v in vc.evaluate(q, dq).items()}
        ddq = robot.stance_dynamics(q, dq, u)
        dy = []
        for sign in (1, -1):
            # Second-order Taylor step of the state along the flow.
            qh = q + sign * h * dq + 0.5 * h * h * ddq
            dqh = dq + sign * h * ddq
            dy.append(vc.evaluate(qh, dqh)["dy"].copy())
        fd = (dy[0] - dy[1]) / (2 * h)
        predicted = out["Lf2_y"] + out["LgLf_y"] @ u
        assert_close(predicted, fd, rtol=1e-5, atol=1e-5 * max(1.0, np.abs(fd).max()),
                     what="ddy")
        # u* zeroes the output acceleration.
        assert_close(out["Lf2_y"] + out["LgLf_y"] @ out["u_star"], np.zeros(4), rtol=0,
                     atol=1e-9, what="ddy at u*")


def test_stance_force_static_and_dynamic(robot):
    """At rest the ground carries the weight; in motion, Newton: lambda = sum m a - m g."""
    q = np.array([0.1, -0.2, 0.2, 0.3, 0.05])
    force = robot.lib.stance_force(q, np.zeros(5), np.zeros(5), robot.model_params)
    assert_close(force, [0.0, 32.0 * 9.81], rtol=0, atol=1e-10, what="static force")
    qs, dqs, us = random_states(seed=32, n=5)
    h = 1e-5
    for q, dq, u in zip(qs, dqs, us):
        ddq = robot.stance_dynamics(q, dq, u)
        # COM acceleration by central differences of the link COM velocities along the flow.
        v = [robot.lib.com_kinematics(q + s * h * dq, dq + s * h * ddq,
                                      robot.model_params)[1].copy() for s in (1, -1)]
        a_com = (v[0] - v[1]) / (2 * h)
        masses = np.array([12.0, 6.8, 3.2, 6.8, 3.2])
        expected = a_com @ masses + np.array([0.0, 32.0 * 9.81])
        actual = robot.lib.stance_force(q, dq, ddq, robot.model_params)
        assert_close(actual, expected, rtol=1e-6, atol=1e-4, what="stance force")


def test_rk4_step_matches_python_rk4(robot):
    qs, dqs, us = random_states(seed=33, n=5)
    for q, dq, u in zip(qs, dqs, us):
        h = 2.5e-4

        def f(x):
            return np.concatenate([x[5:], robot.stance_dynamics(x[:5], x[5:], u)])

        x = np.concatenate([q, dq])
        k1 = f(x)
        k2 = f(x + h / 2 * k1)
        k3 = f(x + h / 2 * k2)
        k4 = f(x + h * k3)
        expected = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        q1, dq1 = robot.lib.rk4_step(q, dq, u, h, robot.model_params)
        assert_close(np.concatenate([q1, dq1]), expected, rtol=1e-12, atol=1e-12, what="rk4")


def test_shipped_gait_meets_its_specification(gait):
    rec = gait.record
    assert rec["made_by"]["ipopt_status"] == "Solve_Succeeded"
    assert rec["step_length"] == 0.45
    assert max(rec["peak_torque"]) <= 100.0
    assert rec["impulse"][1] > 0 and abs(rec["impulse"][0]) <= 0.6 * rec["impulse"][1]


@pytest.mark.slow
def test_make_gait_reproduces_the_shipped_gait():
    """Rerunning the optimiser from scratch gives the shipped coefficients (tol. 1e-6 rad,
    IPOPT's tolerance is 1e-10 on the scaled KKT conditions)."""
    from gaitopt.design import design_gait

    fresh = design_gait(verbose=False)
    shipped = json.loads((GAITS_DIR / "nominal.json").read_text())
    assert fresh["made_by"]["ipopt_status"] == "Solve_Succeeded"
    assert_close(np.array(fresh["alpha"]), np.array(shipped["alpha"]), rtol=0, atol=1e-6,
                 what="alpha")
    assert_close(fresh["theta_bounds"], shipped["theta_bounds"], rtol=0, atol=1e-6,
                 what="theta bounds")
    assert fresh["period"] == pytest.approx(shipped["period"], abs=1e-6)
