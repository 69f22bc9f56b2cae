"""The QP seam: every backend's statuses mapped, DAQP against a fresh Clarabel solve on every
tick of a real library walk, and the KKT conditions of DAQP's answers."""

from __future__ import annotations

import numpy as np
import pytest

from rabbit_cbf.control import qp as qpmod
from rabbit_model import state as st
from rabbit_cbf.control import QpProblem
from rabbit_cbf.control.qp import clarabel_backend, daqp_backend
from rabbit_cbf.runs import ControllerSpec, TerrainSpec, Walk, WalkSpec



def tight_settings():
    """Clarabel's robust settings with its tolerances at 1e-12 (reduced ones 1e-10)."""
    settings = clarabel_backend.robust_settings(200)
    settings.tol_gap_abs = settings.tol_gap_rel = settings.tol_feas = 1e-12
    settings.tol_ktratio = 1e-10
    settings.reduced_tol_gap_abs = settings.reduced_tol_gap_rel = 1e-10
    settings.reduced_tol_feas = 1e-10
    return settings


def test_every_daqp_exit_flag_is_mapped():
    assert set(daqp_backend.STATUS_MAP) == set(daqp_backend.STATUS_NAMES.values())
    assert set(daqp_backend.STATUS_NAMES) == {1, 2, 4, -1, -2, -3, -4, -5, -6, -7, -8}
    assert daqp_backend.STATUS_MAP["optimal"] == qpmod.SOLVED
    assert [k for k, v in daqp_backend.STATUS_MAP.items() if v == qpmod.SOLVED] == ["optimal"]
    assert daqp_backend.status_name(-99) == "unknown_-99"
    # A backend on a small feasible QP (x = 0 is its answer); an unknown status is OTHER.
    A_data = np.random.default_rng(0).normal(size=st.N_U * 9 + 1)
    backend = daqp_backend.DaqpQp(QpProblem.from_data(qpmod.cost_matrix(1e6), A_data,
                                                      np.ones(9)))
    assert backend.accept("unknown_-99", None, None, 0) == qpmod.OTHER
    assert backend.raw_status == "unknown_-99"


def test_unknown_backend_is_refused():
    with pytest.raises(ValueError, match="unknown QP backend 'osqp'"):
        ControllerSpec("clf-cbf-qp", qp_backend="osqp")
    with pytest.raises(ValueError, match="io-pd solves no QP"):
        ControllerSpec("io-pd", qp_backend="daqp")


@pytest.fixture(scope="module")
def compared(robot):
    """A 30-step clf-cbf-qp library walk over random footholds (seed 3) on DAQP; on every tick
    the same QP data is also solved by a freshly built Clarabel solver, and DAQP's answer and
    multipliers are kept for the KKT checks."""
    from rabbit_cbf.gaits.gait import Gait

    gait = Gait.load()
    walk = Walk(WalkSpec(TerrainSpec("footholds", seed=3),
                         ControllerSpec("clf-cbf-qp", qp_backend="daqp"), steps=30), robot, gait)
    ctrl = walk.controller
    problem = ctrl.problem
    ref = clarabel_backend.ClarabelQp(QpProblem.from_data(problem.H, problem.A_data, problem.b))
    tight = clarabel_backend.ClarabelQp(QpProblem.from_data(problem.H, problem.A_data,
                                                            problem.b),
                                        fresh_settings=tight_settings())
    rows = []
    solve = ctrl.__class__.__call__

    def tick(q, dq):
        u = solve(ctrl, q, dq)
        code = ctrl.log.outcome[-1]
        x = ctrl.qp.x if code == qpmod.SOLVED else None
        lam = ctrl.qp.z if code == qpmod.SOLVED else None
        A, b = problem.A_dense(), problem.b.copy()
        answers = []
        for reference in (ref, tight):
            reference.update(problem.A_data.copy(), problem.b.copy())
            ref_code = reference.solve_fresh()
            answers += [ref_code, None if ref_code != qpmod.SOLVED else np.clip(
                problem.u_star + problem.LgLf_inv @ reference.x[: st.N_U], -ctrl.torque_limit,
                ctrl.torque_limit)]
        rows.append((code, u.copy(), x, lam, A, b, *answers))
        return u

    class Calling:  # the simulator calls controller(q, dq); route it through `tick`
        def __getattr__(self, name):
            return getattr(ctrl, name)

        def __call__(self, q, dq):
            return tick(q, dq)

    walk.controller = Calling()
    summary = walk.run(figures=False).summary
    return summary, rows


