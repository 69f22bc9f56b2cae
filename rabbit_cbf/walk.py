"""Run a walk and write what `rabbit-cbf walk` writes (docs/formats.md): summary.json,
trajectory.npz and the scenario's PNG figures.

A walk is a function of its specs: the terrain (`TerrainSpec`), the controller and its gaits
(`ControllerSpec`), the number of steps and the simulator options (`SimConfig`).

    from rabbit_cbf.walk import ControllerSpec, TerrainSpec, run_walk
    result, summary = run_walk(TerrainSpec("footholds", seed=0),
                               ControllerSpec("clf-cbf-qp", gaits="nominal"), steps=30,
                               out="out/footholds")
"""

from __future__ import annotations

import contextlib
import dataclasses
import math
import numbers
import signal
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from rabbit_cbf import parameters as par
from rabbit_cbf import state as st
from rabbit_cbf.control import ClfCbfQp, ClfQp, IoPd
from rabbit_cbf.gait import Gait
from rabbit_cbf.outputs import SUMMARY_NAME, RunDirectory
from rabbit_cbf.streaming import STREAM_STEPS, SummaryMerger, TrajectoryStream
from rabbit_cbf.planner import GAIT_CHOICES, LIBRARY_GAITS, make_planner
from rabbit_cbf.robot import Rabbit
from rabbit_cbf.simulator import HybridSimulator, ModelError, SimConfig, WalkResult
from rabbit_cbf.terrain import (DEFAULT_TERRAIN, Ceiling, Footholds, Obstacle,
                                check_foothold_parameters, check_spacings)

SCENARIOS = ("nominal", "footholds", "ceiling", "obstacle")
CONTROLLERS = {"io-pd": IoPd, "clf-qp": ClfQp, "clf-cbf-qp": ClfCbfQp}
DEFAULT_SEED = 0
"""The terrain seed of a random foothold walk when none is given."""
DEFAULT_STEPS = 10
"""Steps of a walk when none are given (a walk over explicit spacings: one per spacing)."""
DEFAULT_CONTROLLER = {"nominal": "io-pd", "footholds": "clf-cbf-qp", "ceiling": "clf-cbf-qp",
                      "obstacle": "clf-cbf-qp"}
"""The controller of each scenario when none is given: the nominal gait needs no barriers."""
DEFAULT_GAITS = {"nominal": "nominal", "footholds": "library", "ceiling": "library",
                 "obstacle": "library"}
"""The step planner of each scenario when none is given (`rabbit_cbf.planner`): footholds ask
for a different step length every step, and a ceiling or an obstacle for crouched steps under
it, which the gait library (and its crouched families) plan for; the nominal scenario walks
the nominal gait's 0.45 m steps."""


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


_CLI_FLAG = {"seed": "--seed", "min_step": "--min-step", "max_step": "--max-step",
             "width": "--width", "spacings": "--spacings", "with_obstacle": "--with-obstacle",
             "ceiling_height": "--ceiling-height", "ceiling_steps": "--ceiling-steps",
             "obstacle_center": "--obstacle-center", "obstacle_radius": "--obstacle-radius"}
CEILING_OPTIONS = ("ceiling_height", "ceiling_steps")
OBSTACLE_OPTIONS = ("obstacle_center", "obstacle_radius")


def _named(names) -> str:
    """'seed (--seed), min_step (--min-step)': a spec field with its command-line flag."""
    return ", ".join(f"{n} ({_CLI_FLAG[n]})" for n in names)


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

    scenario: str = "nominal"
    seed: int | None = None
    min_step: float | None = None
    max_step: float | None = None
    width: float | None = None
    spacings: tuple | None = None
    with_obstacle: bool = False
    ceiling_height: float | None = None
    ceiling_steps: tuple | str | None = None
    obstacle_center: tuple | None = None
    obstacle_radius: float | None = None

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


def _checked_gains(gains) -> tuple:
    """barrier_gains as ((name, float), ...), or a ValueError naming the gain that is not a
    (name, finite number) pair."""
    try:
        pairs = list(dict(gains).items())
    except (TypeError, ValueError):
        raise ValueError(f"barrier_gains must be (name, value) pairs or a dict, got "
                         f"{gains!r}") from None
    checked = []
    for name, value in pairs:
        if not isinstance(name, str):
            raise ValueError(f"a barrier gain's name must be a string, got {name!r}")
        if isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Real) \
                or not math.isfinite(value):
            raise ValueError(f"barrier gain {name} must be a finite number, got {value!r}")
        checked.append((name, float(value)))
    return tuple(checked)


