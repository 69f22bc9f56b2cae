"""The torso's inertia for the step planner: `TorsoInertiaEstimator`, the torso's swing scaled
by it (`gait.torso_swing_scaled`), and the walks it changes (`momentum-friction-torso`)."""

from __future__ import annotations

import numpy as np
import pytest

from rabbit_cbf.gaits.gait import poses_on_gait, torso_swing_scaled
from rabbit_cbf.gaits.library import GaitLibrary
from rabbit_cbf.gaits.planner import TORSO_RATIO_DEADBAND, LibraryPlanner, StepContext
from rabbit_cbf.runs import ControllerSpec, SimulatorSpec, TerrainSpec, Walk, WalkSpec
from rabbit_cbf.sim.model_error import ModelError
from rabbit_model import parameters as par
from rabbit_model import state as st

HIGH_PAYLOAD = ModelError(torso_payload=3.0, payload_offset=0.44)
"""+3 kg 0.2 m above the torso's COM: 0.44 m from the hip (the COM is 0.24 m from it)."""


def _hip_inertia(mass: float, com: float, inertia: float) -> float:
    return inertia + mass * com**2


def _true_ratio(payload: float, offset: float) -> float:
    """The torso's inertia about the hip with a point payload, over the model's."""
    torso = par.TORSO
    nominal = _hip_inertia(torso.mass, torso.com_offset, torso.inertia)
    return (nominal + payload * offset**2) / nominal


def _library_gait():
    library = GaitLibrary.load()
    alpha, tb, _ = library.interpolate(0.54, 1.0, 0.25)
    return alpha, tb


def test_the_torso_swing_scales_about_its_start_and_keeps_the_legs():
    alpha, tb = _library_gait()
    scaled = torso_swing_scaled(alpha, tb, 0.8)
    before, after = poses_on_gait(alpha, tb), poses_on_gait(scaled, tb)
    torso = st.TORSO
    swing = before[:, torso] - before[0, torso]
    assert np.ptp(swing) > 0.2  # rad: the gait swings its torso (the test means something)
    # The Bezier torso is scaled exactly at its coefficients, so nearly along the curve.
    assert np.abs((after[:, torso] - after[0, torso]) - 0.8 * swing).max() < 0.03 * np.ptp(swing)
    for legs in ((st.STANCE_HIP,), (st.STANCE_HIP, st.STANCE_KNEE), (st.SWING_HIP,),
                 (st.SWING_HIP, st.SWING_KNEE)):  # each link's absolute angle
        absolute = lambda q: q[:, torso] + q[:, list(legs)].sum(axis=1)  # noqa: E731
        assert np.allclose(absolute(after), absolute(before), atol=1e-12)
    assert np.array_equal(scaled[:, :2], alpha[:, :2])  # the re-anchored pose and rate
    assert np.array_equal(torso_swing_scaled(alpha, tb, 1.0), alpha)


def _plan(ratio, error=None):
    library = GaitLibrary.load()
    q, dq = library.periodic_state(0.54)
    return LibraryPlanner(library).plan(StepContext(1, q, dq, 0.0, 0.54, (0.23, 0.27), ratio,
                                                    error))


def test_the_planner_scales_the_torso_swing_by_the_inverse_ratio_outside_the_deadband():
    """Outside the deadband and three standard errors above 1: scaled. Inside either, or
    below 1: the library's gait."""
    unscaled = _plan(None)
    assert "torso_inertia_ratio" not in unscaled.record
    near = _plan(1.0 + 0.9 * TORSO_RATIO_DEADBAND)
    assert np.array_equal(near.alpha, unscaled.alpha)
    assert near.record["torso_swing_scale"] == 1.0
    heavy = _plan(1.25)
    assert heavy.record["torso_inertia_ratio"] == 1.25
    assert heavy.record["torso_swing_scale"] == pytest.approx(0.8)
    assert np.array_equal(heavy.alpha, torso_swing_scaled(unscaled.alpha,
                                                          unscaled.theta_bounds, 0.8))
    assert heavy.record["torso_inertia_error"] == 0.0
    assert np.array_equal(_plan(1.25, 0.1).alpha, unscaled.alpha)  # 2.5 standard errors
    assert np.array_equal(_plan(1.25, 0.08).alpha, heavy.alpha)  # 3.1
    assert _plan(1.25, float("inf")).record["torso_inertia_error"] is None
    light = _plan(0.8)  # a lighter torso: the swing is never grown
    assert light.record["torso_swing_scale"] == 1.0
    assert np.array_equal(light.alpha, unscaled.alpha)


def _walk(robot, error, estimator, steps):
    spec = WalkSpec(TerrainSpec("footholds", seed=0), ControllerSpec(estimator=estimator),
                    SimulatorSpec(model_error=error), steps)
    return Walk(spec, robot).run(figures=False)