@pytest.mark.slow
def test_daqp_equals_a_fresh_clarabel_solve_on_every_tick(compared):
    """Every tick, DAQP against two freshly built Clarabel solvers on the same data.

    Measured (seed 3, 28,436 ticks): DAQP solved every tick. Clarabel with the controllers'
    robust settings (tolerances 1e-9) is `solved` on 26,959 ticks, where the torques differ by
    at most 1.9e-5 N m (99.9th percentile 8.6e-8), and only `inaccurate` (1,456) or
    `numerical_error` (20) on the rest, never infeasible. With 1e-12 tolerances Clarabel
    reaches them on 12,434 ticks, and there the two agree to 1.8e-8 N m. So the 1e-5 N m
    differences are Clarabel's tolerance, not DAQP's: DAQP's answers meet the KKT conditions
    to 1e-9 on every tick (the next test)."""
    summary, rows = compared
    assert summary["completed"] and len(rows) > 20_000
    default_diff, tight_diff, tight_solved = [], [], 0
    for code, u, _, _, _, _, ref_code, u_ref, tight_code, u_tight in rows:
        assert code == qpmod.SOLVED
        assert ref_code in (qpmod.SOLVED, qpmod.INACCURATE, qpmod.NUMERICAL_ERROR)
        if ref_code == qpmod.SOLVED:
            default_diff.append(float(np.abs(u - u_ref).max()))
        if tight_code == qpmod.SOLVED:
            tight_solved += 1
            tight_diff.append(float(np.abs(u - u_tight).max()))
    print(f"DAQP vs fresh Clarabel: {len(rows)} ticks, Clarabel solved {len(default_diff)}, "
          f"max |du| {max(default_diff):.2g} N m (99.9th pct "
          f"{np.percentile(default_diff, 99.9):.2g}); at 1e-12 solved {tight_solved}, max "
          f"{max(tight_diff):.2g} N m")
    assert len(default_diff) > 0.9 * len(rows) and max(default_diff) <= 5e-5
    assert np.percentile(default_diff, 99.9) <= 1e-6
    assert tight_solved > 0.3 * len(rows) and max(tight_diff) <= 1e-6


def test_kkt_conditions_of_daqp_answers_on_every_tick(compared):
    """min 1/2 x^T H x s.t. A x <= b: A x <= b + 1e-9, lam >= -1e-9, |lam_i s_i| <= 1e-7,
    |H x + A^T lam| <= 1e-8 max(1, |H x|) (DAQP's multipliers: lam >= 0 at upper bounds)."""
    _, rows = compared
    H = qpmod.cost_matrix(1e6)  # the controllers' default slack penalty
    active = 0
    for code, _, x, lam, A, b, *_ in rows:
        if code != qpmod.SOLVED:
            continue
        s = b - A @ x
        assert s.min() >= -1e-9
        assert lam.min() >= -1e-9
        assert np.abs(lam * s).max() <= 1e-7 * max(1.0, float(np.abs(b).max()))
        Hx = H @ x
        assert np.abs(Hx + A.T @ lam).max() <= 1e-8 * max(1.0, float(np.abs(Hx).max()))
        active += int((lam > 1e-9).any())
    assert active > 1000  # the rows do bind: the check is not vacuous


