"""Command line: `rabbit-cbf <command>` (also `python -m rabbit_cbf`).

Commands available now:
  walk         simulate a walk, write summary.json, trajectory.npz and figures
  campaign     one foothold walk per seed in worker processes, write campaign.json and .png
  model        print the compiled model's key numbers and draw the angle convention (the demo)
  step-lengths foothold walks for several seeds and their step lengths (paper Fig. 6)
  library-check the gait library: its grid figure, and random off-grid step pairs walked
               with and without barriers (landing errors)
  convention   draw the angle-convention figure
  bench        time the clf-qp control tick against a naive baseline, write bench.json
  bench-model  per-call time of each generated function called from Python
  compare-simulators  the nominal walks in the hybrid simulator and in MuJoCo (a figure)

Exit status (every command):
  0    done (a walk completed, every campaign run completed, no constraint violated)
  1    a walk ended early, or the head went through a ceiling or an obstacle
  2    bad input: an option, a value, or an output path that cannot be written
       (one line on stderr says which, before anything is simulated)
  3    the generated code is missing or stale (the message gives `make codegen`)
  130  interrupted (Ctrl-C or SIGTERM): the partial run is written whole
"""

from __future__ import annotations

import argparse
import os
import shlex
import signal
import sys
import threading
from pathlib import Path

import numpy as np

from rabbit_cbf.console import say
from rabbit_cbf.options import non_negative_int
from rabbit_cbf.files.outputs import RunDirectory, write_json_atomically

EXIT_OK, EXIT_FAILED, EXIT_BAD_ARGS, EXIT_GENERATED_CODE = 0, 1, 2, 3
EXIT_INTERRUPTED = 130
"""Ctrl-C (128 + SIGINT, the shell's convention); a campaign keeps its finished runs."""


def _out_path(text: str) -> Path:
    """--out: a non-empty path (an empty one would silently mean the working directory)."""
    from rabbit_cbf.files.outputs import check_out_path

    try:
        return check_out_path(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}") from None
    if value <= 0:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {value}")
    return value


class _JoinSeeds(argparse.Action):
    """--seeds A-B C D,E: the tokens joined and parsed once (`campaign.parse_seeds`: each seed
    once, at most `campaign.MAX_SEEDS`, counted before any range is expanded)."""

    def __call__(self, parser, namespace, values, option_string=None):
        from rabbit_cbf.runs.campaign import parse_seeds

        try:
            seeds = parse_seeds(" ".join(values))
        except ValueError as exc:
            parser.error(f"argument --seeds: {exc}")
        setattr(namespace, self.dest, seeds)


def _controller_spec(args):
    """The ControllerSpec of walk's, campaign's and step-lengths' controller options."""
    from rabbit_cbf.options import from_args
    from rabbit_cbf.runs import ControllerSpec

    return ControllerSpec(**from_args(args, ControllerSpec))


def _model_error(args):
    """The `simulator.ModelError` of walk's and campaign's model-error options (its noise
    drawn from the walk's seed)."""
    from rabbit_cbf.options import from_args
    from rabbit_cbf.sim.hybrid import ModelError

    return ModelError(**from_args(args, ModelError), noise_seed=getattr(args, "seed", 0) or 0)


def _bad_input(command: str, exc: ValueError) -> int:
    say(f"rabbit-cbf {command}: error: {exc}", file=sys.stderr)
    return EXIT_BAD_ARGS


def _terrain_spec(args, **fixed):
    """The TerrainSpec of walk's and campaign's terrain options (fixed: fields the command
    sets itself)."""
    from rabbit_cbf.options import from_args
    from rabbit_cbf.runs import TerrainSpec

    values = {**from_args(args, TerrainSpec), **fixed}
    steps = values.get("ceiling_steps")
    if steps is not None:  # --ceiling-steps K ... or one random:N
        randoms = [k for k in steps if isinstance(k, str)]
        if randoms and len(steps) > 1:
            raise ValueError(f"--ceiling-steps takes step indices or one random:N, got "
                             f"{' '.join(map(str, steps))}")
        values["ceiling_steps"] = randoms[0] if randoms else tuple(steps)
    return TerrainSpec(**values)


def _simulator_spec(args):
    """The SimulatorSpec of walk's and campaign's simulator and model-error options."""
    from rabbit_cbf.options import from_args
    from rabbit_cbf.runs import SimulatorSpec

    return SimulatorSpec(**from_args(args, SimulatorSpec), model_error=_model_error(args))


