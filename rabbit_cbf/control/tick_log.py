"""The controllers' per-tick records: one preallocated row per control tick.

A `TickLog` is owned by its controller, which appends one row at the end of every tick
(`append`, a handful of writes into preallocated arrays: it is on the tick's hot path) and
clears it when a run starts (`reset`, called by `reset_records()`). Everything that reads a
controller's telemetry (its `report()`, streaming, figures, tests) reads the log's fields,
each a read-only (n,) view (h: (n, n_barriers)) of the n rows so far:

    outcome     int    the QP outcome code (`rabbit_cbf.control.qp.OUTCOMES`), `NO_QP` for a
                       controller that solves none (io-pd)
    iterations  int    the solver's iterations (0 without a QP)
    slack       float  the CLF relaxation d1 of the accepted answer (NaN on a failed tick or
                       without a QP)
    V           float  the CLF value V_eps(eta) (NaN without a QP)
    h           float  (n, n_barriers) the barrier values of the QP data (+inf where a
                       barrier is off); None for a controller without barriers
    eval_s      float  s, the generated-code evaluation (one C call)
    update_s    float  s, the solver data update (NaN without a QP)
    solve_s     float  s, the solve with the answer check (NaN without a QP)
    tick_s      float  s, the whole tick, state in, torque out

and two counts over the same ticks: `fresh_solves` (ticks the reused solver could not
answer, retried on a fresh one) and `soft_fallbacks` (failed ticks answered by the
soft-barrier QP).

The arrays start at `capacity` rows and double when full; `reset` starts new ones, so a view
taken before it keeps its values. Views are snapshots of the rows written when taken.
"""

from __future__ import annotations

import numpy as np

NO_QP = -1
"""`outcome` of a tick without a QP (io-pd)."""
CAPACITY = 16_384
"""Rows allocated at first (a 30-step walk has about 12,000-28,000 ticks; then doubling)."""

_INTS = ("outcome", "iterations")
_FLOATS = ("slack", "V", "eval_s", "update_s", "solve_s", "tick_s")


def _readonly(view: np.ndarray) -> np.ndarray:
    view.flags.writeable = False
    return view


class TickLog:
    """Per-tick records of one controller (module docstring).

    h_source: the (n_barriers,) float64 buffer the barrier values are copied from at every
        `append` (the generated QP data's `h` output), or None (no barriers).
    capacity: rows allocated at first (> 0).
    """

    FIELDS = _INTS + ("h",) + _FLOATS

    def __init__(self, h_source: np.ndarray | None = None, capacity: int = CAPACITY):
        if isinstance(capacity, bool) or not isinstance(capacity, int) or capacity < 1:
            raise ValueError(f"capacity must be an int >= 1 rows, got {capacity!r}")
        if h_source is not None and (h_source.dtype != np.float64 or h_source.ndim != 1
                                     or not h_source.flags.c_contiguous):
            raise ValueError("h_source must be a contiguous (n_barriers,) float64 buffer")
        self._h_source = None if h_source is None else memoryview(h_source)
        self.n_barriers = 0 if h_source is None else int(h_source.size)
        self._initial_capacity = capacity
        self.reset()

    # --- writing (the controller) ---------------------------------------------------------
    def reset(self) -> None:
        """No rows and zero counts: a new run starts (new arrays; old views keep theirs)."""
        self.n = 0
        self.fresh_solves = 0
        self.soft_fallbacks = 0
        self._allocate(self._initial_capacity)

    def _allocate(self, capacity: int) -> None:
        n = self.n
        ints = np.empty((len(_INTS), capacity), dtype=np.int64)
        floats = np.empty((len(_FLOATS), capacity))
        h = np.empty((capacity, self.n_barriers))
        if n:
            ints[:, :n] = self._ints[:, :n]
            floats[:, :n] = self._floats[:, :n]
            h[:n] = self._h[:n]
        self._ints, self._floats, self._h = ints, floats, h
        self.capacity = capacity
        # Item writes into a memoryview cost a third of numpy's __setitem__ (about 40 ns).
        m_ints = memoryview(ints).cast("B").cast("q")
        m_floats = memoryview(floats).cast("B").cast("d")
        (self._w_outcome, self._w_iterations) = (m_ints[k * capacity:(k + 1) * capacity]
                                                 for k in range(len(_INTS)))
        (self._w_slack, self._w_V, self._w_eval, self._w_update, self._w_solve,
         self._w_tick) = (m_floats[k * capacity:(k + 1) * capacity]
                          for k in range(len(_FLOATS)))
        self._w_h = (memoryview(h).cast("B").cast("d") if self._h_source is not None
                     else None)

    def append(self, outcome: int, iterations: int, slack: float, V: float, eval_s: float,
               update_s: float, solve_s: float, tick_s: float) -> None:
        """One tick's row (h is copied from `h_source`)."""
        i = self.n
        if i == self.capacity:
            self._allocate(2 * i)
        self._w_outcome[i] = outcome
        self._w_iterations[i] = iterations
        self._w_slack[i] = slack
        self._w_V[i] = V
        self._w_eval[i] = eval_s
        self._w_update[i] = update_s
        self._w_solve[i] = solve_s
        self._w_tick[i] = tick_s
        if self._w_h is not None:
            j = i * self.n_barriers
            self._w_h[j:j + self.n_barriers] = self._h_source
        self.n = i + 1

    # --- reading --------------------------------------------------------------------------
    def __len__(self) -> int:
        return self.n

    @property
    def outcome(self) -> np.ndarray:
        return _readonly(self._ints[0, :self.n])

    @property
    def iterations(self) -> np.ndarray:
        return _readonly(self._ints[1, :self.n])

    @property
    def slack(self) -> np.ndarray:
        return _readonly(self._floats[0, :self.n])

    @property
    def V(self) -> np.ndarray:
        return _readonly(self._floats[1, :self.n])

    @property
    def eval_s(self) -> np.ndarray:
        return _readonly(self._floats[2, :self.n])

    @property
    def update_s(self) -> np.ndarray:
        return _readonly(self._floats[3, :self.n])

    @property
    def solve_s(self) -> np.ndarray:
        return _readonly(self._floats[4, :self.n])

    @property
    def tick_s(self) -> np.ndarray:
        return _readonly(self._floats[5, :self.n])

    @property
    def h(self) -> np.ndarray | None:
        """(n, n_barriers) barrier values (+inf where off), or None without barriers."""
        return None if self._h_source is None else _readonly(self._h[:self.n])
