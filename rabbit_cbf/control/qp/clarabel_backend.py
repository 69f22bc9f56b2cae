"""The Clarabel backend (the default): built once and updated every tick.

The QP of `rabbit_cbf.control.qp.base` with all rows in one nonnegative cone. `ClarabelQp`
builds one Clarabel solver at construction and, each tick, overwrites A's nonzeros and b
(`update`) and solves (`solve`). This is the only module that imports clarabel.

Clarabel pitfalls this module is designed around (Clarabel 0.11):

- Data updates need `presolve_enable = False` (the presolver may remove rows, so the solver's
  internal A would no longer match ours) and `input_sparse_dropzeros = False` (an entry that is
  zero on the first tick must keep its slot). Because presolve is off, a row must never be
  "switched off" with b = inf (the update refuses it): a row that does not apply is written as
  0 x <= 1 by the generated code.
- An updated solver keeps the equilibration (scaling) computed for its first problem, which
  can be wrong for a later, harder tick. The generated code normalises every row to unit norm
  each tick instead, and the reused solver runs without equilibration (`solver_settings`).
  Every answer is checked here, independently of the solver's word, for finiteness and primal
  feasibility (max(A x - b) <= `FEASIBILITY_TOL`). A tick whose answer is not `Solved`, or fails
  that check, is solved once more by a freshly built solver (`solve_fresh`).
- The reused solver runs lean settings (`solver_settings`); the retry runs Clarabel's robust
  defaults (`robust_settings`), so a retry differs in both scaling and numerics.
- `time_limit` counts the time of every solve since the solver was built, so a reused solver
  would eventually stop at once with MaxTime. It is therefore left unset (infinite); the work
  per tick is bounded by `max_iter` instead.

Every `clarabel.SolverStatus` is mapped explicitly in `STATUS_NAMES` and `STATUS_MAP` (a test
checks the map is complete), and only `Solved` is accepted.
"""

from __future__ import annotations

import math

import clarabel
import numpy as np
from scipy import sparse

from rabbit_model import state as st
from rabbit_cbf.control.qp import base

TOLERANCE = 1e-9
"""Clarabel's gap and feasibility tolerances (`robust_settings` says why not the default)."""
MAX_ITER = 50
"""Interior-point iterations per solve (a well-posed tick takes 5-10)."""

FAR_ROW_FLOOR = 1.0
FAR_ROW_FACTOR = 10.0
"""The reused solver gets every row with b > max(FAR_ROW_FLOOR, FAR_ROW_FACTOR * |x_prev|)
(|x_prev|: the largest entry of the last accepted answer) as 0 x <= 1. Every row has unit
norm, so a x <= |x|: a row with b above the size of this tick's answer cannot bind there,
and consecutive 1 ms ticks' answers are close (a factor of 10 of margin). An interior-point
method pays for rows far from binding in iterations: the barrier rows' b reaches 1e8-1e9 far
from their boundary (gamma h^3 with gamma up to 8e4), and torque rows sit far from their
limits most of the time. Measured on the QP data of a 10-step library walk over footholds
(seed 0, 9,427 ticks), interior-point iterations a tick: 10.8 with only b > 1e4 dropped,
6.4 with this bound, no more fresh solves, torques within the same 5e-6 of DAQP's.
Dropping a row only relaxes the QP, so the independent answer check (on the true rows)
catches a tick where a dropped row should have bound (a jump of the answer, e.g. at a step's
first tick), and the fresh retry solves the true problem: the answer is always the true
QP's."""

STATUS_NAMES = {
    clarabel.SolverStatus.Solved: "solved",
    clarabel.SolverStatus.AlmostSolved: "almost_solved",
    clarabel.SolverStatus.PrimalInfeasible: "primal_infeasible",
    clarabel.SolverStatus.DualInfeasible: "dual_infeasible",
    clarabel.SolverStatus.AlmostPrimalInfeasible: "almost_primal_infeasible",
    clarabel.SolverStatus.AlmostDualInfeasible: "almost_dual_infeasible",
    clarabel.SolverStatus.MaxIterations: "max_iterations",
    clarabel.SolverStatus.MaxTime: "max_time",
    clarabel.SolverStatus.NumericalError: "numerical_error",
    clarabel.SolverStatus.InsufficientProgress: "insufficient_progress",
    clarabel.SolverStatus.CallbackTerminated: "callback_terminated",
    clarabel.SolverStatus.Unsolved: "unsolved",
}
"""Clarabel status -> its name (`raw_status`)."""
_OUTCOME_OF_NAME = {
    "solved": base.SOLVED, "almost_solved": base.INACCURATE,
    "primal_infeasible": base.INFEASIBLE, "almost_primal_infeasible": base.INFEASIBLE,
    "dual_infeasible": base.UNBOUNDED, "almost_dual_infeasible": base.UNBOUNDED,
    "max_iterations": base.ITERATION_LIMIT, "max_time": base.ITERATION_LIMIT,
    "numerical_error": base.NUMERICAL_ERROR, "insufficient_progress": base.NUMERICAL_ERROR,
    "callback_terminated": base.OTHER, "unsolved": base.OTHER,
}
STATUS_MAP = {name: _OUTCOME_OF_NAME[name] for name in STATUS_NAMES.values()}
"""Clarabel status name -> the solver-independent outcome (`base.OUTCOMES`). Only "solved" is
accepted."""


