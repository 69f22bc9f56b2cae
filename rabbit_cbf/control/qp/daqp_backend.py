"""The DAQP backend: a dual active-set solver for small dense QPs (Arnstrom, Bemporad,
Axehill 2022), called through its C API.

DAQP solves  min 1/2 x^T H x + f^T x  s.t.  bl <= A x <= bu  with a dense A. Here f = 0,
bu = b and bl = -`LOWER_BOUND` (one-sided rows). A 5-variable QP with 9-17 rows is the size
active-set methods are made for: no factorisation of a KKT system per iteration, only rank-one
updates of the working set's LDL^T. This is the only module that imports daqp.

The every-tick solve calls DAQP's public C entry point `daqp_quadprog` (set up, solve, free:
2.3 us for this QP) through ctypes, on buffers this backend owns, instead of the Python
`daqp.Model` (whose update and solve wrappers cost about 10 us a tick more than their C).
The C functions are the ones statically linked into the pinned daqp extension module (it
exports them); the structs below are DAQP 0.11.0's `DAQPProblem`, `DAQPSettings` and
`DAQPResult` (csrc/include/types.h and api.h of its sdist). `c_api()` verifies them before
first use: the version is the pinned one, `daqp_default_settings` fills the struct with
DAQP's documented defaults, and a known QP solved through the C API equals `daqp.solve`'s
answer; if any of that fails the backend refuses to start, naming the fix.

Every exit flag DAQP documents is mapped in `STATUS_MAP` (a test checks it); an unknown flag
maps to "other". Only OPTIMAL (1) is accepted, and only after the independent answer check of
`rabbit_cbf.control.qp.base`. The retry (`solve_fresh`) solves the same data through the Python
`daqp.solve`, an independent path into the same solver.
"""

from __future__ import annotations

import ctypes
import functools
import importlib.metadata

import daqp
import numpy as np

from rabbit_model import state as st
from rabbit_cbf.control.qp import base

LOWER_BOUND = 1e30
"""bl = -LOWER_BOUND: DAQP's "no lower bound" (its fval_bound and infinity are 1e30)."""
PRIMAL_TOL = 1e-9
"""DAQP's primal feasibility tolerance (default 1e-6): the same as Clarabel's 1e-9, so the two
backends' torques agree to the comparison test's 1e-6 N m where a row is active."""
ITER_LIMIT = 100
"""Active-set iterations per solve: a tick adds or drops a few constraints of at most 17."""

STATUS_NAMES = {
    1: "optimal", 2: "soft_optimal", 4: "optimal_inexact",
    -1: "infeasible", -2: "cycling", -3: "unbounded", -4: "iteration_limit",
    -5: "nonconvex", -6: "overdetermined_initial", -7: "time_limit", -8: "unsupported",
}
"""DAQP exit flag -> its name (`raw_status`), from DAQP's constants.h (DAQP_EXIT_*)."""
STATUS_MAP = {
    "optimal": base.SOLVED,
    "soft_optimal": base.OTHER,  # no soft rows are used here: a soft optimum is unexpected
    "optimal_inexact": base.INACCURATE,
    "infeasible": base.INFEASIBLE,
    "cycling": base.NUMERICAL_ERROR,
    "unbounded": base.UNBOUNDED,
    "iteration_limit": base.ITERATION_LIMIT,
    "nonconvex": base.NUMERICAL_ERROR,  # H > 0 here: only a numerically broken H gets this
    "overdetermined_initial": base.NUMERICAL_ERROR,
    "time_limit": base.ITERATION_LIMIT,
    "unsupported": base.OTHER,
}
"""DAQP exit flag name -> the solver-independent outcome (`base.OUTCOMES`)."""


PINNED_VERSION = "0.11.0"
"""The daqp release whose C structs `_Problem`, `_Settings`, `_Result` mirror (pyproject.toml
pins it)."""

_double_p = ctypes.POINTER(ctypes.c_double)
_int_p = ctypes.POINTER(ctypes.c_int)


class _Problem(ctypes.Structure):
    """DAQPProblem (types.h): min 1/2 x'Hx + f'x s.t. blower <= A x <= bupper; A (m, n)
    row-major, no simple bounds (ms = 0)."""
    _fields_ = [("n", ctypes.c_int), ("m", ctypes.c_int), ("ms", ctypes.c_int),
                ("H", _double_p), ("f", _double_p), ("A", _double_p), ("bupper", _double_p),
                ("blower", _double_p), ("sense", _int_p), ("break_points", _int_p),
                ("nh", ctypes.c_int), ("problem_type", ctypes.c_int)]