def _cmd_walk(args) -> int:
    from rabbit_cbf.errors import GaitLibraryError
    from rabbit_cbf.runs import Walk, WalkSpec
    from rabbit_cbf.runs.spec import check_steps

    try:
        spec = WalkSpec(_terrain_spec(args), _controller_spec(args), _simulator_spec(args),
                        args.steps)
        # A walk into --out streams its records in the hybrid simulator only; MuJoCo's
        # walks are held in memory: at most MAX_STEPS.
        check_steps(spec.steps, streamed=spec.simulator.name == "hybrid",
                    simulator=spec.simulator.name)
        # Refuses too few spacings, a ceiling beyond the walk, or a ceiling / obstacle lower
        # than any planned gait can pass, before anything runs; the walk is built once.
        walk = Walk(spec)
    except (ValueError, GaitLibraryError) as exc:
        return _bad_input("walk", exc)
    return _run_and_report("walk", walk, args.out)


def _run_and_report(command: str, walk, out: Path) -> int:
    """Run `walk` into `out`, a line per step, and its outcome; the exit status."""
    from rabbit_cbf.runs.summary import describe_violations

    spec = walk.spec
    steps, controller = spec.steps, spec.controller

    def progress(step):
        foothold = ("" if step.l_min is None else
                    f", foothold [{step.l_min:.3f}, {step.l_max:.3f}] m "
                    f"{'hit' if step.in_range else 'MISSED'}")
        impulse = ("" if step.impulse is None else
                   f", impulse (t, n) = ({step.impulse[0]:+.2f}, {step.impulse[1]:+.2f}) N s")
        say(f"  step {step.index + 1:3d}/{steps}: length {step.step_length:.4f} m"
            f"{foothold}, duration {step.duration:.3f} s{impulse}")

    say(f"{command}: {spec.terrain.scenario} scenario, {controller.name} controller, "
        f"{controller.gaits} gaits, {steps} steps, {spec.simulator.name} simulator")
    summary = walk.run(out, progress).summary
    if summary["interrupted"]:
        say(f"{command}: {summary['failure'] or 'interrupted while drawing the figures'}; "
            f"wrote the partial run to {out}",
            file=sys.stderr)
        return EXIT_INTERRUPTED
    status = "completed" if summary["completed"] else f"ended early: {summary['failure']}"
    violated = summary["constraint_violated"]
    if violated:
        status += f"; CONSTRAINT VIOLATED: {describe_violations(violated)}"
    say(f"{command}: {status}; max |u| = {summary['max_abs_torque']:.1f} N m; real-time "
        f"factor {summary['real_time_factor']:.1f}; wrote {out}")
    return EXIT_OK if summary["completed"] and not violated else EXIT_FAILED


def _cmd_rerun(args) -> int:
    from rabbit_cbf.errors import GaitLibraryError
    from rabbit_cbf.runs import Walk, WalkSpec

    try:
        walk = Walk(WalkSpec.from_summary(args.summary))
    except (ValueError, GaitLibraryError) as exc:
        return _bad_input("rerun", exc)
    return _run_and_report("rerun", walk, args.out)


def _cmd_campaign_table(args) -> int:
    from rabbit_cbf.runs.campaign import TABLE_HEADER, read_campaign, table_row

    rows = []
    for item in args.campaigns:
        path, _, label = item.partition("=")
        try:
            rows.append(table_row(read_campaign(path), label or Path(path).name))
        except ValueError as exc:
            return _bad_input("campaign-table", exc)
    say(TABLE_HEADER)
    say("\n".join(rows))
    return 0


