"""Estimation between the measurement and the controller: the momentum observer, the delay
predictor, and the controllers with them off (the walks of tests/reference, bit for bit)."""

from __future__ import annotations

import numpy as np
import pytest

from rabbit_cbf.control.estimators import DelayLine, Estimation, MomentumObserver
from rabbit_cbf.control.identification import (FRICTION_PARAMETERS, FrictionEstimator,
                                               ParameterEstimator)
from rabbit_cbf.gaits.gait import Gait
from rabbit_cbf.runs import ControllerSpec, SimulatorSpec, TerrainSpec, Walk, WalkSpec
from rabbit_cbf.sim.model_error import ModelError
from rabbit_model import state as st


def _walk(robot, error: ModelError, steps: int = 3, **controller):
    spec = WalkSpec(TerrainSpec("footholds", seed=0), ControllerSpec(**controller),
                    SimulatorSpec(model_error=error), steps)
    return Walk(spec, robot).run(figures=False)


def _through_the_observer(result, tau: np.ndarray) -> np.ndarray:
    """What a correct observer reports for the unmodelled force tau (N, 5) of each recorded
    tick: its residual's first-order response r' = K (tau - r) and the output filter's
    out' = K_f (r - out), tick by tick as the observer sums them, both swapped with the legs
    at each step's start (where no time passes)."""
    from rabbit_cbf.control.estimators import OBSERVER_GAIN, OUTPUT_FILTER

    dt = 1e-3
    step = result.step_of_tick()
    r, out = np.zeros(st.N_Q), np.zeros(st.N_Q)
    expected = np.zeros_like(tau)
    permutation = list(st.RELABEL_PERMUTATION)
    for k in range(1, len(tau)):
        if step[k] != step[k - 1]:
            r, out = r[permutation], out[permutation]
        else:
            r = r + OBSERVER_GAIN * dt * (0.5 * (tau[k - 1] + tau[k]) - r)
            out = out + OUTPUT_FILTER * dt * (r - out)
        expected[k] = out
    return expected


def test_the_observer_converges_to_the_true_friction_torque_on_a_walk(robot):
    """Friction x1.3: the plant's joints lose 0.3 F(dq) more than the model says, so the
    unmodelled force is tau_d = -0.3 F(dq) on the actuated joints and 0 on the torso. The
    estimate the QP takes is tau_d through the observer's two first-order lags (20 ms each):
    it equals that response to 0.1% (RMS, measured 0.01%), its lag behind tau_d itself is 18%
    RMS of a signal that changes with the joint speeds, and the walk, which slips in step 0
    without the estimator, lands its steps."""
    record = _walk(robot, ModelError(friction_scale=1.3), estimator="momentum")
    result = record.result
    assert result.completed, result.failure
    estimate = result.extra["per_tick"]["disturbance"]
    assert estimate.shape == result.dq.shape
    truth = np.array([-0.3 * robot.friction(dq) for dq in result.dq])
    expected = _through_the_observer(result, truth)
    settled = result.t > 0.1  # 5 time constants
    scale = np.sqrt((truth[settled][:, list(st.ACTUATED)] ** 2).mean())
    assert scale > 5.0  # N m: the test means something
    error = estimate[settled] - expected[settled]
    assert np.sqrt((error ** 2).mean()) < 0.001 * scale
    lag = estimate[settled] - truth[settled]
    assert np.sqrt((lag[:, list(st.ACTUATED)] ** 2).mean()) < 0.25 * scale


def test_without_the_estimator_the_same_walk_slips_in_step_0(robot):
    """The control case of the test above: it can fail."""
    record = _walk(robot, ModelError(friction_scale=1.3), estimator="none")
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
    assert np.abs(result.extra["per_tick"]["disturbance"]).max() < 0.05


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
    assert np.allclose(observer.r[list(st.ACTUATED)], expected[list(st.ACTUATED)], atol=1e-9)
    assert 0.5 * expected[0] < out[0] < expected[0]  # the output filter's further lag


def test_the_generated_observer_tick_is_the_update_law(robot):
    """One call of the generated `momentum_observer` is the module docstring's discrete
    update, written here in numpy from the generated p and beta, at random states (to 1e-9
    N m of r, whose size is K p, tens of N m)."""
    rng = np.random.default_rng(7)
    tick = robot.lib.bind("momentum_observer")
    gain, output_filter, dt = 50.0, 50.0, 1e-3
    B = robot.input_matrix()
    for _ in range(20):
        q, dq = rng.normal(0, 0.5, st.N_Q), rng.normal(0, 2.0, st.N_Q)
        u = rng.normal(0, 50.0, st.N_U)
        integral, before, r, filtered = rng.normal(0, 5.0, (len(st.OBSERVER_STATE), st.N_Q))
        state = np.concatenate([integral, before, r, filtered])
        got = tick(q, dq, u, robot.model_params, state, [gain, output_filter, dt]).copy()
        p, beta = (x.copy() for x in robot.lib.momentum(q, dq, robot.model_params))
        integral_next = integral + (B @ u + 0.5 * (before + beta) + r) * dt
        r_next = gain * (p - integral_next)
        expected = np.concatenate([integral_next, beta, r_next,
                                   filtered + output_filter * dt * (r_next - filtered)])
        assert np.allclose(got, expected, rtol=0, atol=1e-9), np.abs(got - expected).max()


