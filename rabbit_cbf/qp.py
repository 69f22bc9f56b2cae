"""Clarabel, built once and updated every tick: the solver side of the CLF(-CBF)-QP controllers.

A QP here is  min 1/2 x^T H x  s.t.  A x <= b  (all rows in one nonnegative cone), with H
constant and A's sparsity fixed (`state.qp_sparsity`). `ReusedQp` builds one Clarabel solver
at construction and, each tick, overwrites A's nonzeros and b (`update`) and solves (`solve`).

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

Every `clarabel.SolverStatus` is mapped explicitly in `STATUS_NAMES` (a test checks the map is
complete), and only `Solved` is accepted.
"""

from __future__ import annotations

import math

import clarabel
import numpy as np
from scipy import sparse

from rabbit_cbf import state as st

TOLERANCE = 1e-9
"""Clarabel's gap and feasibility tolerances (`robust_settings` says why not the default)."""
MAX_ITER = 50
"""Interior-point iterations per solve (a well-posed tick takes 5-10)."""
FEASIBILITY_TOL = 1e-6
"""Largest accepted row violation max(A x - b); rows are unit-normalised, so this is a distance
in the normalised units, far above the solver's own tolerance (`TOLERANCE`) on a good solve."""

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
"""Clarabel status -> the name recorded per tick. Only "solved" is accepted."""
EXTRA_STATUSES = ("non_finite_data", "infeasible_answer", "non_finite_answer")
"""Outcomes decided here, not by Clarabel: the QP data had a NaN/inf (never given to the
solver), or a `Solved` answer failed the independent feasibility or finiteness check."""
OUTCOMES = tuple(STATUS_NAMES.values()) + EXTRA_STATUSES
"""Per-tick outcome codes are indices into this tuple."""
SOLVED = OUTCOMES.index("solved")
NON_FINITE_DATA = OUTCOMES.index("non_finite_data")
INFEASIBLE_ANSWER = OUTCOMES.index("infeasible_answer")
NON_FINITE_ANSWER = OUTCOMES.index("non_finite_answer")
_CODE = {status: OUTCOMES.index(name) for status, name in STATUS_NAMES.items()}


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


def cost_matrix(slack_penalty: float, output_weights=None) -> sparse.csc_matrix:
    """H of paper eq. 19 for the cost mu^T W mu + p1 d1^2 = 1/2 x^T H x: diag(2 W, 2 p1),
    upper triangle in CSC as Clarabel wants it. W = diag(output_weights) (4,), default I
    (the paper's mu^T mu)."""
    if not (math.isfinite(slack_penalty) and slack_penalty > 0):
        raise ValueError(f"slack_penalty p1 must be a finite number > 0, got {slack_penalty}")
    weights = np.ones(st.N_U) if output_weights is None else np.asarray(output_weights, float)
    if weights.shape != (st.N_U,) or not np.all(np.isfinite(weights) & (weights > 0)):
        raise ValueError(f"output_weights must be 4 finite numbers > 0, got {output_weights}")
    diagonal = np.full(st.N_QP_VARIABLES, 2.0)
    diagonal[: st.N_U] = 2.0 * weights
    diagonal[st.SLACK] = 2.0 * slack_penalty
    return sparse.diags(diagonal).tocsc()


