"""The step-to-step gait library at run time: loading, checking, interpolation (the one-step
planner over it is `planner.LibraryPlanner`; the crouched families `crouch.CrouchLibrary`).

The library (`make gait-library`, `gaitopt/library.py`, shipped as gaits/library.json)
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

Library files are checked when read (`rabbit_cbf.files.records.RecordCheck`, in the constructors of
`GaitLibrary` and `CrouchLibrary`): types, shapes, finiteness, the grids strictly increasing
and every transition on the grid, each fault one `GaitLibraryError` naming the file, the
field (e.g. `transitions[17].alpha`) and the command that rebuilds the file.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from rabbit_model import state as st
from rabbit_cbf.errors import GaitLibraryError
from rabbit_cbf.gaits.gait import (GAITS_DIR, Gait, check_model_hash, file_kind, gait_fields,
                                   poses_on_gait)
from rabbit_cbf.files.records import RecordCheck, field_name

LIBRARY_FILE = GAITS_DIR / "library.json"
LIBRARY_FILES = {"standard": (LIBRARY_FILE, "make gait-library"),
                 "wide": (GAITS_DIR / "library-wide.json", "make gait-library-wide")}
"""The shipped gait libraries by name, with the command that rebuilds each: standard (step
lengths 0.20-0.65 m, for the paper's 0.25-0.60 m terrain; the default) and wide (0.15-0.75 m,
for terrain beyond the paper's)."""
DEFAULT_LIBRARY = "standard"
NEW_LIBRARY_ADVICE = ("give a library file built by python -m gaitopt.library --grid A:B "
                      "--out PATH, or standard / wide")
"""What to do when the file given as a gait library is not one (a gait file, the crouch
library)."""
DEFAULT_START_STEP = 0.45
"""m: a walk starts as if it had just landed a step of this length (the paper's nominal)."""
SUBSTITUTE_SCALE = (0.05, 0.05)
"""(m, dimensionless): the distance of (L_prev, c_in, L_next) corners for substituting a
transition that did not converge (`GaitLibrary.nearest_converged`): one grid spacing of
step length weighs as much as 0.05 of speed factor."""
GRID_DECIMALS = 4
"""A transition's L_prev / L_next is on the step grid if it rounds to a grid value here."""
SPEED_TOLERANCE = 1e-3
"""A transition's c_in is on its speed grid within this (the grids' values are 4-decimal
and at least 0.07 apart)."""


def read_library(path: Path, what: str, command: str, check_model: bool,
                  advice: str | None = None) -> tuple[dict, str, str]:
    """(record, sha256, command) of library file `path` ("gait library" / "crouch library",
    rebuilt by `command`; a user's file's command with its own grid for A:B), or a
    GaitLibraryError naming that command if it is missing, not whole JSON, of another kind
    (a gait file: `advice`), has no string `made_by.model_hash`, or (check_model) was built
    for another model (`gait.check_model_hash`, the gait files' check).
    The rest of the record is checked by the library's constructor."""
    check = RecordCheck(path, what, command, GaitLibraryError, advice=advice)
    record, sha256 = check.read(kind_of=file_kind)
    grid = record.get("step_grid")
    if "A:B" in command and isinstance(grid, list) and grid and all(
            isinstance(L, (int, float)) for L in grid):  # a user's file: its own grid
        check.command = command.replace("A:B", f"{grid[0]:.2f}:{grid[-1]:.2f}")
        check.remedy = f"run: {check.command}"
    check_model_hash(check, record, compare=check_model)
    return record, sha256, check.command


def library_file(library: Path | str | None) -> tuple[Path, str]:
    """(path, the command that rebuilds it) of `library`: a name of `LIBRARY_FILES`, a path to
    a library file (built by `python -m gaitopt.library --grid A:B --out PATH`), or None
    (`DEFAULT_LIBRARY`). Anything else that is not a .json path (a misspelled name) is
    refused (GaitLibraryError). The path of a shipped library takes its make target; the
    path of another shipped file (the nominal gait, the crouch library) is never offered as
    an --out to overwrite: its command builds a new PATH."""
    if library is None or str(library) in LIBRARY_FILES:
        return LIBRARY_FILES[str(library or DEFAULT_LIBRARY)]
    path = Path(library)
    if path.suffix != ".json":
        raise GaitLibraryError(f"unknown gait library {str(library)!r}; choose one of "
                               f"{list(LIBRARY_FILES)} or give a library file's path (.json)")
    resolved = path.resolve()
    for shipped, command in LIBRARY_FILES.values():
        if resolved == shipped.resolve():
            return path, command
    target = "PATH" if resolved.parent == GAITS_DIR.resolve() else str(library)
    return path, f"python -m gaitopt.library --grid A:B --out {target}"


def bracket(grid: np.ndarray, x: float) -> tuple[int, int, float, bool]:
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


_RECORD_NAMES = {key: key for key in ("step_grid", "speed_grid", "periodic", "end_periodic",
                                       "transitions")}


def _check_periodic(check: RecordCheck, periodic, field: str, grid: np.ndarray) -> np.ndarray:
    """The periodic gaits P(L) `periodic` (the list named `field`), one per grid length L
    (m) in order, each a gait record (`gait.gait_fields`) with its step_length on the grid
    and a positive post-impact theta rate. Returns that rate (n,) rad/s: the unit of c."""
    check.as_sequence(periodic, field)
    if len(periodic) != len(grid):
        check.fail(field, f"has {len(periodic)} gaits, expected one per step_grid value "
                          f"({len(grid)})")
    rates = np.empty(len(grid))
    for i, (p, L) in enumerate(zip(periodic, grid)):
        where = field_name(field, i)
        gait = gait_fields(check, p, where)
        if abs(gait["step_length"] - L) > 0.5 * 10.0 ** -GRID_DECIMALS:
            check.fail((where, "step_length"),
                       f"is {gait['step_length']}, expected the grid's {L}")
        rates[i] = np.dot(st.THETA_COEFFS, gait["dq_plus"])
        if not rates[i] > 0:
            check.fail((where, "dq_plus"), f"has a post-impact theta rate {rates[i]:.4g} "
                                           f"rad/s, expected > 0")
    return rates


def _check_record(check: RecordCheck, record: dict, names: dict) -> dict:
    """One transition table's record checked (faults raised by `check`, fields named by
    `names`: record key -> name in the file):

    step_grid (n,) m, strictly increasing; speed_grid, one entry per step length (key
    f"{L:.2f}"), each (k,) strictly increasing, k the same for all; periodic (and
    end_periodic if given): n gaits (`_check_periodic`); transitions: a list with exactly
    one entry per (L_prev, c_in, L_next) of the grid, each with L_prev and L_next on the
    step grid, c_in on L_prev's speed grid (`SPEED_TOLERANCE`) and converged a bool; a
    converged one with alpha (4, 6) rad, theta_bounds (2,) rad increasing and c_out > 0,
    all finite.

    Returns {"step_grid": (n,), "speed_grid": (n, k), "dtheta_plus": (n,) rad/s,
    "transitions": [((i, j, m), converged, (alpha, theta_bounds, c_out) or None), ...]}.
    """
    def value(key):  # record[key], which is `names[key]` in the file
        if key not in record:
            check.fail(names[key], "is missing")
        return record[key]

    grid = check.as_grid(value("step_grid"), names["step_grid"])
    keys = [f"{L:.2f}" for L in grid]
    speeds_field = names["speed_grid"]
    speeds = check.as_mapping(value("speed_grid"), speeds_field)
    if sorted(speeds) != sorted(keys):
        check.fail(speeds_field, f"has entries {sorted(speeds)}, expected one per step_grid "
                                 f"value {keys}")
    rows = [check.as_grid(speeds[key], field_name(speeds_field, key)) for key in keys]
    if len({len(row) for row in rows}) > 1:
        check.fail(speeds_field, f"has entries of {sorted({len(row) for row in rows})} speeds, "
                                 f"expected the same number for every step length")
    speed_grid = np.array(rows)
    n, k = speed_grid.shape
    rates = _check_periodic(check, value("periodic"), names["periodic"], grid)
    if "end_periodic" in record:
        _check_periodic(check, record["end_periodic"], names["end_periodic"], grid)
    field = names["transitions"]
    entries = check.as_sequence(value("transitions"), field)
    index = {round(float(L), GRID_DECIMALS): i for i, L in enumerate(grid)}
    rows = speed_grid.tolist()
    on_rows = [{round(c, GRID_DECIMALS): j for j, c in enumerate(row)} for row in rows]
    seen: dict[tuple, int] = {}  # (i, j, m) -> the entry's position in the list
    transitions = []
    for t, e in enumerate(entries):
        where = field_name(field, t)
        check.as_mapping(e, where)
        cell = []
        for key in ("L_prev", "L_next"):
            L = round(check.number(e, key, where), GRID_DECIMALS)
            if L not in index:
                check.fail((where, key), f"is {e[key]}, not on step_grid {grid.tolist()}")
            cell.append(index[L])
        i, m = cell
        c_in = check.number(e, "c_in", where)
        j = on_rows[i].get(round(c_in, GRID_DECIMALS))  # (else the nearest, if near enough)
        if j is None:
            j = min(range(k), key=lambda j: abs(rows[i][j] - c_in))
            if abs(rows[i][j] - c_in) > SPEED_TOLERANCE:
                check.fail((where, "c_in"), f"is {c_in}, not on its L_prev's speed grid "
                                            f"{rows[i]}")
        if (i, j, m) in seen:
            check.fail(where, f"repeats (L_prev, c_in, L_next) = ({grid[i]}, {rows[i][j]}, "
                              f"{grid[m]}) of {field_name(field, seen[i, j, m])}")
        seen[i, j, m] = t
        converged = check.flag(e, "converged", where)
        gait = None
        if converged:
            gait = (check.array(e, "alpha", where, (st.N_U, st.N_ALPHA)),
                    check.array(e, "theta_bounds", where, (2,), increasing=True),
                    check.number(e, "c_out", where, positive=True))
        transitions.append(((i, j, m), converged, gait))
    if len(entries) != n * k * n:  # (more would repeat one)
        i, j, m = next(c for c in np.ndindex(n, k, n) if c not in seen)
        check.fail(field, f"has {len(entries)} transitions, expected {n * k * n} (one per "
                          f"(L_prev, c_in, L_next)); none for ({grid[i]}, {rows[i][j]}, "
                          f"{grid[m]})")
    return {"step_grid": grid, "speed_grid": speed_grid, "dtheta_plus": rates,
            "transitions": transitions}


class GaitLibrary:
    """The shipped library: step_grid (n,) m, speed_grid (n, k) per L_prev, and the
    transition table (n, k, n) of alpha (4, 6), theta bounds (2,), c_out, converged."""

    def __init__(self, record: dict, path: Path | None = None,
                 command: str = "make gait-library", what: str = "gait library",
                 names: dict | None = None):
        """Check `record` (a library file's, or a crouch table's) and build the table.

        path, command, what: the file, the command that rebuilds it and what it is, for the
        messages. names: where each of the record's keys (step_grid, speed_grid, periodic,
        end_periodic, transitions) is in the file if not at its top (a crouch table's:
        "levels[0].tables.enter" for transitions). Every fault is one GaitLibraryError
        (`_check_record`).
        """
        self.record, self.path, self.command = record, path, command
        self.sha256 = None  # of the file, set by `load`
        check = RecordCheck(path, what, command, GaitLibraryError)
        names = {**_RECORD_NAMES, **(names or {})}
        table = _check_record(check, record, names)
        self.step_grid, self.speed_grid = table["step_grid"], table["speed_grid"]
        n, k = len(self.step_grid), self.speed_grid.shape[1]
        self.alpha = np.full((n, k, n, st.N_U, st.N_ALPHA), np.nan)
        self.theta_bounds = np.full((n, k, n, 2), np.nan)
        self.c_out = np.full((n, k, n), np.nan)
        self.converged = np.zeros((n, k, n), dtype=bool)
        for (i, j, m), converged, gait in table["transitions"]:
            self.converged[i, j, m] = converged
            if converged:
                self.alpha[i, j, m], self.theta_bounds[i, j, m], self.c_out[i, j, m] = gait
        self.periodic = record["periodic"]
        # The gaits the transitions end on (another family's for a crouch entry or exit).
        self.end_periodic = record.get("end_periodic", self.periodic)
        self.dtheta_plus = table["dtheta_plus"]  # P(L)'s post-impact theta rate: c's unit
        self._converged_index = np.argwhere(self.converged)  # (N, 3): every converged (i, j, m)
        empty = np.flatnonzero(~self.converged.any(axis=(1, 2)))
        if empty.size:
            check.fail(names["transitions"], f"has no converged transition from L_prev = "
                                             f"{self.step_grid[empty].tolist()} m")

    @classmethod
    def load(cls, path: Path | str | None = None, check_model: bool = True) -> GaitLibrary:
        """Load a library: a name of `LIBRARY_FILES` ("standard", "wide"), a library file's
        path, or None (the standard one). check_model: refuse a library built for another
        model (its `made_by.model_hash`, `rabbit_model.contract.same_model`)."""
        path, command = library_file(path)
        record, sha256, command = read_library(path, "gait library", command, check_model,
                                                advice=NEW_LIBRARY_ADVICE)
        library = cls(record, path, command)
        library.sha256 = sha256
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
            from rabbit_cbf.model.robot import Rabbit

            robot = robot or Rabbit()
            peak = -np.inf
            for _, gait in self.grid_gaits():
                for q in poses_on_gait(gait.alpha, gait.theta_bounds, n):
                    peak = max(peak, float(robot.points(q)["torso_top"][1]))
            self._head_peak = peak
        return self._head_peak

    def nearest_converged(self, i: int, j: int, m: int) -> tuple[int, int, int]:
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
        (`nearest_converged`; counted in `substituted`). Units: L in m, c dimensionless.
        """
        i0, i1, wi, clamp_prev = bracket(self.step_grid, L_prev)
        m0, m1, wm, clamp_next = bracket(self.step_grid, L_next)
        alpha = np.zeros((st.N_U, st.N_ALPHA))
        tb = np.zeros(2)
        c_out = 0.0
        corners, substituted, clamp_speed = [], 0, False
        for i, w_i in _weighted(i0, i1, wi):
            j0, j1, wj, clamped = bracket(self.speed_grid[i], c_in)
            clamp_speed |= clamped
            for j, w_j in _weighted(j0, j1, wj):
                for m, w_m in _weighted(m0, m1, wm):
                    w = w_i * w_j * w_m
                    ii, jj, mm = ((i, j, m) if self.converged[i, j, m]
                                  else self.nearest_converged(i, j, m))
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
