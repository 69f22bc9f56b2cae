"""The solver seam of the CLF(-CBF)-QP: one interface, solver-independent outcomes.

A QP here is  min 1/2 x^T H x  s.t.  A x <= b, x = (mu (4,), d1), with H constant and A's
sparsity fixed (`state.qp_sparsity`: the mu columns dense, d1 only in the CLF row): a
`rabbit_cbf.control.problem.QpProblem`. A backend is built once on the problem (its current
data is the first problem solved) and then, every tick, gets the new nonzeros of A and b
(`update`) and solves (`solve`); a tick it cannot answer is solved once more from scratch
(`solve_fresh`). Everything a backend uses besides the data (the answer check, the row
filter, the zero-copy buffers) it takes from the problem at construction. Every accepted
answer passes the same independent check, whatever the solver: finite, and max(A x - b) <=
`FEASIBILITY_TOL` on the unit-normalised rows.

Outcome codes (`OUTCOMES`, recorded per tick in trajectory.npz as `qp_outcome`) mean the same
thing with every backend; each backend also keeps its solver's own status name of the last
solve (`raw_status`) and maps every status it can return (`STATUS_MAP` of each backend, a
test checks it is complete).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from rabbit_model import state as st

if TYPE_CHECKING:
    from rabbit_cbf.control.problem import QpProblem

OUTCOMES = (
    "solved",             # an optimum, and the answer passed the independent check
    "inaccurate",         # the solver stopped near an optimum without meeting its tolerances
    "infeasible",         # the constraints cannot all hold (the solver's certificate)
    "unbounded",          # the cost is unbounded below (cannot happen with H > 0)
    "iteration_limit",    # the iteration (or time) budget ran out
    "numerical_error",    # the solver broke down (factorisation, cycling, no progress)
    "non_finite_data",    # NaN/inf in A or b: never given to the solver
    "infeasible_answer",  # the solver said optimal, the answer violates a row
    "non_finite_answer",  # the solver said optimal, the answer has a NaN
    "other",              # any other solver status (e.g. a callback stop, an unknown flag)
)
"""Solver-independent outcome of a QP solve; per-tick codes are indices into this tuple."""
SOLVED = OUTCOMES.index("solved")
INACCURATE = OUTCOMES.index("inaccurate")
INFEASIBLE = OUTCOMES.index("infeasible")
UNBOUNDED = OUTCOMES.index("unbounded")
ITERATION_LIMIT = OUTCOMES.index("iteration_limit")
NUMERICAL_ERROR = OUTCOMES.index("numerical_error")
NON_FINITE_DATA = OUTCOMES.index("non_finite_data")
INFEASIBLE_ANSWER = OUTCOMES.index("infeasible_answer")
NON_FINITE_ANSWER = OUTCOMES.index("non_finite_answer")
OTHER = OUTCOMES.index("other")

FEASIBILITY_TOL = 1e-6
"""Largest accepted row violation max(A x - b); rows are unit-normalised, so this is a distance
in the normalised units, far above the solvers' own tolerances on a good solve."""


def data_finite(A_data: np.ndarray, b: np.ndarray) -> bool:
    """One reduction instead of two isfinite passes: a NaN or inf anywhere makes the sum
    non-finite (a finite overflow to inf also lands here, and is as unusable)."""
    return math.isfinite(float(A_data.sum()) + float(b.sum()))


def dense_A(A_data: np.ndarray, n_rows: int) -> np.ndarray:
    """A (n_rows, 5) from its nonzeros in `state.qp_sparsity` order: the first 4 * n_rows are
    the dense mu columns (column-major), the last one is d1's coefficient in the CLF row."""
    A = np.zeros((n_rows, st.N_QP_VARIABLES))
    A[:, : st.N_U] = np.asarray(A_data[: st.N_U * n_rows]).reshape(st.N_U, n_rows).T
    A[st.CLF_ROW, st.SLACK] = A_data[-1]
    return A


def cost_matrix(slack_penalty: float, output_weights=None) -> np.ndarray:
    """H of paper eq. 19 for the cost mu^T W mu + p1 d1^2 = 1/2 x^T H x: diag(2 W, 2 p1),
    (5, 5) dense (each backend converts it once). W = diag(output_weights) (4,), default I
    (the paper's mu^T mu)."""
    if not (math.isfinite(slack_penalty) and slack_penalty > 0):
        raise ValueError(f"slack_penalty p1 must be a finite number > 0, got {slack_penalty}")
    weights = np.ones(st.N_U) if output_weights is None else np.asarray(output_weights, float)
    if weights.shape != (st.N_U,) or not np.all(np.isfinite(weights) & (weights > 0)):
        raise ValueError(f"output_weights must be 4 finite numbers > 0, got {output_weights}")
    diagonal = np.full(st.N_QP_VARIABLES, 2.0)
    diagonal[: st.N_U] = 2.0 * weights
    diagonal[st.SLACK] = 2.0 * slack_penalty
    return np.diag(diagonal)


