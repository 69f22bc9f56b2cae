"""Step planners: at the start of every step, decide the gait the controller tracks.

The simulator calls `planner.plan(context)` with the step's initial (post-impact) state, the
step just taken and the next foothold, and hands the returned `Gait` to the controller
(`controller.set_gait(gait)`) before `controller.begin_step(...)`. A controller therefore no
longer owns one gait for its life.

    NominalPlanner   the paper's method: the same periodic gait for every step, bent by the
                     barriers (`--gaits nominal`).
    LibraryPlanner   a step-to-step gait library with one-step preview (`--gaits library`,
                     `rabbit_cbf.gaits.library`).
"""

from __future__ import annotations

import functools
import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from rabbit_model import state as st
from rabbit_cbf.gaits.crouch import CrouchLibrary
from rabbit_cbf.gaits.gait import Gait, reanchored, torso_swing_scaled
from rabbit_cbf.gaits.library import (DEFAULT_START_STEP, LIBRARY_FILES, GaitLibrary,
                                      bracket)

GAIT_CHOICES = ("library", "nominal", "library-periodic")
"""library: transitions T(L_prev, c_in, L_next) with one-step preview; nominal: the paper's
one gait; library-periodic: an ablation, the library's periodic gait P(L_next) alone."""
LIBRARY_GAITS = ("library", "library-periodic")
"""The choices planned from the gait library."""
TORSO_RATIO_DEADBAND = 0.05
"""A torso inertia ratio (`StepContext.torso_inertia_ratio`) within this of 1 plans the gaits
as designed: the estimate's own scatter on the nominal robot, so that its walks stay the
library's."""
TORSO_RATIO_SIGNIFICANCE = 3.0
"""... and one within this many standard errors of 1 too (`torso_inertia_error`): under
measurement noise the estimate wanders (0.75-1.42 on the nominal robot with 2 mrad / 20
mrad/s) with a standard error of 0.09-0.45, against 0.004-0.009 under a payload."""


@dataclass(frozen=True)
class StepContext:
    """What a planner knows at the start of step `index` (one-step preview).

    q, dq: (5,) the step's initial state (post-impact, relabelled), rad, rad/s.
    stance_x: world x of the stance foot, m.
    previous_step_length: m, the measured length of the step just taken (None for step 0).
    target: (l_min, l_max) m, this step's foothold relative to the stance foot, or None.
    torso_inertia_ratio: the controller's estimate of the robot's torso inertia about the hip
        relative to the model's, per the links' overall scale (1: as designed;
        `control.identification.TorsoInertiaEstimator`), or None: no estimate.
    torso_inertia_error: its standard error (inf: nothing measured yet; None: exact).
    """

    index: int
    q: np.ndarray
    dq: np.ndarray
    stance_x: float
    previous_step_length: float | None
    target: tuple[float, float] | None
    torso_inertia_ratio: float | None = None
    torso_inertia_error: float | None = None


class NominalPlanner:
    """One gait for every step (the paper's single-gait method)."""

    name = "nominal"
    library = None
    """No gait library (summary.json's `library` is null)."""
    on_clamp = None
    """(Nothing to clamp: the one gait is planned as it is.)"""

    def __init__(self, gait: Gait):
        self.gait = gait

    def plan(self, context: StepContext) -> Gait:
        return self.gait

    def start_state(self):
        """Where a walk with this planner starts: the gait's periodic post-impact state."""
        return self.gait.q_plus, self.gait.dq_plus

    def record(self) -> list[dict]:
        """Per-step plan records for summary.json (nothing to record: always the same gait)."""
        return []

    def drain_record(self) -> list[dict]:
        """The records so far, forgotten here (a streamed walk writes them out part by
        part)."""
        return []


