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

import hashlib
import json
from pathlib import Path

import numpy as np

from rabbit_cbf import state as st
from rabbit_cbf.errors import GaitLibraryError
from rabbit_cbf.gait import GAITS_DIR, Gait, poses_on_gait, reanchored

LIBRARY_FILE = GAITS_DIR / "library.json"
LIBRARY_FILES = {"standard": (LIBRARY_FILE, "make gait-library"),
                 "wide": (GAITS_DIR / "library-wide.json", "make gait-library-wide")}
"""The shipped gait libraries by name, with the command that rebuilds each: standard (step
lengths 0.20-0.65 m, for the paper's 0.25-0.60 m terrain; the default) and wide (0.15-0.75 m,
for terrain beyond the paper's)."""
DEFAULT_LIBRARY = "standard"
CROUCH_FILE = GAITS_DIR / "crouch.json"
DEFAULT_START_STEP = 0.45
"""m: a walk starts as if it had just landed a step of this length (the paper's nominal)."""
SUBSTITUTE_SCALE = (0.05, 0.05)
"""(m, dimensionless): the distance of (L_prev, c_in, L_next) corners for substituting a
transition that did not converge (`GaitLibrary._nearest_converged`): one grid spacing of
step length weighs as much as 0.05 of speed factor."""
HEAD_MARGIN = 0.01
"""m: a gait family whose head stays below h serves head room (a ceiling, an obstacle's lowest
point) of h + HEAD_MARGIN or more. The bound holds at the NLP's 31 grid points; the margin
covers the head between them, the interpolation between grid gaits and the tracking error,
and leaves the barrier room to act."""


def _read_library(path: Path, what: str, command: str, check_model: bool) -> dict:
    """The record of library file `path` ("gait library" / "crouch library", rebuilt by
    `command`), or a GaitLibraryError naming that command if it is missing, malformed or
    (check_model) built for another model: its `made_by.model_hash` against
    `generated.hash_model_inputs()` now."""
    if not path.is_file():
        raise GaitLibraryError(f"{what} {path} does not exist (or is not a file); run: "
                               f"{command}")
    try:
        record = json.loads(path.read_text())
        built_for = record["made_by"]["model_hash"]
    except (ValueError, KeyError, TypeError) as exc:
        raise GaitLibraryError(f"{what} {path} is malformed ({exc!r}); run: {command}") from None
    grid = record.get("step_grid") if isinstance(record, dict) else None
    if "A:B" in command and isinstance(grid, list) and grid:  # a user's file: its own grid
        command = command.replace("A:B", f"{grid[0]:.2f}:{grid[-1]:.2f}")
    if check_model:
        from rabbit_cbf.generated import REPO_ROOT, hash_model_inputs

        if (REPO_ROOT / "codegen").is_dir() and built_for != hash_model_inputs():
            raise GaitLibraryError(f"{what} {path} was built for another model (model hash "
                                   f"{built_for[:12]}...); run: {command}")
    return record