class ReusedQp:
    """One Clarabel solver for a QP of fixed structure, updated and solved every tick.

    H: (5, 5) CSC cost; n_rows: constraint rows; A_data (nnz,) and b (n_rows,) of a first
    problem (finite; any walking state will do).
    After `solve`/`solve_fresh`, `x` (5,) holds the last accepted answer (`x_list` as a list),
    `solution` Clarabel's raw result and `z` (n_rows,) its multipliers.
    """

    def __init__(self, H: sparse.csc_matrix, n_rows: int, A_data: np.ndarray, b: np.ndarray,
                 settings: clarabel.DefaultSettings | None = None):
        self.H = H
        self.n_rows = n_rows
        self.indptr, self.indices = (np.array(a, dtype=np.int64) for a in st.qp_sparsity(n_rows))
        self.settings = settings or solver_settings()
        if self.settings.presolve_enable or self.settings.input_sparse_dropzeros:
            # Clarabel only refuses updates once presolve has actually removed a row, i.e. on
            # the first tick with an infinite b; refuse the settings up front instead.
            raise ValueError("a reused QP needs presolve_enable = False and "
                             "input_sparse_dropzeros = False (see rabbit_cbf.qp)")
        self.fresh_settings = robust_settings(self.settings.max_iter)
        self._q = np.zeros(st.N_QP_VARIABLES)
        self._cones = [clarabel.NonnegativeConeT(n_rows)]
        self.A_data = np.array(A_data, dtype=float)
        self.b = np.array(b, dtype=float)
        self._A_mu = self.A_data[: st.N_U * n_rows].reshape(st.N_U, n_rows)
        if not self.data_finite(self.A_data, self.b):
            raise ValueError("the first QP of a ReusedQp must have finite data (Clarabel "
                             "refuses NaN/inf); build it at a regular walking state")
        self.solver = self._build(self.A_data, self.b)
        if not self.solver.is_data_update_allowed():
            raise RuntimeError("Clarabel refuses data updates with these settings; keep "
                               "presolve_enable and input_sparse_dropzeros False")
        self.x_list = [0.0] * st.N_QP_VARIABLES
        self.checker = None
        """Optional callable(x as a list) -> max(A x - b) for the current data, replacing the
        numpy `violation` (the controllers pass a generated C function)."""
        self.solution = None
        self.iterations = 0

    def A_matrix(self, A_data: np.ndarray) -> sparse.csc_matrix:
        """A (n_rows, 5) in CSC from its nonzeros in `state.qp_sparsity` order."""
        return sparse.csc_matrix((np.asarray(A_data, dtype=float), self.indices, self.indptr),
                                 shape=(self.n_rows, st.N_QP_VARIABLES))

    def _build(self, A_data, b, settings=None) -> clarabel.DefaultSolver:
        return clarabel.DefaultSolver(self.H, self._q, self.A_matrix(A_data), np.asarray(b),
                                      self._cones, settings or self.settings)

    @staticmethod
    def data_finite(A_data: np.ndarray, b: np.ndarray) -> bool:
        # One reduction instead of two isfinite passes: a NaN or inf anywhere makes the sum
        # non-finite (a finite overflow to inf also lands here, and is as unusable).
        return math.isfinite(float(A_data.sum()) + float(b.sum()))

    def update(self, A_data: np.ndarray, b: np.ndarray, data_sum: float | None = None) -> bool:
        """Give the reused solver this tick's data. False (solver untouched) if non-finite.

        data_sum: sum of all entries of A_data and b when the caller has it (the generated
        QP-data functions return it), so finiteness costs one scalar test.
        """
        if A_data is not self.A_data:
            self._A_mu = A_data[: st.N_U * self.n_rows].reshape(st.N_U, self.n_rows)
        self.A_data, self.b = A_data, b
        if not (self.data_finite(A_data, b) if data_sum is None else math.isfinite(data_sum)):
            return False
        # Python lists cross into Clarabel about twice as fast as numpy arrays (measured
        # 2.3 us against 4.6 us for this problem's 37 + 9 numbers).
        self.solver.update(A=A_data.tolist(), b=b.tolist())
        return True

    def solve(self) -> int:
        """Solve the updated problem with the reused solver; returns an `OUTCOMES` code."""
        return self._accept(self.solver.solve())

    def solve_fresh(self) -> int:
        """Solve the current data with a newly built solver (the slow, reference path)."""
        if not self.data_finite(self.A_data, self.b):
            return NON_FINITE_DATA
        return self._accept(self._build(self.A_data, self.b, self.fresh_settings).solve())

    def _accept(self, solution) -> int:
        self.solution = solution
        self.iterations = solution.iterations
        code = _CODE[solution.status]
        if code != SOLVED:
            return code
        x = solution.x  # a list of 5 floats
        violation = self.checker(x) if self.checker is not None else self.violation(np.array(x))
        if not violation <= FEASIBILITY_TOL:  # also rejects NaN, which fails every comparison
            return NON_FINITE_ANSWER if math.isnan(violation) else INFEASIBLE_ANSWER
        self.x_list = x
        return SOLVED

    @property
    def x(self) -> np.ndarray:
        """The last accepted answer (5,) = (mu, d1)."""
        return np.array(self.x_list)

    @property
    def z(self) -> np.ndarray:
        """Multipliers (n_rows,) of the last solve (>= 0 at an optimum)."""
        return np.array(self.solution.z)

    def violation(self, x: np.ndarray) -> float:
        """max(A x - b) for the current data (<= 0 when x is feasible; NaN if x is not finite).

        Uses the layout of `state.qp_sparsity`: the first 4 * n_rows nonzeros are the dense mu
        columns, the last one is d1's coefficient in the CLF row.
        """
        Ax = x[: st.N_U] @ self._A_mu  # (4,) @ (4, n_rows): the mu columns, a view of A_data
        Ax[st.CLF_ROW] += self.A_data[-1] * x[st.SLACK]
        return float((Ax - self.b).max())