def _cmd_campaign(args) -> int:
    from rabbit_cbf.runs.campaign import CampaignSpec, InputChanged, resumed_runs, run_campaign
    from rabbit_cbf.errors import GaitLibraryError
    from rabbit_cbf.runs import WalkSpec

    try:
        walk = WalkSpec(_terrain_spec(args), _controller_spec(args), _simulator_spec(args),
                        args.steps)
        spec = CampaignSpec(walk, args.seeds)
        if args.resume:  # refused now, not after the workers start
            kept = len(resumed_runs(spec, Path(args.out)))
            say(f"campaign: resuming: {kept} of {len(spec.seeds)} runs already done")
    except (ValueError, GaitLibraryError) as exc:
        return _bad_input("campaign", exc)
    jobs = min(args.jobs, len(spec.seeds))
    say(f"campaign: {len(spec.seeds)} foothold walks of {spec.steps} steps, "
        f"{spec.controller.name} controller, {spec.controller.gaits} gaits, spacing "
        f"[{walk.terrain.min_step}, {walk.terrain.max_step}] m, width {walk.terrain.width} m; "
        f"{jobs} "
        f"{'process' if jobs == 1 else 'worker processes'}")
    try:
        record = run_campaign(spec, args.out, jobs=jobs, keep_runs=args.keep_runs,
                              resume=args.resume,
                              command=args.command_line,
                              progress=say)
    except InputChanged as exc:  # campaign.json says "error" and keeps the finished runs
        return _bad_input("campaign", exc)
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
        check_walk(WalkSpec(TerrainSpec("footholds", **terrain), _controller_spec(args),
                            steps=args.steps))
    except (ValueError, GaitLibraryError) as exc:
        return _bad_input("step-lengths", exc)

    def progress(summary):
        landed = sum(1 for s in summary["steps"] if s["in_range"])
        say(f"  seed {summary['seed']}: {landed}/{args.steps} steps on their footholds"
            f"{'' if summary['completed'] else '; ended: ' + summary['failure']}")

    say(f"step-lengths: {len(args.seeds)} foothold walks of {args.steps} steps "
        f"({args.controller or 'clf-cbf-qp'})")
    summaries = foothold_runs(args.seeds, args.steps, _controller_spec(args), args.out,
                              progress, **terrain)
    say(f"wrote {Path(args.out) / 'step_lengths_seeds.png'}")
    return EXIT_OK if all(s["completed"] for s in summaries) else EXIT_FAILED


def _cmd_library_check(args) -> int:
    from rabbit_cbf.gaits.library import GaitLibrary

    if not (np.isfinite(args.width) and 0 < args.width < 0.25):
        say(f"rabbit-cbf library-check: error: --width must be in (0, 0.25) m, got "
            f"{args.width}", file=sys.stderr)
        return EXIT_BAD_ARGS
    low, high = args.min_step, args.max_step
    if not (np.isfinite(low) and np.isfinite(high) and args.width < low < high):
        say(f"rabbit-cbf library-check: error: need --width < --min-step < --max-step, "
            f"got {args.width}, {low}, {high} m", file=sys.stderr)
        return EXIT_BAD_ARGS
    from rabbit_cbf.errors import GaitLibraryError

    try:
        library = GaitLibrary.load(args.library)
    except GaitLibraryError as exc:
        return _bad_input("library-check", exc)
    grid = library.step_grid
    if low < grid[0] - 1e-9 or high > grid[-1] + 1e-9:
        return _bad_input("library-check", ValueError(
            f"[--min-step, --max-step] = [{low}, {high}] m reaches beyond the library's grid "
            f"[{grid[0]:.2f}, {grid[-1]:.2f}] m, where its plans are clamped, not "
            f"interpolated; choose a range inside it (or --library wide)"))
    out = Path(args.out)
    # --out checked and locked before the minutes of walking
    with RunDirectory(out, outputs=("library.png", "library_check.json")):
        return _library_check(args, library, out, low, high)


def _library_check(args, library, out: Path, low: float, high: float) -> int:
    import time

    from rabbit_cbf.bench.library_check import check_pair, random_pairs, summarize_pairs
    from rabbit_cbf.figures.plotting import plot_library
    from rabbit_cbf.model.robot import Rabbit

    made = library.record["made_by"]
    say(f"library-check: {library.describe()['file']}, {made['converged']} (built in "
        f"{made['build_wall_time_s']} s); {args.pairs} random pairs in [{low:.2f}, "
        f"{high:.2f}]^2 m, seed {args.seed}")
    figure = plot_library(library, out / "library.png")
    robot = Rabbit()
    results, start = [], time.perf_counter()
    for k, (a, b) in enumerate(random_pairs(args.pairs, args.seed, low, high), 1):
        r = check_pair(a, b, width=args.width, robot=robot, library=args.library)
        results.append(r)
        err = r["clf_qp"]["landing_error_m"]
        eta = (time.perf_counter() - start) / k * (args.pairs - k)
        say(f"  pair {k}/{args.pairs}: {a:.3f} -> {b:.3f} m: error without barriers "
            f"{'-' if err is None else f'{err * 1000:.1f} mm'}, with barriers "
            f"{'in' if r['clf_cbf_qp']['in_foothold'] else 'NOT in'} the foothold "
            f"(ETA {eta:.0f} s)")
    summary = {"command": args.command_line, "seed": args.seed, "width": args.width,
               "library": library.describe(), "min_step": low, "max_step": high,
               **summarize_pairs(results), "pairs_detail": results}
    write_json_atomically(out / "library_check.json", summary)
    e = summary["clf_qp_landing_error_m"]
    if e:
        say(f"library-check: without barriers median {e['median'] * 1000:.1f} mm, p95 "
            f"{e['p95'] * 1000:.1f} mm, max {e['max'] * 1000:.1f} mm; with barriers "
            f"{summary['clf_cbf_qp_in_foothold']}/{args.pairs} in a {args.width} m foothold")
    say(f"wrote {out / 'library_check.json'}, {figure}")
    ok = summary["clf_cbf_qp_in_foothold"] == args.pairs
    return EXIT_OK if ok else EXIT_FAILED