def library_file(library: Path | str | None) -> tuple[Path, str]:
    """(path, the command that rebuilds it) of `library`: a name of `LIBRARY_FILES`, a path to
    a library file (built by `python -m codegen.gait_library --grid A:B --out PATH`), or None
    (`DEFAULT_LIBRARY`). Anything else that is not a .json path (a misspelled name) is
    refused (GaitLibraryError)."""
    if library is None or str(library) in LIBRARY_FILES:
        return LIBRARY_FILES[str(library or DEFAULT_LIBRARY)]
    path = Path(library)
    if path.suffix != ".json":
        raise GaitLibraryError(f"unknown gait library {str(library)!r}; choose one of "
                               f"{list(LIBRARY_FILES)} or give a library file's path (.json)")
    return path, f"python -m codegen.gait_library --grid A:B --out {library}"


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

    def __init__(self, record: dict, path: Path | None = None,
                 command: str = "make gait-library"):
        self.record, self.path, self.command = record, path, command
        self.sha256 = None  # of the file, set by `load`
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
        # The gaits the transitions end on (another family's for a crouch entry or exit).
        self.end_periodic = record.get("end_periodic", self.periodic)
        # P(L)'s post-impact theta rate: the unit of the speed factor c.
        self.dtheta_plus = np.array([np.dot(st.THETA_COEFFS, p["dq_plus"])
                                     for p in self.periodic])
        self._converged_index = np.argwhere(self.converged)  # (N, 3): every converged (i, j, m)
        empty = np.flatnonzero(~self.converged.any(axis=(1, 2)))
        if empty.size:
            raise GaitLibraryError(f"gait library {path or '(record)'}: no transition from "
                                   f"L_prev = {self.step_grid[empty].tolist()} m converged; "
                                   f"run: {command}")

    @classmethod
    def load(cls, path: Path | str | None = None, check_model: bool = True) -> GaitLibrary:
        """Load a library: a name of `LIBRARY_FILES` ("standard", "wide"), a library file's
        path, or None (the standard one). check_model: refuse a library built for another
        model (its `made_by.model_hash` against `generated.hash_model_inputs()` now)."""
        path, command = library_file(path)
        library = cls(_read_library(path, "gait library", command, check_model), path, command)
        library.sha256 = hashlib.sha256(path.read_bytes()).hexdigest()
        return library

    def describe(self) -> dict:
        """summary.json's `library` (and a campaign spec's): the file (its name if shipped,
        else its absolute path), the library's name, its step-length range (m) and the file's
        sha256 (a rebuilt file is another library)."""
        path = None if self.path is None else Path(self.path)
        shipped = path is not None and path.resolve().parent == GAITS_DIR.resolve()
        return {"file": None if path is None else path.name if shipped else str(path.resolve()),
                "name": self.record.get("name"),
                "step_grid_m": [float(self.step_grid[0]), float(self.step_grid[-1])],
                "sha256": self.sha256}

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
            start, end = self.periodic[i], self.end_periodic[m]
            c_in, c_out = self.speed_grid[i, j], self.c_out[i, j, m]
            yield (f"T({self.step_grid[i]:.2f}, {c_in:.3f}, {self.step_grid[m]:.2f})", Gait(
                alpha=self.alpha[i, j, m], theta_bounds=self.theta_bounds[i, j, m],
                q_minus=np.array(end["q_minus"]), dq_minus=c_out * np.array(end["dq_minus"]),
                q_plus=np.array(start["q_plus"]), dq_plus=c_in * np.array(start["dq_plus"]),
                step_length=float(self.step_grid[m]), period=float("nan"),
                speed=float("nan"), record={"index": [int(i), int(j), int(m)]}))

    def head_peak(self, robot=None, n: int = 31) -> float:
        """m: the highest head (torso top) position over every converged gait of the table,
        sampled at n points of theta per gait (the NLP's 30-interval grid: n = 31)."""
        if getattr(self, "_head_peak", None) is None:
            from rabbit_cbf.robot import Rabbit

            robot = robot or Rabbit()
            peak = -np.inf
            for _, gait in self.grid_gaits():
                for q in poses_on_gait(gait.alpha, gait.theta_bounds, n):
                    peak = max(peak, float(robot.points(q)["torso_top"][1]))
            self._head_peak = peak
        return self._head_peak

    def _nearest_converged(self, i: int, j: int, m: int) -> tuple[int, int, int]:
        """The converged transition nearest the corner (i, j, m) that did not converge, by
        SUBSTITUTE_SCALE: |dL_prev| / 0.05 m + |dc_in| / 0.05 + |dL_next| / 0.05 m. The speed
        counts as much as the step lengths: a start too slow for any step from L_prev (the
        whole row, e.g. 0.25 m at c_in 0.75) takes the neighbouring L_prev's transition at
        its own slow speed rather than L_prev's own at a speed 20% higher (measured: seed 43
        over [0.25, 0.60] m, a 0.256 m step at c_in 0.787 into 0.29 m, planned from
        T(0.25, 0.905, .) the robot rolled back and slipped)."""
        cand = self._converged_index
        L, c = self.step_grid, self.speed_grid
        scale_L, scale_c = SUBSTITUTE_SCALE
        cost = (np.abs(L[cand[:, 0]] - L[i]) / scale_L
                + np.abs(c[cand[:, 0], cand[:, 1]] - c[i, j]) / scale_c
                + np.abs(L[cand[:, 2]] - L[m]) / scale_L)
        best = cand[int(np.argmin(cost))]
        return int(best[0]), int(best[1]), int(best[2])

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
                    ii, jj, mm = ((i, j, m) if self.converged[i, j, m]
                                  else self._nearest_converged(i, j, m))
                    substituted += (ii, jj, mm) != (i, j, m)
                    alpha += w * self.alpha[ii, jj, mm]
                    tb += w * self.theta_bounds[ii, jj, mm]
                    c_out += w * self.c_out[ii, jj, mm]
                    corners.append([int(ii), int(jj), int(mm), round(float(w), 6)])
        plan = {"L_prev": float(L_prev), "c_in": float(c_in), "L_next": float(L_next),
                "c_out_planned": float(c_out), "corners": corners,
                "clamped": [name for name, c in (("L_prev", clamp_prev), ("c_in", clamp_speed),
                                                  ("L_next", clamp_next)) if c],
                "substituted": int(substituted)}
        return alpha, tb, plan


