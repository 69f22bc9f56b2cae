"""CLF-QP with torque saturation (paper eq. 13-20) on the reused Clarabel solver."""

from __future__ import annotations

import json

import clarabel
import numpy as np
import pytest

from rabbit_model import parameters as par
from rabbit_cbf.control import qp as qpmod
from rabbit_cbf.control.qp import clarabel_backend
from rabbit_model import state as st
from rabbit_cbf.control.clf import ResClf, transverse_dynamics
from rabbit_cbf.control import ClfQp, QpProblem, QpTuning, VirtualConstraints
from rabbit_cbf.gaits.gait import Gait
from rabbit_cbf.runs import ControllerSpec, StartState, Walk, WalkSpec
from rabbit_cbf.runs.summary import summarize
from rabbit_cbf.sim.hybrid import HybridSimulator

U_MAX = par.TORQUE_LIMIT


@pytest.fixture(scope="module")
def gait():
    return Gait.load()


def perturbed_start(gait, tilt, velocity_scale):
    q0 = gait.q_plus.copy()
    q0[st.TORSO] += tilt
    return q0, gait.dq_plus * velocity_scale


@pytest.fixture(scope="module")
def clf_walk50(robot, gait, tmp_path_factory):
    """50 clf-qp steps from the perturbed start of the io-pd test (torso +0.05, dq +10%)."""
    out = tmp_path_factory.mktemp("clf50")
    q0, dq0 = perturbed_start(gait, 0.05, 1.1)
    spec = WalkSpec(controller=ControllerSpec("clf-qp"), steps=50, start=StartState(q0, dq0))
    record = Walk(spec, robot, gait).run(out, figures=False)
    return record.result, record.summary, out


@pytest.fixture(scope="module")
def hard_walk(robot, gait):
    """A recorded 10-step clf-qp walk whose first steps drive a torque to the limit
    (torso +0.08 rad, velocities +10%), so the torque rows are active on some ticks."""
    q0, dq0 = perturbed_start(gait, 0.08, 1.1)
    result = HybridSimulator(robot).run(ClfQp(robot, gait), q0, dq0, 10)
    assert result.completed, result.failure
    return result


# --- the RES-CLF ----------------------------------------------------------------------------
def test_res_clf_solves_the_riccati_equation():
    clf = ResClf(epsilon=0.05, q_weight=2.0)
    F, G = transverse_dynamics()
    P = clf.P
    residual = F.T @ P + P @ F - P @ G @ G.T @ P + 2.0 * np.eye(8)
    assert np.abs(residual).max() < 1e-10
    assert np.linalg.eigvalsh(clf.P_eps).min() > 0
    scale = np.diag(np.r_[np.full(4, 1 / 0.05), np.ones(4)])
    assert np.allclose(clf.P_eps, scale @ P @ scale, rtol=1e-14)
    assert clf.rate == pytest.approx(2.0 / np.linalg.eigvalsh(P).max() / 0.05, rel=1e-14)
    # The fallback law is the Riccati loop slowed by eps: its poles are the Riccati loop's / eps.
    slow = np.sort_complex(np.linalg.eigvals(F - G @ clf.feedback_gain))
    fast = np.sort_complex(np.linalg.eigvals(F - G @ (G.T @ P)) / 0.05)
    assert np.allclose(slow, fast, atol=1e-8) and slow.real.max() < 0


@pytest.mark.parametrize("kwargs, message", [
    ({"epsilon": 0.0}, "epsilon must be"), ({"epsilon": float("nan")}, "epsilon must be"),
    ({"q_weight": -1.0}, "q_weight must be"), ({"clf_rate": 0.0}, "clf_rate must be")])
def test_res_clf_refuses_bad_parameters(kwargs, message):
    with pytest.raises(ValueError, match=message):
        ResClf(**kwargs)


# --- the generated QP data ------------------------------------------------------------------
def _rows_by_hand(vc_out, clf, slack_coefficient, u_max):
    """The QP rows of paper eq. 19-20 in numpy, then row-normalised: (A (9, 5), b (9,))."""
    eta = np.r_[vc_out["y"], vc_out["dy"]]
    F, G = transverse_dynamics()
    P = clf.P_eps
    V, LfV, LgV = eta @ P @ eta, eta @ (F.T @ P + P @ F) @ eta, 2 * eta @ P @ G
    L_inv = np.linalg.inv(vc_out["LgLf_y"])
    u_star = vc_out["u_star"]
    A = np.zeros((9, 5))
    A[0, :4], A[0, 4] = LgV, slack_coefficient
    A[1:5, :4], A[5:, :4] = L_inv, -L_inv
    b = np.r_[-LfV - clf.rate * V, u_max - u_star, u_star + u_max]
    norm = np.linalg.norm(A, axis=1)
    return A / norm[:, None], b / norm