def test_the_friction_estimator_identifies_the_friction_under_rate_noise(robot):
    """Friction x0.5 with 2 mrad / 20 mrad/s of noise: `momentum-friction` (the friction
    part of the footholds default) finds each joint kind's viscous and Coulomb friction at half the model's (rho =
    -0.5 within 0.05, i.e. each coefficient within 10% of the truth; measured after these 5
    steps: rho -0.472 to -0.525, the worst the hips' Coulomb friction), and the torso keeps
    the model's parameters."""
    walk = Walk(WalkSpec(TerrainSpec("footholds", seed=0),
                         ControllerSpec(estimator="momentum-friction"),
                         SimulatorSpec(model_error=ModelError(friction_scale=0.5, noise_q=0.002,
                                                              noise_dq=0.02)), 5), robot)
    record = walk.run(figures=False)
    assert record.result.completed, record.result.failure
    estimator = walk.controller.parameters
    assert estimator.estimated == FRICTION_PARAMETERS
    rho = dict(zip(estimator.estimated, estimator.d_phi / estimator.phi0))
    for name in FRICTION_PARAMETERS:
        assert rho[name] == pytest.approx(-0.5, abs=0.05), (name, rho[name])
    model = walk.controller.model_params
    for name in ("torso_mass", "torso_com_offset", "torso_inertia"):
        assert model[st.MODEL_PARAM[name]] == robot.model_params[st.MODEL_PARAM[name]]


def test_the_generated_friction_estimator_is_the_parameter_estimators_least_squares(robot):
    """`FrictionEstimator` (generated C, the `momentum-friction` estimator) replays a walk's
    first step as `ParameterEstimator` of the friction alone (numpy) does: the estimate, the
    model it writes and the disturbance it leaves within 1e-9 (measured 1.4e-11) at every tick,
    and it finds the friction x1.3 within the step (measured rho 0.288-0.305)."""
    walk = _walk(robot, ModelError(friction_scale=1.3), steps=1, estimator="momentum-friction")
    result = walk.result
    end = int(np.searchsorted(result.t, result.impact_t[0]))
    replays = []
    for kind in (FrictionEstimator, lambda r, o: ParameterEstimator(r, o, FRICTION_PARAMETERS)):
        observer = MomentumObserver(robot, np.zeros(st.N_Q))
        replays.append((observer, kind(robot, observer), robot.model_params.copy(),
                        np.zeros(st.N_Q)))
        observer.start(result.q[0], result.dq[0])
        replays[-1][1].start()
    for i in range(1, end):
        for observer, estimator, model, disturbance in replays:
            observer.update(result.q[i], result.dq[i], result.u[i - 1])
            estimator.update(result.q[i], result.dq[i], result.u[i - 1])
            disturbance[:] = observer.out
            estimator.apply(model, disturbance)
        (_, c, c_model, c_out), (_, p, p_model, p_out) = replays
        assert np.allclose(c.d_phi, p.d_phi, rtol=0, atol=1e-9)
        assert np.allclose(c_model, p_model, rtol=0, atol=1e-9)
        assert np.allclose(c_out, p_out, rtol=0, atol=1e-9)
    assert np.allclose(c.d_phi / c.phi0, 0.3, atol=0.03)  # the friction x1.3, found


def test_the_delay_line_applies_what_the_plant_applies():
    line = DelayLine(2)
    u = [np.full(4, float(i)) for i in range(5)]
    applied = [line.send(x)[0] for x in u]
    assert applied == [0.0, 0.0, 0.0, 1.0, 2.0]  # as sim.loop.measured_controller applies
    assert [x[0] for x in line.upcoming()] == [3.0, 4.0]


def test_estimation_options_are_checked(robot):
    with pytest.raises(ValueError, match="unknown estimator 'kalman'"):
        Estimation("kalman")
    with pytest.raises(ValueError, match="unknown estimator"):
        ControllerSpec(estimator="kalman")
    with pytest.raises(ValueError, match="io-pd has no model"):
        ControllerSpec("io-pd", estimator="momentum")
    with pytest.raises(ValueError, match="estimates some of"):
        ParameterEstimator(robot, MomentumObserver(robot, np.zeros(st.N_Q)), ("rotor",))
    with pytest.raises(ValueError, match="estimated together"):
        ParameterEstimator(robot, MomentumObserver(robot, np.zeros(st.N_Q)), ("torso_mass",))


def test_the_parameter_estimator_identifies_the_joint_friction(robot):
    """Friction x0.5: `momentum-params` finds each joint kind's viscous and Coulomb friction
    at half the model's (within 5%; measured 0.3-2.5%), leaves the torso's parameters near
    the model's, and the controller's model carries the estimate."""
    from rabbit_cbf.control.identification import ESTIMATED

    walk = Walk(WalkSpec(TerrainSpec("footholds", seed=0),
                         ControllerSpec(estimator="momentum-params"),
                         SimulatorSpec(model_error=ModelError(friction_scale=0.5)), 5), robot)
    record = walk.run(figures=False)
    assert record.result.completed, record.result.failure
    estimator = walk.controller.parameters
    index = st.MODEL_PARAM
    assert walk.controller.model_params[index["hip_coulomb"]] == pytest.approx(
        0.5 * robot.model_params[index["hip_coulomb"]], rel=0.05)
    rho = dict(zip(ESTIMATED, estimator.d_phi / estimator.phi0))
    for name in ("hip_viscous", "hip_coulomb", "knee_viscous", "knee_coulomb"):
        assert rho[name] == pytest.approx(-0.5, abs=0.025), (name, rho[name])
    for name in ESTIMATED[:3]:
        assert abs(rho[name]) < 0.02, (name, rho[name])
