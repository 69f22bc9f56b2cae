"""The step-to-step gait library at run time: loading, interpolation, the one-step planner.

The library (`make gait-library`, `codegen/gait_library.py`, shipped as gaits/library.json)
holds transitions T(L_prev, c_in, L_next): a step that starts at the periodic gait P(L_prev)'s
post-impact pose with c_in times its velocity and ends at P(L_next)'s touchdown pose with
c_out times its velocity. The grid: L_prev, L_next in `step_grid` (m); c_in, per L_prev, in
`speed_grid[L_prev]` (three values spanning the speeds the library's own transitions reach).

At each impact `LibraryPlanner` reads the measured step just taken (L_prev), the measured
speed factor (c_in: the post-impact dtheta over P(L_prev)'s), and the next foothold's centre
(L_next); interpolates alpha (4, 6) and the theta bounds multilinearly from the (up to) eight
neighbouring transitions; and re-anchors the first two Bezier columns on the actual
post-impact state (`gait.reanchored`), so the outputs start at zero error. Outside the grid
the indices are clamped to its edge (recorded in the plan).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from rabbit_cbf import state as st
from rabbit_cbf.errors import GaitLibraryError
from rabbit_cbf.gait import GAITS_DIR, Gait, reanchored

LIBRARY_FILE = GAITS_DIR / "library.json"
DEFAULT_START_STEP = 0.45
"""m: a walk starts as if it had just landed a step of this length (the paper's nominal)."""


def _bracket(grid: np.ndarray, x: float) -> tuple[int, int, float, bool]:
    """(i, j, w, clamped): x ~ (1 - w) grid[i] + w grid[j] with j = i + 1 (or i = j at an
    edge); clamped is True if x lay outside the grid."""
    n = len(grid)
    if n == 1:
        return 0, 0, 0.0, bool(x != grid[0])
    if x <= grid[0]:
        return 0, 0, 0.0, bool(x < grid[0])
    if x >= grid[-1]:
        return n - 1, n - 1, 0.0, bool(x > grid[-1])
    i = int(np.searchsorted(grid, x, side="right") - 1)
    return i, i + 1, float((x - grid[i]) / (grid[i + 1] - grid[i])), False


def _weighted(i: int, j: int, w: float) -> list[tuple[int, float]]:
    """The bracket (i, j, w) of `_bracket` as its corners with nonzero weight."""
    return [(k, v) for k, v in ((i, 1.0 - w), (j, w)) if v > 0]


class GaitLibrary:
    """The shipped library: step_grid (n,) m, speed_grid (n, k) per L_prev, and the
    transition table (n, k, n) of alpha (4, 6), theta bounds (2,), c_out, converged."""

    def __init__(self, record: dict, path: Path | None = None):
        self.record, self.path = record, path
        self.step_grid = np.array(record["step_grid"], dtype=float)
        n = len(self.step_grid)
        self.speed_grid = np.array([record["speed_grid"][f"{L:.2f}"] for L in self.step_grid])
        k = self.speed_grid.shape[1]
        self.alpha = np.full((n, k, n, st.N_U, st.N_ALPHA), np.nan)
        self.theta_bounds = np.full((n, k, n, 2), np.nan)
        self.c_out = np.full((n, k, n), np.nan)
        self.converged = np.zeros((n, k, n), dtype=bool)
        index = {round(float(L), 4): i for i, L in enumerate(self.step_grid)}
        for e in record["transitions"]:
            i, m = index[round(e["L_prev"], 4)], index[round(e["L_next"], 4)]
            j = int(np.argmin(np.abs(self.speed_grid[i] - e["c_in"])))
            self.converged[i, j, m] = bool(e["converged"])
            if e["converged"]:
                self.alpha[i, j, m] = np.array(e["alpha"])
                self.theta_bounds[i, j, m] = e["theta_bounds"]
                self.c_out[i, j, m] = e["c_out"]
        self.periodic = record["periodic"]
        # P(L)'s post-impact theta rate: the unit of the speed factor c.
        self.dtheta_plus = np.array([np.dot(st.THETA_COEFFS, p["dq_plus"])
                                     for p in self.periodic])
        empty = np.flatnonzero(~self.converged.any(axis=(1, 2)))
        if empty.size:
            raise GaitLibraryError(f"gait library {path or '(record)'}: no transition from "
                                   f"L_prev = {self.step_grid[empty].tolist()} m converged; "
                                   f"run: make gait-library")

    @classmethod
    def load(cls, path: Path | str | None = None, check_model: bool = True) -> GaitLibrary:
        """Load a library file (default: the shipped one). check_model: refuse a library
        built for another model (its `made_by.model_hash` against the codegen inputs now)."""
        path = Path(path) if path is not None else LIBRARY_FILE
        if not path.is_file():
            raise GaitLibraryError(f"gait library {path} does not exist; run: make gait-library")
        try:
            record = json.loads(path.read_text())
            built_for = record["made_by"]["model_hash"]
        except (ValueError, KeyError, TypeError) as exc:
            raise GaitLibraryError(f"gait library {path} is malformed ({exc!r}); run: make "
                                   f"gait-library") from None
        if check_model:
            from rabbit_cbf.generated import REPO_ROOT, hash_codegen_inputs

            if (REPO_ROOT / "codegen").is_dir() and built_for != hash_codegen_inputs()[0]:
                raise GaitLibraryError(f"gait library {path} was built for another model "
                                       f"(model hash {built_for[:12]}...); run: make "
                                       f"gait-library")
        return cls(record, path)

    def speed_factor(self, L_prev: float, dtheta: float) -> float:
        """c: the post-impact theta rate dtheta (rad/s) over P(L_prev)'s."""
        return float(dtheta / np.interp(L_prev, self.step_grid, self.dtheta_plus))

    def periodic_state(self, L: float = DEFAULT_START_STEP) -> tuple[np.ndarray, np.ndarray]:
        """P(L)'s post-impact (q, dq) for a grid length L: a walk's start state."""
        i = int(np.argmin(np.abs(self.step_grid - L)))
        return np.array(self.periodic[i]["q_plus"]), np.array(self.periodic[i]["dq_plus"])

    def grid_gaits(self):
        """Every converged grid gait as (name, Gait) with its exact boundary states: the
        periodic P(L) (start = its post-impact state) and each transition T(L_prev, c_in,
        L_next) (start = P(L_prev)'s post-impact pose with c_in times its velocity; end =
        P(L_next)'s touchdown pose with c_out times its velocity)."""
        for p in self.periodic:
            yield f"P({p['step_length']:.2f})", Gait(
                alpha=np.array(p["alpha"]), theta_bounds=np.array(p["theta_bounds"]),
                q_minus=np.array(p["q_minus"]), dq_minus=np.array(p["dq_minus"]),
                q_plus=np.array(p["q_plus"]), dq_plus=np.array(p["dq_plus"]),
                step_length=float(p["step_length"]), period=float(p["period"]),
                speed=float(p["speed"]), record=p)
        for i, j, m in zip(*np.nonzero(self.converged)):
            start, end = self.periodic[i], self.periodic[m]
            c_in, c_out = self.speed_grid[i, j], self.c_out[i, j, m]
            yield (f"T({self.step_grid[i]:.2f}, {c_in:.3f}, {self.step_grid[m]:.2f})", Gait(
                alpha=self.alpha[i, j, m], theta_bounds=self.theta_bounds[i, j, m],
                q_minus=np.array(end["q_minus"]), dq_minus=c_out * np.array(end["dq_minus"]),
                q_plus=np.array(start["q_plus"]), dq_plus=c_in * np.array(start["dq_plus"]),
                step_length=float(self.step_grid[m]), period=float("nan"),
                speed=float("nan"), record={"index": [int(i), int(j), int(m)]}))

    def _nearest_converged(self, i: int, j: int, m: int) -> tuple[int, int]:
        """The converged transition from L_prev index i nearest (j, m): the nearest L_next in
        the same speed row, or, for a row with none (a start too slow for any step, e.g.
        0.25 m at c_in 0.75), the nearest converged speed row."""
        rows = [jj for jj in np.argsort(np.abs(np.arange(self.converged.shape[1]) - j),
                                        kind="stable") if self.converged[i, jj].any()]
        jj = int(rows[0])
        ok = np.flatnonzero(self.converged[i, jj])
        return jj, int(ok[np.argmin(np.abs(ok - m))])

    def interpolate(self, L_prev: float, c_in: float, L_next: float):
        """Multilinear interpolation over the (up to) eight neighbouring transitions.

        Returns (alpha (4, 6), theta_bounds (2,), plan) where plan records the indices: the
        corners used with their weights, the interpolated c_out, and which index was clamped.
        A corner whose solve did not converge is replaced by the nearest converged one
        (`_nearest_converged`; counted in `substituted`). Units: L in m, c dimensionless.
        """
        i0, i1, wi, clamp_prev = _bracket(self.step_grid, L_prev)
        m0, m1, wm, clamp_next = _bracket(self.step_grid, L_next)
        alpha = np.zeros((st.N_U, st.N_ALPHA))
        tb = np.zeros(2)
        c_out = 0.0
        corners, substituted, clamp_speed = [], 0, False
        for i, w_i in _weighted(i0, i1, wi):
            j0, j1, wj, clamped = _bracket(self.speed_grid[i], c_in)
            clamp_speed |= clamped
            for j, w_j in _weighted(j0, j1, wj):
                for m, w_m in _weighted(m0, m1, wm):
                    w = w_i * w_j * w_m
                    jj, mm = ((j, m) if self.converged[i, j, m]
                              else self._nearest_converged(i, j, m))
                    substituted += (jj, mm) != (j, m)
                    alpha += w * self.alpha[i, jj, mm]
                    tb += w * self.theta_bounds[i, jj, mm]
                    c_out += w * self.c_out[i, jj, mm]
                    corners.append([int(i), int(jj), int(mm), round(float(w), 6)])
        plan = {"L_prev": float(L_prev), "c_in": float(c_in), "L_next": float(L_next),
                "c_out_planned": float(c_out), "corners": corners,
                "clamped": [name for name, c in (("L_prev", clamp_prev), ("c_in", clamp_speed),
                                                  ("L_next", clamp_next)) if c],
                "substituted": int(substituted)}
        return alpha, tb, plan


class LibraryPlanner:
    """One-step preview over a `GaitLibrary` (`--gaits library`).

    mode "transitions" (default): T(L_prev, c_in, L_next) interpolated over all three indices.
    mode "periodic" (an ablation): the periodic gait P(L_next) alone, interpolated in L_next,
        ignoring where the previous step left the robot (but for re-anchoring).
    reanchor: re-anchor the first two Bezier columns on the actual post-impact state (the
        default); False is the "no re-anchoring" ablation.
    default_step: m, the step length planned where no foothold is given.
    """

    name = "library"

    def __init__(self, library: GaitLibrary, mode: str = "transitions", reanchor: bool = True,
                 default_step: float = DEFAULT_START_STEP):
        if mode not in ("transitions", "periodic"):
            raise ValueError(f"mode must be 'transitions' or 'periodic', got {mode!r}")
        self.library, self.mode, self.reanchor = library, mode, bool(reanchor)
        self.default_step = float(default_step)
        self.plans: list[dict] = []

    def start_state(self) -> tuple[np.ndarray, np.ndarray]:
        """Where a walk planned by this library starts: P(default_step)'s post-impact state."""
        return self.library.periodic_state(self.default_step)

    def plan(self, context) -> Gait:
        lib = self.library
        if context.index == 0:
            self.plans = []
        L_prev = (self.default_step if context.previous_step_length is None
                  else context.previous_step_length)
        L_next = (self.default_step if context.target is None
                  else 0.5 * (context.target[0] + context.target[1]))
        dtheta = float(np.dot(st.THETA_COEFFS, context.dq))
        c_in = lib.speed_factor(L_prev, dtheta)
        if self.mode == "transitions":
            alpha, tb, plan = lib.interpolate(L_prev, c_in, L_next)
        else:
            m0, m1, wm, clamped = _bracket(lib.step_grid, L_next)
            p0, p1 = lib.periodic[m0], lib.periodic[m1]
            alpha = (1 - wm) * np.array(p0["alpha"]) + wm * np.array(p1["alpha"])
            tb = (1 - wm) * np.array(p0["theta_bounds"]) + wm * np.array(p1["theta_bounds"])
            plan = {"L_prev": float(L_prev), "c_in": float(c_in), "L_next": float(L_next),
                    "periodic": [[int(m0), round(1 - wm, 6)], [int(m1), round(wm, 6)]],
                    "clamped": ["L_next"] if clamped else []}
        plan["step"] = int(context.index)
        plan["reanchored"] = False
        if self.reanchor:
            anchored = reanchored(alpha, tb, context.q, context.dq)
            if anchored is not None:
                alpha, tb = anchored
                plan["reanchored"] = True
        self.plans.append(plan)
        return Gait(alpha=alpha, theta_bounds=np.asarray(tb, dtype=float),
                    q_minus=np.full(st.N_Q, np.nan), dq_minus=np.full(st.N_Q, np.nan),
                    q_plus=np.asarray(context.q, float), dq_plus=np.asarray(context.dq, float),
                    step_length=L_next, period=float("nan"), speed=float("nan"), record=plan)

    def record(self) -> list[dict]:
        """Per step: the plan (indices, interpolation corners and weights, c_out planned)."""
        return list(self.plans)