@dataclass(frozen=True)
class ControllerSpec:
    """The controller of a walk and the gaits it tracks; checked on construction.

    name: one of `CONTROLLERS`, or None: the scenario's `DEFAULT_CONTROLLER`.
    gaits: the step planner, one of `rabbit_cbf.planner.GAIT_CHOICES` ("library": the gait
        library with one-step preview; "nominal": the paper's single gait for every step), or
        None: the scenario's `DEFAULT_GAITS`.
    torque_limit: N m, the controller's symmetric torque limit, or None: the controller's own
        default. summary.json's u_max is read back from the built controller.
    `resolve(scenario)` fills the scenario's defaults in.
    """

    name: str | None = None
    gaits: str | None = None
    torque_limit: float | None = None
    reanchor: bool = True
    """Re-anchor each step's outputs on its actual post-impact state (the library planner's
    and the clf-cbf-qp's); False is the "no re-anchoring" ablation."""
    barrier_gains: tuple = ()
    """clf-cbf-qp: ((name, value), ...) overriding `rabbit_cbf.barriers.BarrierGains` fields
    (and the gaits' defaults, `barriers.LIBRARY_GAINS` for library gaits)."""
    foothold_barriers: bool = True
    """clf-cbf-qp: False leaves the foothold barrier rows out (the contact, clearance and
    torque rows stay; the simulator still checks every landing)."""
    qp_backend: str | None = None
    """clf-qp, clf-cbf-qp: the QP solver, one of `rabbit_cbf.qp.BACKENDS` (None: the default,
    Clarabel)."""
    library: str | None = None
    """Library gaits: the gait library, a name of `rabbit_cbf.gait_library.LIBRARY_FILES`
    ("standard": 0.20-0.65 m, "wide": 0.15-0.75 m) or a library file's path; None: the
    standard one."""

    def __post_init__(self):
        for field, choices in (("name", sorted(CONTROLLERS)), ("gaits", list(GAIT_CHOICES))):
            value = getattr(self, field)
            if value is not None and (not isinstance(value, str) or value not in choices):
                what = "controller" if field == "name" else "gaits"
                raise ValueError(f"unknown {what} {value!r}; choose from {choices}")
        for field in ("reanchor", "foothold_barriers"):
            if not isinstance(getattr(self, field), (bool, np.bool_)):
                raise ValueError(f"{field} must be True or False, got {getattr(self, field)!r}")
            object.__setattr__(self, field, bool(getattr(self, field)))
        if self.qp_backend is not None and not isinstance(self.qp_backend, str):
            raise ValueError(f"qp_backend must be a backend name, got {self.qp_backend!r}")
        if self.library is not None and not isinstance(self.library, (str, Path)):
            raise ValueError(f"library must be a library name or a file path, got "
                             f"{self.library!r}")
        if self.torque_limit is not None:
            limit = self.torque_limit
            if (isinstance(limit, bool) or not isinstance(limit, (int, float, np.floating))
                    or not (math.isfinite(limit) and limit > 0)):
                raise ValueError(f"torque_limit must be a finite number > 0 N m, got {limit!r}")
            object.__setattr__(self, "torque_limit", float(limit))
        object.__setattr__(self, "barrier_gains", _checked_gains(self.barrier_gains))
        if (self.barrier_gains or not self.foothold_barriers) and self.name not in (
                None, "clf-cbf-qp"):
            raise ValueError(f"barrier gains and foothold_barriers are options of the "
                             f"clf-cbf-qp controller, not of {self.name} (with no controller "
                             f"given, a scenario's default: io-pd for nominal); choose "
                             f"clf-cbf-qp or drop them")
        if self.qp_backend is not None:
            from rabbit_cbf.control.qp import BACKENDS

            if self.qp_backend not in BACKENDS:
                raise ValueError(f"unknown QP backend {self.qp_backend!r}; choose from "
                                 f"{list(BACKENDS)}")
            if self.name == "io-pd":
                raise ValueError("io-pd solves no QP: a QP backend (--qp-backend) is an option "
                                 "of clf-qp and clf-cbf-qp")
        if self.library is not None:
            object.__setattr__(self, "library", str(self.library))
            if self.gaits is not None and self.gaits not in LIBRARY_GAITS:
                # (resolve() comes here too, with a scenario's default gaits filled in.)
                raise ValueError(f"a gait library (--library {self.library}) is an option of "
                                 f"the library gaits {list(LIBRARY_GAITS)}, not of "
                                 f"{self.gaits} gaits (nominal is the nominal scenario's "
                                 f"default); give --gaits library, or drop --library")
        self.gains()  # unknown names or bad values are refused now

    def gains(self):
        """The clf-cbf-qp's `BarrierGains`: the gaits' defaults with `barrier_gains` on top."""
        from rabbit_cbf.control.barriers import BarrierGains, default_gains

        base = dataclasses.asdict(default_gains(self.gaits))
        unknown = [k for k, _ in self.barrier_gains if k not in base]
        if unknown:
            raise ValueError(f"unknown barrier gain(s) {unknown}; choose from {sorted(base)}")
        return BarrierGains(**{**base, **dict(self.barrier_gains)})

    def resolve(self, scenario: str) -> ControllerSpec:
        """This spec with `scenario`'s default controller and gaits filled in."""
        if scenario not in SCENARIOS:
            raise ValueError(f"unknown scenario {scenario!r}; choose from {list(SCENARIOS)}")
        spec = dataclasses.replace(self, name=self.name or DEFAULT_CONTROLLER[scenario],
                                   gaits=self.gaits or DEFAULT_GAITS[scenario])
        # (replace() has re-run __post_init__'s checks on the resolved controller name.)
        if not spec.reanchor and not (spec.gaits in LIBRARY_GAITS or spec.name == "clf-cbf-qp"):
            raise ValueError(f"reanchor=False (--no-reanchor) changes nothing for {spec.name} "
                             f"with {spec.gaits} gaits (only the library planners and the "
                             f"clf-cbf-qp re-anchor); drop it")
        if not spec.foothold_barriers and scenario != "footholds":
            raise ValueError(f"foothold_barriers=False (--no-foothold-barriers) is for the "
                             f"footholds scenario; {scenario} has no footholds")
        return spec

    def build(self, robot: Rabbit, gait: Gait, scenario: Scenario | None = None):
        """The controller (name must be resolved), with the scenario's barriers."""
        if self.name is None:
            raise ValueError("ControllerSpec.build needs a controller name; call "
                             "resolve(scenario) first")
        return make_controller(self.name, robot, gait, scenario, self.torque_limit,
                               self.reanchor, self.gains(), self.foothold_barriers,
                               self.qp_backend)