class _Settings(ctypes.Structure):
    """DAQPSettings (types.h)."""
    _fields_ = ([(name, ctypes.c_double) for name in
                 ("primal_tol", "dual_tol", "zero_tol", "pivot_tol", "progress_tol")]
                + [("cycle_tol", ctypes.c_int), ("iter_limit", ctypes.c_int)]
                + [(name, ctypes.c_double) for name in
                   ("fval_bound", "eps_prox", "eta_prox", "rho_soft", "rel_subopt",
                    "abs_subopt", "sing_tol", "refactor_tol", "time_limit", "w_soft")]
                + [("eq_reduction", ctypes.c_int), ("presolve", ctypes.c_int)])


class _Result(ctypes.Structure):
    """DAQPResult (api.h)."""
    _fields_ = [("x", _double_p), ("lam", _double_p), ("fval", ctypes.c_double),
                ("soft_slack", ctypes.c_double), ("exitflag", ctypes.c_int),
                ("iter", ctypes.c_int), ("nodes", ctypes.c_int),
                ("solve_time", ctypes.c_double), ("setup_time", ctypes.c_double)]


DEFAULT_SETTINGS = {"primal_tol": 1e-6, "dual_tol": 1e-12, "zero_tol": 1e-11,
                    "pivot_tol": 1e-8, "progress_tol": 1e-14, "cycle_tol": 10,
                    "iter_limit": 10000, "fval_bound": 1e30, "time_limit": 0.0, "presolve": 1}
"""DAQP 0.11.0's defaults (constants.h): what `daqp_default_settings` must write into a
`_Settings` laid out like DAQP's own."""


class DaqpApiMismatch(RuntimeError):
    """DAQP's C API is not the one this module was written against."""


@functools.cache
def c_api():
    """(daqp_quadprog, daqp_default_settings) of the installed daqp, verified (module
    docstring); raises DaqpApiMismatch with the fix otherwise."""
    fix = f"install the pinned daqp=={PINNED_VERSION} (make setup), or use --qp-backend clarabel"
    version = importlib.metadata.version("daqp")
    if version != PINNED_VERSION:
        raise DaqpApiMismatch(f"daqp {version} is installed; the DAQP backend's C structs are "
                              f"those of {PINNED_VERSION}: {fix}")
    lib = ctypes.CDLL(daqp.__file__)
    quadprog, defaults = lib.daqp_quadprog, lib.daqp_default_settings
    quadprog.argtypes = [ctypes.POINTER(_Result), ctypes.POINTER(_Problem),
                         ctypes.POINTER(_Settings)]
    quadprog.restype = None
    defaults.argtypes = [ctypes.POINTER(_Settings)]
    defaults.restype = None
    probe = _Settings()
    defaults(ctypes.byref(probe))
    got = {name: getattr(probe, name) for name in DEFAULT_SETTINGS}
    if got != DEFAULT_SETTINGS:
        raise DaqpApiMismatch(f"daqp's default settings read back as {got}, not DAQP "
                              f"{PINNED_VERSION}'s {DEFAULT_SETTINGS}: {fix}")
    return quadprog, defaults


def settings() -> dict:
    return {"primal_tol": PRIMAL_TOL, "iter_limit": ITER_LIMIT}


def status_name(flag: int) -> str:
    """The name of a DAQP exit flag ("unknown_<flag>" for one DAQP does not document)."""
    return STATUS_NAMES.get(int(flag), f"unknown_{int(flag)}")


