"""A walk's summary.json record (docs/formats.md), field by field: from its `WalkResult`, its
controller's report and its scenario."""

from __future__ import annotations

import numpy as np

from rabbit_model import parameters as par
from rabbit_model import state as st
from rabbit_cbf.model.robot import Rabbit
from rabbit_cbf.sim.loop import WalkResult
from rabbit_cbf.terrain import Scenario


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
    outcome (`rabbit_cbf.control.qp.OUTCOMES`); saturated_ticks: ticks with some |u_i| at the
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
    that holds the stance foot still under it. plant: {"model_params"} of a simulated robot
    with a model error (`sim.model_error.ModelError`), else the controller's model."""
    ddq_fn = robot.lib.bind("stance_dynamics")  # private buffers: model params stay preloaded
    params = robot.model_params if plant is None else plant["model_params"]
    ddq_fn.inputs[3][:] = params
    force_fn = robot.lib.bind("stance_force")
    force_fn.inputs[3][:] = params
    force_fn.share_input(2, ddq_fn.outputs[0])  # F from this tick's ddq, no copy
    q_in, dq_in, u_in = ddq_fn.inputs[:3]
    fq_in, fdq_in = force_fn.inputs[:2]
    force = force_fn.outputs[0]
    reaction = np.empty((len(result.t), 2))
    for i, (q, dq, u) in enumerate(zip(result.q, result.dq, result.u)):
        q_in[:] = q
        dq_in[:] = dq
        u_in[:] = u
        ddq_fn.call()
        fq_in[:] = q
        fdq_in[:] = dq
        force_fn.call()
        reaction[i] = force
    return reaction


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
        "failure_record": (None if result.failure_record is None
                           else result.failure_record.record()),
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


def pad_rows(values: np.ndarray, n: int) -> np.ndarray:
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




# --- how each field folds across the parts of a streamed walk --------------------------------
def _first(a, b):
    return a


def _last(a, b):
    return b


def _sum(a, b):
    return None if a is None or b is None else a + b


def _max(a, b):
    return a if b is None else b if a is None else max(a, b)


def _min(a, b):
    return a if b is None else b if a is None else min(a, b)


def _per_joint_max(a, b):
    return np.maximum(a, b).tolist()


def _concat(a, b):
    return (a or []) + (b or [])


def _outcomes(a, b):
    return {name: a.get(name, 0) + b.get(name, 0) for name in {**a, **b}}


def _first_violation(a, b):
    return a or b


def _timing(a, b):
    """{median, p99, max}: the max folds here; the streaming merger recomputes the median
    and p99 from its histograms of every tick."""
    return {**a, "max": _max(a["max"], b["max"])}


DERIVED = "derived"
"""A field computed from the merged ones (`fold`'s last pass), not folded itself."""

SUMMARY_FIELDS = {
    "scenario": _first, "controller": _first, "seed": _first,
    "completed": _last, "failure": _last, "failure_record": _last, "interrupted": _last,
    "u_max": _first, "actuator_limit_N_m": _first,
    "max_abs_torque": _max, "max_abs_torque_per_joint": _per_joint_max,
    "steps": _concat, "planner": _concat,
    "qp": {"ticks": _sum, "failures": _sum, "fresh_solves": _sum, "backend": _first,
           "outcomes": _outcomes, "iterations": DERIVED, "solve_us": _timing,
           "tick_us": _timing, "max_slack": _max, "saturated_ticks": _sum},
    "barriers": {"min_h": DERIVED, "first_violation": _first_violation,
                 "soft_fallbacks": _sum},
    "scenario_params": _first,
    "simulated_time_s": DERIVED, "wall_time_s": _sum, "real_time_factor": DERIVED,
    "simulator": _first, "model_error": _first, "gaits": _first, "nominal_gait": _first,
    "library": _first,
    "contact": {"min_normal_force_N": _min, "max_friction_ratio": _max},
    "clearance": DERIVED, "constraint_violated": DERIVED, "spec": _first,
}
"""Every field of a walk's summary.json (docs/formats.md) and how it folds across the parts of a
streamed walk (`fold`): the first part's, the last part's, summed, the extreme, concatenated,
or derived from the merged fields. An unstreamed walk is the one-part case."""


def fold(merged: dict, part: dict) -> None:
    """Fold the summary of a streamed walk's next `part` into `merged` (in place), field by
    field as `SUMMARY_FIELDS` says; then the derived fields: the QP's mean iterations
    weighted by ticks, the barriers' smallest h, the head clearances (the smallest and where)
    and `constraint_violated` from the merged clearances (the same as one walk's)."""
    ticks = (merged["qp"]["ticks"], part["qp"]["ticks"])
    iterations = (merged["qp"].get("iterations"), part["qp"].get("iterations"))
    _fold_fields(SUMMARY_FIELDS, merged, part)
    if iterations[0] and iterations[1]:
        merged["qp"]["iterations"] = {
            "mean": (iterations[0]["mean"] * ticks[0] + iterations[1]["mean"] * ticks[1])
            / (ticks[0] + ticks[1]),
            "max": max(iterations[0]["max"], iterations[1]["max"])}
    if merged.get("barriers") and part.get("barriers"):
        b, nb = merged["barriers"]["min_h"], part["barriers"]["min_h"]
        merged["barriers"]["min_h"] = {k: _min(b[k], nb[k]) for k in b}
    cl, ncl = merged["clearance"], part["clearance"]
    for name in ("ceiling", "obstacle"):
        a, b = cl[f"{name}_min_m"], ncl[f"{name}_min_m"]
        if b is not None and (a is None or b < a):
            cl[f"{name}_min_m"], cl[f"{name}_min_at"] = b, ncl[f"{name}_min_at"]
    merged["constraint_violated"] = constraint_violations(cl)


def _fold_fields(fields: dict, merged: dict, part: dict) -> None:
    for name, how in fields.items():
        if how is DERIVED or name not in part:
            continue
        if isinstance(how, dict):
            if merged.get(name) and part.get(name):
                _fold_fields(how, merged[name], part[name])
            continue
        merged[name] = how(merged.get(name), part[name])