def head_clearance(robot: Rabbit, result: WalkResult, scenario: Scenario) -> dict:
    """Smallest head clearance over the run, m (negative: the head went through), and where.

    ceiling_min_m: min of (ceiling height - head z) over the ticks of the ceiling steps;
    obstacle_min_m: min of (|head - obstacle centre| - radius) over every tick. None where the
    scenario has no such thing or the run never reached it. ceiling_min_at / obstacle_min_at:
    {"step", "t"} of that tick (None likewise).
    """
    clearance = {"ceiling_min_m": None, "obstacle_min_m": None, "ceiling_min_at": None,
                 "obstacle_min_at": None}
    if not result.t.size or (scenario.ceiling is None and scenario.obstacle is None):
        return clearance
    head_index = st.POINT_NAMES.index("torso_top")
    points = robot.lib.bind("points")
    head = np.array([points(q)[:, head_index].copy() for q in result.q])  # views: copy
    head[:, 0] += result.stance_x
    step_of_tick = result.step_of_tick()
    gaps = {}
    if scenario.ceiling is not None:
        gap = np.full(len(head), np.inf)
        under = np.isin(step_of_tick, scenario.ceiling.steps)
        gap[under] = scenario.ceiling.height - head[under, 1]
        if under.any():
            gaps["ceiling"] = gap
    if scenario.obstacle is not None:
        centre = np.array(scenario.obstacle.center)
        gaps["obstacle"] = np.linalg.norm(head - centre, axis=1) - scenario.obstacle.radius
    for name, gap in gaps.items():
        tick = int(np.argmin(gap))
        clearance[f"{name}_min_m"] = float(gap[tick])
        clearance[f"{name}_min_at"] = {"step": int(step_of_tick[tick]),
                                       "t": float(result.t[tick])}
    return clearance


def constraint_violations(clearance: dict) -> list[dict] | None:
    """summary.json's `constraint_violated`: per head constraint the head went through (its
    clearance < 0 at some sample), {"constraint", "depth_m" (> 0), "step", "t"} of the
    deepest sample; None if none was violated."""
    found = [{"constraint": name, "depth_m": -clearance[f"{name}_min_m"],
              **clearance[f"{name}_min_at"]}
             for name in ("ceiling", "obstacle")
             if clearance.get(f"{name}_min_m") is not None and clearance[f"{name}_min_m"] < 0]
    return found or None


def describe_violations(violations: list[dict]) -> str:
    """One line: 'the head went 3.2 cm into the ceiling in step 3 (t = 2.712 s)'."""
    where = {"ceiling": "into the ceiling", "obstacle": "into the obstacle"}
    return "; ".join(f"the head went {100 * v['depth_m']:.1f} cm {where[v['constraint']]} in "
                     f"step {v['step']} (t = {v['t']:.3f} s)" for v in violations)


def make_controller(name: str, robot: Rabbit, gait: Gait, scenario: Scenario | None = None,
                    torque_limit: float | None = None, reanchor: bool = True, gains=None,
                    foothold_barriers: bool = True, qp_backend: str | None = None):
    """The named controller; clf-cbf-qp gets the scenario's barriers. torque_limit: N m, or
    None for the controller's default. reanchor: False switches the clf-cbf-qp's output
    re-anchoring off (the other controllers never re-anchor themselves). gains: the
    clf-cbf-qp's `BarrierGains` (None: the defaults); foothold_barriers: False leaves its
    foothold rows out. qp_backend: the QP solver of clf-qp and clf-cbf-qp
    (`rabbit_cbf.qp.BACKENDS`; None: the default, Clarabel)."""
    if name not in CONTROLLERS:
        raise ValueError(f"unknown controller {name!r}; choose from {sorted(CONTROLLERS)}")
    options = {} if torque_limit is None else {"torque_limit": torque_limit}
    if qp_backend is not None and name != "io-pd":
        options["qp_backend"] = qp_backend
    if name == "clf-cbf-qp" and scenario is not None:
        options.update(footholds=scenario.footholds if foothold_barriers else None,
                       ceiling=scenario.ceiling, obstacle=scenario.obstacle)
    if name == "clf-cbf-qp":
        options.update(reanchor=bool(reanchor), gains=gains)
    return CONTROLLERS[name](robot, gait, **options)


AT_LIMIT_TOL = 1e-3
"""N m: a torque this close to the limit counts as saturated (a QP's active torque row is met
to the solver's tolerance, about 1e-7 N m)."""
NO_TIMING = {"median": None, "p99": None, "max": None}


def ticks_at_limit(u: np.ndarray, u_max: float = par.TORQUE_LIMIT) -> int:
    """Ticks (rows of u (N, 4), N m) with some |u_i| at the limit u_max N m, within
    `AT_LIMIT_TOL`. Walks pass their controller's `torque_limit`; the default is every
    controller's default limit (for `tick_bench`, whose ClfQp keeps it)."""
    return int((np.abs(u) >= u_max - AT_LIMIT_TOL).any(axis=1).sum()) if u.size else 0


def qp_summary(report: dict, u: np.ndarray, u_max: float | None) -> dict:
    """summary.json's `qp` record from a controller's report (io-pd has no QP: zero failures,
    null timings). failures: ticks that used the fallback torque; fresh_solves: ticks the
    reused solver could not answer and a freshly built one was asked; outcomes: ticks per
    outcome (`rabbit_cbf.qp.OUTCOMES`); saturated_ticks: ticks with some |u_i| at the
    controller's limit u_max N m (within `AT_LIMIT_TOL`), whether the QP put it there or io-pd
    clipped it (null if u_max is not known)."""
    return {"ticks": int(report.get("ticks", 0)), "failures": int(report.get("failures", 0)),
            "fresh_solves": int(report.get("fresh_solves", 0)),
            "backend": report.get("backend"),
            "outcomes": dict(report.get("outcomes", {})),
            "iterations": report.get("iterations"),
            "solve_us": report.get("solve_us", NO_TIMING),
            "tick_us": report.get("tick_us", NO_TIMING),
            "max_slack": report.get("max_slack"),
            "saturated_ticks": None if u_max is None else ticks_at_limit(u, u_max)}