def make_planner(gaits: str, gait: Gait | None = None, reanchor: bool = True,
                 head_room=(), library=None):
    """The planner for `--gaits`: "nominal" (the paper's single gait, `gait` or the shipped
    0.45 m one), "library" (the shipped gait library, `rabbit_cbf.gaits.library`) or
    "library-periodic" (its periodic gaits only). reanchor: the library planners re-anchor
    each step's gait on the actual post-impact state (False: the ablation). head_room: (n,)
    m per step, the lowest thing over the head (inf: nothing): the library planners crouch
    under it (`LibraryPlanner`); the nominal gait walks as it is. library: the gait library
    of the library planners (`rabbit_cbf.gaits.library.GaitLibrary.load`: "standard", "wide",
    a file's path, or None: the standard one)."""
    if gaits not in GAIT_CHOICES:
        raise ValueError(f"unknown gaits {gaits!r}; choose from {list(GAIT_CHOICES)}")
    if gaits == "nominal":
        return NominalPlanner(gait or Gait.load())

    mode = "periodic" if gaits == "library-periodic" else "transitions"
    return LibraryPlanner(GaitLibrary.load(library), mode=mode, reanchor=reanchor,
                          head_room=head_room)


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
    on_clamp: callable(str) or None (the default): given `clamp_warning`'s line for every
        step planned with an index clamped to the grid (`Walk.run(notes=...)` sets it).

    With the controller's torso estimate in the context (`StepContext.torso_inertia_ratio`),
    the step's torso swing is scaled by its inverse (`gait.torso_swing_scaled`) where it is
    more than `TORSO_RATIO_DEADBAND` and `TORSO_RATIO_SIGNIFICANCE` standard errors above 1:
    the swing only ever shrinks. A swing larger than designed was never checked against the
    torque and friction limits the library's gaits were optimised within, and a lighter
    torso's reading came with losses (mass x0.7 with the swing grown: 251/300 steps at
    friction x0.5, against 284/300 as designed). Never on a crouched step either, whose head
    height under a ceiling or an obstacle is designed with its torso's pitch.
    """

    name = "library"
    on_clamp = None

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
            m0, m1, wm, clamped = bracket(lib.step_grid, L_next)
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
        ratio, error = context.torso_inertia_ratio, context.torso_inertia_error
        if ratio is not None:
            error = 0.0 if error is None else float(error)
            plan["torso_inertia_ratio"] = round(float(ratio), 6)
            plan["torso_inertia_error"] = round(float(error), 6) if np.isfinite(error) else None
            plan["torso_swing_scale"] = 1.0
            crouched = "crouch" in plan and plan["crouch"] != [None, None]
            if (ratio - 1.0 > max(TORSO_RATIO_DEADBAND, TORSO_RATIO_SIGNIFICANCE * error)
                    and not crouched):  # (a crouched gait's head height is its torso's)
                # A torso heavier about the hip than designed swings the legs harder: its
                # swing scaled by the inverse ratio (`TorsoInertiaEstimator` says why).
                alpha = torso_swing_scaled(alpha, tb, 1.0 / ratio)
                plan["torso_swing_scale"] = round(1.0 / ratio, 6)
        self.plans.append(plan)
        if plan["clamped"] and self.on_clamp is not None:
            self.on_clamp(clamp_warning(plan, lib, self.library))
        return Gait(alpha=alpha, theta_bounds=np.asarray(tb, dtype=float),
                    q_minus=np.full(st.N_Q, np.nan), dq_minus=np.full(st.N_Q, np.nan),
                    q_plus=np.asarray(context.q, float), dq_plus=np.asarray(context.dq, float),
                    step_length=L_next, period=float("nan"), speed=float("nan"), record=plan)

    def record(self) -> list[dict]:
        """Per step: the plan (indices, interpolation corners and weights, c_out planned; with
        a torso estimate, `torso_inertia_ratio`, `torso_inertia_error` and the
        `torso_swing_scale` planned)."""
        return list(self.plans)

    def drain_record(self) -> list[dict]:
        """The records so far, forgotten here (a streamed walk writes them out part by
        part; the plans carry no state between steps)."""
        plans, self.plans = self.plans, []
        return plans


@functools.lru_cache(maxsize=None)
def _shipped_grid(path: Path) -> tuple[float, float] | None:
    """(first, last) m of the step grid of the shipped library file `path`; None if it is
    missing or unreadable (it is then no suggestion)."""
    try:
        grid = json.loads(Path(path).read_text())["step_grid"]
        return float(grid[0]), float(grid[-1])
    except (OSError, ValueError, KeyError, IndexError, TypeError):
        return None


def shipped_grids() -> dict[str, tuple[float, float]]:
    """{name: (first, last) m} of the step grids of the shipped gait libraries
    (`library.LIBRARY_FILES`: standard 0.20-0.65 m, wide 0.15-0.75 m)."""
    grids = {name: _shipped_grid(path) for name, (path, _) in LIBRARY_FILES.items()}
    return {name: grid for name, grid in grids.items() if grid is not None}


def library_label(library: GaitLibrary) -> str:
    """How a warning names `library`: "the standard library" / "the wide library" for a
    shipped one, else "the library <path>"."""
    path = None if library.path is None else Path(library.path).resolve()
    for name, (shipped, _) in LIBRARY_FILES.items():
        if path is not None and path == Path(shipped).resolve():
            return f"the {name} library"
    return f"the library {library.path}" if library.path is not None else "the gait library"


def clamp_warning(plan: dict, table: GaitLibrary, library: GaitLibrary) -> str:
    """One line: step `plan["step"]` (numbered from 0, as summary.json's planner[].step) was
    planned with `plan["clamped"]` indices outside the grid of `table` (the transition table
    used: `library` itself, or one of its crouched families'). For a step length (L_next,
    the foothold's centre; L_prev, the step just taken) it names the length asked, the grid,
    the length planned instead, and the shipped library (not the one in use) whose grid covers
    it (`--library NAME`) or that none does (and how to build one); for a crouched family,
    that the crouched gaits cover only their own grid (`--library` does not change them); for
    the speed factor c_in its grid at L_prev."""
    grid = (float(table.step_grid[0]), float(table.step_grid[-1]))
    label = library_label(library)
    if table is not library:
        label += "'s crouched family"
    parts = []
    for name in plan["clamped"]:
        if name in ("L_next", "L_prev"):
            asked = plan[name]
            what = ("planned length" if name == "L_next" else
                    "the previous step's length")
            edge = min(max(asked, grid[0]), grid[1])
            in_use = library_label(library)
            covering = [n for n, (lo, hi) in shipped_grids().items()
                        if lo <= asked <= hi and in_use != f"the {n} library"]
            if table is not library:  # (the crouched families are make crouch-library's)
                advice = ("the crouched gaits under a ceiling or an obstacle are designed for "
                          "that grid only (make crouch-library builds them; --library does "
                          "not change them)")
            else:
                advice = (f"--library {covering[0]} covers it" if covering else
                          "no shipped library covers it ("
                          + ", ".join(f"{n} {lo:.3f}-{hi:.3f} m"
                                      for n, (lo, hi) in shipped_grids().items())
                          + "): build one with python -m gaitopt.library --grid A:B --out "
                            "PATH and give --library PATH")
            parts.append(f"{what} {asked:.3f} m ({name}) is outside {label}'s step grid "
                         f"{grid[0]:.3f}-{grid[1]:.3f} m, planned as {edge:.3f} m; {advice}")
        elif name == "c_in":
            i = int(np.argmin(np.abs(table.step_grid - plan["L_prev"])))
            speeds = table.speed_grid[i]
            parts.append(f"speed factor c_in {plan['c_in']:.3f} is outside {label}'s speed "
                         f"grid {speeds[0]:.3f}-{speeds[-1]:.3f} at L_prev "
                         f"{plan['L_prev']:.3f} m, planned from its edge")
    return f"warning: step {plan['step']}: " + "; ".join(parts)