@pytest.mark.slow
def test_clarabel_without_far_rows_equals_a_fresh_solve_of_the_true_qp(robot):
    """The reused Clarabel solver gets the rows that cannot bind as 0 x <= 1
    (`clarabel_backend.FAR_ROW_FACTOR`); on every tick of a 10-step library walk over footholds its
    torque equals a freshly built solver's on the true rows (both at Clarabel's 1e-9), and
    such rows do occur. (The fresh solver, on the true rows, stops short of 1e-9 on some
    ticks: `almost_solved` or `numerical_error`; those ticks are not compared.)"""
    from rabbit_cbf.gaits.gait import Gait

    gait = Gait.load()
    walk = Walk(WalkSpec(TerrainSpec("footholds", seed=1), ControllerSpec("clf-cbf-qp"),
                         steps=10), robot, gait)
    ctrl = walk.controller
    problem = ctrl.problem
    ref = clarabel_backend.ClarabelQp(QpProblem.from_data(problem.H, problem.A_data, problem.b))
    worst, far_ticks, n, unsolved = 0.0, 0, 0, []
    solve = ctrl.__class__.__call__

    class Calling:
        def __getattr__(self, name):
            return getattr(ctrl, name)

        def __call__(self, q, dq):
            nonlocal worst, far_ticks, n
            bound = ctrl.qp.far_bound()  # from the last tick's answer
            u = solve(ctrl, q, dq)
            far_ticks += bool((problem.b > bound).any())
            ref.update(problem.A_data.copy(), problem.b.copy())
            assert ctrl.log.outcome[-1] == qpmod.SOLVED
            n += 1
            if ref.solve_fresh() != qpmod.SOLVED:  # the true rows' bad scaling, see above
                unsolved.append(ref.raw_status)
                return u
            u_ref = np.clip(problem.u_star + problem.LgLf_inv @ ref.x[: st.N_U],
                            -ctrl.torque_limit, ctrl.torque_limit)
            worst = max(worst, float(np.abs(u - u_ref).max()))
            return u

    walk.controller = Calling()
    summary = walk.run(figures=False).summary
    assert summary["completed"] and summary["qp"]["fresh_solves"] == 0
    assert far_ticks > n // 2
    assert len(unsolved) <= n // 10, set(unsolved)  # measured: see the assertion message
    assert worst <= 1e-4, worst


@pytest.mark.parametrize("qp_function", ["clf_qp", "clf_cbf_qp"])
def test_generated_far_row_filter_equals_the_numpy_rule(lib, qp_function):
    """`<qp>_far_rows` (the C filter the controllers hand Clarabel) writes exactly the rows
    with b > max(floor, factor * max|x_prev|) as 0 x <= 1, as `ClarabelQp`'s own numpy path
    does, on seeded random data where some rows are far and some are not."""
    far_fn = lib.bind(f"{qp_function}_far_rows")
    n_rows = far_fn.input_shapes[1][0]
    rng = np.random.default_rng(3)
    H = qpmod.cost_matrix(1e6)
    n_far = n_kept = 0
    for _ in range(20):
        A_data = rng.normal(size=far_fn.input_shapes[0][0])
        b = 10.0 ** rng.uniform(-2, 3, n_rows) * rng.choice([-1, 1], n_rows)
        x_prev = rng.normal(scale=rng.choice([0.01, 1.0, 30.0]), size=st.N_QP_VARIABLES)
        A_kept, b_kept = far_fn(A_data, b, x_prev, clarabel_backend.ClarabelQp.far_params)
        qp = clarabel_backend.ClarabelQp(QpProblem.from_data(H, A_data, np.abs(b)))
        qp.x_list = list(x_prev)
        sent = {}
        qp.solver = type("Spy", (), {"update": lambda self, A, b: sent.update(A=A, b=b)})()
        assert qp.update(A_data, b)  # (finite) data goes to the solver, rows filtered
        far = b > qp.far_bound()
        n_far, n_kept = n_far + far.sum(), n_kept + (~far).sum()
        assert np.array_equal(A_kept, sent["A"]) and np.array_equal(b_kept, sent["b"])
        assert np.all(b_kept[far] == 1.0) and np.array_equal(b_kept[~far], b[~far])
    assert n_far > 20 and n_kept > 20  # both kinds of row were tested


def test_daqp_c_api_is_verified_before_use(monkeypatch):
    """The C structs mirror DAQP 0.11.0: the defaults read back through them are DAQP's
    documented ones, and another daqp version or a layout that reads back wrong is refused."""
    daqp_backend.c_api.cache_clear()
    daqp_backend.c_api()  # the installed, pinned daqp passes
    wrong = dict(daqp_backend.DEFAULT_SETTINGS, iter_limit=123)
    monkeypatch.setattr(daqp_backend, "DEFAULT_SETTINGS", wrong)
    daqp_backend.c_api.cache_clear()
    with pytest.raises(daqp_backend.DaqpApiMismatch, match="default settings read back"):
        daqp_backend.c_api()
    monkeypatch.undo()
    monkeypatch.setattr(daqp_backend.importlib.metadata, "version", lambda name: "0.12.0")
    daqp_backend.c_api.cache_clear()
    with pytest.raises(daqp_backend.DaqpApiMismatch, match=r"daqp 0.12.0 is installed"):
        daqp_backend.c_api()
    monkeypatch.undo()
    daqp_backend.c_api.cache_clear()
    daqp_backend.c_api()