def contact_forces(robot: Rabbit, result: WalkResult, plant: dict | None = None) -> np.ndarray:
    """(N, 2) N: the stance foot's ground reaction (F_t, F_n) at every recorded tick, for the
    torque applied there: the generated `stance_dynamics` gives ddq, `stance_force` the force
    that holds the stance foot still under it. plant: {"model_params", "mass_scale"} of a
    simulated robot with a model error (`simulator.ModelError`), else the nominal model."""
    ddq_fn = robot.lib.bind("stance_dynamics")  # private buffers: model params stay preloaded
    scale = 1.0 if plant is None else float(plant["mass_scale"])
    ddq_fn.inputs[3][:] = robot.model_params if plant is None else plant["model_params"]
    force_fn = robot.lib.bind("stance_force")
    force_fn.share_input(2, ddq_fn.outputs[0])  # F from this tick's ddq, no copy
    q_in, dq_in, u_in = ddq_fn.inputs[:3]
    fq_in, fdq_in = force_fn.inputs[:2]
    force = force_fn.outputs[0]
    reaction = np.empty((len(result.t), 2))
    for i, (q, dq, u) in enumerate(zip(result.q, result.dq, result.u)):
        q_in[:] = q
        dq_in[:] = dq
        u_in[:] = u / scale
        ddq_fn.call()
        fq_in[:] = q
        fdq_in[:] = dq
        force_fn.call()
        reaction[i] = force
    return reaction * scale if scale != 1.0 else reaction


def contact_summary(robot: Rabbit, result: WalkResult) -> dict:
    """summary.json's `contact`: the stance foot's reaction over the recorded ticks
    (`contact_forces`).

    min_normal_force_N: the smallest F_n, N (<= 0 means the foot would lift off; the
    simulator ends the run there). max_friction_ratio: the largest |F_t| / F_n over the ticks
    with F_n > 0 (above the ground's 0.6 the foot slips). Both null for a run without ticks.
    """
    if not result.t.size:
        return {"min_normal_force_N": None, "max_friction_ratio": None}
    measured = result.extra.get("per_tick", {}).get("mujoco_contact_force")
    # MuJoCo measures its contact force; the hybrid model's is computed from the dynamics.
    reaction = measured if measured is not None else contact_forces(
        robot, result, result.extra.get("plant"))
    tangential, normal = reaction[:, 0], reaction[:, 1]
    pressed = normal > 0
    return {"min_normal_force_N": float(normal.min()),
            "max_friction_ratio": (float((np.abs(tangential[pressed]) / normal[pressed]).max())
                                   if pressed.any() else None)}


def barrier_summary(result: WalkResult) -> dict | None:
    """For controllers with barriers: the smallest h of each barrier over the run and the
    first tick where one went negative (the step it happened in, or null if h >= 0 throughout).
    None for controllers without barriers."""

    h = result.extra.get("per_tick", {}).get("barrier_h")
    if h is None:
        return None
    n = len(h)
    min_h = {name: (float(np.nanmin(h[:, i])) if np.isfinite(h[:, i]).any() else None)
             for i, name in enumerate(st.BARRIERS)}
    negative = np.argwhere(np.nan_to_num(h, nan=np.inf) < 0)
    first = None
    if negative.size:
        tick, which = negative[0]
        t = float(result.t[:n][tick])
        step = int(result.step_of_tick(t))
        first = {"barrier": st.BARRIERS[which], "step": step, "t": t, "h": float(h[tick, which])}
    return {"min_h": min_h, "first_violation": first,
            "soft_fallbacks": int(result.extra.get("soft_fallbacks", 0))}


def summarize(result: WalkResult, *, scenario: str, controller: str, seed, wall_time: float,
              scenario_params: dict | None = None, u_max: float | None = None) -> dict:
    """The summary.json record of docs/formats.md (plus timing). u_max: N m, the controller's
    `torque_limit` (`run_walk` passes it); None records null and no saturated-tick count."""
    max_abs = float(np.abs(result.u).max()) if result.u.size else 0.0
    extra = result.extra
    simulated = float(result.t[-1] - result.t[0]) if result.t.size else 0.0
    return {
        "scenario": scenario,
        "controller": controller,
        "seed": seed,
        "completed": bool(result.completed),
        "failure": result.failure,
        "u_max": u_max,
        "max_abs_torque": max_abs,
        "max_abs_torque_per_joint": np.abs(result.u).max(axis=0).tolist() if result.u.size
        else [0.0] * 4,
        "steps": [{"index": s.index, "l_min": s.l_min, "l_max": s.l_max,
                   "step_length": s.step_length, "in_range": s.in_range,
                   "duration": s.duration, "impulse": None if s.impulse is None else list(s.impulse),
                   "valid": s.valid}
                  for s in result.steps],
        "qp": qp_summary(extra, result.u, u_max),
        "barriers": barrier_summary(result),
        "scenario_params": scenario_params or {},
        "simulated_time_s": simulated,
        "wall_time_s": wall_time,
        "real_time_factor": simulated / wall_time if wall_time > 0 else None,
    }


def _pad_rows(values: np.ndarray, n: int) -> np.ndarray:
    """Per-tick controller records padded to the trajectory's n rows. A run that ends at a
    touchdown records that state without a controller call: its row is NaN (-1 for integer
    records)."""
    values = np.asarray(values)
    missing = n - len(values)
    if missing <= 0:
        return values
    fill = -1 if np.issubdtype(values.dtype, np.integer) else np.nan
    return np.concatenate([values, np.full((missing, *values.shape[1:]), fill,
                                           dtype=values.dtype)])


WALK_FILES = ("trajectory.npz", "stick_figure.png", "joints_torques.png", "phase_portrait.png",
              "head_constraint.png", "barriers.png", "step_lengths.png", "footholds_5_steps.png",
              "walk.gif")
"""Every file besides summary.json a walk can write (`plotting.walk_figures` names the
figures): an older run's are cleared from a reused directory."""


