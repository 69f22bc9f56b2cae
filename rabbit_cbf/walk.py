"""Run a walk and write what `rabbit-cbf walk` writes (DESIGN.md): summary.json,
trajectory.npz and the scenario's PNG figures.

    from rabbit_cbf.walk import run_walk
    result, summary = run_walk(scenario="footholds", controller="clf-cbf-qp", steps=30, seed=0,
                               out="out/footholds")
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from rabbit_cbf import parameters as par
from rabbit_cbf import state as st
from rabbit_cbf.controllers import ClfCbfQp, ClfQp, IoPd
from rabbit_cbf.gait import Gait
from rabbit_cbf.robot import Rabbit
from rabbit_cbf.simulator import HybridSimulator, SimConfig, WalkResult
from rabbit_cbf.terrain import Ceiling, Footholds, Obstacle

SCENARIOS = ("nominal", "footholds", "ceiling", "obstacle")
CONTROLLERS = {"io-pd": IoPd, "clf-qp": ClfQp, "clf-cbf-qp": ClfCbfQp}
DEFAULT_TERRAIN = {"min_step": 0.25, "max_step": 0.60, "width": 0.04}
"""The paper's foothold range (Section 5) and a 4 cm foothold."""


DEFAULT_CEILING = Ceiling(height=1.39, steps=(2, 3, 4))
"""A ceiling 3.2 cm below the nominal gait's highest head position (1.4215 m; the head is at
1.380 m at touchdown), over steps 2-4, so the robot walks 5 more steps after it."""
DEFAULT_OBSTACLE = Obstacle(x=1.39, z=1.40, radius=0.10)
"""An overhead obstacle whose lowest point is 2.2 cm below the nominal head's peak, at the
world x where the nominal head peaks in step 3 (3 x 0.4504 m + 0.037 m)."""
OBSTACLE_HEIGHT = DEFAULT_OBSTACLE.z
"""m: the lowest point of the obstacle added to a foothold walk (`with_obstacle`)."""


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


def make_scenario(name: str, steps: int, seed=None, min_step: float | None = None,
                  max_step: float | None = None, width: float | None = None,
                  with_obstacle: bool = False) -> Scenario:
    """The scenario's terrain. footholds: `steps` footholds from `seed` (default 0), plus,
    with_obstacle, an overhead obstacle above the stance foot of step 3 (foothold 2).
    ceiling / obstacle: `DEFAULT_CEILING` / `DEFAULT_OBSTACLE`."""
    if name not in SCENARIOS:
        raise ValueError(f"unknown scenario {name!r}; choose from {list(SCENARIOS)}")
    if with_obstacle and name != "footholds":
        raise ValueError("with_obstacle adds an obstacle to the footholds scenario; the "
                         "obstacle scenario has one already")
    if name == "footholds":
        terrain = {**DEFAULT_TERRAIN, **{k: v for k, v in
                   (("min_step", min_step), ("max_step", max_step), ("width", width))
                   if v is not None}}
        footholds = Footholds.random(steps, 0 if seed is None else seed, **terrain)
        obstacle = None
        if with_obstacle:
            if len(footholds) < 3:
                raise ValueError("with_obstacle needs at least 3 steps (it sits over step 3)")
            obstacle = Obstacle(float(footholds.intervals[2].mean()) + 0.04, OBSTACLE_HEIGHT,
                                DEFAULT_OBSTACLE.radius)
        return Scenario(name, footholds, obstacle=obstacle)
    if name == "ceiling":
        return Scenario(name, ceiling=DEFAULT_CEILING)
    if name == "obstacle":
        return Scenario(name, obstacle=DEFAULT_OBSTACLE)
    return Scenario(name)


def head_clearance(robot: Rabbit, result: WalkResult, scenario: Scenario) -> dict:
    """Smallest head clearance over the run, m (negative: the head went through).

    ceiling_min_m: min of (ceiling height - head z) over the ticks of the ceiling steps;
    obstacle_min_m: min of (|head - obstacle centre| - radius) over every tick. None where the
    scenario has no such thing or the run never reached it.
    """
    clearance = {"ceiling_min_m": None, "obstacle_min_m": None}
    if not result.t.size or (scenario.ceiling is None and scenario.obstacle is None):
        return clearance
    head_index = st.POINT_NAMES.index("torso_top")
    points = robot.lib.bind("points")
    head = np.array([points(q)[:, head_index].copy() for q in result.q])  # views: copy
    head[:, 0] += result.stance_x
    if scenario.ceiling is not None:
        under = np.isin(result.step_of_tick(), scenario.ceiling.steps)
        if under.any():
            clearance["ceiling_min_m"] = float((scenario.ceiling.height - head[under, 1]).min())
    if scenario.obstacle is not None:
        centre = np.array(scenario.obstacle.center)
        clearance["obstacle_min_m"] = float(
            (np.linalg.norm(head - centre, axis=1) - scenario.obstacle.radius).min())
    return clearance


