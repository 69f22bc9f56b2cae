"""The walks behind the paper's figures: Fig. 6 (`foothold_runs`, step lengths over random
footholds) and Fig. 5 (`fig5_runs`, the ceiling and the obstacle against the paper's
baseline)."""

from __future__ import annotations

import math
from pathlib import Path

from rabbit_cbf.runs import ControllerSpec, TerrainSpec, WalkSpec
from rabbit_cbf.runs.walk import Walk


FIG6_SEEDS = (0, 1, 2)
"""The seeds of Fig. 6's foothold walks when none are given."""
FIG6_STEPS = 30
"""Steps of each Fig. 6 walk (the paper's 30 footholds)."""
FIG5_STEPS = 10
"""Steps of each Fig. 5 walk (the ceiling or the obstacle, then 5 steps more)."""


def foothold_runs(seeds, steps: int = FIG6_STEPS, controller: ControllerSpec | None = None, out=None,
                  progress=None, **terrain) -> list[dict]:
    """Paper Fig. 6: one foothold walk per seed (terrain: `TerrainSpec` fields such as
    min_step, max_step, width; controller: default clf-cbf-qp with the library gaits);
    returns their summaries and, with `out`, writes each walk's files into out/seed_<S>/ and
    the figure out/step_lengths_seeds.png."""
    from rabbit_cbf.figures.walk import plot_step_lengths

    controller = controller or ControllerSpec("clf-cbf-qp")
    summaries = []
    for seed in seeds:
        run_out = Path(out) / f"seed_{seed}" if out is not None else None
        spec = WalkSpec(TerrainSpec("footholds", seed=seed, **terrain), controller, steps=steps)
        summary = Walk(spec).run(run_out, figures=False).summary
        summaries.append(summary)
        if progress:
            progress(summary)
    if out is not None:
        runs = [(f"seed {s['seed']}" + ("" if s["completed"] else f" (ended: "
                 f"{s['failure'].split(':')[0]})"), s["steps"], steps) for s in summaries]
        p = summaries[0]["scenario_params"]
        plot_step_lengths(
            runs, Path(out) / "step_lengths_seeds.png",
            title=f"{summaries[0]['controller']} ({summaries[0]['gaits']} gaits): step length vs "
                  f"foothold, spacing [{p['min_step']}, {p['max_step']}] m, width {p['width']} m")
    return summaries


def fig5_runs(out, steps: int = FIG5_STEPS, progress=None) -> dict:
    """Paper Fig. 5: the clf-cbf-qp (library gaits, crouched under the head constraints) under
    the default ceiling and past the default obstacle, each against clf-qp with the paper's
    nominal gait (no barriers, no crouching); `steps` steps per walk. Writes each walk's files
    into out/<scenario>-<controller>/ and the two-panel figure out/fig5.png. Returns
    {"ceiling": (summary, baseline summary), "obstacle": (...)}."""
    from rabbit_cbf.figures.robot import plot_fig5

    out = Path(out)
    panels, summaries = [], {}
    for scenario in ("ceiling", "obstacle"):
        runs = {}
        for controller, gaits in (("clf-cbf-qp", "library"), ("clf-qp", "nominal")):
            walk = Walk(WalkSpec(TerrainSpec(scenario), ControllerSpec(controller, gaits),
                                 steps=steps))
            record = walk.run(out / f"{scenario}-{controller}", figures=False)
            runs[controller] = (record.result, record.summary)
            if progress:
                progress(scenario, controller, record.summary)
        (result, summary), (base, base_summary) = runs["clf-cbf-qp"], runs["clf-qp"]
        scen = walk.scenario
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
    plot_fig5(walk.robot, panels, out / "fig5.png")
    return summaries