def _cmd_compare_simulators(args) -> int:
    from rabbit_cbf.figures import plotting
    from rabbit_cbf.runs import ControllerSpec, SimulatorSpec, WalkSpec
    from rabbit_cbf.runs.walk import Walk, shared_models

    out = Path(args.out)
    with RunDirectory(out, outputs=("simulators.png", "simulators.json")):
        robot, gait = shared_models()
        runs, record = {}, {"steps": args.steps, "controllers": {}}
        for controller in ("io-pd", "clf-qp"):
            for simulator in ("hybrid", "mujoco"):
                say(f"compare-simulators: {controller} in {simulator}, {args.steps} steps "
                    f"...")
                walk = Walk(WalkSpec(controller=ControllerSpec(controller),
                                     simulator=SimulatorSpec(simulator), steps=args.steps))
                ran = walk.run()
                runs[(controller, simulator)], summary = ran.result, ran.summary
                record["controllers"].setdefault(controller, {})[simulator] = {
                    "completed": summary["completed"], "failure": summary["failure"],
                    "step_lengths": [s["step_length"] for s in summary["steps"]],
                    "real_time_factor": summary["real_time_factor"]}
            entry = record["controllers"][controller]
            a, b = (np.array(entry[s]["step_lengths"]) for s in ("hybrid", "mujoco"))
            n = min(len(a), len(b))
            entry["max_step_difference_after_step_5_m"] = (
                float(np.abs(a[5:n] - b[5:n]).max()) if n > 5 else None)
            say(f"compare-simulators: {controller}: MuJoCo "
                f"{'completed' if entry['mujoco']['completed'] else 'ended early'}, steps "
                f"within {entry['max_step_difference_after_step_5_m']} m of the hybrid's "
                f"after step 5")
        figure = plotting.plot_simulator_comparison(runs, out / "simulators.png",
                                                    plotting.nominal_orbit(robot, gait))
        write_json_atomically(out / "simulators.json", record)
    say(f"wrote {figure}, {out / 'simulators.json'}")
    return EXIT_OK


def _cmd_convention(args) -> int:
    from rabbit_cbf.figures.plotting import plot_angle_convention
    from rabbit_cbf.model.robot import Rabbit

    path = plot_angle_convention(Rabbit(), args.out)
    say(f"wrote {path}")
    return EXIT_OK


def _cmd_model(args) -> int:
    from rabbit_model import state as st
    from rabbit_cbf.figures.plotting import SAMPLE_Q, plot_angle_convention
    from rabbit_cbf.model.robot import Rabbit

    robot = Rabbit()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    manifest = robot.lib.manifest
    say(f"compiled model: {len(manifest['functions'])} functions from CasADi "
        f"{manifest['casadi_version']}, built {manifest['generated_at']}")
    q = SAMPLE_Q
    say(f"sample q = {np.array2string(q, precision=3)} rad ({', '.join(st.Q_NAMES)})")
    np.set_printoptions(precision=3, suppress=True)
    say("M(q) [kg m^2] =\n", robot.mass_matrix(q))
    say("G(q) [N m] =", robot.gravity(q))
    for name, p in robot.points(q).items():
        say(f"  {name:12s} x = {p[0]:+.3f} m, z = {p[1]:+.3f} m")
    # A typical end-of-step state: swing foot 0.45 m ahead on the ground, whole robot
    # pitching forward about the stance foot at 1.2 rad/s.
    knee, half = 0.25, 0.225
    line = np.arcsin(half / (0.8 * np.cos(knee / 2)))
    q_minus = np.array([line - knee / 2 - 0.05, -line - knee / 2 - 0.05, knee, knee, 0.05])
    dq_minus = np.array([0.0, 0.0, 0.0, 0.0, 1.2])
    post = robot.impact(q_minus, dq_minus)
    ke_minus, ke_plus = robot.energy(q_minus, dq_minus)[0], robot.energy(post.q, post.dq)[0]
    say(f"impact of a 0.45 m step: impulse (t, n) = ({post.impulse[0]:+.2f}, "
        f"{post.impulse[1]:+.2f}) N s, kinetic energy {ke_minus:.2f} J -> {ke_plus:.2f} J")
    path = plot_angle_convention(robot, out / "angle_convention.png")
    say(f"wrote {path}")
    return EXIT_OK