def solver_settings(max_iter: int = MAX_ITER) -> clarabel.DefaultSettings:
    """Lean Clarabel settings for the reused, every-tick solver.

    Besides the update requirements (module docstring):
    - equilibration off: the generated code gives every row unit norm each tick, which is the
      scaling that matters here, while Clarabel's own would be computed once and then go stale;
    - static regularisation off: H is positive definite, so the KKT matrix [[H, A^T], [A, -W]]
      is quasi-definite and its LDL^T factorisation exists without it;
    - iterative refinement off: the 14x14 KKT solves of unit-norm rows do not need it;
    - max_step_fraction 0.999 (default 0.99): a bolder step towards the cone boundary.
    Measured on the first 2,560 ticks of the benchmark walk, against `robust_settings` on the
    same reused solver: 8.26 interior-point iterations a tick instead of 8.35, torques within
    7.6e-8 N m, update + solve 33-35 us instead of 40 us (median). A tick the lean solver
    cannot answer is retried with `robust_settings`.
    """
    settings = robust_settings(max_iter)
    settings.equilibrate_enable = False
    settings.static_regularization_enable = False
    settings.iterative_refinement_enable = False
    settings.max_step_fraction = 0.999
    return settings


def robust_settings(max_iter: int = MAX_ITER) -> clarabel.DefaultSettings:
    """Clarabel's defaults (equilibration, regularisation, iterative refinement on), quiet,
    updatable, with tolerances tightened from 1e-8 to `TOLERANCE`.

    Why tighter: where a torque row switches between active and inactive the QP is degenerate
    (its multiplier passes through zero), and there two solvers stopping at 1e-8 gave torques
    up to 1.3e-4 N m apart on the hard benchmark walk (each ~1e-4 from a 1e-12 solution). At
    1e-9 the worst difference is 2.3e-5 N m, for 0.2 more iterations per tick (measured).
    """
    settings = clarabel.DefaultSettings()
    settings.verbose = False
    settings.presolve_enable = False
    settings.input_sparse_dropzeros = False
    settings.max_iter = max_iter
    settings.tol_gap_abs = settings.tol_gap_rel = settings.tol_feas = TOLERANCE
    settings.tol_ktratio = 100 * TOLERANCE
    return settings