def make_controller(name: str, robot: Rabbit, gait: Gait, scenario: Scenario | None = None):
    """The named controller; clf-cbf-qp gets the scenario's barriers."""
    if name not in CONTROLLERS:
        raise ValueError(f"unknown controller {name!r}; choose from {sorted(CONTROLLERS)}")
    if name == "clf-cbf-qp":
        if scenario is None:
            return ClfCbfQp(robot, gait)
        return ClfCbfQp(robot, gait, footholds=scenario.footholds, ceiling=scenario.ceiling,
                        obstacle=scenario.obstacle)
    return CONTROLLERS[name](robot, gait)


AT_LIMIT_TOL = 1e-3
"""N m: a torque this close to the limit counts as saturated (a QP's active torque row is met
to the solver's tolerance, about 1e-7 N m)."""
NO_TIMING = {"median": None, "p99": None, "max": None}


def ticks_at_limit(u: np.ndarray, u_max: float = par.TORQUE_LIMIT) -> int:
    """Ticks (rows of u (N, 4)) with some |u_i| at the limit, within `AT_LIMIT_TOL`."""
    return int((np.abs(u) >= u_max - AT_LIMIT_TOL).any(axis=1).sum()) if u.size else 0


def qp_summary(report: dict, u: np.ndarray, u_max: float = par.TORQUE_LIMIT) -> dict:
    """summary.json's `qp` record from a controller's report (io-pd has no QP: zero failures,
    null timings). failures: ticks that used the fallback torque; fresh_solves: ticks the
    reused solver could not answer and a freshly built one was asked; outcomes: ticks per
    outcome (`rabbit_cbf.qp.OUTCOMES`); saturated_ticks: ticks with some |u_i| at the limit
    (within `AT_LIMIT_TOL`), whether the QP put it there or io-pd clipped it."""
    at_limit = ticks_at_limit(u, u_max)
    return {"ticks": int(report.get("ticks", 0)), "failures": int(report.get("failures", 0)),
            "fresh_solves": int(report.get("fresh_solves", 0)),
            "outcomes": dict(report.get("outcomes", {})),
            "solve_us": report.get("solve_us", NO_TIMING),
            "tick_us": report.get("tick_us", NO_TIMING),
            "max_slack": report.get("max_slack"),
            "saturated_ticks": at_limit}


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
              scenario_params: dict | None = None) -> dict:
    """The summary.json record of DESIGN.md (plus timing)."""
    max_abs = float(np.abs(result.u).max()) if result.u.size else 0.0
    extra = result.extra
    simulated = float(result.t[-1] - result.t[0]) if result.t.size else 0.0
    return {
        "scenario": scenario,
        "controller": controller,
        "seed": seed,
        "completed": bool(result.completed),
        "failure": result.failure,
        "u_max": par.TORQUE_LIMIT,
        "max_abs_torque": max_abs,
        "max_abs_torque_per_joint": np.abs(result.u).max(axis=0).tolist() if result.u.size
        else [0.0] * 4,
        "steps": [{"index": s.index, "l_min": s.l_min, "l_max": s.l_max,
                   "step_length": s.step_length, "in_range": s.in_range,
                   "duration": s.duration, "impulse": list(s.impulse), "valid": s.valid}
                  for s in result.steps],
        "qp": qp_summary(extra, result.u),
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


def write_outputs(result: WalkResult, summary: dict, out: Path, robot: Rabbit, gait: Gait,
                  figures: bool = True, scenario: Scenario | None = None) -> list[Path]:
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    per_tick = {name: _pad_rows(values, len(result.t))  # qp_outcome, qp_slack, clf_V, ...
                for name, values in result.extra.get("per_tick", {}).items()}
    np.savez_compressed(out / "trajectory.npz", t=result.t, q=result.q, dq=result.dq, u=result.u,
                        stance_x=result.stance_x, impact_t=result.impact_t,
                        impact_q=result.impact_q, impact_dq=result.impact_dq, **per_tick)
    written = [out / "summary.json", out / "trajectory.npz"]
    if figures and result.t.size:
        from rabbit_cbf import plotting

        written += plotting.walk_figures(robot, gait, result, out, scenario)
    return written


def run_walk(scenario: str = "nominal", controller: str = "io-pd", steps: int = 10,
             out: Path | str | None = None, seed=None, gait: Gait | None = None,
             robot: Rabbit | None = None, q0=None, dq0=None, config: SimConfig | None = None,
             figures: bool = True, progress=None, min_step: float | None = None,
             max_step: float | None = None, width: float | None = None, ctrl=None,
             footholds: Footholds | None = None, with_obstacle: bool = False):
    """Simulate a walk; write its files into `out` (if given). Returns (WalkResult, summary).

    scenario: "nominal" or "footholds" (`steps` footholds from `seed`, centre spacing uniform
    in [min_step, max_step] m, `width` m wide; defaults `DEFAULT_TERRAIN`). q0, dq0: initial
    state (default: the gait's periodic post-impact state, stance foot at x = 0, in the middle
    of the starting foothold). ctrl: a ready controller instead of `controller`'s default.
    footholds: a ready terrain for the footholds scenario instead of a seeded one.
    with_obstacle: add an overhead obstacle to the footholds scenario (`make_scenario`).
    """
    if footholds is not None:
        if scenario != "footholds":
            raise ValueError("footholds= is for scenario='footholds'")
        ignored = [name for name, value in (("seed", seed), ("min_step", min_step),
                   ("max_step", max_step), ("width", width)) if value is not None]
        if ignored or with_obstacle:
            raise ValueError(f"footholds= gives the terrain; do not also pass "
                             f"{', '.join(ignored + ['with_obstacle'] * with_obstacle)}")
        scen = Scenario("footholds", footholds)
    else:
        scen = make_scenario(scenario, steps, seed, min_step, max_step, width, with_obstacle)
    if scen.footholds is not None and len(scen.footholds) < steps:
        raise ValueError(f"{steps} steps need {steps} footholds, the terrain has "
                         f"{len(scen.footholds)}")
    robot = robot or Rabbit()
    gait = gait or Gait.load()
    ctrl = ctrl or make_controller(controller, robot, gait, scen)
    sim = HybridSimulator(robot, config)
    q0 = gait.q_plus if q0 is None else q0
    dq0 = gait.dq_plus if dq0 is None else dq0
    limits = scen.footholds.limits if scen.footholds is not None else None
    start = time.perf_counter()
    result = sim.run(ctrl, q0, dq0, steps, footholds=limits, progress=progress)
    wall = time.perf_counter() - start
    summary = summarize(result, scenario=scenario, controller=getattr(ctrl, "name", controller),
                        seed=seed, wall_time=wall, scenario_params=scen.params())
    summary["clearance"] = head_clearance(robot, result, scen)
    if out is not None:
        write_outputs(result, summary, Path(out), robot, gait, figures, scen)
    return result, summary


def foothold_runs(seeds, steps: int = 30, controller: str = "clf-cbf-qp", out=None,
                  progress=None, **terrain) -> list[dict]:
    """Paper Fig. 6: one foothold walk per seed; returns their summaries and, with `out`,
    writes each walk's files into out/seed_<S>/ and the figure out/step_lengths_seeds.png."""
    from rabbit_cbf import plotting

    robot, gait = Rabbit(), Gait.load()
    summaries = []
    for seed in seeds:
        run_out = Path(out) / f"seed_{seed}" if out is not None else None
        _, summary = run_walk("footholds", controller, steps, out=run_out, seed=seed, gait=gait,
                              robot=robot, figures=False, **terrain)
        summaries.append(summary)
        if progress:
            progress(summary)
    if out is not None:
        runs = [(f"seed {s['seed']}" + ("" if s["completed"] else f" (ended: "
                 f"{s['failure'].split(':')[0]})"), s["steps"], steps) for s in summaries]
        p = summaries[0]["scenario_params"]
        plotting.plot_step_lengths(
            runs, Path(out) / "step_lengths_seeds.png",
            title=f"{controller}: step length vs foothold, spacing [{p['min_step']}, "
                  f"{p['max_step']}] m, width {p['width']} m")
    return summaries