class CrouchLibrary:
    """The crouched gait families (`make crouch-library`, shipped as gaits/crouch.json):
    per head bound h (m above the stance foot, `levels`, highest first) three transition
    tables over the level's step grid, each a `GaitLibrary`:

        enter   from the normal library's P(L_prev) to the crouched P_h(L_next)
        within  from P_h(L_prev) to P_h(L_next), head <= h throughout
        leave   from P_h(L_prev) to the normal P(L_next)

    `families(head_room)` chooses the family of every step end from the head room of every
    step; the planner then walks enter ... within ... leave through each stretch of steps
    under something.
    """

    def __init__(self, record: dict, normal: GaitLibrary, path: Path | None = None):
        self.record, self.normal, self.path = record, normal, path
        by_length = {round(float(p["step_length"]), 4): p for p in normal.periodic}
        self.tables: dict[float, dict[str, GaitLibrary]] = {}
        for level in record["levels"]:
            h, grid = float(level["head_max"]), level["step_grid"]
            missing = [L for L in grid if round(float(L), 4) not in by_length]
            if missing:
                raise GaitLibraryError(f"crouch library {path or '(record)'}: level {h} m uses "
                                       f"step lengths {missing} m that the gait library has "
                                       f"no periodic gait for; run: make crouch-library")
            normal_p = [by_length[round(float(L), 4)] for L in grid]
            crouched = level["periodic"]
            pieces = {"enter": (level["enter_speed_grid"], normal_p, crouched),
                      "within": (level["speed_grid"], crouched, crouched),
                      "leave": (level["speed_grid"], crouched, normal_p)}
            self.tables[h] = {}
            for name, (speeds, start, end) in pieces.items():
                table = {"step_grid": grid, "speed_grid": speeds, "periodic": start,
                         "end_periodic": end, "transitions": level["tables"][name]}
                try:
                    self.tables[h][name] = GaitLibrary(table, path)
                except GaitLibraryError as exc:
                    raise GaitLibraryError(f"crouch level {h} m, table {name}: {exc}") from None
        self.levels = tuple(sorted(self.tables, reverse=True))

    @classmethod
    def load(cls, normal: GaitLibrary, path: Path | str | None = None,
             check_model: bool = True) -> CrouchLibrary:
        """Load a crouch library file (default: the shipped one) over the normal library
        `normal`; refuse one built for another model (as `GaitLibrary.load`)."""
        path = Path(path) if path is not None else CROUCH_FILE
        record = _read_library(path, "crouch library", "make crouch-library", check_model)
        return cls(record, normal, path)

    @property
    def lowest_passable(self) -> float:
        """m: the lowest head room any family serves (the lowest level + `HEAD_MARGIN`)."""
        return self.levels[-1] + HEAD_MARGIN

    def level_for(self, room: float) -> float | None:
        """The family for a step end under head room `room` (m; inf: nothing overhead): None
        (the normal gaits) if they pass with `HEAD_MARGIN` to spare, else the highest level
        h with h + HEAD_MARGIN <= room. A ValueError if room is below `lowest_passable`."""
        if not room < np.inf or room - HEAD_MARGIN >= self.normal.head_peak():
            return None
        fitting = [h for h in self.levels if h + HEAD_MARGIN <= room + 1e-12]
        if not fitting:
            raise ValueError(f"head room {room:.4f} m is below what the crouched gaits can "
                             f"pass: the lowest keeps the head below {self.levels[-1]} m, so "
                             f"the lowest passable ceiling or obstacle is "
                             f"{self.lowest_passable:.3f} m")
        return max(fitting)

    def families(self, head_room) -> list:
        """The family (a level, or None: normal) of every step end, from `head_room` (n,):
        per step, the lowest thing over the head in that step (m; inf: nothing).

        Returns (n + 1,): entry k + 1 is step k's end (= step k+1's start), entry 0 the
        walk's start. A step end needs the room of both steps it joins; each stretch of
        crouched step ends takes its tightest level (there are no tables between levels).
        """
        room = [np.inf, *[float(r) for r in head_room], np.inf]  # steps -1 .. n
        families = []
        for k in range(len(room) - 1):  # the end of step k - 1
            try:
                families.append(self.level_for(min(room[k], room[k + 1])))
            except ValueError as exc:
                step = k if room[k + 1] <= room[k] else k - 1
                raise ValueError(f"step {step}: {exc}") from None
        k = 0
        while k < len(families):
            if families[k] is None:
                k += 1
                continue
            end = k
            while end < len(families) and families[end] is not None:
                end += 1
            families[k:end] = [min(families[k:end])] * (end - k)
            k = end
        return families

    def table(self, start, end) -> GaitLibrary:
        """The transition table from family `start` to family `end` (levels or None)."""
        if start is None and end is None:
            return self.normal
        if start is None:
            return self.tables[end]["enter"]
        if end is None:
            return self.tables[start]["leave"]
        if start != end:
            raise ValueError(f"no transitions between crouch levels {start} and {end} m")
        return self.tables[start]["within"]


