"""What every plant's run loop shares (`hybrid.HybridSimulator`, `mujoco_plant.MujocoSimulator`):
the simulator's options (`SimConfig`), how the plant differs from the controller's model
(`ModelError`) and what the controller measures (`measured_controller`), the start of each
step (`start_step`: the planner, then the controller), where a run continues a walk
(`Resume`), and what a run records (`Recorder` -> `WalkResult`, one `StepRecord` per step).
"""

from __future__ import annotations

import dataclasses
import math
import numbers
from dataclasses import dataclass, field

import numpy as np

from rabbit_model import parameters as par
from rabbit_model import state as st
from rabbit_cbf.model.robot import finite_number
from rabbit_cbf.options import FIELD_DEFAULT, option
from rabbit_cbf.sim.monitors import Failure


def start_step(controller, planner, k, stance_x, q, dq, previous_length, limits) -> None:
    """Step k begins at (q, dq): the planner (if any) chooses its gait, then the controller
    sets up the step (barrier geometry, output re-anchoring). Every simulator calls this.
    limits: (l_min, l_max) of the step's foothold relative to the stance foot, or Nones."""
    if planner is not None:
        from rabbit_cbf.gaits.planner import StepContext

        target = None if limits[0] is None else (float(limits[0]), float(limits[1]))
        context = StepContext(k, q.copy(), dq.copy(), float(stance_x),
                              None if previous_length is None else float(previous_length),
                              target)
        controller.set_gait(planner.plan(context))
    controller.begin_step(k, stance_x, q, dq)


def measured_controller(controller, error: "ModelError"):
    """The per-tick torque as the plant receives it: `controller` itself, or, with the
    `ModelError`'s noise and delay, a callable (q, dq) -> u that hands the controller the
    state with seeded Gaussian noise and returns the previous tick's torque (on the first
    tick, its own). Every simulator's loop calls what this returns."""
    if not (error.noise_q or error.noise_dq or error.delay_ticks):
        return controller
    noise = np.random.default_rng(error.noise_seed)
    delayed = []  # the torque computed last tick

    def measured(q, dq):
        if error.noise_q or error.noise_dq:
            q = q + noise.normal(0.0, error.noise_q, st.N_Q)
            dq = dq + noise.normal(0.0, error.noise_dq, st.N_Q)
        u = np.array(controller(q, dq), dtype=float)
        if not error.delay_ticks:
            return u
        applied = delayed[0] if delayed else u
        delayed[:] = [u]
        return applied

    return measured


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


DELAY_TICKS = (0, 1)
"""The input delays a `ModelError` can give, in control ticks."""


@dataclass(frozen=True)
class ModelError:
    """How the simulated robot (the plant) differs from the model the controller uses.

    mass_scale: every link's mass and inertia times this factor (the rotor inertia, the
        friction and the geometry stay): M_plant = s M_links + R, bias_plant = s bias.
    friction_scale: the joint friction (viscous and Coulomb) times this factor.
    noise_q, noise_dq: standard deviation of the zero-mean Gaussian noise on the angles (rad)
        and rates (rad/s) the controller is given (the plant keeps the true state), drawn
        from `noise_seed`.
    delay_ticks: one of `DELAY_TICKS` (0 or 1): the torque applied in a tick is the one computed the tick before.
    torso_com_shift: m, the torso's centre of mass moved along the torso (up > 0); MuJoCo
        only (the hybrid model's geometry is compiled into its C).

    The mass scale needs no other generated code: with s M_links + R the stance dynamics
    are the nominal ones with the rotor inertia R/s, the friction F/s and the torque u/s
    (divide the equations by s), the impact map's velocities are the nominal map's with
    R/s and its impulse s times, and the ground reaction is s times the nominal one.
    """

    mass_scale: float = field(default=1.0, metadata=option(
        "--mass-scale", "every link's mass and inertia times this (e.g. 1.1 for +10%%)",
        shown=FIELD_DEFAULT, type=float))
    friction_scale: float = field(default=1.0, metadata=option(
        "--friction-scale", "the joint friction times this (e.g. 0.7 for -30%%)",
        shown=FIELD_DEFAULT, type=float))
    noise_q: float = field(default=0.0, metadata=option(
        "--noise", "Gaussian noise on the angles (rad) and rates (rad/s) the controller "
        "measures", shown=FIELD_DEFAULT, pair=("noise_q", "noise_dq"), type=float, nargs=2,
        metavar=("Q_STD", "DQ_STD")))
    noise_dq: float = 0.0
    delay_ticks: int = field(default=0, metadata=option(
        "--delay-ticks", "1: the torque is applied one tick late", shown=FIELD_DEFAULT,
        type=int, choices=DELAY_TICKS))
    noise_seed: int = 0
    """The noise generator's seed (a walk: its terrain seed; a campaign: each run's seed)."""
    torso_com_shift: float = field(default=0.0, metadata=option(
        "--torso-com-shift", "m, the torso's COM moved along the torso (MuJoCo only)",
        shown=FIELD_DEFAULT, type=float))

    def __post_init__(self):
        for name in ("mass_scale", "friction_scale"):
            finite_number(getattr(self, name), name)
        for name in ("noise_q", "noise_dq"):
            finite_number(getattr(self, name), name, positive=False)
        if self.delay_ticks not in DELAY_TICKS or isinstance(self.delay_ticks, bool):
            raise ValueError(f"delay_ticks must be 0 or 1, got {self.delay_ticks!r}")
        shift = self.torso_com_shift
        if isinstance(shift, bool) or not isinstance(shift, numbers.Real) or not (
                math.isfinite(shift) and abs(shift) < par.TORSO.length):
            raise ValueError(f"torso_com_shift must be a finite number of m within the torso "
                             f"(|shift| < {par.TORSO.length}), got {shift!r}")

    @property
    def is_nominal(self) -> bool:
        return self == ModelError(noise_seed=self.noise_seed)

    def plant_params(self, model_params: np.ndarray) -> np.ndarray:
        """The generated functions' model_params (`state.MODEL_PARAM_NAMES`) that make the
        nominal stance dynamics the plant's when given the torque u / mass_scale."""
        p = np.array(model_params, dtype=float)
        s = self.mass_scale
        p[0] /= s  # rotor inertia R/s
        p[1:5] *= self.friction_scale / s  # viscous and Coulomb friction F/s
        return p

    def record(self) -> dict:
        return dataclasses.asdict(self)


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


