"""`TerrainSpec`: what the robot walks on, the one owner of every terrain option (defaults
filled in and checked once, on construction); `build(steps)` gives the walk's `Scenario`."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

import numpy as np

from rabbit_cbf.options import FIELD_DEFAULT, ceiling_step, non_negative_int, option
from rabbit_cbf.options import spacings as spacings_arg
from rabbit_cbf.terrain import (DEFAULT_CEILING, DEFAULT_OBSTACLE, DEFAULT_TERRAIN,
                                OBSTACLE_HEIGHT, RANDOM_CEILING, Ceiling, Footholds, Obstacle,
                                Scenario, check_foothold_parameters, check_spacings)

SCENARIOS = ("nominal", "footholds", "ceiling", "obstacle")
DEFAULT_SEED = 0
"""The terrain seed of a random foothold walk when none is given."""
DEFAULT_STEPS = 10
"""Steps of a walk when none are given (a walk over explicit spacings: one per spacing)."""

CEILING_OPTIONS = ("ceiling_height", "ceiling_steps")
OBSTACLE_OPTIONS = ("obstacle_center", "obstacle_radius")


def _named(names) -> str:
    """'seed (--seed), min_step (--min-step)': a spec field with its command-line flag."""
    flags = {f.name: f.metadata["cli"]["flag"] for f in dataclasses.fields(TerrainSpec)}
    return ", ".join(f"{n} ({flags[n]})" for n in names)


@dataclass(frozen=True)
class TerrainSpec:
    """What the robot walks on; the one owner of every terrain option. Defaults are filled in
    and everything is checked once, on construction (a ValueError says what to change);
    options the scenario would ignore are refused.

    scenario: one of `SCENARIOS`.
    seed: footholds drawn at random: the generator's seed, an int >= 0 (default
        `DEFAULT_SEED`). Other scenarios echo it in summary.json.
    min_step, max_step: m, the range of the random centre spacings (default `DEFAULT_TERRAIN`).
    width: m, the foothold width (default `DEFAULT_TERRAIN`'s 0.04).
    spacings: m, explicit centre spacings, one per step, instead of seed / min_step / max_step
        (a tuple of floats, each finite and larger than `width`). Foothold k is centred at
        spacings[0] + ... + spacings[k].
    with_obstacle: footholds only: an overhead obstacle over foothold 2 (step 3).
    ceiling_height, ceiling_steps: scenarios ceiling and footholds: a ceiling at this height
        (m above the ground; default `DEFAULT_CEILING`'s 1.39) over these steps (0-based
        step indices, default (2, 3, 4); or "random:N", N consecutive steps at a position
        drawn from the seed, with at least two steps before and after). Explicit steps
        beyond the walk are refused; the default steps apply as far as the walk goes. A
        foothold walk has a ceiling only if one of them is given.
    obstacle_center, obstacle_radius: scenarios obstacle and footholds: an overhead disc of
        this centre (x, z) (world, m) and radius (m) (default `DEFAULT_OBSTACLE`'s
        (1.39, 1.50) and 0.10); its lowest point must be above the ground.
    """

    scenario: str = field(default="nominal", metadata=option(
        "--scenario", "what the robot walks on", shown=FIELD_DEFAULT, choices=SCENARIOS))
    seed: int | None = field(default=None, metadata=option(
        "--seed", "footholds: random seed of the terrain (echoed in summary.json)",
        shown=DEFAULT_SEED, type=non_negative_int))
    min_step: float | None = field(default=None, metadata=option(
        "--min-step", "footholds: smallest centre spacing, m",
        shown=lambda: DEFAULT_TERRAIN["min_step"], type=float))
    max_step: float | None = field(default=None, metadata=option(
        "--max-step", "footholds: largest centre spacing, m",
        shown=lambda: DEFAULT_TERRAIN["max_step"], type=float))
    width: float | None = field(default=None, metadata=option(
        "--width", "footholds: width, m", shown=lambda: DEFAULT_TERRAIN["width"], type=float))
    spacings: tuple | None = field(default=None, metadata=option(
        "--spacings", "footholds: explicit centre spacings in m, one per step, "
        "comma-separated (e.g. 0.30,0.58,0.45), instead of --seed/--min-step/--max-step; at "
        "least --steps of them", type=spacings_arg))
    with_obstacle: bool = field(default=False, metadata=option(
        "--with-obstacle", "footholds: add an overhead obstacle above the third foothold",
        action="store_true"))
    ceiling_height: float | None = field(default=None, metadata=option(
        "--ceiling-height", "ceiling, footholds: a ceiling H m above the ground (3 cm below "
        "the nominal head peak)", shown=lambda: DEFAULT_CEILING.height, type=float,
        metavar="H"))
    ceiling_steps: tuple | str | None = field(default=None, metadata=option(
        "--ceiling-steps", "ceiling, footholds: the steps under the ceiling, 0-based, or "
        "random:N for N consecutive steps drawn from the seed",
        shown=lambda: DEFAULT_CEILING.steps, type=ceiling_step, nargs="+", metavar="K"))
    obstacle_center: tuple | None = field(default=None, metadata=option(
        "--obstacle-center", "obstacle, footholds: an overhead disc centred at world (X, Z) m",
        shown=lambda: (DEFAULT_OBSTACLE.x, DEFAULT_OBSTACLE.z + DEFAULT_OBSTACLE.radius),
        type=float, nargs=2, metavar=("X", "Z")))
    obstacle_radius: float | None = field(default=None, metadata=option(
        "--obstacle-radius", "obstacle, footholds: its radius, m",
        shown=lambda: DEFAULT_OBSTACLE.radius, type=float, metavar="R"))

    def __post_init__(self):
        def fill(name, value):  # the dataclass is frozen: defaults are set this way, once
            object.__setattr__(self, name, value)

        if self.scenario not in SCENARIOS:
            raise ValueError(f"unknown scenario {self.scenario!r}; choose from "
                             f"{list(SCENARIOS)}")
        if not isinstance(self.with_obstacle, bool):
            raise ValueError(f"with_obstacle must be True or False, got {self.with_obstacle!r}")
        if self.seed is not None and (isinstance(self.seed, bool) or not isinstance(
                self.seed, (int, np.integer)) or self.seed < 0):
            raise ValueError(f"seed must be an integer >= 0, got {self.seed!r}")
        if self.seed is not None:
            fill("seed", int(self.seed))
        self._check_head_options(fill)
        if self.scenario != "footholds":
            given = [n for n in ("min_step", "max_step", "width", "spacings")
                     if getattr(self, n) is not None] + ["with_obstacle"] * self.with_obstacle
            if given:
                raise ValueError(f"{_named(given)} describe a foothold walk; use them with "
                                 f"scenario 'footholds' (--scenario footholds), not "
                                 f"{self.scenario!r}")
            return
        width = DEFAULT_TERRAIN["width"] if self.width is None else self.width
        if not isinstance(width, (int, float, np.floating)) or isinstance(width, bool):
            raise ValueError(f"width must be a number of metres, got {width!r}")
        fill("width", float(width))
        if self.spacings is not None:
            given = [n for n in ("seed", "min_step", "max_step") if getattr(self, n) is not None]
            if given:
                raise ValueError(f"explicit spacings (--spacings) give the whole terrain; do "
                                 f"not also give {_named(given)}")
            fill("spacings", check_spacings(self.spacings, self.width))
            return
        for name in ("min_step", "max_step"):
            value = DEFAULT_TERRAIN[name] if getattr(self, name) is None else getattr(self, name)
            if not isinstance(value, (int, float, np.floating)) or isinstance(value, bool):
                raise ValueError(f"{name} must be a number of metres, got {value!r}")
            fill(name, float(value))
        check_foothold_parameters(self.min_step, self.max_step, self.width)
        if self.seed is None:
            fill("seed", DEFAULT_SEED)

    def _check_head_options(self, fill) -> None:
        """Refuse ceiling / obstacle options the scenario would ignore; check their values."""
        for names, allowed in ((CEILING_OPTIONS, ("ceiling", "footholds")),
                               (OBSTACLE_OPTIONS, ("obstacle", "footholds"))):
            given = [n for n in names if getattr(self, n) is not None]
            if given and self.scenario not in allowed:
                raise ValueError(f"{_named(given)} describe a {allowed[0]}; use them with "
                                 f"scenario {allowed[0]!r} or 'footholds' (--scenario "
                                 f"{allowed[0]} or footholds), not {self.scenario!r}")
        if self.ceiling_height is not None:
            height = self.ceiling_height
            if isinstance(height, bool) or not isinstance(height, (int, float, np.floating)):
                raise ValueError(f"ceiling_height must be a number of metres, got {height!r}")
            fill("ceiling_height", float(height))
            Ceiling(self.ceiling_height, (0,))  # a finite height > 0
        steps = self.ceiling_steps
        if isinstance(steps, str):
            count = steps[len(RANDOM_CEILING):] if steps.startswith(RANDOM_CEILING) else ""
            if not (count.isdigit() and int(count) >= 1):
                raise ValueError(f"ceiling_steps must be step indices or 'random:N' (N >= 1 "
                                 f"consecutive steps drawn from the seed), got {steps!r}")
        elif steps is not None:
            if isinstance(steps, (list, np.ndarray)):
                steps = tuple(int(k) if isinstance(k, np.integer) else k for k in steps)
            Ceiling(1.0, steps)  # a non-empty tuple of step indices >= 0
            fill("ceiling_steps", tuple(sorted(set(steps))))
        if self.obstacle_center is not None:
            try:
                x, z = (float(v) for v in self.obstacle_center)
            except (TypeError, ValueError):
                raise ValueError(f"obstacle_center must be two numbers (x, z), m, got "
                                 f"{self.obstacle_center!r}") from None
            fill("obstacle_center", (x, z))
        if self.obstacle_radius is not None:
            radius = self.obstacle_radius
            if isinstance(radius, bool) or not isinstance(radius, (int, float, np.floating)):
                raise ValueError(f"obstacle_radius must be a number of metres, got {radius!r}")
            fill("obstacle_radius", float(radius))
        if self.scenario == "footholds":
            if self.with_obstacle and self.obstacle_center is not None:
                raise ValueError("with_obstacle (--with-obstacle) places the obstacle over "
                                 "foothold 2; obstacle_center (--obstacle-center) places it "
                                 "where you say: give one of them")
            if (self.obstacle_radius is not None and self.obstacle_center is None
                    and not self.with_obstacle):
                raise ValueError("obstacle_radius (--obstacle-radius) needs an obstacle: give "
                                 "obstacle_center (--obstacle-center X Z) or with_obstacle "
                                 "(--with-obstacle)")
        self.obstacle()  # its values are checked now

    def ceiling(self, steps: int | None = None) -> Ceiling | None:
        """The walk's ceiling (None if it has none); "random:N" steps are drawn for a walk of
        `steps` steps from the seed (a generator of its own: the footholds stay the same)."""
        if self.scenario == "footholds" and (self.ceiling_height, self.ceiling_steps) == (
                None, None):
            return None
        if self.scenario not in ("ceiling", "footholds"):
            return None
        height = DEFAULT_CEILING.height if self.ceiling_height is None else self.ceiling_height
        chosen = DEFAULT_CEILING.steps if self.ceiling_steps is None else self.ceiling_steps
        if isinstance(chosen, str):
            count = int(chosen[len(RANDOM_CEILING):])
            if steps is None:
                return Ceiling(height, tuple(range(count)))  # a placeholder of the same size
            if count + 4 > steps:
                raise ValueError(f"ceiling_steps {chosen!r} draws {count} ceiling steps with two "
                                 f"steps before and after them: walk {count + 4} steps or "
                                 f"more, not {steps}")
            rng = np.random.default_rng([DEFAULT_SEED if self.seed is None else self.seed, 1])
            first = int(rng.integers(2, steps - count - 1))  # 2 .. steps - count - 2
            chosen = tuple(range(first, first + count))
        elif steps is not None and self.ceiling_steps is not None and max(chosen) >= steps:
            raise ValueError(f"ceiling step {max(chosen)} is beyond the walk's {steps} steps "
                             f"(0..{steps - 1}); walk more steps or choose earlier ones")
        return Ceiling(height, tuple(chosen))

    def obstacle(self, footholds: Footholds | None = None) -> Obstacle | None:
        """The walk's obstacle (None if it has none). with_obstacle: over foothold 2 of
        `footholds` (4 cm past its centre, lowest point at `OBSTACLE_HEIGHT`)."""
        radius = DEFAULT_OBSTACLE.radius if self.obstacle_radius is None else self.obstacle_radius
        if self.obstacle_center is not None or (self.scenario == "obstacle"):
            if self.obstacle_center is None:
                return Obstacle(DEFAULT_OBSTACLE.x, DEFAULT_OBSTACLE.z + DEFAULT_OBSTACLE.radius
                                - radius, radius)
            x, z = self.obstacle_center
            if not (math.isfinite(radius) and radius > 0):
                raise ValueError(f"the obstacle radius must be > 0 m, got {radius}")
            return Obstacle(x, z - radius, radius)
        if self.with_obstacle and footholds is not None:
            return Obstacle(float(footholds.intervals[2].mean()) + 0.04, OBSTACLE_HEIGHT, radius)
        return None

    @property
    def default_steps(self) -> int:
        """Steps of a walk that does not say: one per explicit spacing, else `DEFAULT_STEPS`."""
        return len(self.spacings) if self.spacings is not None else DEFAULT_STEPS

    def build(self, steps: int) -> Scenario:
        """The scenario for a walk of `steps` steps. footholds: `steps` random footholds (or
        one per explicit spacing, at least `steps` of them), plus, with_obstacle, an overhead
        obstacle 4 cm past the centre of foothold 2, and the ceiling or obstacle of the
        options. ceiling / obstacle: the options' (default `DEFAULT_CEILING` /
        `DEFAULT_OBSTACLE`)."""
        if isinstance(steps, bool) or not isinstance(steps, (int, np.integer)) or steps < 1:
            raise ValueError(f"steps must be an integer >= 1, got {steps!r}")
        if self.scenario != "footholds":
            return Scenario(self.scenario, ceiling=self.ceiling(steps),
                            obstacle=self.obstacle())
        if self.spacings is not None:
            if len(self.spacings) < steps:
                raise ValueError(f"{steps} steps need {steps} footholds; the spacings give "
                                 f"{len(self.spacings)}: give more spacings or fewer steps")
            footholds = Footholds.from_spacings(self.spacings, self.width)
        else:
            footholds = Footholds.random(steps, self.seed, self.min_step, self.max_step,
                                         self.width)
        if self.with_obstacle and steps < 3:
            raise ValueError("with_obstacle (--with-obstacle) puts the obstacle over step 3; "
                             "walk 3 steps or more (--steps 3 or more)")
        return Scenario(self.scenario, footholds, ceiling=self.ceiling(steps),
                        obstacle=self.obstacle(footholds))