class LibraryPlanner:
    """One-step preview over a `GaitLibrary` (`--gaits library`).

    mode "transitions" (default): T(L_prev, c_in, L_next) interpolated over all three indices.
    mode "periodic" (an ablation): the periodic gait P(L_next) alone, interpolated in L_next,
        ignoring where the previous step left the robot (but for re-anchoring).
    reanchor: re-anchor the first two Bezier columns on the actual post-impact state (the
        default); False is the "no re-anchoring" ablation.
    default_step: m, the step length planned where no foothold is given.
    head_room: (n,) m per step, the lowest thing over the head in that step (a ceiling, an
        obstacle's lowest point; inf: nothing), or empty. Where it is finite, the steps are
        planned from `crouch` (a `CrouchLibrary`, default the shipped one) by
        `CrouchLibrary.families`; a head room no family passes is refused (ValueError) here,
        before any simulation.
    """

    name = "library"

    def __init__(self, library: GaitLibrary, mode: str = "transitions", reanchor: bool = True,
                 default_step: float = DEFAULT_START_STEP, crouch: CrouchLibrary | None = None,
                 head_room=()):
        if mode not in ("transitions", "periodic"):
            raise ValueError(f"mode must be 'transitions' or 'periodic', got {mode!r}")
        self.library, self.mode, self.reanchor = library, mode, bool(reanchor)
        self.default_step = float(default_step)
        self.plans: list[dict] = []
        head_room = [float(r) for r in head_room]
        if any(np.isnan(head_room)):
            raise ValueError(f"head room must be numbers (m) or inf, got {head_room}")
        self.crouch = None
        self.families = [None] * (len(head_room) + 1)
        if any(r < np.inf for r in head_room):
            self.crouch = crouch or CrouchLibrary.load(library)
            self.families = self.crouch.families(head_room)

    def family(self, k: int):
        """The family of step k's end (k = -1: the walk's start): a level (m) or None."""
        return self.families[k + 1] if k + 1 < len(self.families) else None

    def _table(self, index: int) -> GaitLibrary:
        if self.crouch is None:
            return self.library
        return self.crouch.table(self.family(index - 1), self.family(index))

    def start_state(self) -> tuple[np.ndarray, np.ndarray]:
        """Where a walk planned by this library starts: P(default_step)'s post-impact state
        (of the crouched family if the first step is under something)."""
        if self.family(-1) is not None:
            return self.crouch.tables[self.family(-1)]["within"].periodic_state(
                self.default_step)
        return self.library.periodic_state(self.default_step)

    def plan(self, context) -> Gait:
        if context.index == 0:
            self.plans = []
        lib = self._table(context.index)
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
            p0, p1 = lib.end_periodic[m0], lib.end_periodic[m1]
            alpha = (1 - wm) * np.array(p0["alpha"]) + wm * np.array(p1["alpha"])
            tb = (1 - wm) * np.array(p0["theta_bounds"]) + wm * np.array(p1["theta_bounds"])
            plan = {"L_prev": float(L_prev), "c_in": float(c_in), "L_next": float(L_next),
                    "periodic": [[int(m0), round(1 - wm, 6)], [int(m1), round(wm, 6)]],
                    "clamped": ["L_next"] if clamped else []}
        plan["step"] = int(context.index)
        if self.crouch is not None:  # the head bound of the step's start and end families
            plan["crouch"] = [self.family(context.index - 1), self.family(context.index)]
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

    def drain_record(self) -> list[dict]:
        """The records so far, forgotten here (a streamed walk writes them out part by
        part; the plans carry no state between steps)."""
        plans, self.plans = self.plans, []
        return plans
