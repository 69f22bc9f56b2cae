"""The walking subcommands: walk, rerun, campaign, step-lengths and fig5 (their options and
what each runs and reports); campaign-table and results: `rabbit_cbf.cli.campaigns`."""

from __future__ import annotations

import os
import sys
from pathlib import Path

from rabbit_cbf.cli import EXIT_FAILED, EXIT_INTERRUPTED, EXIT_OK
from rabbit_cbf.cli.arguments import JoinSeeds, bad_input, out_path, positive_int
from rabbit_cbf.cli.specs import (add_controller_options, add_simulator_options,
                                  add_terrain_options, controller_spec, simulator_spec,
                                  terrain_spec)
from rabbit_cbf.console import progress_bar, say, step_label
from rabbit_cbf.options import non_negative_int


def _cmd_walk(args) -> int:
    from rabbit_cbf.errors import GaitLibraryError
    from rabbit_cbf.runs import Walk, WalkSpec
    from rabbit_cbf.runs.spec import check_steps

    try:
        spec = WalkSpec(terrain_spec(args), controller_spec(args), simulator_spec(args),
                        args.steps)
        # A walk into --out streams its records in the hybrid simulator only; MuJoCo's
        # walks are held in memory: at most MAX_STEPS.
        check_steps(spec.steps, streamed=spec.simulator.name == "hybrid",
                    simulator=spec.simulator.name)
        # Refuses too few spacings, a ceiling beyond the walk, or a ceiling / obstacle lower
        # than any planned gait can pass, before anything runs; the walk is built once.
        walk = Walk(spec)
    except (ValueError, GaitLibraryError) as exc:
        return bad_input("walk", exc)
    return _run_and_report("walk", walk, args.out, _figures(args))


def _figures(args):
    """The `Figures` of --no-figures / --no-gif."""
    from rabbit_cbf.runs.walk import Figures

    return (Figures.NONE if args.no_figures else Figures.NO_GIF if args.no_gif
            else Figures.ALL)


def _run_and_report(command: str, walk, out: Path, figures) -> int:
    """Run `walk` into `out` drawing `figures` (`runs.walk.Figures`): a line per step (named
    as everywhere: `console.step_label`), the planner's warnings and the figures as they
    are drawn, its outcome and the figure to open first; the exit status."""
    from rabbit_cbf.runs.summary import describe_violations
    from rabbit_cbf.runs.walk import first_figure

    spec = walk.spec
    steps, controller = spec.steps, spec.controller

    def progress(step):
        # Lengths and footholds alike in mm (3 decimals of a metre).
        foothold = ("" if step.l_min is None else
                    f", foothold [{step.l_min:.3f}, {step.l_max:.3f}] m "
                    f"{'hit' if step.in_range else 'MISSED'}")
        impulse = ("" if step.impulse is None else
                   f", impulse (t, n) = ({step.impulse[0]:+.2f}, {step.impulse[1]:+.2f}) N s")
        say(f"  {step_label(step.index, steps, aligned=True)}: length "
            f"{step.step_length:.3f} m{foothold}, duration {step.duration:.3f} s{impulse}")

    def note(line: str):
        say(f"{command}: {line}" if line.startswith(("warning", "drawing")) else line)

    say(f"{command}: {spec.terrain.scenario} scenario, {controller.name} controller, "
        f"{controller.gaits} gaits, {steps} steps, {spec.simulator.name} simulator")
    summary = walk.run(out, progress, figures, notes=note).summary
    if summary["interrupted"]:
        say(f"{command}: {summary['failure'] or 'interrupted while drawing the figures'}; "
            f"wrote the partial run to {out}",
            file=sys.stderr)
        return EXIT_INTERRUPTED
    failed_in = (summary.get("failure_record") or {}).get("step")
    status = ("completed" if summary["completed"] else
              f"ended early{'' if failed_in is None else ' in ' + step_label(failed_in, steps)}"
              f": {summary['failure']}")
    violated = summary["constraint_violated"]
    if violated:
        status += f"; CONSTRAINT VIOLATED: {describe_violations(violated)}"
    say(f"{command}: {status}; max |u| = {summary['max_abs_torque']:.1f} N m; real-time "
        f"factor {summary['real_time_factor']:.1f}; wrote {out}")
    first = first_figure(summary["files"])
    if first is not None:
        gif = "; walk.gif animates the walk" if "walk.gif" in summary["files"] else ""
        say(f"{command}: open first {Path(out) / first[0]} ({first[1]}){gif}")
    return EXIT_OK if summary["completed"] and not violated else EXIT_FAILED