@pytest.mark.parametrize("relaxed", [True, False])
def test_generated_qp_data_equals_the_formulas(robot, gait, hard_walk, relaxed):
    """At 50 states of a walk: A (in CSC order) and b equal eq. 19-20 built by hand."""
    ctrl = ClfQp(robot, gait, tuning=QpTuning(relaxed=relaxed))
    vc = VirtualConstraints(robot, gait)
    for q, dq in zip(hard_walk.q[::150], hard_walk.dq[::150]):
        problem = ctrl.evaluate(q, dq)
        A_hand, b_hand = _rows_by_hand(vc.evaluate(q, dq), ctrl.clf,
                                       -1.0 if relaxed else 0.0, U_MAX)
        A = ctrl.qp.A_matrix(problem.A_data).toarray()
        assert np.allclose(A, A_hand, rtol=1e-9, atol=1e-12)
        assert np.allclose(problem.b, b_hand, rtol=1e-9, atol=1e-9)
        assert problem.data_sum[0] == pytest.approx(problem.A_data.sum() + problem.b.sum(),
                                                    rel=1e-12)


def test_qp_sparsity_layout():
    indptr, indices = st.qp_sparsity(9)
    assert indptr == (0, 9, 18, 27, 36, 37)
    assert indices[-1] == st.CLF_ROW and len(indices) == 37
    assert len(st.CLF_QP_ROWS) == 9


# --- the solver wrapper ---------------------------------------------------------------------
def test_every_clarabel_status_is_mapped():
    members = [getattr(clarabel.SolverStatus, n) for n in dir(clarabel.SolverStatus)
               if not n.startswith("_")]
    statuses = [m for m in members if isinstance(m, clarabel.SolverStatus)]
    assert len(statuses) >= 12
    assert set(statuses) == set(clarabel_backend.STATUS_NAMES)
    assert set(clarabel_backend.STATUS_MAP) == set(clarabel_backend.STATUS_NAMES.values())
    assert set(clarabel_backend.STATUS_MAP.values()) <= set(range(len(qpmod.OUTCOMES)))
    assert len(set(qpmod.OUTCOMES)) == len(qpmod.OUTCOMES)


def test_reused_qp_refuses_what_clarabel_would_mishandle(robot, gait):
    ctrl = ClfQp(robot, gait)
    A, b = ctrl.problem.A_data.copy(), ctrl.problem.b.copy()
    bad = A.copy()
    bad[3] = np.nan
    with pytest.raises(ValueError, match="finite data"):
        clarabel_backend.ClarabelQp(QpProblem.from_data(ctrl.problem.H, bad, b))
    settings = clarabel_backend.solver_settings()
    settings.presolve_enable = True
    with pytest.raises(ValueError, match="presolve_enable"):
        clarabel_backend.ClarabelQp(QpProblem.from_data(ctrl.problem.H, A, b), settings)
    assert ctrl.qp.update(bad, b) is False  # non-finite data never reaches the solver
    with pytest.raises(ValueError, match="slack_penalty"):
        qpmod.cost_matrix(0.0)
    with pytest.raises(ValueError, match="output_weights"):
        qpmod.cost_matrix(1e6, [1.0, 1.0, 1.0])
    with pytest.raises(ValueError, match="output_weights"):
        qpmod.cost_matrix(1e6, [1.0, 0.0, 1.0, 1.0])
    assert np.array_equal(qpmod.cost_matrix(1e6, [1.0, 2.0, 3.0, 4.0]).diagonal(),
                          [2.0, 4.0, 6.0, 8.0, 2e6])


# --- acceptance -----------------------------------------------------------------------------
@pytest.mark.slow
def test_fifty_clf_qp_steps_converge_to_the_gait(clf_walk50, robot, gait):
    """Like io-pd: every step valid, converging to the 0.45 m orbit, |u| <= 150 every tick."""
    result, summary, _ = clf_walk50
    assert summary["completed"], summary["failure"]
    assert all(s["valid"] for s in summary["steps"])
    assert np.abs(result.u).max() <= U_MAX
    assert summary["qp"]["failures"] == 0 and summary["qp"]["ticks"] == len(result.t)
    # The QP holds the outputs on the constraints, so the step length is right from the start
    # (0.4503 m); the extra speed shows in the step durations (0.51 s at first) and decays
    # through the zero dynamics back to the gait's period.
    lengths = np.array([s["step_length"] for s in summary["steps"]])
    durations = np.array([s["duration"] for s in summary["steps"]])
    assert gait.period - durations[0] > 0.2, "the perturbation should be visible at first"
    assert np.abs(durations[-10:] - gait.period).max() < 0.005, durations
    assert np.abs(lengths - 0.45).max() < 1e-3, lengths
    assert np.abs(result.impact_q[-1] - result.impact_q[-2]).max() < 1e-6
    assert np.abs(result.impact_dq[-1] - result.impact_dq[-2]).max() < 1e-5