class QpBackend:
    """What every backend does. Subclasses set `name`, `STATUS_MAP` (solver status -> an
    `OUTCOMES` code) and implement `_load(A_data, b)` (give the solver this data),
    `_solve()` and `_solve_fresh()` (each returning (status, x list or None, z or None,
    iterations), which `solve` and `solve_fresh` hand to `accept`).

    problem: the `QpProblem`: H (5, 5) positive definite (dense or sparse), n_rows, and its
    current A_data (nnz,) and b (n_rows,) as the first problem (finite; any walking state
    will do). Its answer check (`problem.check`, None: numpy's `violation`) checks every
    answer. After a solve, `x` (5,) / `x_list` hold the last accepted answer, `z` (n_rows,) its
    multipliers (>= 0 at an optimum), `iterations` the solver's count, `raw_status` its status.
    """

    name = "base"
    STATUS_MAP: dict = {}
    far_params = None
    """(floor, factor) if this backend wants the rows that cannot bind left out (b >
    max(floor, factor * max|x_prev|) on unit rows): an interior-point solver pays for them
    in iterations, an active-set solver does not."""

    def __init__(self, problem: QpProblem):
        self.problem = problem
        self.H = problem.H
        self.n_rows = n_rows = problem.n_rows
        self.A_data = np.array(problem.A_data, dtype=float)
        self.b = np.array(problem.b, dtype=float)
        self._A_mu = self.A_data[: st.N_U * n_rows].reshape(st.N_U, n_rows)
        if not data_finite(self.A_data, self.b):
            raise ValueError(f"the first QP of a {self.name} backend must have finite data "
                             f"(build it at a regular walking state)")
        self.x_list = [0.0] * st.N_QP_VARIABLES
        self.z_values = np.zeros(n_rows)
        self.checker = problem.check
        """callable(x as a list) -> max(A x - b) for the current data (the problem's
        generated check), or None: the numpy `violation`."""
        self.row_filter = None
        """callable() -> (A_data, b) as lists: the current data with the rows that cannot
        bind at `far_params` written as 0 x <= 1 (`problem.row_filter(far_params)`, taken by
        a backend with `far_params`), or None."""
        self.iterations = 0
        self.raw_status = None

    data_finite = staticmethod(data_finite)

    def bind_data(self, A_rows: np.ndarray, b: np.ndarray) -> None:
        """Zero-copy binding: from now on, whenever `update` is called, these buffers already
        hold that tick's data: A_rows as A (n_rows, 5) row-major (flat) and b (n_rows,). A
        backend that can read them in place (DAQP, from its problem's `A_rows` and `b` at
        construction) does; this default ignores them (the data arrives through `update`)."""

    def update(self, A_data: np.ndarray, b: np.ndarray, data_sum: float | None = None) -> bool:
        """Give the solver this tick's data. False (solver untouched) if non-finite.

        data_sum: sum of all entries of A_data and b when the caller has it (the generated
        QP-data functions return it), so finiteness costs one scalar test.
        """
        if A_data is not self.A_data:
            self._A_mu = A_data[: st.N_U * self.n_rows].reshape(st.N_U, self.n_rows)
        self.A_data, self.b = A_data, b
        if not (data_finite(A_data, b) if data_sum is None else math.isfinite(data_sum)):
            return False
        self._load(A_data, b)
        return True

    def solve(self) -> int:
        """Solve the updated problem with the reused solver; returns an `OUTCOMES` code."""
        return self.accept(*self._solve())

    def solve_fresh(self) -> int:
        """Solve the current data with a newly built solver (the slow, reference path)."""
        if not data_finite(self.A_data, self.b):
            return NON_FINITE_DATA
        return self.accept(*self._solve_fresh())

    def accept(self, status, x, z, iterations) -> int:
        """A solve's result: the solver's status (kept as `raw_status`), x (list), z,
        iterations. Maps the status (`STATUS_MAP`, unknown ones to OTHER); a SOLVED answer
        must also pass the answer check, and is then kept (`x_list`, `z_values`). Returns
        the `OUTCOMES` code."""
        self.raw_status = status
        self.iterations = iterations
        code = self.STATUS_MAP.get(status, OTHER)
        if code != SOLVED:
            return code
        violation = self.checker(x) if self.checker is not None else self.violation(np.array(x))
        if not violation <= FEASIBILITY_TOL:  # also rejects NaN, which fails every comparison
            return NON_FINITE_ANSWER if math.isnan(violation) else INFEASIBLE_ANSWER
        self.x_list = x
        if z is not None:
            self.z_values = z
        return SOLVED

    @property
    def x(self) -> np.ndarray:
        """The last accepted answer (5,) = (mu, d1)."""
        return np.array(self.x_list)

    @property
    def z(self) -> np.ndarray:
        """Multipliers (n_rows,) of the last accepted solve (>= 0 at an optimum)."""
        return np.array(self.z_values, dtype=float)

    def A_dense(self, A_data: np.ndarray | None = None) -> np.ndarray:
        """A (n_rows, 5) of `A_data` (default the current data)."""
        return dense_A(self.A_data if A_data is None else A_data, self.n_rows)

    def violation(self, x: np.ndarray) -> float:
        """max(A x - b) for the current data (<= 0 when x is feasible; NaN if x is not
        finite), from the layout of `state.qp_sparsity`."""
        Ax = x[: st.N_U] @ self._A_mu  # (4,) @ (4, n_rows): the mu columns, a view of A_data
        Ax[st.CLF_ROW] += self.A_data[-1] * x[st.SLACK]
        return float((Ax - self.b).max())

    def solve_relaxed(self, H, A: np.ndarray, b: np.ndarray):
        """A one-off QP min 1/2 x^T H x s.t. A x <= b (dense A, any size) on a fresh solver of
        this backend: x (list), or None if it is not solved (the soft-barrier fallback)."""
        raise NotImplementedError

    def _load(self, A_data, b):  # pragma: no cover - every backend implements it
        raise NotImplementedError

    def _solve(self):  # pragma: no cover
        raise NotImplementedError

    def _solve_fresh(self):  # pragma: no cover
        raise NotImplementedError
