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

from dataclasses import dataclass

import numpy as np

from rabbit_cbf.gaits.gait import Gait

GAIT_CHOICES = ("library", "nominal", "library-periodic")
"""library: transitions T(L_prev, c_in, L_next) with one-step preview; nominal: the paper's
one gait; library-periodic: an ablation, the library's periodic gait P(L_next) alone."""
LIBRARY_GAITS = ("library", "library-periodic")
"""The choices planned from the gait library."""


@dataclass(frozen=True)
class StepContext:
    """What a planner knows at the start of step `index` (one-step preview).

    q, dq: (5,) the step's initial state (post-impact, relabelled), rad, rad/s.
    stance_x: world x of the stance foot, m.
    previous_step_length: m, the measured length of the step just taken (None for step 0).
    target: (l_min, l_max) m, this step's foothold relative to the stance foot, or None.
    """

    index: int
    q: np.ndarray
    dq: np.ndarray
    stance_x: float
    previous_step_length: float | None
    target: tuple[float, float] | None


class NominalPlanner:
    """One gait for every step (the paper's single-gait method)."""

    name = "nominal"
    library = None
    """No gait library (summary.json's `library` is null)."""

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
    from rabbit_cbf.gaits.library import GaitLibrary, LibraryPlanner

    mode = "periodic" if gaits == "library-periodic" else "transitions"
    return LibraryPlanner(GaitLibrary.load(library), mode=mode, reanchor=reanchor,
                          head_room=head_room)