def _cmd_rerun(args) -> int:
    from rabbit_cbf.errors import GaitLibraryError
    from rabbit_cbf.runs import Walk, WalkSpec

    try:
        walk = Walk(WalkSpec.from_summary(args.summary))
    except (ValueError, GaitLibraryError) as exc:
        return bad_input("rerun", exc)
    return _run_and_report("rerun", walk, args.out, _figures(args))


def _cmd_campaign(args) -> int:
    from rabbit_cbf.cli.campaigns import campaign_spec, executor_of, existing_campaign
    from rabbit_cbf.runs.campaign import InputChanged, run_campaign
    from rabbit_cbf.runs.executors import ExecutorError
    from rabbit_cbf.runs.campaign_output import CampaignExists
    from rabbit_cbf.errors import GaitLibraryError
    from rabbit_cbf.terrain import spacing_label

    try:
        spec = campaign_spec(args)
        existing = existing_campaign(args, spec)  # refused now, not after the workers start
        executor = executor_of(args, len(spec.seeds))
    except (ValueError, GaitLibraryError) as exc:
        return bad_input("campaign", exc)
    terrain = spec.walk.terrain
    spacing = spacing_label(terrain.spacings, terrain.min_step, terrain.max_step)
    try:
        with executor:  # a scheduler is reached (or refused) before --out is touched
            say(f"campaign: {len(spec.seeds)} foothold walks of {spec.steps} steps, "
                f"{spec.controller.name} controller, {spec.controller.gaits} gaits, "
                f"{spacing}, width {terrain.width} m; {executor.describe()}")
            this_session = None if existing == "resume" else len(spec.seeds)  # (else: told)
            with progress_bar("run", this_session) as progress:
                record = run_campaign(spec, args.out, jobs=executor, keep_runs=args.keep_runs,
                                      existing=existing, command=args.command_line,
                                      progress=progress)
    except (InputChanged, CampaignExists, ExecutorError) as exc:
        # (InputChanged: campaign.json says "error" and keeps the finished runs)
        return bad_input("campaign", exc)
    except KeyboardInterrupt:
        say(f"campaign: interrupted; {Path(args.out) / 'campaign.json'} keeps the finished "
            f"runs (status 'interrupted'); rerun with --resume to finish it",
            file=sys.stderr)
        return EXIT_INTERRUPTED
    t = record["totals"]
    say(f"campaign: {t['steps_landed']}/{t['runs'] * spec.steps} steps landed "
        f"({100 * t['step_success_rate']:.1f}%; {t['steps_landed']}/{t['steps_tried']} of "
        f"the steps tried), {t['runs_completed']}/{t['runs']} runs completed; failures: "
        f"{t['failures_by_reason'] or 'none'}"
        + "".join(f"; smallest head clearance {name} {100 * t[f'{name}_min_m']:+.1f} cm"
                    for name in ("ceiling", "obstacle") if t[f"{name}_min_m"] is not None)
          + (f"; {t['runs_violating_a_constraint']} runs with the head through the ceiling or "
             f"the obstacle" if t["runs_violating_a_constraint"] else "")
          + f"; {record['wall_time_s']:.1f} s wall, {record['real_time_factor']:.1f}x real "
            f"time; wrote {Path(args.out) / 'campaign.json'}, {Path(args.out) / 'campaign.png'}")
    return (EXIT_OK if t["runs_completed"] == t["runs"] and not t["runs_violating_a_constraint"]
            else EXIT_FAILED)


