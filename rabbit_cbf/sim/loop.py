"""What every plant's run loop shares (`hybrid.HybridSimulator`, `mujoco_plant.MujocoSimulator`):
the simulator's options (`SimConfig`), what the controller measures under a `ModelError`
(`measured_controller`), the start of each
step (`start_step`: the planner, then the controller), where a run continues a walk
(`Resume`), and what a run records (`Recorder` -> `WalkResult`, one `StepRecord` per step).
"""

from __future__ import annotations

import numbers
from dataclasses import dataclass, field

import numpy as np

from rabbit_model import state as st
from rabbit_cbf.control.estimators import DelayLine
from rabbit_cbf.model.robot import finite_number
from rabbit_cbf.sim.model_error import ModelError
from rabbit_cbf.sim.monitors import Failure


def start_step(controller, planner, k, stance_x, q, dq, previous_length, limits) -> None:
    """Step k begins at (q, dq): the planner (if any) chooses its gait, then the controller
    sets up the step (barrier geometry, output re-anchoring). Every simulator calls this.
    limits: (l_min, l_max) of the step's foothold relative to the stance foot, or Nones."""
    if planner is not None:
        from rabbit_cbf.gaits.planner import StepContext

        target = None if limits[0] is None else (float(limits[0]), float(limits[1]))
        torso = getattr(controller, "torso_inertia_estimate", None)  # (a QP controller's)
        torso = None if torso is None else torso()
        context = StepContext(k, q.copy(), dq.copy(), float(stance_x),
                              None if previous_length is None else float(previous_length),
                              target, *((None, None) if torso is None else torso))
        controller.set_gait(planner.plan(context))
    controller.begin_step(k, stance_x, q, dq)


class MeasuredController:
    """The controller as the plant sees it under a `ModelError`'s noise and delay: called
    with the true state, it hands the controller the state with seeded Gaussian noise and
    returns the torque computed `delay_ticks` ticks before (until there is one, the first
    tick's). The torques still in flight belong to physical motors: `relabel()`, at every
    swap of the legs' roles, swaps them with the legs (`control.estimators.DelayLine`)."""

    def __init__(self, controller, error: ModelError):
        self.controller, self.error = controller, error
        self._noise = np.random.default_rng(error.noise_seed)
        self._line = DelayLine(error.delay_ticks)
        self.relabel = self._line.relabel

    def __call__(self, q, dq):
        error = self.error
        if error.noise_q or error.noise_dq:
            q = q + self._noise.normal(0.0, error.noise_q, st.N_Q)
            dq = dq + self._noise.normal(0.0, error.noise_dq, st.N_Q)
        u = np.array(self.controller(q, dq), dtype=float)
        return self._line.send(u) if error.delay_ticks else u


def measured_controller(controller, error: ModelError):
    """The per-tick torque as the plant receives it: `controller` itself, or, with the
    `ModelError`'s noise and delay, its `MeasuredController`. Every simulator's loop calls
    what this returns, and its `relabel` (if it has one) when the legs swap roles."""
    if not (error.noise_q or error.noise_dq or error.delay_ticks):
        return controller
    return MeasuredController(controller, error)


@dataclass
class SimConfig:
    """control_dt: control period, s (1 kHz). substeps: RK4 steps per control tick.
    max_step_duration: s, a longer step means theta stopped progressing."""

    control_dt: float = 1e-3
    substeps: int = 4
    max_step_duration: float = 3.0

    def __post_init__(self):
        for name in ("control_dt", "max_step_duration"):
            finite_number(getattr(self, name), name, unit="s")
        if (isinstance(self.substeps, bool) or not isinstance(self.substeps, numbers.Integral)
                or self.substeps < 1):
            raise ValueError(f"substeps must be a whole number >= 1, got {self.substeps!r}")


@dataclass
class StepRecord:
    """One completed step: it ends with the impact at t_impact. Lengths in m, times in s,
    impulse (tangential, normal) in N s (None where the simulator has no impact map:
    MuJoCo). l_min/l_max: foothold relative to the stance foot."""

    index: int
    t_start: float
    t_impact: float
    step_length: float
    impulse: tuple
    l_min: float | None = None
    l_max: float | None = None
    valid: bool = True
    """False if the impact failed a validity check (the run's failure says which)."""

    @property
    def duration(self) -> float:
        return self.t_impact - self.t_start

    @property
    def in_range(self) -> bool | None:
        if self.l_min is None:
            return None
        return bool(self.l_min <= self.step_length <= self.l_max)


@dataclass
class WalkResult:
    """Everything a walk produced. Per tick (N,): t, q (N,5), dq (N,5), u (N,4), stance_x.
    Per impact (S,): impact_t, impact_q, impact_dq (pre-impact state)."""

    t: np.ndarray
    q: np.ndarray
    dq: np.ndarray
    u: np.ndarray
    stance_x: np.ndarray
    impact_t: np.ndarray
    impact_q: np.ndarray
    impact_dq: np.ndarray
    steps: list
    completed: bool
    failure: str | None
    """The failure's one-line message (summary.json's `failure`), or None."""
    extra: dict = field(default_factory=dict)
    first_step: int = 0
    """Index of the walk's step this result starts with (a part of a streamed walk)."""
    failure_record: Failure | None = None
    """The failure as fields (`monitors.Failure`: kind, detail, step, t), or None."""

    def step_of_tick(self, t=None) -> np.ndarray:
        """Step index (from 0) of each time in `t` (default: every recorded tick): step k
        runs from impact k-1 (or the start) up to, not including, impact k."""
        return self.first_step + np.searchsorted(self.impact_t, self.t if t is None else t,
                                                 side="right")


@dataclass(frozen=True)
class Resume:
    """Where a run continues a walk (a streamed walk's next part): t (s) and the stance foot's
    world x (m) at its start, its first step's index, and the length of the step before it
    (m; None: the planner's own start)."""

    t: float = 0.0
    stance_x: float = 0.0
    step: int = 0
    previous_length: float | None = None


class Recorder:
    """A run's per-tick and per-impact records, appended as it goes; `result` gives its
    `WalkResult`."""

    def __init__(self):
        self.t, self.q, self.dq, self.u, self.stance_x = [], [], [], [], []
        self.impact_t, self.impact_q, self.impact_dq = [], [], []

    def tick(self, t, q, dq, u, stance_x):
        self.t.append(t)
        self.q.append(q.copy())
        self.dq.append(dq.copy())
        self.u.append(u.copy())
        self.stance_x.append(stance_x)

    def result(self, steps, completed, failure, extra, first_step: int = 0) -> WalkResult:
        def arr(x, width):
            return np.array(x, dtype=float).reshape(-1, width) if width else np.array(x, float)
        return WalkResult(arr(self.t, 0), arr(self.q, 5), arr(self.dq, 5), arr(self.u, 4),
                          arr(self.stance_x, 0), arr(self.impact_t, 0), arr(self.impact_q, 5),
                          arr(self.impact_dq, 5), steps, completed,
                          None if failure is None else failure.message, extra, first_step,
                          failure)


