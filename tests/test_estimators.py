"""Estimation between the measurement and the controller: the momentum observer, the delay
predictor, and the controllers with them off (the walks of tests/reference, bit for bit)."""

from __future__ import annotations

import numpy as np
import pytest

from rabbit_cbf.control.estimators import DelayLine, Estimation, MomentumObserver
from rabbit_cbf.gaits.gait import Gait
from rabbit_cbf.runs import ControllerSpec, SimulatorSpec, TerrainSpec, Walk, WalkSpec
from rabbit_cbf.sim.model_error import ModelError
from rabbit_model import state as st


def _walk(robot, error: ModelError, steps: int = 3, **controller):
    spec = WalkSpec(TerrainSpec("footholds", seed=0), ControllerSpec(**controller),
                    SimulatorSpec(model_error=error), steps)
    return Walk(spec, robot).run(figures=False)


def test_the_observer_converges_to_the_true_friction_torque_on_a_walk(robot):
    """Friction x1.3: the plant's joints lose 0.3 F(dq) more than the model says, so the
    unmodelled force is tau_d = -0.3 F(dq) on the actuated joints and 0 on the torso. After
    the observer's settling (0.1 s = 5 time constants into the walk, and 20 ms after each
    impact, where the joint speeds jump), r tracks it within 10% (RMS; measured 7.5%: the
    20 ms lag behind a friction torque that changes with the joint speeds), and the walk, which
    slips in step 0 without the estimator, lands its steps."""
    record = _walk(robot, ModelError(friction_scale=1.3), estimator="momentum")
    result = record.result
    assert result.completed, result.failure
    r = result.extra["per_tick"]["disturbance"]
    assert r.shape == result.dq.shape
    truth = np.array([-0.3 * robot.friction(dq) for dq in result.dq])
    since_impact = np.min(np.abs(result.t[:, None] - np.r_[0.0, result.impact_t][None, :]),
                          axis=1)
    settled = (result.t > 0.1) & (since_impact > 0.02)
    error = r[settled] - truth[settled]
    rms = np.sqrt((error[:, list(st.ACTUATED)] ** 2).mean())
    scale = np.sqrt((truth[settled][:, list(st.ACTUATED)] ** 2).mean())
    assert scale > 5.0  # tens of N m: the test means something
    assert rms < 0.1 * scale, (rms, scale)
    assert np.sqrt((error[:, st.TORSO] ** 2).mean()) < 0.1 * scale


def test_without_the_estimator_the_same_walk_slips_in_step_0(robot):
    """The control case of the test above: it can fail."""
    record = _walk(robot, ModelError(friction_scale=1.3))
    assert not record.result.completed and "slips" in record.result.failure
    assert record.result.failure_record.step == 0
    assert "disturbance" not in record.result.extra["per_tick"]


def test_the_observer_is_exact_on_its_own_model(robot):
    """No model error: the residual stays at the integration error of the tick sums, through
    the impacts too (measured 0.004 N m), far below the friction tests' tens of N m."""
    result = _walk(robot, ModelError(), steps=2, estimator="momentum").result
    assert result.completed
    r = result.extra["per_tick"]["disturbance"]
    assert np.abs(r).max() < 0.05, np.abs(r).max()


def test_the_observer_follows_a_constant_force_with_its_time_constant(robot):
    """Held at the gait's start state by the torque that makes ddq = 0 except for a known
    constant joint torque d, r(t) = d (1 - exp(-K t)) on the actuated joints, to the Euler
    sum's accuracy: the first-order law of the module docstring."""
    out = np.zeros(st.N_Q)
    observer = MomentumObserver(robot, out, gain=50.0, dt=1e-3)
    q, dq = Gait.load().q_plus, np.zeros(st.N_Q)
    d = np.array([5.0, -3.0, 2.0, 1.0, 0.0])
    # At rest the momentum stays 0: the plant's torque u + d balances gravity (beta = -G).
    u_plant = robot.gravity(q)[list(st.ACTUATED)]
    u_applied = u_plant - d[list(st.ACTUATED)]
    observer.start(q, dq)
    for _ in range(100):
        observer.update(q, dq, u_applied)
    # The discrete first-order response; the first update, at the start's own state, is the
    # start's tick (no time has passed).
    expected = d * (1 - (1 - 50.0 * 1e-3) ** 99)
    assert np.allclose(out[list(st.ACTUATED)], expected[list(st.ACTUATED)], atol=1e-9)


def test_the_delay_line_applies_what_the_plant_applies():
    line = DelayLine(2)
    u = [np.full(4, float(i)) for i in range(5)]
    applied = [line.send(x)[0] for x in u]
    assert applied == [0.0, 0.0, 0.0, 1.0, 2.0]  # as sim.loop.measured_controller applies
    assert [x[0] for x in line.upcoming()] == [3.0, 4.0]


def test_estimation_options_are_checked():
    with pytest.raises(ValueError, match="unknown estimator 'kalman'"):
        Estimation("kalman")
    with pytest.raises(ValueError, match="unknown estimator"):
        ControllerSpec(estimator="kalman")
    with pytest.raises(ValueError, match="io-pd has no model"):
        ControllerSpec("io-pd", estimator="momentum")