def _cmd_bench_model(args) -> int:
    from rabbit_cbf.bench.functions import time_model_functions

    out = Path(args.out)
    with RunDirectory(out, outputs=("model_calls.json",)):
        say(f"timing each generated function, {args.calls} calls each ...")
        results = time_model_functions(n_calls=args.calls)
        write_json_atomically(out / "model_calls.json", {
            "n_calls": args.calls, "unit": "microseconds per call", "functions": results})
    say(f"{'function':16s} {'instr':>6s} {'C call med':>11s} {'p99':>7s} {'API med':>8s}")
    for name, r in results.items():
        say(f"{name:16s} {r['n_instructions']:6d} {r['hot_us']['median']:9.2f}us "
            f"{r['hot_us']['p99']:6.2f} {r['api_us']['median']:7.2f}us")
    say(f"wrote {out / 'model_calls.json'}")
    return EXIT_OK


def _cmd_bench(args) -> int:
    from rabbit_cbf.bench.tick import MIN_TICKS, bench_control_tick

    if args.ticks < MIN_TICKS:
        say(f"bench: note: {args.ticks} ticks is a quick check; the README's figures use "
            f">= {MIN_TICKS}")
    out = Path(args.out)
    with RunDirectory(out, outputs=("bench.json",)):  # checked and locked before the timing
        result = bench_control_tick(n_ticks=args.ticks,
                                    progress=say,
                                    qp_backend=args.qp_backend)
        write_json_atomically(out / "bench.json", result)
    say(f"{'part':22s} {'median':>8s} {'p99':>8s} {'max':>8s}   (us per tick, "
        f"{result['n_ticks']} ticks)")
    for key in ("eval_us", "update_us", "solve_us", "tick_us", "in_walk_tick_us",
                "baseline_tick_us"):
        r = result[key]
        say(f"{key:22s} {r['median']:8.1f} {r['p99']:8.1f} {r['max']:8.1f}")
    met = result["targets_met"]
    say(f"baseline / tick (median): {result['ratio_baseline_over_tick']:.1f}x; targets: "
        f"median <= {result['targets']['tick_median_us']:.0f} us "
        f"{'met' if met['tick_median_us'] else 'NOT met'}, p99 <= "
        f"{result['targets']['tick_p99_us']:.0f} us {'met' if met['tick_p99_us'] else 'NOT met'}"
        f", >= {result['targets']['ratio_min']:.0f}x {'met' if met['ratio_min'] else 'NOT met'}")
    cbf = result["clf_cbf_qp"]
    say(f"clf-cbf-qp ({cbf['rows']} rows): tick median {cbf['tick_us']['median']:.1f} us, "
        f"p99 {cbf['tick_us']['p99']:.1f} us (in the walk {cbf['in_walk_tick_us']['median']:.1f}"
        f" us)")
    say(f"fast vs baseline torque: max difference "
        f"{result['max_torque_difference_fast_vs_baseline']:.1e} N m")
    for backend, record in result["backends"].items():
        for name, r in record.items():
            say(f"{backend:9s} {name:11s} tick median {r['tick_us']['median']:6.1f} us, p99 "
                f"{r['tick_us']['p99']:6.1f}, max {r['tick_us']['max']:7.1f} ({r['n_ticks']} "
                f"ticks, {r['iterations']['mean']:.1f} iterations a tick, baseline / tick "
                f"{r['ratio_baseline_over_tick']:.1f}x, walk {r['real_time_factor']:.1f}x "
                f"real time)")
    say(f"wrote {out / 'bench.json'}")
    return EXIT_OK


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="rabbit-cbf", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="command", required=True)
    from rabbit_cbf.runs.campaign import CAMPAIGN_SCENARIOS
    from rabbit_cbf.control.qp import BACKENDS as QP_BACKENDS
    from rabbit_cbf.options import add_options
    from rabbit_cbf.runs import ControllerSpec, SimulatorSpec, TerrainSpec
    from rabbit_cbf.runs.terrain_spec import DEFAULT_STEPS
    from rabbit_cbf.sim.hybrid import ModelError
    from rabbit_cbf.terrain import DEFAULT_TERRAIN

    def terrain_options(p, skip=(), **changes):
        add_options(p, TerrainSpec, skip, **changes)

    def simulator_option(p):
        add_options(p, SimulatorSpec)
        add_options(p.add_argument_group("model error (the simulated robot differs from the "
                                         "controller's model)"), ModelError)

    def controller_options(p):
        add_options(p, ControllerSpec)

    p = sub.add_parser("walk", help="simulate a walk and write its files")
    terrain_options(p)
    controller_options(p)
    simulator_option(p)
    p.add_argument("--steps", type=_positive_int, default=None,
                   help=f"number of steps (default {DEFAULT_STEPS}, or one per --spacings "
                        f"entry)")
    p.add_argument("--out", required=True, type=_out_path, help="output directory (created)")
    p.set_defaults(run=_cmd_walk)
    p = sub.add_parser("rerun", help="rerun a recorded walk from its summary.json (the same "
                                     "trajectory, bit for bit)")
    p.add_argument("summary", type=Path, metavar="SUMMARY_JSON",
                   help="a walk's summary.json (its `spec` gives everything the walk was)")
    p.add_argument("--out", required=True, type=_out_path, help="output directory (created)")
    p.set_defaults(run=_cmd_rerun)
    p = sub.add_parser("campaign", help="one foothold walk per seed, in worker processes")
    simulator_option(p)
    p.add_argument("--seeds", nargs="+", required=True, action=_JoinSeeds,
                   help="seeds: ranges and single seeds, e.g. 0-49, '0 1 2' or 0,3,7")
    p.add_argument("--steps", type=_positive_int, default=30,
                   help="steps per walk (default 30)")
    terrain_options(p, skip=("seed", "spacings"),
                    scenario={"choices": CAMPAIGN_SCENARIOS, "default": "footholds"})
    controller_options(p)
    p.add_argument("--jobs", type=_positive_int, default=os.cpu_count() or 1,
                   help=f"worker processes (default: the CPU count, {os.cpu_count()})")
    p.add_argument("--resume", action="store_true",
                   help="keep the finished runs of the campaign.json already in --out (same "
                        "options required) and run only the seeds it lacks")
    p.add_argument("--keep-runs", action="store_true", dest="keep_runs",
                   help="also write each walk's summary.json and trajectory.npz into "
                        "OUT/runs/seed_<S>/")
    p.add_argument("--out", required=True, type=_out_path,
                   help="output directory (campaign.json, campaign.png)")
    p.set_defaults(run=_cmd_campaign)
    p = sub.add_parser("campaign-table",
                       help="print finished campaigns as the README's markdown table")
    p.add_argument("campaigns", nargs="+", metavar="DIR[=LABEL]",
                   help="a campaign's --out directory (or its campaign.json), optionally "
                        "with the row's label after '=' (default: the directory's name)")
    p.set_defaults(run=_cmd_campaign_table)
    p = sub.add_parser("step-lengths", help="foothold walks for several seeds (paper Fig. 6)")
    p.add_argument("--seeds", type=non_negative_int, nargs="+", default=[0, 1, 2])
    p.add_argument("--steps", type=_positive_int, default=30)
    controller_options(p)
    terrain_options(p, skip=("scenario", "seed", "spacings", "with_obstacle",
                             "ceiling_height", "ceiling_steps", "obstacle_center",
                             "obstacle_radius"))
    p.add_argument("--out", required=True, type=_out_path, help="output directory")
    p.set_defaults(run=_cmd_step_lengths)
    p = sub.add_parser("fig5", help="walks under the ceiling and past the obstacle, with and "
                       "without barriers and crouched gaits (paper Fig. 5)")
    p.add_argument("--steps", type=_positive_int, default=10)
    p.add_argument("--out", required=True, type=_out_path, help="output directory")
    p.set_defaults(run=_cmd_fig5)
    p = sub.add_parser("model", help="print the model's key numbers, draw the convention")
    p.add_argument("--out", required=True, type=_out_path, help="output directory")
    p.set_defaults(run=_cmd_model)
    p = sub.add_parser("library-check", help="the gait library's figure and an interpolation "
                       "check over random off-grid step pairs")
    p.add_argument("--pairs", type=_positive_int, default=200)
    p.add_argument("--library", default=None, metavar="NAME|PATH",
                   help="the gait library to check: 'standard' (default), 'wide', or a file")
    p.add_argument("--min-step", type=float, default=DEFAULT_TERRAIN["min_step"],
                   dest="min_step",
                   help="m, the pairs' lower end (0.15 for the wide library's terrain)")
    p.add_argument("--max-step", type=float, default=DEFAULT_TERRAIN["max_step"],
                   dest="max_step",
                   help="m, the pairs' upper end (0.75 for the wide library's terrain)")
    p.add_argument("--seed", type=non_negative_int, default=0)
    p.add_argument("--width", type=float, default=DEFAULT_TERRAIN["width"],
                   help="foothold width, m")
    p.add_argument("--out", required=True, type=_out_path, help="output directory")
    p.set_defaults(run=_cmd_library_check)
    p = sub.add_parser("convention", help="draw the angle-convention figure")
    p.add_argument("--out", required=True, type=_out_path, help="PNG file to write")
    p.set_defaults(run=_cmd_convention)
    p = sub.add_parser("bench", help="time the control tick against a naive baseline")
    p.add_argument("--out", required=True, type=_out_path, help="output directory (bench.json)")
    p.add_argument("--ticks", type=_positive_int, default=10_000,
                   help="at least this many ticks of a real walk (default 10000)")
    p.add_argument("--qp-backend", choices=QP_BACKENDS, default="clarabel", dest="qp_backend",
                   help="the QP solver of the top-level figures (the backends record times "
                        "every backend)")
    p.set_defaults(run=_cmd_bench)
    p = sub.add_parser("compare-simulators",
                       help="the nominal io-pd and clf-qp walks in the hybrid simulator and in "
                            "MuJoCo: phase portraits, step lengths")
    p.add_argument("--steps", type=_positive_int, default=30, help="steps (default 30)")
    p.add_argument("--out", required=True, type=_out_path, help="output directory (created)")
    p.set_defaults(run=_cmd_compare_simulators)
    p = sub.add_parser("bench-model", help="time each generated function called from Python")
    p.add_argument("--out", required=True, type=_out_path, help="output directory")
    p.add_argument("--calls", type=_positive_int, default=10_000,
                   help="calls per function (default 10000)")
    p.set_defaults(run=_cmd_bench_model)
    return parser