def write_outputs(result: WalkResult, summary: dict, out, robot: Rabbit, gait: Gait,
                  figures: bool = True, scenario: Scenario | None = None, *,
                  u_max: float, stop=None) -> list[Path]:
    """Write summary.json, trajectory.npz and (figures) the PNGs into `out`: a path (locked
    for the writing) or a `RunDirectory` already held (`rabbit_cbf.outputs`: the previous
    run's files cleared, every file renamed into place whole, summary.json last, listing
    them in `files`). u_max: N m, the controller's torque limit, drawn on the torque plot.
    stop: callable() -> bool (an interrupt arrived): the figures stop at once and the run is
    written with those drawn so far, summary["interrupted"] true."""
    per_tick = {name: _pad_rows(values, len(result.t))  # qp_outcome, qp_slack, clf_V, ...
                for name, values in result.extra.get("per_tick", {}).items()}

    def write_files(staging: Path) -> list[Path]:
        path = staging / "trajectory.npz"
        np.savez_compressed(path, t=result.t, q=result.q, dq=result.dq, u=result.u,
                            stance_x=result.stance_x, impact_t=result.impact_t,
                            impact_q=result.impact_q, impact_dq=result.impact_dq, **per_tick)
        written = [path]
        if figures and result.t.size:
            from rabbit_cbf import plotting

            written += plotting.walk_figures(robot, gait, result, staging, scenario,
                                             u_max=u_max, stop=stop)
        if stop is not None and stop():
            summary["interrupted"] = True  # (the walk itself may have completed)
        return written

    if isinstance(out, RunDirectory):
        return out.publish(summary, write_files)
    with walk_directory(out) as run:
        return run.publish(summary, write_files)


def walk_directory(out) -> RunDirectory:
    """`out` taken for a walk (`outputs.RunDirectory`: its record summary.json, its outputs
    `WALK_FILES`)."""
    return RunDirectory(out, record=SUMMARY_NAME, outputs=WALK_FILES)


TERRAIN_KEYWORDS = tuple(f.name for f in dataclasses.fields(TerrainSpec))
CONTROLLER_KEYWORDS = ("gaits", "torque_limit")


def walk_specs(terrain=None, controller=None, **keywords) -> tuple[TerrainSpec, ControllerSpec]:
    """The (TerrainSpec, ControllerSpec) of `run_walk`'s arguments. terrain: a TerrainSpec,
    a scenario name or None ("nominal", or `scenario=`); controller: a ControllerSpec, a
    controller name or None. keywords: the specs' fields (`TERRAIN_KEYWORDS`, "scenario",
    `CONTROLLER_KEYWORDS`), the older keyword form; refused next to a ready spec."""
    unknown = sorted(set(keywords) - set(TERRAIN_KEYWORDS) - set(CONTROLLER_KEYWORDS))
    if unknown:
        raise TypeError(f"run_walk got unexpected keyword arguments {unknown}")
    terrain_kw = {k: v for k, v in keywords.items() if k in TERRAIN_KEYWORDS}
    controller_kw = {k: v for k, v in keywords.items() if k in CONTROLLER_KEYWORDS}
    if isinstance(terrain, TerrainSpec):
        if terrain_kw:
            raise ValueError(f"the TerrainSpec gives the terrain; do not also pass "
                             f"{sorted(terrain_kw)} to run_walk")
    else:
        if terrain is not None:
            if "scenario" in terrain_kw and terrain_kw["scenario"] != terrain:
                raise ValueError(f"two scenarios given: {terrain!r} and "
                                 f"scenario={terrain_kw['scenario']!r}")
            terrain_kw["scenario"] = terrain
        terrain = TerrainSpec(**terrain_kw)
    if isinstance(controller, ControllerSpec):
        if controller_kw:
            raise ValueError(f"the ControllerSpec gives the controller; do not also pass "
                             f"{sorted(controller_kw)} to run_walk")
    else:
        controller = ControllerSpec(controller, **controller_kw)
    return terrain, controller


def check_walk(terrain: TerrainSpec, controller: ControllerSpec, steps: int,
               streamed: bool = True) -> Scenario:
    """Everything `run_walk` would refuse, checked without simulating: the terrain for `steps`
    steps and, for the library planners, that every ceiling and obstacle leaves a head room
    the crouched gaits pass (ValueError; `GaitLibraryError` for a missing library file).
    controller: resolved. Returns the scenario."""
    scen = terrain.build(check_steps(steps, streamed))
    if controller.gaits in LIBRARY_GAITS:
        make_planner(controller.gaits, None, controller.reanchor,
                     head_room=scen.head_room(steps), library=controller.library)
    return scen


SIMULATORS = ("hybrid", "mujoco")
"""The simulators a walk can run in (`make_simulator`)."""


def make_simulator(name: str, robot: Rabbit, config: SimConfig | None = None,
                   model_error: ModelError | None = None):
    """The simulator `name` (`SIMULATORS`): `HybridSimulator` or `mujoco_sim.MujocoSimulator`
    (same `run` interface, same `WalkResult`). model_error: the plant's difference from the
    controller's model (`simulator.ModelError`; the hybrid simulator only)."""
    if model_error is not None and not isinstance(model_error, ModelError):
        raise ValueError(f"model_error must be a ModelError, got {model_error!r}")
    if name == "hybrid":
        return HybridSimulator(robot, config, model_error)
    if name == "mujoco":
        from rabbit_cbf.mujoco_sim import MujocoSimulator

        return MujocoSimulator(robot, config, model_error=model_error)
    raise ValueError(f"unknown simulator {name!r}; choose one of {list(SIMULATORS)}")


MAX_STREAMED_STEPS = 1_000_000
"""Steps of one walk written to an output directory at most (its records stream to disk in
parts, `rabbit_cbf.streaming`; 10^6 steps are about 10 days of walking)."""
MAX_STEPS = 1000
"""Steps of a walk returned in memory (`run_walk` without `out`) at most: the whole
trajectory and the controller's per-tick records are kept in memory. Measured (clf-cbf-qp over footholds, peak RSS):
1.3 MB a step without figures, 1.8 MB with (20 steps 171 MB, 200 steps 498 MB), so 1000
steps peak near 2 GB. Longer studies: a campaign, or walks in parts (`q0`, `dq0` from the
last one's end)."""