class DaqpQp(base.QpBackend):
    """A QP of fixed size solved every tick by DAQP's C API on buffers set up once: dense A
    (n_rows, 5) row-major, rewritten in place from `A_data` each tick, bu = b, bl = -1e30;
    or, if the problem has them (`problem.A_rows`, a generated QP), A and b read in place
    from the problem's buffers (`bind_data`). Arguments as `base.QpBackend` (H dense or
    sparse)."""

    name = "daqp"
    STATUS_MAP = STATUS_MAP

    def __init__(self, problem):
        super().__init__(problem)
        H = problem.H
        self.H = np.asarray(H.toarray() if hasattr(H, "toarray") else H, dtype=float)
        n_rows = self.n_rows
        quadprog, defaults = c_api()
        n = st.N_QP_VARIABLES
        self._H = np.ascontiguousarray(self.H)
        self._f = np.zeros(n)
        self._A = np.ascontiguousarray(base.dense_A(self.A_data, n_rows))  # rewritten per tick
        self._A_mu_T = self._A[:, : st.N_U]
        self._bu = np.array(self.b)
        self._bl = np.full(n_rows, -LOWER_BOUND)
        self._sense = np.zeros(n_rows, dtype=np.intc)
        self._x = np.zeros(n)
        self._lam = np.zeros(n_rows)
        ptr = lambda a, kind=_double_p: a.ctypes.data_as(kind)
        self._problem = _Problem(n, n_rows, 0, ptr(self._H), ptr(self._f), ptr(self._A),
                                 ptr(self._bu), ptr(self._bl), ptr(self._sense, _int_p), None,
                                 0, 0)
        self._settings = _Settings()
        defaults(ctypes.byref(self._settings))
        for key, value in settings().items():
            setattr(self._settings, key, value)
        self._result = _Result(ptr(self._x), ptr(self._lam))
        self._bound = None
        self._call = functools.partial(quadprog, ctypes.byref(self._result),
                                       ctypes.byref(self._problem),
                                       ctypes.byref(self._settings))
        status, x, _, _ = self._solve()
        _, x_ref, _, _ = self._solve_fresh()
        if status != "optimal" or not np.allclose(x, x_ref, rtol=0, atol=1e-9):
            raise DaqpApiMismatch(f"DAQP's C API and daqp.solve disagree on the first problem "
                                  f"({status}: {x} against {x_ref}); install the pinned "
                                  f"daqp=={PINNED_VERSION}, or use --qp-backend clarabel")
        if problem.A_rows is not None:
            self.bind_data(problem.A_rows, problem.b)

    def bind_data(self, A_rows: np.ndarray, b: np.ndarray) -> None:
        """DAQP reads A and b straight from these buffers (the generated QP data's `A_rows`
        and `b`, bound at construction): `update` then copies nothing."""
        n = self.n_rows
        if (A_rows.dtype != np.float64 or A_rows.size != n * st.N_QP_VARIABLES
                or not A_rows.flags.f_contiguous or b.dtype != np.float64 or b.shape != (n,)
                or not b.flags.c_contiguous):
            raise ValueError(f"bind_data needs a float64 A_rows block of {n} x "
                             f"{st.N_QP_VARIABLES} and a contiguous b ({n},)")
        self._bound = (A_rows, b)  # keeps them alive as long as the problem points at them
        self._problem.A = A_rows.ctypes.data_as(_double_p)
        self._problem.bupper = b.ctypes.data_as(_double_p)

    def _load(self, A_data, b) -> None:
        if self._bound is not None:
            return  # the problem reads the bound buffers, which hold this tick's data
        n = self.n_rows
        self._A_mu_T[:] = A_data[: st.N_U * n].reshape(st.N_U, n).T
        self._A[st.CLF_ROW, st.SLACK] = A_data[-1]
        self._bu[:] = b

    def _solve(self):
        self._call()  # a cold start every tick: daqp_quadprog reads sense (all 0), never writes it
        result = self._result
        return status_name(result.exitflag), self._x.tolist(), None, result.iter

    @property
    def z(self) -> np.ndarray:
        """Multipliers (n_rows,) of the last solve (>= 0 at an optimum)."""
        return self._lam.copy()

    def _solve_fresh(self):
        x, _, flag, info = daqp.solve(self.H, np.zeros(st.N_QP_VARIABLES),
                                      base.dense_A(self.A_data, self.n_rows), np.array(self.b),
                                      np.full(self.n_rows, -LOWER_BOUND), **settings())
        return status_name(flag), x.tolist(), info.get("lam"), int(info.get("iterations", 0))

    def solve_relaxed(self, H, A: np.ndarray, b: np.ndarray):
        H = np.asarray(H.toarray() if hasattr(H, "toarray") else H, dtype=float)
        x, _, flag, _ = daqp.solve(H, np.zeros(A.shape[1]), np.asarray(A, dtype=float),
                                   np.asarray(b, dtype=float), np.full(A.shape[0], -LOWER_BOUND),
                                   **settings())
        return list(x) if flag == 1 else None