class ClarabelQp(base.QpBackend):
    """One Clarabel solver for a QP of fixed structure, updated and solved every tick.

    problem: as `base.QpBackend` (H is converted to CSC once); settings: the reused solver's
    (default `solver_settings`); fresh_settings: the retry's (default `robust_settings` with
    the same max_iter); drop_far_rows: hand the rows that cannot bind (`FAR_ROW_FACTOR`) to
    the reused solver as 0 x <= 1, through the problem's generated row filter
    (`problem.row_filter`) if it has one, else in numpy. `solution` is Clarabel's raw
    result of the last solve.
    """

    name = "clarabel"
    STATUS_MAP = STATUS_MAP

    def __init__(self, problem, settings: clarabel.DefaultSettings | None = None,
                 drop_far_rows: bool = True,
                 fresh_settings: clarabel.DefaultSettings | None = None):
        super().__init__(problem)
        self.H = sparse.csc_matrix(problem.H)
        n_rows = self.n_rows
        self.drop_far_rows = bool(drop_far_rows)
        self.indptr, self.indices = (np.array(a, dtype=np.int64) for a in st.qp_sparsity(n_rows))
        self.settings = settings or solver_settings()
        if self.settings.presolve_enable or self.settings.input_sparse_dropzeros:
            # Clarabel only refuses updates once presolve has actually removed a row, i.e. on
            # the first tick with an infinite b; refuse the settings up front instead.
            raise ValueError("a reused QP needs presolve_enable = False and "
                             "input_sparse_dropzeros = False (see "
                             "rabbit_cbf.control.qp.clarabel_backend)")
        self.fresh_settings = fresh_settings or robust_settings(self.settings.max_iter)
        self._q = np.zeros(st.N_QP_VARIABLES)
        self._cones = [clarabel.NonnegativeConeT(n_rows)]
        self.solver = self._build(self.A_data, self.b)
        if not self.solver.is_data_update_allowed():
            raise RuntimeError("Clarabel refuses data updates with these settings; keep "
                               "presolve_enable and input_sparse_dropzeros False")
        self.solution = None
        self.row_filter = problem.row_filter(self.far_params)

    def A_matrix(self, A_data: np.ndarray) -> sparse.csc_matrix:
        """A (n_rows, 5) in CSC from its nonzeros in `state.qp_sparsity` order."""
        return sparse.csc_matrix((np.asarray(A_data, dtype=float), self.indices, self.indptr),
                                 shape=(self.n_rows, st.N_QP_VARIABLES))

    def _build(self, A_data, b, settings=None) -> clarabel.DefaultSolver:
        return clarabel.DefaultSolver(self.H, self._q, self.A_matrix(A_data), np.asarray(b),
                                      self._cones, settings or self.settings)

    far_params = (FAR_ROW_FLOOR, FAR_ROW_FACTOR)
    """(floor, factor) of the far-row bound, for a generated `<qp>_far_rows` row filter."""

    def far_bound(self) -> float:
        """b above which a row cannot bind at this tick's answer (`FAR_ROW_FACTOR`)."""
        return max(FAR_ROW_FLOOR, FAR_ROW_FACTOR * max(map(abs, self.x_list)))

    def _load(self, A_data, b) -> None:
        if self.row_filter is not None and self.drop_far_rows:  # the generated filter
            A_kept, b_kept = self.row_filter()
            self.solver.update(A=A_kept, b=b_kept)
            return
        bound = self.far_bound() if self.drop_far_rows else math.inf
        if b.max() > bound:  # rows that cannot bind: 0 x <= 1
            far = b > bound
            A_data = A_data.copy()
            A_data[: st.N_U * self.n_rows].reshape(st.N_U, self.n_rows)[:, far] = 0.0
            if far[st.CLF_ROW]:
                A_data[-1] = 0.0
            b = np.where(far, 1.0, b)
        # Python lists cross into Clarabel about twice as fast as numpy arrays (measured
        # 2.3 us against 4.6 us for this problem's 37 + 9 numbers).
        self.solver.update(A=A_data.tolist(), b=b.tolist())

    def _result(self, solution):
        self.solution = solution
        # z is read on demand (`z`): fetching it from the solver costs a microsecond a tick.
        return STATUS_NAMES[solution.status], solution.x, None, solution.iterations

    @property
    def z(self) -> np.ndarray:
        """Multipliers (n_rows,) of the last solve (>= 0 at an optimum)."""
        return np.array(self.solution.z, dtype=float)

    def _solve(self):
        return self._result(self.solver.solve())

    def _solve_fresh(self):
        return self._result(self._build(self.A_data, self.b, self.fresh_settings).solve())

    def solve_relaxed(self, H, A: np.ndarray, b: np.ndarray):
        solver = clarabel.DefaultSolver(sparse.csc_matrix(H), np.zeros(A.shape[1]),
                                        sparse.csc_matrix(A), np.asarray(b, dtype=float),
                                        [clarabel.NonnegativeConeT(A.shape[0])],
                                        robust_settings())
        solution = solver.solve()
        return solution.x if solution.status == clarabel.SolverStatus.Solved else None


VERSION = clarabel.__version__


def naive_solver(H, A: np.ndarray, b: np.ndarray) -> clarabel.DefaultSolver:
    """A new Clarabel solver with default settings for min 1/2 x^T H x s.t. A x <= b (dense A):
    the benchmark's naive baseline builds one every tick (`rabbit_cbf.bench.tick`)."""
    settings = clarabel.DefaultSettings()
    settings.verbose = False
    return clarabel.DefaultSolver(sparse.csc_matrix(H), np.zeros(A.shape[1]),
                                  sparse.csc_matrix(A), np.asarray(b, dtype=float),
                                  [clarabel.NonnegativeConeT(A.shape[0])], settings)


def is_solved(solution) -> bool:
    return solution.status == clarabel.SolverStatus.Solved