def check_steps(steps, streamed: bool = True, simulator: str = "hybrid"):
    """`steps` as given, if it is None or a whole number in [1, `MAX_STREAMED_STEPS`] (a walk
    written to an output directory streams its records, `rabbit_cbf.streaming`) or, for a walk
    returned in memory (streamed=False), [1, `MAX_STEPS`]; else ValueError (a float such as
    2.5 is refused, not rounded)."""
    if steps is None:
        return None
    if isinstance(steps, bool) or not isinstance(steps, numbers.Integral):
        raise ValueError(f"steps must be a whole number >= 1, got {steps!r}")
    if streamed and not 1 <= steps <= MAX_STREAMED_STEPS:
        raise ValueError(f"steps must be in [1, {MAX_STREAMED_STEPS}], got {steps}")
    if not streamed and not 1 <= steps <= MAX_STEPS:
        if simulator != "hybrid":
            raise ValueError(f"steps must be in [1, {MAX_STEPS}] in {simulator}, got {steps}: "
                             f"its walks are held in memory (only the hybrid simulator "
                             f"streams longer walks to disk)")
        raise ValueError(f"steps must be in [1, {MAX_STEPS}] for a walk returned in memory "
                         f"(no out=), got {steps}: its whole trajectory is kept, about 2 MB "
                         f"a step; give out= and the walk streams its records to disk")
    return int(steps)