def _ratios(record) -> list:
    return [plan["torso_inertia_ratio"] for plan in record.summary["planner"]]


@pytest.mark.slow
def test_the_estimate_finds_a_high_payload_and_the_walk_lands_where_it_slipped(robot):
    """+3 kg 0.2 m above the torso's COM: the torso's hip inertia is 1.29 times the model's.
    From step 1 on the estimate is within 8% of it (measured 1.19-1.23: the fit's
    acceleration is the model's, and the prior's floor weighs), clearly significant, and the
    planner scales the torso's swing by its inverse. So it walks seed 0's 13 steps;
    momentum-friction, on the same robot and terrain, slips in step 11 (the short step after
    a long one)."""
    truth = _true_ratio(3.0, 0.44)
    assert truth == pytest.approx(1.287, abs=1e-3)
    record = _walk(robot, HIGH_PAYLOAD, "momentum-friction-torso", 13)
    assert record.result.completed, record.result.failure
    ratios = _ratios(record)
    assert ratios[0] == 1.0  # step 0: nothing measured yet, the prior's
    for step, ratio in enumerate(ratios[1:], start=1):
        assert ratio == pytest.approx(truth, rel=0.08), (step, ratio)
    scales = [plan["torso_swing_scale"] for plan in record.summary["planner"]]
    assert scales[0] == 1.0 and all(s == pytest.approx(1 / r) for s, r in
                                    zip(scales[1:], ratios[1:]))
    control = _walk(robot, HIGH_PAYLOAD, "momentum-friction", 13)
    assert not control.result.completed
    assert control.result.failure_record.step == 11 and "slips" in control.result.failure


@pytest.mark.slow
@pytest.mark.parametrize("error", [ModelError(), ModelError(mass_scale=1.2),
                                   ModelError(mass_scale=0.8), ModelError(friction_scale=1.3),
                                   ModelError(noise_q=0.002, noise_dq=0.02)],
                         ids=["nominal", "mass-1.2", "mass-0.8", "friction-1.3", "noise-2"])
def test_a_uniformly_heavier_robot_other_friction_or_noise_is_no_torso_error(robot, error):
    """Every link heavier or lighter alike, or the joints' friction off, leave the estimate
    within the deadband; under measurement noise it wanders, but within three of its
    standard errors. The gaits are the library's (and nominally the walk is
    momentum-friction's, bit for bit: the QP never sees the estimate)."""
    record = _walk(robot, error, "momentum-friction-torso", 6)
    ratios = _ratios(record)
    if error.noise_dq:
        errors = [plan["torso_inertia_error"] for plan in record.summary["planner"]]
        assert max(abs(r - 1.0) for r in ratios) > TORSO_RATIO_DEADBAND  # it does wander
        assert all(e is None or abs(r - 1.0) < 3 * e for r, e in zip(ratios, errors))
    else:
        assert all(abs(r - 1.0) < TORSO_RATIO_DEADBAND for r in ratios), ratios
    assert {plan["torso_swing_scale"] for plan in record.summary["planner"]} == {1.0}
    if error == ModelError():
        other = _walk(robot, error, "momentum-friction", 6)
        assert np.array_equal(record.result.impact_dq, other.result.impact_dq)
        assert np.array_equal(record.result.u, other.result.u)


def _regressor_by_hand(robot, q, dq, u) -> np.ndarray:
    """The fit's regressor (5, 8) from the generated model's pieces, in units of the model's
    values: the torso's columns, the links' scale column M_links ddq + bias, the friction's."""
    p = robot.model_params
    index = st.MODEL_PARAM
    m, c, inertia = (p[index[f"torso_{name}"]] for name in st.LINK_PARAM_FIELDS)
    ddq = robot.stance_dynamics(q, dq, u)
    links = p.copy()
    links[index["reflected_rotor_inertia"]] = 0.0
    Y = np.zeros((st.N_Q, len(st.TORSO_FIT_COLUMNS)))
    Y[:, :3] = robot.lib.torso_regressor(q, dq, ddq, p) * [m, m * c, inertia + m * c * c]
    Y[:, 3] = robot.lib.mass_matrix(q, links) @ ddq + robot.bias(q, dq)
    atan = (2 / np.pi) * np.arctan(p[index["friction_smoothing"]] * dq)
    for col, joints in ((4, (st.STANCE_HIP, st.SWING_HIP)), (6, (st.STANCE_KNEE, st.SWING_KNEE))):
        for j in joints:
            Y[j, col] = dq[j] * p[index[st.FRICTION_PARAMS[col - 4]]]
            Y[j, col + 1] = atan[j] * p[index[st.FRICTION_PARAMS[col - 3]]]
    return Y


