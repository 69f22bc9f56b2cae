"""Barrier parameters of the CLF-CBF-QP (paper Section 4): gains and per-step geometry.

The generated functions take one vector `barrier_params` (`state.BARRIER_PARAM_NAMES`); this
module is its only writer. Geometry is relative to the current stance foot (m); a controller
updates it at the start of every step (`BarrierSchedule`). See `codegen/barriers.py` for the
barriers themselves.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from rabbit_model import state as st

_INDEX = {name: i for i, name in enumerate(st.BARRIER_PARAM_NAMES)}


@dataclass(frozen=True)
class BarrierGains:
    """Gains and shapes of the barriers (paper eq. 34, 30, 42).

    gamma_b (1/s): h = gamma_b g + dg/dt; the larger, the later the barrier bites (g may
        approach zero at rate gamma_b). gamma: dh/dt >= -gamma h^3 (eq. 30 with B = 1/h).
    far_tilt (rad, in [0, pi/2)): how far below the ground the far circle's centre sits
        (codegen/barriers.py); 0 is the paper's circle, the default 1.14 the gait's touchdown
        direction atan2(1.03, 0.47).
    foothold_R1, foothold_R2 (m): radii offsets of the two foothold circles (eq. 42). A large
        R1 makes the far circle a near-vertical wall at l_max; R2 sets how high the near circle's
        dome rises between the stance foot and l_min (height ~ (l_min/2)^2 / (2 R2)).
    """

    foothold_R1: float = 2.0
    foothold_R2: float = 0.8
    far_tilt: float = 1.14
    far_gamma_b: float = 26.0
    far_gamma: float = 185.0
    near_gamma_b: float = 86.0
    near_gamma: float = 8.0e4
    ceiling_gamma_b: float = 10.0
    ceiling_gamma: float = 1.0
    obstacle_gamma_b: float = 10.0
    obstacle_gamma: float = 1.0
    clearance_gamma_b: float = 10.0
    clearance_gamma: float = 100.0

    def __post_init__(self):
        for name, value in asdict(self).items():
            if name == "far_tilt":
                if not (math.isfinite(value) and 0 <= value < math.pi / 2):
                    raise ValueError(f"far_tilt must be in [0, pi/2) rad (0: the paper's far "
                                     f"circle), got {value}")
            elif not (math.isfinite(value) and value > 0):
                raise ValueError(f"barrier gain {name} must be a finite number > 0, got {value}")


NOMINAL_GAINS = BarrierGains()
"""Tuned for the paper's method: one 0.45 m gait bent by the barriers over every foothold."""
LIBRARY_GAINS = BarrierGains(far_gamma_b=100.0, clearance_gamma_b=100.0,
                             ceiling_gamma=1000.0, obstacle_gamma=1000.0, far_tilt=1.0)