@contextlib.contextmanager
def stop_on_signals(sim: HybridSimulator):
    """While inside: SIGINT (Ctrl-C) and SIGTERM ask `sim` to stop at its next tick
    (`HybridSimulator.request_stop`), so the walk ends as "interrupted at step k, t = ..."
    and its partial run is written whole. A second Ctrl-C interrupts at once
    (KeyboardInterrupt). Only in the main thread, and not where SIGINT is ignored (a
    campaign's worker processes: the campaign handles the interrupt)."""
    if (threading.current_thread() is not threading.main_thread()
            or signal.getsignal(signal.SIGINT) is signal.SIG_IGN):
        yield
        return

    def handler(signum, frame):
        if sim.stop_reason is not None and signum == signal.SIGINT:
            raise KeyboardInterrupt
        sim.request_stop(signal.Signals(signum).name)

    previous = {s: signal.signal(s, handler) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield
    finally:
        for s, h in previous.items():
            signal.signal(s, h)


def run_walk(terrain: TerrainSpec | str | None = None,
             controller: ControllerSpec | str | None = None, steps: int | None = None,
             out: Path | str | None = None, *, config: SimConfig | None = None,
             gait: Gait | None = None, robot: Rabbit | None = None, q0=None, dq0=None,
             figures: bool = True, progress=None, ctrl=None,
             footholds: Footholds | None = None, stop_on_interrupt: bool = True,
             simulator: str = "hybrid", model_error: ModelError | None = None,
             **keywords):
    """Simulate a walk; write its files into `out` (if given). Returns (WalkResult, summary).

    terrain: a `TerrainSpec` (or, the older form, a scenario name plus the spec's fields as
        keywords: seed=, min_step=, max_step=, width=, spacings=, with_obstacle=).
    controller: a `ControllerSpec` (or a controller name plus gaits=, torque_limit=).
        Defaults: the scenario's `DEFAULT_CONTROLLER` and `DEFAULT_GAITS`.
    steps: the number of steps (default: `terrain.default_steps`; at most `MAX_STEPS`).
    config: the simulator's options (`SimConfig`, default 1 ms ticks, RK4 x 4).
    gait: the nominal gait the controller is built with and the nominal planner plans
        (default the shipped one). robot: the model (default `Rabbit()`; reuse one across
        walks to save loading). q0, dq0: (5,) initial state, rad, rad/s (default: the
        planner's start state, the planned gaits' periodic post-impact state, stance foot at
        x = 0, in the middle of the starting foothold). figures: draw the PNGs into `out`.
        progress: callable(StepRecord) after each impact. ctrl: a ready controller instead
        of the spec's (the spec may then only give gaits, or the same name and torque limit).
        footholds: a ready `Footholds` for the footholds scenario instead of the spec's (no
        other terrain option then). stop_on_interrupt: Ctrl-C / SIGTERM end the walk at its
        next tick and the partial run is returned and written (`stop_on_signals`); False
        leaves the signals alone (a campaign handles them itself). simulator: one of
        `SIMULATORS`: "hybrid" (ours, rigid impacts) or "mujoco" (`mujoco_sim`, compliant
        contact); summary.json records it. model_error: how the simulated robot differs
        from the controller's model (`simulator.ModelError`: mass and friction scales,
        measurement noise, one tick of delay); summary.json records it as `model_error`.

    The planner of `controller.gaits` (`rabbit_cbf.planner.make_planner`) hands the
    controller its gait at the start of every step. summary.json adds to docs/formats.md's basic record:
    gaits, planner (the planner's per-step record), contact (`contact_summary`), clearance
    (`head_clearance`), barriers, and the qp record's saturated_ticks.
    """
    if footholds is not None:
        ignored = [k for k in keywords if k in TERRAIN_KEYWORDS and k != "scenario"]
        if ignored or isinstance(terrain, TerrainSpec):
            given = ", ".join(ignored) if ignored else "a TerrainSpec"
            raise ValueError(f"footholds= gives the terrain; do not also pass {given}")
        scenario = keywords.pop("scenario", None) or terrain or "footholds"
        if scenario != "footholds":
            raise ValueError(f"footholds= is for scenario='footholds', got {scenario!r}")
        terrain = "footholds"
    terrain, controller = walk_specs(terrain, controller, **keywords)
    # Only the hybrid simulator streams: a part starts from the last one's post-impact state,
    # which is the whole state of the hybrid model but not of MuJoCo's contact.
    steps = check_steps(steps, streamed=out is not None and simulator == "hybrid",
                        simulator=simulator)
    if ctrl is not None:
        defaults = ControllerSpec()
        if controller.name not in (None, ctrl.name) or controller.torque_limit not in (
                None, ctrl.torque_limit) or (controller.barrier_gains, controller.reanchor,
                                             controller.foothold_barriers,
                                             controller.qp_backend) != (
                defaults.barrier_gains, defaults.reanchor, defaults.foothold_barriers,
                defaults.qp_backend):
            raise ValueError(f"ctrl= is a ready {ctrl.name} controller (torque limit "
                             f"{ctrl.torque_limit} N m); the controller spec asks for "
                             f"{controller.name} with limit {controller.torque_limit} N m "
                             f"(and its barrier, re-anchoring, foothold-barrier and QP "
                             f"backend options "
                             f"must be the defaults, they cannot reach a built controller): "
                             f"give one or the other")
        controller = dataclasses.replace(controller, name=ctrl.name)
    controller = controller.resolve(terrain.scenario)
    steps = terrain.default_steps if steps is None else steps
    if footholds is not None:
        scen = Scenario("footholds", footholds)
        if len(footholds) < steps:
            raise ValueError(f"{steps} steps need {steps} footholds, the terrain has "
                             f"{len(footholds)}")
        seed = footholds.seed
    else:
        scen = terrain.build(steps)
        seed = terrain.seed
    robot = robot or Rabbit()
    gait = gait or Gait.load()
    if ctrl is None:
        ctrl = controller.build(robot, gait, scen)
    planner = make_planner(controller.gaits, gait, controller.reanchor,
                           head_room=scen.head_room(steps), library=controller.library)
    sim = make_simulator(simulator, robot, config, model_error)
    start_q, start_dq = planner.start_state()  # the planned gaits' own periodic start
    q0 = start_q if q0 is None else q0
    dq0 = start_dq if dq0 is None else dq0
    limits = scen.footholds.limits if scen.footholds is not None else None
    # The output directory is taken before anything runs: a bad --out fails now, and no
    # other run can write into it until this one has written its files.
    run_dir = walk_directory(out) if out is not None else None
    stopped = (lambda: sim.stop_reason is not None) if stop_on_interrupt else None
    try:
        with stop_on_signals(sim) if stop_on_interrupt else contextlib.nullcontext():
            if run_dir is not None and steps > STREAM_STEPS and simulator == "hybrid":
                return None, _run_streamed(run_dir, sim, ctrl, planner, q0, dq0, steps, limits,
                                           progress, figures, terrain, controller, robot,
                                           gait, scen, seed, stopped)
            start = time.perf_counter()
            result = sim.run(ctrl, q0, dq0, steps, footholds=limits, progress=progress,
                             planner=planner)
            wall = time.perf_counter() - start
            summary = _walk_summary(result, terrain, controller, ctrl, robot, scen, planner,
                                    seed, wall, sim)
            if run_dir is not None:  # an interrupt now waits until the files are whole
                write_outputs(result, summary, run_dir, robot, gait, figures, scen,
                              u_max=float(ctrl.torque_limit), stop=stopped)
    finally:
        if run_dir is not None:
            run_dir.release()
    return result, summary


def _run_streamed(run_dir, sim, ctrl, planner, q, dq, steps, limits, progress, figures,
                  terrain, controller, robot, gait, scen, seed, stopped=None) -> dict:
    """A walk of more than `STREAM_STEPS` steps in parts of that many (`rabbit_cbf.streaming`):
    every part's records go to disk as soon as it ends; the figures show the first part.
    Returns the summary; its `steps` and `planner` lists only for at most `MAX_STEPS` steps
    (longer ones are in summary.json only)."""
    scratch = run_dir.scratch("stream")
    stream, merger = TrajectoryStream(scratch / "arrays"), SummaryMerger(scratch)
    figure_files: list[Path] = []
    k, t, x, previous = 0, 0.0, 0.0, None
    while True:
        n = min(STREAM_STEPS, steps - k)
        if hasattr(ctrl, "reset_records"):
            ctrl.reset_records()  # each part's controller records start afresh
        start = time.perf_counter()
        part = sim.run(ctrl, q, dq, n, footholds=limits, t0=t, stance_x0=x, progress=progress,
                       planner=planner, first_step=k, previous_length=previous)
        wall = time.perf_counter() - start
        summary = _walk_summary(part, terrain, controller, ctrl, robot, scen, planner, seed,
                                wall, sim, planner_record=planner.drain_record())
        stream.append({"t": part.t, "q": part.q, "dq": part.dq, "u": part.u,
                       "stance_x": part.stance_x,
                       **{name: _pad_rows(values, len(part.t)) for name, values
                          in part.extra.get("per_tick", {}).items()}})
        stream.append({"impact_t": part.impact_t, "impact_q": part.impact_q,
                       "impact_dq": part.impact_dq})
        if k == 0 and figures and part.t.size:
            from rabbit_cbf import plotting

            figure_files = plotting.walk_figures(robot, gait, part, scratch, scen,
                                                 u_max=float(ctrl.torque_limit), stop=stopped)
        merger.add(summary, getattr(ctrl, "tick_s", ()), getattr(ctrl, "solve_s", ()),
                   t_first=float(part.t[0]) if part.t.size else None,
                   t_last=float(part.t[-1]) if part.t.size else None)
        if not part.completed or k + n >= steps:
            break
        # The next part starts where this one's last impact left the robot.
        post = sim.reset(part.impact_q[-1], part.impact_dq[-1])
        q, dq = post.q, post.dq
        previous = part.steps[-1].step_length
        x = part.stance_x[-1] + previous
        t = float(part.impact_t[-1])
        k += n
        del part
    summary = merger.summary
    if stopped is not None and stopped():
        summary["interrupted"] = True  # (also when it came while the figures were drawn)
    summary["streamed"] = {"parts_of_steps": STREAM_STEPS, "steps_recorded": merger.steps.count,
                           "figures_show_steps": min(STREAM_STEPS, steps)}

    def write_files(staging: Path) -> list[Path]:
        written = [stream.write_npz(staging / "trajectory.npz")]
        for path in figure_files:
            written.append(Path(path).replace(staging / Path(path).name))
        return written

    if merger.steps.count <= MAX_STEPS:  # small enough to hand back whole, as a short walk does
        summary["steps"], summary["planner"] = merger.steps.read(), merger.planner.read()
    # (summary.json's lists are spliced from disk either way: `SummaryMerger.write_summary`)
    run_dir.publish(summary, write_files, write_summary=merger.write_summary)
    return summary


def _walk_summary(result, terrain, controller, ctrl, robot, scen, planner, seed, wall,
                  sim, planner_record=None) -> dict:
    """summary.json of a finished (or stopped) `run_walk`."""
    summary = summarize(result, scenario=terrain.scenario, controller=ctrl.name, seed=seed,
                        wall_time=wall, scenario_params=scen.params(),
                        u_max=float(ctrl.torque_limit))
    summary["interrupted"] = sim.stop_reason is not None
    summary["simulator"] = getattr(sim, "name", "hybrid")
    error = getattr(sim, "model_error", None)
    summary["model_error"] = None if error is None or error.is_nominal else error.record()
    summary["gaits"] = controller.gaits
    library = getattr(planner, "library", None)
    summary["library"] = None if library is None else library.describe()
    summary["planner"] = planner.record() if planner_record is None else planner_record
    summary["contact"] = contact_summary(robot, result)
    summary["clearance"] = head_clearance(robot, result, scen)
    summary["constraint_violated"] = constraint_violations(summary["clearance"])
    return summary


def foothold_runs(seeds, steps: int = 30, controller: str | ControllerSpec = "clf-cbf-qp",
                  out=None, progress=None, gaits: str | None = None,
                  **terrain) -> list[dict]:
    """Paper Fig. 6: one foothold walk per seed (terrain: min_step, max_step, width;
    controller: a name (with `gaits`) or a `ControllerSpec`); returns their summaries and,
    with `out`, writes each walk's files into out/seed_<S>/ and the figure
    out/step_lengths_seeds.png."""
    from rabbit_cbf import plotting

    robot, gait = Rabbit(), Gait.load()
    if isinstance(controller, ControllerSpec):
        if gaits is not None:
            raise ValueError("give gaits inside the ControllerSpec")
        spec = controller
    else:
        spec = ControllerSpec(controller, gaits)
    summaries = []
    for seed in seeds:
        run_out = Path(out) / f"seed_{seed}" if out is not None else None
        _, summary = run_walk(TerrainSpec("footholds", seed=seed, **terrain), spec, steps,
                              out=run_out, gait=gait, robot=robot, figures=False)
        summaries.append(summary)
        if progress:
            progress(summary)
    if out is not None:
        runs = [(f"seed {s['seed']}" + ("" if s["completed"] else f" (ended: "
                 f"{s['failure'].split(':')[0]})"), s["steps"], steps) for s in summaries]
        p = summaries[0]["scenario_params"]
        plotting.plot_step_lengths(
            runs, Path(out) / "step_lengths_seeds.png",
            title=f"{summaries[0]['controller']} ({summaries[0]['gaits']} gaits): step length vs "
                  f"foothold, spacing [{p['min_step']}, {p['max_step']}] m, width {p['width']} m")
    return summaries


def fig5_runs(out, steps: int = 10, progress=None) -> dict:
    """Paper Fig. 5: the clf-cbf-qp (library gaits, crouched under the head constraints) under
    the default ceiling and past the default obstacle, each against clf-qp with the paper's
    nominal gait (no barriers, no crouching); `steps` steps per walk. Writes each walk's files
    into out/<scenario>-<controller>/ and the two-panel figure out/fig5.png. Returns
    {"ceiling": (summary, baseline summary), "obstacle": (...)}."""
    from rabbit_cbf import plotting

    out = Path(out)
    robot, gait = Rabbit(), Gait.load()
    panels, summaries = [], {}
    for scenario in ("ceiling", "obstacle"):
        runs = {}
        for controller, gaits in (("clf-cbf-qp", "library"), ("clf-qp", "nominal")):
            terrain = TerrainSpec(scenario)
            result, summary = run_walk(terrain, ControllerSpec(controller, gaits), steps,
                                       out=out / f"{scenario}-{controller}", robot=robot,
                                       gait=gait, figures=False)
            runs[controller] = (result, summary)
            if progress:
                progress(scenario, controller, summary)
        (result, summary), (base, base_summary) = runs["clf-cbf-qp"], runs["clf-qp"]
        scen = terrain.build(steps)
        room = scen.head_room(steps)
        shown = [k for k, r in enumerate(room) if r < math.inf][:3]
        key = f"{scenario}_min_m"
        panels.append({
            "result": result, "scenario": scen, "steps": shown, "baseline": base,
            "clearance_m": summary["clearance"][key],
            "baseline_label": f"clf-qp, nominal gait: {100 * base_summary['clearance'][key]:+.1f} cm",
            "title": f"{'low ceiling (eq. 35)' if scenario == 'ceiling' else 'overhead obstacle (eq. 38)'}: "
                     f"clf-cbf-qp with crouched library gaits, steps {shown[0]}-{shown[-1]}"})
        summaries[scenario] = (summary, base_summary)
    plotting.plot_fig5(robot, panels, out / "fig5.png")
    return summaries