def test_the_generated_torso_estimator_is_its_least_squares(robot):
    """Three samples of the generated `torso_estimator` against the fit written out here:
    the regressor through r's lag, the normal equations, r^T r and the samples, with
    forgetting (to 1e-9 relative)."""
    from rabbit_cbf.control.estimators import OBSERVER_GAIN, MomentumObserver
    from rabbit_cbf.control.identification import TorsoInertiaEstimator

    observer = MomentumObserver(robot, np.zeros(st.N_Q))
    estimator = TorsoInertiaEstimator(robot, observer, sample_ticks=1)
    estimator.start()
    library = GaitLibrary.load()
    q, dq = library.periodic_state(0.45)
    rng = np.random.default_rng(3)
    lag, keep = estimator.lag, estimator.keep
    assert lag == pytest.approx(OBSERVER_GAIN * 1e-3)  # one tick of r's discrete lag
    n = len(st.TORSO_FIT_COLUMNS)
    Yf, A, b, rr = np.zeros((st.N_Q, n)), np.zeros((n, n)), np.zeros(n), 0.0
    for k in range(3):
        qk, dqk = q + 0.02 * k, dq * (1 + 0.1 * k)
        u = rng.normal(0, 20, st.N_U)
        observer.r[:] = rng.normal(0, 3, st.N_Q)
        estimator.update(qk, dqk, u)
        Yf = Yf + lag * (_regressor_by_hand(robot, qk, dqk, u) - Yf)
        A, b = keep * A + Yf.T @ Yf, keep * b - Yf.T @ observer.r
        rr = keep * rr + observer.r @ observer.r
    assert np.abs(Yf).max() > 1.0  # N m: the test means something
    fit = estimator.fit_state()
    for name, want in (("regressor_filtered", Yf), ("normal_matrix", A), ("normal_vector", b),
                       ("residual_squares", rr)):
        assert np.allclose(fit[name], want, rtol=1e-9, atol=1e-9 * np.abs(want).max()), name
    assert fit["samples"] == pytest.approx(1 + keep + keep**2)


def test_the_estimate_of_an_exact_residual_is_its_ratio_with_no_error(robot):
    """A residual made exactly of the fit's regressor through its lag, r = -Y_f rho, for a
    torso 30% heavier about the hip beyond a robot 10% heavier throughout: the estimate is
    (1.1 + 0.3) / 1.1 = 1.273 to the ridge prior's pull (measured 1.1% over these 400
    samples; the unregularized solve is exact), its standard error small. The samples are
    taken every 5th update (4 of 5 are skipped), and a relabel swaps the filtered
    regressor's rows with the legs."""
    from rabbit_cbf.control.estimators import MomentumObserver
    from rabbit_cbf.control.identification import TorsoInertiaEstimator

    observer = MomentumObserver(robot, np.zeros(st.N_Q))
    estimator = TorsoInertiaEstimator(robot, observer)
    estimator.start()
    assert estimator.estimate() == (1.0, float("inf"))  # no data: the model's, unknown
    rho = np.zeros(len(st.TORSO_FIT_COLUMNS))
    rho[st.TORSO_FIT_COLUMNS.index("torso_hip_inertia")] = 0.3
    rho[st.TORSO_FIT_COLUMNS.index("link_scale")] = 0.1
    library = GaitLibrary.load()
    alpha, tb, _ = library.interpolate(0.45, 1.0, 0.45)
    poses = poses_on_gait(alpha, tb, n=400)
    rng = np.random.default_rng(5)
    Yf = np.zeros((st.N_Q, len(rho)))
    for q in poses:
        dq = rng.normal(0, 1.0, st.N_Q)
        u = rng.normal(0, 30, st.N_U)
        Yf_next = Yf + estimator.lag * (_regressor_by_hand(robot, q, dq, u) - Yf)
        observer.r[:] = -Yf_next @ rho
        for _ in range(estimator.sample_ticks):  # only the last one samples
            estimator.update(q, dq, u)
        Yf = Yf_next
    assert np.allclose(estimator.fit_state()["regressor_filtered"], Yf, rtol=1e-9, atol=1e-9)
    ratio, error = estimator.estimate()
    fit = estimator.fit_state()
    exact = np.linalg.solve(fit["normal_matrix"], fit["normal_vector"])
    assert np.allclose(exact, rho, atol=1e-6)
    assert ratio == pytest.approx(1.4 / 1.1, rel=0.02)
    assert error < 0.005
    before = estimator.fit_state()["regressor_filtered"]
    estimator.relabel()
    assert np.array_equal(estimator.fit_state()["regressor_filtered"],
                          before[list(st.RELABEL_PERMUTATION)])