def test_clf_qp_walk_files(clf_walk50):
    out = clf_walk50[2]
    on_disk = json.loads((out / "summary.json").read_text())
    qp = on_disk["qp"]
    assert on_disk["controller"] == "clf-qp"
    assert qp["outcomes"] == {"solved": qp["ticks"]}
    assert 0 < qp["solve_us"]["median"] <= qp["solve_us"]["p99"] <= qp["solve_us"]["max"]
    traj = np.load(out / "trajectory.npz")
    n = traj["t"].shape[0]
    assert traj["qp_outcome"].shape == (n,) and np.all(traj["qp_outcome"] == qpmod.SOLVED)
    assert traj["qp_slack"].shape == (n,) and traj["clf_V"].shape == (n,)
    # The CLF does its job: V at the end of the walk is orders of magnitude below the start.
    assert traj["clf_V"][-500:].max() < 1e-3 * traj["clf_V"][:50].max()


def _fresh_torque(ctrl):
    assert ctrl.qp.solve_fresh() == qpmod.SOLVED
    u = ctrl.problem.u_star + ctrl.problem.LgLf_inv @ ctrl.qp.x[:4]
    return np.clip(u, -U_MAX, U_MAX)


@pytest.mark.slow
def test_reused_solver_equals_a_freshly_built_one_on_every_tick(robot, gait, hard_walk):
    """Replaying the recorded walk: reused+updated solver vs new solver, within 1e-4 N m."""
    ctrl = ClfQp(robot, gait)
    worst, at_limit = 0.0, 0
    for q, dq in zip(hard_walk.q, hard_walk.dq):
        u_fast = ctrl(q, dq).copy()
        assert ctrl.log.outcome[-1] == qpmod.SOLVED
        worst = max(worst, np.abs(u_fast - _fresh_torque(ctrl)).max())
        at_limit += np.abs(u_fast).max() >= U_MAX - 1e-3
    print(f"{len(hard_walk.t)} ticks, {at_limit} at the torque limit, worst |du| {worst:.1e} N m")
    assert at_limit > 10, "the walk should exercise the torque rows"
    assert worst <= 1e-4


def test_kkt_conditions_on_every_tick(robot, gait, hard_walk):
    """Optimality checked from the data, not from the solver's status. With s = b - A x:
    primal feasibility s >= -1e-9, dual feasibility z >= -1e-9, complementarity
    max |z_i s_i| <= 1e-7 max(1, f) (f = 1/2 x^T H x, the objective: the gap is relative,
    and f reaches 1e2 where mu is large), stationarity |H x + A^T z|_inf <= 1e-8 max(1,
    |H x|_inf). Measured worst over this walk: 0, 0, 6e-9, 1e-10. For a convex QP these KKT
    conditions are sufficient: x is the minimiser."""
    ctrl = ClfQp(robot, gait)
    active_torque = active_clf = 0
    for q, dq in zip(hard_walk.q, hard_walk.dq):
        ctrl(q, dq)
        qp = ctrl.qp
        A = qp.A_matrix(ctrl.problem.A_data).toarray()
        x, z = qp.x, qp.z
        slack = ctrl.problem.b - A @ x
        objective = 0.5 * x @ (qp.H @ x)
        assert slack.min() >= -1e-9
        assert z.min() >= -1e-9
        assert np.abs(z * slack).max() <= 1e-7 * max(1.0, objective)
        assert np.abs(qp.H @ x + A.T @ z).max() <= 1e-8 * max(1.0, np.abs(qp.H @ x).max())
        active_torque += (z[1:] > 1e-3).any()
        active_clf += z[0] > 1e-3
    assert active_torque > 10 and active_clf > 1000, (active_torque, active_clf)


