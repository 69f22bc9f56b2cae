"""QP backends of the CLF(-CBF)-QP controllers behind one seam (`base.QpBackend`).

    clarabel  the interior-point solver Clarabel, reused across ticks (the default)
    daqp      the dual active-set solver DAQP, reused across ticks

`make_backend(name, problem)` builds one on a `rabbit_cbf.control.problem.QpProblem`; outcome
codes (`OUTCOMES`) and the answer check are the same for every backend. Solver packages are
imported only by their own backend module, on first use.
"""

from __future__ import annotations

from rabbit_cbf.control.qp.base import (
    FEASIBILITY_TOL,
    INACCURATE,
    INFEASIBLE,
    INFEASIBLE_ANSWER,
    ITERATION_LIMIT,
    NON_FINITE_ANSWER,
    NON_FINITE_DATA,
    NUMERICAL_ERROR,
    OTHER,
    OUTCOMES,
    SOLVED,
    UNBOUNDED,
    QpBackend,
    cost_matrix,
    data_finite,
    dense_A,
)

BACKENDS = ("clarabel", "daqp")
"""The QP backends (`--qp-backend`); the first is the default."""
DEFAULT_BACKEND = BACKENDS[0]


def backend_class(name: str) -> type[QpBackend]:
    """The backend class of `name` (one of `BACKENDS`); a ValueError names the choices."""
    if name == "clarabel":
        from rabbit_cbf.control.qp.clarabel_backend import ClarabelQp

        return ClarabelQp
    if name == "daqp":
        from rabbit_cbf.control.qp.daqp_backend import DaqpQp

        return DaqpQp
    raise ValueError(f"unknown QP backend {name!r}; choose from {list(BACKENDS)}")


def make_backend(name: str, problem, **options) -> QpBackend:
    """A `name` backend built on `problem` (a `QpProblem`; its current data is the first
    problem solved); options: the backend's own (Clarabel: settings, fresh_settings,
    drop_far_rows)."""
    return backend_class(name)(problem, **options)


__all__ = ["BACKENDS", "DEFAULT_BACKEND", "FEASIBILITY_TOL", "INACCURATE", "INFEASIBLE",
           "INFEASIBLE_ANSWER", "ITERATION_LIMIT", "NON_FINITE_ANSWER", "NON_FINITE_DATA",
           "NUMERICAL_ERROR", "OTHER", "OUTCOMES", "SOLVED", "UNBOUNDED", "QpBackend",
           "backend_class", "cost_matrix", "data_finite", "dense_A", "make_backend"]