def _cmd_fig5(args) -> int:
    from rabbit_cbf.runs.paper import fig5_runs
    from rabbit_cbf.runs.summary import describe_violations

    def progress(scenario, controller, summary):
        violated = summary["constraint_violated"]
        say(f"  {scenario}, {controller} ({summary['gaits']} gaits): "
            f"{'completed' if summary['completed'] else 'ended: ' + summary['failure']}; "
            f"head clearance {100 * summary['clearance'][scenario + '_min_m']:+.1f} cm"
            f"{'; ' + describe_violations(violated) if violated else ''}")

    say(f"fig5: ceiling and obstacle walks of {args.steps} steps, clf-cbf-qp (library gaits) "
        f"against clf-qp (nominal gait)")
    fig5_runs(args.out, args.steps, progress)
    say(f"wrote {Path(args.out) / 'fig5.png'}")
    return EXIT_OK


def _cmd_step_lengths(args) -> int:
    from rabbit_cbf.errors import GaitLibraryError
    from rabbit_cbf.runs.paper import foothold_runs
    from rabbit_cbf.runs import TerrainSpec, WalkSpec
    from rabbit_cbf.runs.spec import check_steps
    from rabbit_cbf.runs.walk import check_walk

    terrain = {k: getattr(args, k) for k in ("min_step", "max_step", "width")}
    try:
        check_steps(args.steps, streamed=False)
        check_walk(WalkSpec(TerrainSpec("footholds", **terrain), controller_spec(args),
                            steps=args.steps))
    except (ValueError, GaitLibraryError) as exc:
        return bad_input("step-lengths", exc)

    def progress(summary):
        landed = sum(1 for s in summary["steps"] if s["in_range"])
        say(f"  seed {summary['seed']}: {landed}/{args.steps} steps on their footholds"
            f"{'' if summary['completed'] else '; ended: ' + summary['failure']}")

    say(f"step-lengths: {len(args.seeds)} foothold walks of {args.steps} steps "
        f"({args.controller or 'clf-cbf-qp'})")
    summaries = foothold_runs(args.seeds, args.steps, controller_spec(args), args.out,
                              progress, **terrain)
    say(f"wrote {Path(args.out) / 'step_lengths_seeds.png'}")
    return EXIT_OK if all(s["completed"] for s in summaries) else EXIT_FAILED


def add_figure_options(parser) -> None:
    """--no-figures and --no-gif (one or the other) of a command that writes a walk."""
    group = parser.add_mutually_exclusive_group()
    group.add_argument("--no-figures", action="store_true", dest="no_figures",
                       help="write summary.json and trajectory.npz only (no PNGs, no GIF)")
    group.add_argument("--no-gif", action="store_true", dest="no_gif",
                       help="draw the PNGs but not walk.gif (the slowest figure)")


def add_campaign_options(p) -> None:
    """The options of one campaign (campaign's, and each point's of robustness-map): the
    simulator and model error, --seeds, --steps, the terrain, the controller, --jobs."""
    from rabbit_cbf.runs.campaign import CAMPAIGN_SCENARIOS, CAMPAIGN_STEPS

    add_simulator_options(p)
    p.add_argument("--seeds", nargs="+", required=True, action=JoinSeeds,
                   help="seeds: ranges and single seeds, e.g. 0-49, '0 1 2' or 0,3,7 (over "
                        "--spacings every seed walks the same footholds; the seed draws only "
                        "the --noise)")
    p.add_argument("--steps", type=positive_int, default=None,
                   help=f"steps per walk (default {CAMPAIGN_STEPS}, or one per --spacings "
                        f"entry)")
    add_terrain_options(p, skip=("seed",),
                        scenario={"choices": CAMPAIGN_SCENARIOS, "default": "footholds",
                                  "shown": CAMPAIGN_SCENARIOS[0]})
    add_controller_options(p)
    p.add_argument("--jobs", type=positive_int, default=os.cpu_count() or 1,
                   help=f"worker processes (default: the CPU count, {os.cpu_count()}); with "
                        f"--executor dask, those of its local cluster")
    add_executor_options(p)