def test_infeasible_qp_gives_the_fallback_and_a_failed_tick(robot, gait):
    """The hard CLF condition (eq. 16, no d1) with the torque limits, far from the orbit: no
    torque meets it. The tick is retried with a fresh solver, then falls back to the saturated
    eps-scaled Riccati feedback; nothing raises."""
    ctrl = ClfQp(robot, gait, tuning=QpTuning(relaxed=False))
    q, dq = gait.q_plus.copy(), gait.dq_plus.copy()
    q[st.SWING_HIP] += 0.2
    dq[:4] += 2.0
    u = ctrl(q, dq)
    report = ctrl.report()
    assert report["failures"] == 1 and report["fresh_solves"] == 1
    assert report["outcomes"] == {"infeasible": 1}
    assert ctrl.qp.raw_status == "primal_infeasible"
    vc = VirtualConstraints(robot, gait).evaluate(q, dq)
    eta = np.r_[vc["y"], vc["dy"]]
    expected = np.clip(vc["u_star"] + np.linalg.solve(vc["LgLf_y"], -ctrl.clf.feedback_gain @ eta),
                       -U_MAX, U_MAX)
    assert np.allclose(u, expected, rtol=1e-9, atol=1e-9)
    assert np.isnan(report["per_tick"]["qp_slack"][0])
    # The relaxed CLF-QP of the same state is feasible (d1 absorbs what the torques cannot).
    relaxed = ClfQp(robot, gait)
    relaxed(q, dq)
    assert relaxed.report()["failures"] == 0


def test_failed_ticks_reach_the_walk_summary(robot, gait):
    ctrl = ClfQp(robot, gait, tuning=QpTuning(relaxed=False))
    q0, dq0 = gait.q_plus.copy(), gait.dq_plus.copy()
    q0[st.SWING_HIP] += 0.2
    dq0[:4] += 2.0
    result = HybridSimulator(robot).run(ctrl, q0, dq0, 1)
    summary = summarize(result, scenario="nominal", controller="clf-qp", seed=None,
                        wall_time=1.0)
    assert summary["qp"]["failures"] >= 1
    assert summary["qp"]["outcomes"]["infeasible"] >= 1
    assert np.abs(result.u).max() <= U_MAX


def test_non_finite_state_gives_zero_torque_not_an_exception(robot, gait):
    ctrl = ClfQp(robot, gait)
    q = gait.q_plus.copy()
    q[0] = np.nan
    u = ctrl(q, gait.dq_plus)
    assert np.array_equal(u, np.zeros(4))
    assert ctrl.report()["outcomes"] == {"non_finite_data": 1}
    assert ctrl.log.fresh_solves == 0  # never handed to a solver


def test_clf_qp_parameters_are_checked(robot, gait):
    with pytest.raises(ValueError, match="torque_limit"):
        ClfQp(robot, gait, torque_limit=-1.0)
    with pytest.raises(ValueError, match="slack_penalty"):
        ClfQp(robot, gait, tuning=QpTuning(slack_penalty=float("inf")))


# --- command line ---------------------------------------------------------------------------
def test_cli_walk_clf_qp(tmp_path):
    from rabbit_cbf.cli import main

    assert main(["walk", "--controller", "clf-qp", "--steps", "2", "--out", str(tmp_path)]) == 0
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["controller"] == "clf-qp" and summary["qp"]["ticks"] > 1000


@pytest.mark.slow
def test_cli_bench_writes_bench_json(tmp_path):
    from rabbit_cbf.cli import main

    assert main(["bench", "--ticks", "1500", "--out", str(tmp_path)]) == 0
    bench = json.loads((tmp_path / "bench.json").read_text())
    assert bench["n_ticks"] >= 1500
    for key in ("tick_us", "eval_us", "update_us", "solve_us", "baseline_tick_us"):
        r = bench[key]
        assert 0 < r["median"] <= r["p99"] <= r["max"], key
    assert bench["ratio_baseline_over_tick"] == pytest.approx(
        bench["baseline_tick_us"]["median"] / bench["tick_us"]["median"])
    # The baseline solves the same QP: its torques agree with the fast path's.
    assert bench["max_torque_difference_fast_vs_baseline"] < 1e-4
    assert bench["baseline_failures"] == 0 and bench["fast_outcomes"] == {
        "solved": bench["n_ticks"]}
    cbf = bench["clf_cbf_qp"]
    assert cbf["rows"] == 17 and cbf["all_steps_on_their_footholds"] and cbf["failures"] == 0
    assert 0 < cbf["tick_us"]["median"] <= cbf["tick_us"]["p99"]


def test_answer_function_reads_the_qp_data_in_place(robot, gait, lib):
    """The answer function shares the QP data buffers (no copies); a wrong buffer is refused."""
    ctrl = ClfQp(robot, gait)
    ctrl(gait.q_plus, gait.dq_plus)
    problem = ctrl.problem
    names = problem.answer.input_names
    assert np.shares_memory(problem.answer.inputs[names.index("A_data")], problem.A_data)
    assert np.shares_memory(problem.answer.inputs[names.index("LgLf_inv")], problem.LgLf_inv)
    answer = lib.bind("clf_qp_answer")
    with pytest.raises(ValueError, match="column-major"):
        answer.share_input(names.index("b"), np.zeros(5))
    with pytest.raises(ValueError, match="column-major"):
        answer.share_input(names.index("LgLf_inv"), np.zeros((4, 4)))  # C order, not F
