"""The QP a CLF(-CBF)-QP controller solves every tick, as one object (`QpProblem`).

    min 1/2 x^T H x   s.t.   A x <= b,      x = (mu (4,), d1)

H is constant; A's sparsity is fixed (`state.qp_sparsity`: the mu columns dense, d1 only in
the CLF row) and its rows follow a fixed layout (`RowLayout`: the CLF row, then the barrier,
contact and torque rows of the generated code, `state.CLF_QP_ROWS` / `CLF_CBF_QP_ROWS`). The
controller builds the problem once on the output buffers of its generated `<qp>_data`
function, which every evaluation overwrites with that tick's data, and hands it to a backend
at construction (`rabbit_cbf.control.qp.make_backend(name, problem)`). The problem also holds:

- the answer check: the generated `<qp>_answer` reads A, b, u*, LgLf_y^-1 straight from the
  data buffers; given x it returns the clipped torque (`u_answer`) and max(A x - b) in one C
  call (`check`);
- the row filter (`row_filter(far_params)`): the generated `<qp>_far_rows`, the current data
  with the rows that cannot bind at the last checked answer written as 0 x <= 1;
- the soft-barrier variant (`relaxed`), built once from the row layout.

A problem built from plain arrays (`QpProblem.from_data`) has no generated functions: a
backend then checks answers with numpy and filters no rows (the reference solvers of tests).
"""

from __future__ import annotations

import numpy as np

from rabbit_model import state as st
from rabbit_cbf.control.qp.base import dense_A

ROW_KINDS = ("clf", "barrier", "contact", "torque")
"""The kinds of constraint row, in the order they appear in every QP."""


def _kind(name: str) -> str:
    if name == "clf":
        return "clf"
    for kind, names in (("barrier", st.BARRIERS), ("contact", st.CONTACT_ROWS),
                        ("torque", st.TORQUE_ROWS)):
        if name in names:
            return kind
    raise ValueError(f"unknown QP row {name!r}")


class RowLayout:
    """The constraint rows of a QP by name (`names`) and kind (`ROW_KINDS`); each kind is a
    contiguous block, `rows(kind)` its slice (empty if the QP has none)."""

    def __init__(self, names):
        self.names = tuple(names)
        self.kinds = tuple(_kind(name) for name in self.names)
        if not self.names or self.names[st.CLF_ROW] != "clf":
            raise ValueError(f"a QP's row {st.CLF_ROW} is the CLF row, got {self.names}")
        self._slices = {}
        for kind in ROW_KINDS:
            index = [i for i, k in enumerate(self.kinds) if k == kind]
            if not index:
                self._slices[kind] = slice(0, 0)
                continue
            if index != list(range(index[0], index[-1] + 1)):
                raise ValueError(f"the {kind} rows of {self.names} are not one block")
            self._slices[kind] = slice(index[0], index[-1] + 1)

    @classmethod
    def of_size(cls, n_rows: int) -> RowLayout:
        """The layout of the generated QP with `n_rows` rows (9: CLF-QP, 17: CLF-CBF-QP)."""
        for names in (st.CLF_QP_ROWS, st.CLF_CBF_QP_ROWS):
            if len(names) == n_rows:
                return cls(names)
        raise ValueError(f"no generated QP has {n_rows} rows")

    @property
    def n_rows(self) -> int:
        return len(self.names)

    def rows(self, kind: str) -> slice:
        """The slice of the rows of `kind` (one of `ROW_KINDS`)."""
        if kind not in self._slices:
            raise ValueError(f"unknown row kind {kind!r}; choose from {list(ROW_KINDS)}")
        return self._slices[kind]

    def __repr__(self) -> str:
        return f"RowLayout({self.names})"


def _readonly(array):
    if array is None:
        return None
    view = array.view()
    view.flags.writeable = False
    return view