"""With the gait library each planned step already lands on its foothold's centre (the CLF-QP
alone lands seed 0's 30 steps within 0.6 mm); the barriers are the last centimetre of
correction and must not bend a good plan. Measured (`rabbit-cbf campaign --seeds 0-9`,
footholds [0.25, 0.60] m, 4 cm, 30 steps): with the nominal gains the swing-clearance barrier
(gamma_b 10 1/s) lifts the foot as it passes the stance foot low in a long-to-short step and
the far barrier (gamma_b 26 1/s) lands long steps 1-2 cm short, and seed 0 ends in step 12;
with far_gamma_b = clearance_gamma_b = 100 1/s seeds 0-9 land 300/300 steps with no failed
QP tick (far 300 and near 300 as well: 300/300, one failed tick).

The far circle is tilted 1.0 rad (the nominal gait's 1.14 less 0.14), chosen by measurement
over five campaigns (`rabbit-cbf campaign --scenario footholds --steps 30 --jobs 2
--barrier-gain far_tilt=T`; wide: `--seeds 0-49 --gaits library --library wide --min-step
0.15 --max-step 0.75`; mass: `--seeds 0-19 --mass-scale S`; delay: `--seeds 0-19
--delay-ticks 1`; standard: `--seeds 0-49`; all with the near circle only short of l_min,
codegen/barriers.py, and the slow-start substitution of `GaitLibrary.nearest_converged`):

    tilt (rad)   wide [0.15, 0.75]   mass 0.9   mass 1.1   delay 1   standard
    0            1492/1500           83/600     556/600    441/600   1500/1500
    0.8          1492                600        404        567       1500
    0.9          1492                600        393        567       1500
    1.0          1500                600        429        567       1500
    1.14         828                 600        561        567       1500

Tilted further than a step's own touchdown direction (0.99 rad for the 0.15 m gait, 1.11 for
0.20 m, 0.61 for 0.70 m) the circle cuts across the planned descent and lands it short: 1.14
fails the short steps of the wide terrain. The paper's circle (0, a vertical wall at l_max)
lets an overshooting foot (the lighter robot of mass 0.9) run on until the last millisecond,
where the row brakes it with every joint at 150 N m and the stance foot slips. A per-step
tilt from each plan's steepest descent (an experiment, removed) did worse: 243, 1491, 452,
551, 1500. The heavier robot (mass 1.1) is the one campaign that 1.0 does worse on than 1.14:
its long steps land 1-2 cm long and the steps after them fail.

Under a ceiling or past an obstacle the library plans crouched steps (`gait_library.
CrouchLibrary`) whose head stays 1 cm or more below it. The row dh/dt >= -gamma h^3 binds
where h^3 is small against the head's own dh/dt, i.e. the smaller gamma, the farther from the
ceiling it bends the plan. Measured on the default ceiling walk (`rabbit-cbf walk --scenario
ceiling --steps 10 --barrier-gain ceiling_gamma=G`): G = 1 (the nominal gains), with the
1.35 m family (4 cm of clearance), steps 3-5 land 2.7-4.4 cm short with |u| at 150 N m and
the stance foot at the contact rows' limits; G = 100 with the 1.38 m family (1 cm of
clearance) lands steps 2-4 1.2-2.8 cm short, |u| at 150 N m for 5 ticks; G = 1000 walks the
plan (0.4505 m steps, |u| <= 72 N m, clearance 1.0 cm). Any gamma > 0 keeps h >= 0."""


def default_gains(gaits: str | None) -> BarrierGains:
    """The barrier gains for a step planner (`rabbit_cbf.gaits.planner.GAIT_CHOICES`)."""
    from rabbit_cbf.gaits.planner import LIBRARY_GAITS

    return LIBRARY_GAINS if gaits in LIBRARY_GAITS else NOMINAL_GAINS