def add_executor_options(p) -> None:
    """--executor, --scheduler and --scheduler-file (`runs.executors.make_executor`)."""
    from rabbit_cbf.runs.executors import EXECUTORS

    p.add_argument("--executor", choices=EXECUTORS, default="processes",
                   help="where the walks run: processes (default: --jobs worker processes on "
                        "this machine) or dask (Dask distributed: a local cluster of --jobs "
                        "worker processes, or a running cluster's workers with --scheduler "
                        "or --scheduler-file; docs/cluster.md)")
    p.add_argument("--scheduler", metavar="ADDRESS",
                   help="with --executor dask: the address of a running Dask scheduler, e.g. "
                        "tcp://host:8786 (its workers run the walks; --jobs is not used)")
    p.add_argument("--scheduler-file", dest="scheduler_file", type=Path, metavar="PATH",
                   help="with --executor dask: the file a running scheduler wrote (dask "
                        "scheduler --scheduler-file PATH), instead of --scheduler")


def add_commands(sub) -> None:
    """Add walk, rerun, campaign, campaign-table, step-lengths and fig5 to the subparsers
    `sub`."""
    from rabbit_cbf.runs.paper import FIG5_STEPS, FIG6_SEEDS, FIG6_STEPS
    from rabbit_cbf.runs.terrain_spec import DEFAULT_STEPS

    p = sub.add_parser("walk", help="simulate a walk and write its files")
    add_terrain_options(p)
    add_controller_options(p)
    add_simulator_options(p)
    p.add_argument("--steps", type=positive_int, default=None,
                   help=f"number of steps (default {DEFAULT_STEPS}, or one per --spacings "
                        f"entry)")
    p.add_argument("--out", required=True, type=out_path, help="output directory (created)")
    add_figure_options(p)
    p.set_defaults(run=_cmd_walk)
    p = sub.add_parser("rerun", help="rerun a recorded walk from its summary.json (the same "
                                     "trajectory, bit for bit)")
    p.add_argument("summary", type=Path, metavar="SUMMARY_JSON",
                   help="a walk's summary.json (its `spec` gives everything the walk was)")
    p.add_argument("--out", required=True, type=out_path, help="output directory (created)")
    add_figure_options(p)
    p.set_defaults(run=_cmd_rerun)
    p = sub.add_parser("campaign", help="one foothold walk per seed, in worker processes")
    add_campaign_options(p)
    again = p.add_mutually_exclusive_group()
    again.add_argument("--resume", action="store_true",
                       help="keep the finished runs of the campaign.json already in --out "
                            "(same options required; more seeds may be listed) and run only "
                            "the seeds it lacks")
    again.add_argument("--force", action="store_true",
                       help="replace the campaign already in --out (without it, a campaign "
                            "there is refused)")
    p.add_argument("--keep-runs", action="store_true", dest="keep_runs",
                   help="also write each walk's summary.json and trajectory.npz into "
                        "OUT/runs/seed_<S>/")
    p.add_argument("--out", required=True, type=out_path,
                   help="output directory (campaign.json, campaign.png)")
    p.set_defaults(run=_cmd_campaign)
    from rabbit_cbf.cli.campaigns import add_commands as add_campaign_commands

    add_campaign_commands(sub)  # campaign-table, results
    p = sub.add_parser("step-lengths", help="foothold walks for several seeds (paper Fig. 6)")
    p.add_argument("--seeds", type=non_negative_int, nargs="+", default=list(FIG6_SEEDS),
                   help=f"the walks' terrain seeds (default {' '.join(map(str, FIG6_SEEDS))})")
    p.add_argument("--steps", type=positive_int, default=FIG6_STEPS,
                   help=f"steps per walk (default {FIG6_STEPS})")
    add_controller_options(p)
    add_terrain_options(p, skip=("scenario", "seed", "spacings", "with_obstacle",
                                 "ceiling_height", "ceiling_steps", "obstacle_center",
                                 "obstacle_radius"))
    p.add_argument("--out", required=True, type=out_path, help="output directory")
    p.set_defaults(run=_cmd_step_lengths)
    p = sub.add_parser("fig5", help="walks under the ceiling and past the obstacle, with and "
                       "without barriers and crouched gaits (paper Fig. 5)")
    p.add_argument("--steps", type=positive_int, default=FIG5_STEPS,
                   help=f"steps per walk (default {FIG5_STEPS})")
    p.add_argument("--out", required=True, type=out_path, help="output directory")
    p.set_defaults(run=_cmd_fig5)