class QpProblem:
    """One tick's QP (module docstring). Build it with `generated` (a controller) or
    `from_data` (plain arrays); every array attribute is a read-only view.

    H: (5, 5) cost (`qp.cost_matrix`). rows: `RowLayout`. A_data (nnz,) and b (n_rows,): A's
    nonzeros in `state.qp_sparsity` order and b, the buffers each evaluation overwrites.
    data_sum (1,): their sum, from the generated code (None from plain arrays). A_rows:
    (5, n_rows) Fortran-order, i.e. A (n_rows, 5) row-major in one block (None from plain
    arrays). u_star (4,), LgLf_inv (4, 4), eta (8,), V (1,): the pre-control u =
    u* + LgLf_y^-1 mu and the CLF of the evaluated state; h (5,): the barrier values (+inf
    where a barrier is off), None without barriers. answer: the bound generated
    `<qp>_answer` (None from plain arrays); u_answer (4,): its clipped torque for the last
    checked x. check: callable(x as a list) -> max(A x - b) on the current data, or None.
    """

    STATE_OUTPUTS = ("data_sum", "A_rows", "u_star", "LgLf_inv", "eta", "V", "h")
    """The generated QP function's outputs besides A_data and b (the class docstring)."""

    def __init__(self, H, rows: RowLayout, A_data: np.ndarray, b: np.ndarray,
                 outputs: dict | None = None):
        if b.shape != (rows.n_rows,) or A_data.shape != (st.N_U * rows.n_rows + 1,):
            raise ValueError(f"QP data of shape A_data {A_data.shape}, b {b.shape} does not "
                             f"fit the {rows.n_rows} rows {rows.names}")
        self.H = H
        self.rows = rows
        self.n_rows = rows.n_rows
        self.A_data, self.b = _readonly(A_data), _readonly(b)
        outputs = outputs or {}
        unknown = set(outputs) - set(self.STATE_OUTPUTS)
        if unknown:
            raise ValueError(f"unknown QP outputs {sorted(unknown)}; a QpProblem takes "
                             f"{list(self.STATE_OUTPUTS)}")
        for name in self.STATE_OUTPUTS:  # (None where the source has no such output)
            setattr(self, name, _readonly(outputs.get(name)))
        self.answer = None
        self.u_answer = None
        self.check = None
        self._far_rows = None

    @classmethod
    def from_data(cls, H, A_data, b, rows: RowLayout | None = None) -> QpProblem:
        """A problem on copies of plain arrays (no generated check or filter); rows: the
        layout, by default the generated QP's of that size (`RowLayout.of_size`)."""
        b = np.array(b, dtype=float)
        return cls(H, rows or RowLayout.of_size(b.size), np.array(A_data, dtype=float), b)

    @classmethod
    def generated(cls, lib, qp_function: str, data: dict, H, rows: RowLayout,
                  torque_limit: float) -> QpProblem:
        """The problem on the output buffers `data` (name -> array) of the generated
        `qp_function` (e.g. "clf_qp_data") of `lib`, with its `_answer` check (at the torque
        limit `torque_limit` N m) and its `_far_rows` filter."""
        problem = cls(H, rows, data["A_data"], data["b"],
                      {name: data[name] for name in cls.STATE_OUTPUTS if name in data})
        stem = qp_function.removesuffix("_data")
        answer = lib.bind(f"{stem}_answer")
        for i, name in enumerate(answer.input_names):
            if name in data:
                answer.share_input(i, data[name])
        answer.inputs[answer.input_names.index("u_max")][:] = torque_limit
        x_in = answer.inputs[answer.input_names.index("x")]
        u_out, violation = answer.outputs

        def check(x: list) -> float:
            x_in[:] = x
            answer.call()
            return violation[0]

        problem.answer, problem.u_answer, problem.check = answer, _readonly(u_out), check
        problem._far_rows = (lib, f"{stem}_far_rows", data, x_in)
        return problem

    def row_filter(self, far_params):
        """callable() -> (A_kept, b_kept) as lists: this tick's data with every row of
        b > max(floor, factor * max|x_prev|) written as 0 x <= 1, far_params = (floor,
        factor), x_prev the last answer checked (after a rejected one the bound is only
        looser or tighter: the check and the fresh retry keep the answer the true QP's).
        None for a problem without generated functions."""
        if self._far_rows is None:
            return None
        lib, name, data, x_in = self._far_rows
        far = lib.bind(name)
        far.share_input(0, data["A_data"])
        far.share_input(1, data["b"])
        far.share_input(2, x_in)
        far.inputs[3][:] = far_params
        A_kept, b_kept = far.outputs

        def row_filter():
            far.call()
            return A_kept.tolist(), b_kept.tolist()

        return row_filter

    def A_dense(self) -> np.ndarray:
        """A (n_rows, 5) of the current data."""
        return dense_A(self.A_data, self.n_rows)

    def relaxed(self, kind: str, penalty: float) -> RelaxedQp:
        """This problem with the rows of `kind` relaxed by one more variable (`RelaxedQp`)."""
        return RelaxedQp(self, kind, penalty)


class RelaxedQp:
    """min 1/2 x^T H x + penalty d2^2 s.t. A x - d2 <= b on the rows of `kind`, A x <= b on
    the others: the problem's current data with one more variable d2, built once (H and the
    d2 column); `data()` fills in the current A and b. (H stays writable: daqp.solve takes
    only writable arrays; no solver writes it.)
    """

    def __init__(self, problem: QpProblem, kind: str, penalty: float):
        if not (np.isfinite(penalty) and penalty > 0):
            raise ValueError(f"the relaxation penalty must be a finite number > 0, got {penalty}")
        self.problem = problem
        self.kind = kind
        self.penalty = float(penalty)
        n = st.N_QP_VARIABLES
        H = problem.H
        self.H = np.zeros((n + 1, n + 1))
        self.H[:n, :n] = np.asarray(H.toarray() if hasattr(H, "toarray") else H)
        self.H[n, n] = 2.0 * self.penalty
        self._A = np.zeros((problem.n_rows, n + 1))
        self._A[problem.rows.rows(kind), n] = -1.0

    def data(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(H (6, 6), A (n_rows, 6), b (n_rows,)) of the current data (A: a buffer reused
        by the next call; b: a copy)."""
        p = self.problem
        n_rows = p.n_rows
        A = self._A
        A[:, : st.N_U] = p.A_data[: st.N_U * n_rows].reshape(st.N_U, n_rows).T
        A[st.CLF_ROW, st.SLACK] = p.A_data[-1]
        return self.H, A, np.array(p.b)