def _terminate_as_interrupt(signum, frame):
    raise KeyboardInterrupt


def main(argv: list[str] | None = None) -> int:
    if (threading.current_thread() is threading.main_thread()
            and signal.getsignal(signal.SIGTERM) is signal.SIG_DFL):
        # SIGTERM outside a walk's own handlers ends the command like Ctrl-C (exit 130).
        signal.signal(signal.SIGTERM, _terminate_as_interrupt)
    parser = build_parser()
    argv = sys.argv[1:] if argv is None else list(argv)
    args = parser.parse_args(argv)  # exits with status 2 on bad arguments
    args.command_line = shlex.join(["rabbit-cbf", *argv])  # recorded by campaign
    from rabbit_cbf.errors import GaitFileError, GeneratedCodeError

    try:
        return args.run(args)
    except GaitFileError as exc:  # a broken or missing nominal gait: bad input, one line
        say(f"rabbit-cbf {args.command}: error: {exc}", file=sys.stderr)
        return EXIT_BAD_ARGS
    except GeneratedCodeError as exc:
        say(f"rabbit-cbf: error: {exc}", file=sys.stderr)
        return EXIT_GENERATED_CODE
    except KeyboardInterrupt:  # before a walk's own handlers, or a second Ctrl-C
        say(f"rabbit-cbf {args.command}: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    except OSError as exc:  # an output path that cannot be written, a file that went away
        detail = exc.strerror or str(exc)
        if exc.filename:
            detail = f"{exc.filename}: {detail}"
        say(f"rabbit-cbf {args.command}: error: {detail}", file=sys.stderr)
        return EXIT_BAD_ARGS


if __name__ == "__main__":
    sys.exit(main())
