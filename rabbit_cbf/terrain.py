"""Terrain: discrete footholds (paper Section 4.3 and 5, Fig. 1, 6, 7).

Foothold k is where step k must land, an interval [x_start, x_end] of world x (m). The robot
starts with its stance foot at x = 0 in the middle of a starting foothold; the centres of
successive footholds are `spacing` apart, each spacing drawn uniformly from
[min_step, max_step] with numpy's default generator seeded by `seed` (`Footholds.random`), or
given one per step (`Footholds.from_spacings`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from rabbit_model import parameters as par


DEFAULT_TERRAIN = {"min_step": 0.25, "max_step": 0.60, "width": 0.04}
"""m: the paper's foothold range (Section 5) and a 4 cm foothold; the one place these
defaults are written (`walk.TerrainSpec`, the CLI and `library-check` read them here)."""


@dataclass(frozen=True)
class Footholds:
    """intervals (n, 2): world x of foothold k (step k's target), m. start (2,): the starting
    foothold. Generation parameters are kept for the record (summary.json): seed (None unless
    drawn at random), the smallest and largest centre spacing (m), width (m), and spacings
    (the centre spacings, m, when they were given explicitly; else None)."""

    intervals: np.ndarray
    start: np.ndarray
    seed: int | None
    min_step: float
    max_step: float
    width: float
    spacings: tuple | None = None

    @classmethod
    def random(cls, n_steps: int, seed: int, min_step: float = DEFAULT_TERRAIN["min_step"],
               max_step: float = DEFAULT_TERRAIN["max_step"],
               width: float = DEFAULT_TERRAIN["width"]) -> Footholds:
        """n_steps footholds of `width` m, centre spacing uniform in [min_step, max_step] m."""
        check_foothold_parameters(min_step, max_step, width)
        if n_steps < 1:
            raise ValueError(f"n_steps must be >= 1, got {n_steps}")
        rng = np.random.default_rng(seed)
        centres = np.cumsum(rng.uniform(min_step, max_step, n_steps))
        return cls.from_centres(centres, width, seed=seed, min_step=min_step, max_step=max_step)

    @classmethod
    def from_spacings(cls, spacings, width: float = DEFAULT_TERRAIN["width"]) -> Footholds:
        """One foothold per step, `width` m wide, the centre of foothold k at
        spacings[0] + ... + spacings[k] m (world x; the start foothold is centred at 0).

        spacings: (n,) centre-to-centre distances, m, each finite and larger than `width`
        (narrower and the neighbouring footholds would overlap).
        """
        spacings = check_spacings(spacings, width)
        return cls.from_centres(np.cumsum(spacings), width, min_step=min(spacings),
                                max_step=max(spacings), spacings=spacings)

    @classmethod
    def from_centres(cls, centres, width: float, seed=None, min_step=None,
                     max_step=None, spacings=None) -> Footholds:
        """Footholds of `width` m centred at `centres` (world x, m, increasing). seed,
        min_step, max_step, spacings: recorded as given (min_step / max_step default to the
        smallest / largest centre spacing)."""
        centres = np.asarray(centres, dtype=float)
        if centres.ndim != 1 or not np.all(np.diff(np.r_[0.0, centres]) > width):
            raise ValueError("foothold centres must increase, each more than the width beyond "
                             f"the previous (and the start at 0), got {centres}")
        spacing = np.diff(np.r_[0.0, centres])
        intervals = np.column_stack([centres - width / 2, centres + width / 2])
        return cls(intervals, np.array([-width / 2, width / 2]), seed,
                   float(spacing.min()) if min_step is None else min_step,
                   float(spacing.max()) if max_step is None else max_step, width, spacings)

    def __len__(self) -> int:
        return len(self.intervals)

    def limits(self, k: int, stance_x: float) -> tuple[float, float]:
        """(l_min, l_max): foothold k relative to a stance foot at world x `stance_x`, m."""
        if not 0 <= k < len(self.intervals):
            raise ValueError(f"step {k} has no foothold: the terrain has {len(self)} "
                             f"(steps 0..{len(self) - 1})")
        x_start, x_end = self.intervals[k]
        return float(x_start - stance_x), float(x_end - stance_x)

    def record(self) -> dict:
        """scenario_params of summary.json (world coordinates)."""
        record = {"footholds": self.intervals.tolist(), "start_foothold": self.start.tolist(),
                  "seed": self.seed, "min_step": self.min_step, "max_step": self.max_step,
                  "width": self.width}
        if self.spacings is not None:
            record["spacings"] = list(self.spacings)
        return record

    def centre_spacings(self) -> np.ndarray:
        """(n,) m: the distance from each foothold's centre to the previous one's (foothold 0:
        to the start foothold's), i.e. the step each foothold asks for on the ground."""
        centres = np.r_[self.start.mean(), self.intervals.mean(axis=1)]
        return np.diff(centres)


MAX_SPACING = 2 * (par.FEMUR.length + par.TIBIA.length)
"""m: the longest centre spacing a terrain may ask for (1.6 m): with both 0.8 m legs straight
the feet are at most this far apart, so a longer step is beyond any gait."""
MIN_WIDTH = 1e-3
"""m: the narrowest foothold (1 mm). The foothold barrier needs l_min < l_max in every step's
stance frame; far narrower footholds vanish in the floating-point sum of the world positions
(at 1e-17 m, l_min == l_max), and the library lands within 0.5 mm (median) of a centre."""


def _check_length(name: str, value, low: float, high: float, why: str) -> float:
    """`value` (m) as a float, or a ValueError naming `name` unless low <= value <= high."""
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ValueError(f"{name} must be a number of metres, got {value!r}")
    value = float(value)
    if not math.isfinite(value):
        raise ValueError(f"{name} must be a finite number of metres, got {value}")
    if not low <= value <= high:
        raise ValueError(f"{name} is {value} m, outside [{low}, {high}] m: {why}")
    return value


def check_foothold_parameters(min_step: float, max_step: float, width: float) -> None:
    """Refuse impossible terrain with a message that says what to change: a width in
    [`MIN_WIDTH`, `MAX_SPACING`], steps in (0, `MAX_SPACING`], min_step <= max_step, and
    footholds that do not overlap (width < min_step)."""
    check_width(width)
    for name, value in (("min_step", min_step), ("max_step", max_step)):
        if isinstance(value, (int, float)) and math.isfinite(value) and value <= 0:
            raise ValueError(f"the {name.replace('_', 'imum ')} must be > 0 m, got {value}")
        _check_length(name, value, 0.0, MAX_SPACING, f"no step of RABBIT's 0.8 m legs reaches "
                      f"farther than {MAX_SPACING} m")
    if min_step > max_step:
        raise ValueError(f"the minimum step ({min_step} m) is larger than the maximum step "
                         f"({max_step} m); swap them or widen the range")
    if width >= min_step:
        raise ValueError(f"the foothold width ({width} m) must be smaller than the minimum step "
                         f"({min_step} m), or neighbouring footholds would overlap")


def check_width(width) -> float:
    """The foothold width (m) as a float in [`MIN_WIDTH`, `MAX_SPACING`], else ValueError."""
    if isinstance(width, (int, float)) and not isinstance(width, bool) and width <= 0:
        raise ValueError(f"the foothold width must be > 0 m, got {width}")
    return _check_length("the foothold width", width, MIN_WIDTH, MAX_SPACING,
                         f"a foothold narrower than {MIN_WIDTH * 1000:g} mm vanishes in the "
                         f"floating-point positions of the footholds")


def check_spacings(spacings, width: float) -> tuple[float, ...]:
    """Explicit centre spacings (m, one per step) as a tuple of floats, or a ValueError saying
    which entry is wrong: each must be finite, larger than the foothold width `width` m and at
    most `MAX_SPACING`."""
    if not (isinstance(width, (int, float)) and math.isfinite(width) and width > 0):
        raise ValueError(f"the foothold width must be a finite number > 0 m, got {width!r}")
    width = check_width(width)
    try:
        values = np.asarray(spacings, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"spacings must be a list of numbers (m), got {spacings!r}") from None
    if values.ndim != 1 or values.size == 0:
        raise ValueError(f"spacings must be a non-empty list of centre spacings (m), one per "
                         f"step, got {spacings!r}")
    for k, value in enumerate(values):
        if not math.isfinite(value):
            raise ValueError(f"spacing {k} (step {k}) must be a finite number of metres, got "
                             f"{value}")
        if value <= width:
            raise ValueError(f"spacing {k} (step {k}) is {value} m, not more than the foothold "
                             f"width {width} m: neighbouring footholds would overlap; make it "
                             f"larger or the footholds narrower")
        if value > MAX_SPACING:
            raise ValueError(f"spacing {k} (step {k}) is {value} m, more than {MAX_SPACING} m: "
                             f"no step of RABBIT's 0.8 m legs reaches that far")
    return tuple(float(v) for v in values)


def spacing_label(spacings, min_step, max_step) -> str:
    """How a terrain's spacing is named in lines and titles: "3 explicit spacings" (a
    `spacings` sequence) or "spacing [0.25, 0.6] m" (the random range, m)."""
    if spacings is not None:
        return f"{len(spacings)} explicit spacings"
    return f"spacing [{min_step}, {max_step}] m"


@dataclass(frozen=True)
class Ceiling:
    """A low ceiling (paper eq. 35-36): the head stays below `height` m during the steps in
    `steps` (0-based step indices)."""

    height: float
    steps: tuple

    def __post_init__(self):
        if not (math.isfinite(self.height) and self.height > 0):
            raise ValueError(f"the ceiling height must be a finite number > 0 m, got "
                             f"{self.height}")
        steps = self.steps
        if (not isinstance(steps, tuple) or not steps
                or not all(isinstance(k, int) and not isinstance(k, bool) and k >= 0
                           for k in steps)):
            raise ValueError(f"ceiling steps must be a non-empty tuple of step indices >= 0 "
                             f"(ints), got {steps!r}")

    def record(self) -> dict:
        return {"ceiling_height": self.height, "ceiling_steps": list(self.steps)}


@dataclass(frozen=True)
class Obstacle:
    """An overhead obstacle (paper eq. 37-38, Fig. 2): its lowest point is at world
    (x, z) m; the head stays outside the circle of `radius` m resting on that point from
    above, centre (x, z + radius)."""

    x: float
    z: float
    radius: float

    def __post_init__(self):
        if not (math.isfinite(self.x) and math.isfinite(self.z)):
            raise ValueError(f"the obstacle's lowest point must be finite, got ({self.x}, "
                             f"{self.z})")
        if not (math.isfinite(self.radius) and self.radius > 0):
            raise ValueError(f"the obstacle radius must be > 0 m, got {self.radius}")
        if self.z <= 0:
            raise ValueError(f"the obstacle's lowest point is at z = {self.z:.3f} m, on or below "
                             f"the ground: it blocks every path; raise its centre above "
                             f"{self.radius:.3f} m (its radius)")

    @property
    def center(self) -> tuple[float, float]:
        return (self.x, self.z + self.radius)

    def record(self) -> dict:
        return {"obstacle_center": list(self.center), "obstacle_radius": self.radius,
                "obstacle_lowest_point": [self.x, self.z]}


NOMINAL_HEAD_PEAK = 1.4215
"""m: the nominal gait's highest head (torso top) position above the stance foot."""
DEFAULT_CEILING = Ceiling(height=1.39, steps=(2, 3, 4))
"""A ceiling 3.2 cm below the nominal gait's highest head position (`NOMINAL_HEAD_PEAK`; the
head is at 1.377 m at touchdown), over steps 2-4, so the robot walks 5 more steps after it."""
DEFAULT_OBSTACLE = Obstacle(x=1.39, z=1.40, radius=0.10)
"""An overhead obstacle whose lowest point is 2.2 cm below the nominal head's peak, at the
world x where the nominal head peaks in step 3 (3 x 0.4504 m + 0.037 m)."""
OBSTACLE_HEIGHT = DEFAULT_OBSTACLE.z
"""m: the lowest point of the obstacle added to a foothold walk (`with_obstacle`)."""
HEAD_REACH = 0.30
"""m: how far the head's x can be from the hip's over a step (the torso, 0.625 m, leans at most
0.4 rad in any library gait: 0.24 m; plus 6 cm). Over step k the hip moves from about
half the previous step behind the stance foot to half this step ahead of it, so an obstacle
is over step k if its disc overlaps that x range widened by HEAD_REACH (`Scenario.head_room`)."""
RANDOM_CEILING = "random:"
"""ceiling_steps "random:N": N consecutive ceiling steps at a position drawn from the seed."""


@dataclass
class Scenario:
    """What a walk must respect (footholds, ceiling, obstacle, each optional) and its record
    for summary.json (`params`)."""

    name: str
    footholds: Footholds | None = None
    ceiling: Ceiling | None = None
    obstacle: Obstacle | None = None

    def params(self) -> dict:
        record = {}
        for part in (self.footholds, self.ceiling, self.obstacle):
            if part is not None:
                record.update(part.record())
        return record

    def head_room(self, steps: int, default_step: float = 0.45) -> list[float]:
        """(steps,) m: per step, the lowest thing over the head (the ceiling's height in its
        steps, the obstacle's lowest point in the steps whose head x range it overlaps; inf:
        nothing). The obstacle's steps are predicted from the footholds' centres (or, without
        footholds, `default_step` m steps from x = 0) and `HEAD_REACH`."""
        room = [math.inf] * steps
        if self.ceiling is not None:
            for k in self.ceiling.steps:
                if k < steps:
                    room[k] = min(room[k], self.ceiling.height)
        if self.obstacle is not None:
            if self.footholds is not None:
                centres = np.r_[0.0, self.footholds.intervals.mean(axis=1)]
                lengths = np.diff(centres)
            else:
                centres = default_step * np.arange(steps + 1)
                lengths = np.full(steps, default_step)
            x_c, radius = self.obstacle.x, self.obstacle.radius
            for k in range(steps):
                previous = lengths[k - 1] if k > 0 else default_step
                lo = centres[k] - previous / 2 - HEAD_REACH
                hi = centres[k] + lengths[k] / 2 + HEAD_REACH
                if lo < x_c + radius and hi > x_c - radius:
                    room[k] = min(room[k], self.obstacle.z)
        return room