class BarrierParams:
    """The `barrier_params` vector, written in place (`vector` may be a generated input
    buffer). Every barrier starts switched off."""

    def __init__(self, gains: BarrierGains | None = None, vector: np.ndarray | None = None):
        self.gains = gains or BarrierGains()
        self.vector = np.zeros(len(st.BARRIER_PARAM_NAMES)) if vector is None else vector
        self.vector[:] = 0.0
        for name, value in asdict(self.gains).items():
            self.vector[_INDEX[name]] = value

    def __getitem__(self, name: str) -> float:
        return float(self.vector[_INDEX[name]])

    def _set(self, **values) -> None:
        for name, value in values.items():
            self.vector[_INDEX[name]] = value

    def set_foothold(self, l_min: float, l_max: float) -> None:
        """The next foothold spans [l_min, l_max] m ahead of the stance foot."""
        if not (math.isfinite(l_min) and math.isfinite(l_max) and 0 < l_min < l_max):
            raise ValueError(f"a foothold needs 0 < l_min < l_max (m ahead of the stance foot), "
                             f"got [{l_min}, {l_max}]")
        self._set(foothold_on=1.0, l_min=l_min, l_max=l_max)

    def clear_foothold(self) -> None:
        self._set(foothold_on=0.0)

    def set_ceiling(self, height: float) -> None:
        """The head stays below `height` m (above the stance foot's ground level)."""
        if not (math.isfinite(height) and height > 0):
            raise ValueError(f"the ceiling height must be a finite number > 0 m, got {height}")
        self._set(ceiling_on=1.0, ceiling_height=height)

    def clear_ceiling(self) -> None:
        self._set(ceiling_on=0.0)

    def set_obstacle(self, x: float, z: float, radius: float) -> None:
        """The head stays outside the circle of `radius` m resting on (x, z) from above
        (x relative to the stance foot)."""
        if not (math.isfinite(x) and math.isfinite(z) and math.isfinite(radius) and radius > 0):
            raise ValueError(f"an obstacle needs finite x, z and a radius > 0 m, got "
                             f"({x}, {z}, {radius})")
        self._set(obstacle_on=1.0, obstacle_x=x, obstacle_z=z, obstacle_radius=radius)

    def clear_obstacle(self) -> None:
        self._set(obstacle_on=0.0)

    def set_clearance(self, on: bool = True) -> None:
        """Switch the swing-foot clearance barrier (behind the stance foot) on or off."""
        self._set(clearance_on=1.0 if on else 0.0)

    def set_contact(self, friction_coefficient: float, min_normal_force: float) -> None:
        """Keep the stance foot's reaction inside the friction cone |F_t| <= mu F_n with
        F_n >= min_normal_force (N)."""
        if not (math.isfinite(friction_coefficient) and friction_coefficient > 0
                and math.isfinite(min_normal_force) and min_normal_force >= 0):
            raise ValueError(f"contact rows need a friction coefficient > 0 and a minimum "
                             f"normal force >= 0 N, got ({friction_coefficient}, "
                             f"{min_normal_force})")
        self._set(contact_on=1.0, friction_coefficient=friction_coefficient,
                  min_normal_force=min_normal_force)

    def clear_contact(self) -> None:
        self._set(contact_on=0.0)


class BarrierSchedule:
    """Which barriers are on in each step, and where: the terrain relative to each step's
    stance foot, written into `params` (a `BarrierParams`) at the start of every step.

    footholds: a `rabbit_cbf.terrain.Footholds` (or None): at the start of step k the two
        foothold barriers get [l_min, l_max] of foothold k relative to the stance foot (off
        past the last foothold). ceiling: a `rabbit_cbf.terrain.Ceiling` (or None), on during
        its steps. obstacle: a `rabbit_cbf.terrain.Obstacle` (or None), on in every step,
        placed relative to each step's stance foot. swing_clearance: the swing-foot clearance
        barrier on at the start of every step.
    """

    def __init__(self, params: BarrierParams, footholds=None, ceiling=None, obstacle=None,
                 swing_clearance: bool = True):
        self.params = params
        self.footholds = footholds
        self.ceiling = ceiling
        self.obstacle = obstacle
        self.swing_clearance = bool(swing_clearance)
        params.set_clearance(self.swing_clearance)

    def begin_step(self, index: int, stance_x: float) -> None:
        """Step `index` starts with the stance foot at `stance_x` m."""
        params = self.params
        params.set_clearance(self.swing_clearance)
        if self.footholds is not None and index < len(self.footholds):
            params.set_foothold(*self.footholds.limits(index, stance_x))
        else:
            params.clear_foothold()
        if self.ceiling is not None and index in self.ceiling.steps:
            params.set_ceiling(self.ceiling.height)
        else:
            params.clear_ceiling()
        if self.obstacle is not None:
            params.set_obstacle(self.obstacle.x - stance_x, self.obstacle.z,
                                self.obstacle.radius)

    def touchdown(self) -> None:
        """The swing foot is on the ground: its barriers (the foothold circles and the
        clearance) are off until the next step begins."""
        self.params.clear_foothold()
        self.params.set_clearance(False)
