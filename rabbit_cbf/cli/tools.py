"""The model, benchmark and check subcommands: model, library-check, convention, bench,
compare-simulators and bench-model (their options and what each runs and reports)."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from rabbit_cbf.cli import EXIT_BAD_ARGS, EXIT_FAILED, EXIT_OK
from rabbit_cbf.cli.arguments import bad_input, out_path, positive_int
from rabbit_cbf.console import say
from rabbit_cbf.files.outputs import RunDirectory, write_json_atomically
from rabbit_cbf.options import non_negative_int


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
        return bad_input("library-check", exc)
    grid = library.step_grid
    if low < grid[0] - 1e-9 or high > grid[-1] + 1e-9:
        return bad_input("library-check", ValueError(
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
    from rabbit_cbf.figures.studies import plot_library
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
    from rabbit_cbf.figures.robot import nominal_orbit
    from rabbit_cbf.figures.studies import plot_simulator_comparison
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
        figure = plot_simulator_comparison(runs, out / "simulators.png",
                                           nominal_orbit(robot, gait))
        write_json_atomically(out / "simulators.json", record)
    say(f"wrote {figure}, {out / 'simulators.json'}")
    return EXIT_OK


def _cmd_convention(args) -> int:
    from rabbit_cbf.figures.robot import plot_angle_convention
    from rabbit_cbf.model.robot import Rabbit

    path = plot_angle_convention(Rabbit(), args.out)
    say(f"wrote {path}")
    return EXIT_OK


def _cmd_model(args) -> int:
    from rabbit_model import state as st
    from rabbit_cbf.figures.robot import SAMPLE_Q, plot_angle_convention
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
        say(f"bench: note: {args.ticks} ticks is a quick check; a benchmark uses "
            f">= {MIN_TICKS}")
    out = Path(args.out)
    with RunDirectory(out, outputs=("bench.json",)):  # checked and locked before the timing
        result = bench_control_tick(n_ticks=args.ticks,
                                    progress=say,
                                    qp_backend=args.qp_backend,
                                    estimator=args.estimator)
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


def add_commands(sub) -> None:
    """Add model, library-check, convention, bench, compare-simulators and bench-model to the
    subparsers `sub`."""
    from rabbit_cbf.control.qp import BACKENDS as QP_BACKENDS
    from rabbit_cbf.control.estimators import ESTIMATORS
    from rabbit_cbf.terrain import DEFAULT_TERRAIN

    p = sub.add_parser("model", help="print the model's key numbers, draw the convention")
    p.add_argument("--out", required=True, type=out_path, help="output directory")
    p.set_defaults(run=_cmd_model)
    p = sub.add_parser("library-check", help="the gait library's figure and an interpolation "
                       "check over random off-grid step pairs")
    p.add_argument("--pairs", type=positive_int, default=200)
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
    p.add_argument("--out", required=True, type=out_path, help="output directory")
    p.set_defaults(run=_cmd_library_check)
    p = sub.add_parser("convention", help="draw the angle-convention figure")
    p.add_argument("--out", required=True, type=out_path, help="PNG file to write")
    p.set_defaults(run=_cmd_convention)
    p = sub.add_parser("bench", help="time the control tick against a naive baseline")
    p.add_argument("--out", required=True, type=out_path, help="output directory (bench.json)")
    p.add_argument("--ticks", type=positive_int, default=10_000,
                   help="at least this many ticks of a real walk (default 10000)")
    p.add_argument("--qp-backend", choices=QP_BACKENDS, default="clarabel", dest="qp_backend",
                   help="the QP solver of the top-level figures (the backends record times "
                        "every backend)")
    p.add_argument("--estimator", choices=ESTIMATORS, default="none",
                   help="the estimator of the fast path and the clf-cbf-qp tick (the naive "
                        "baseline has none)")
    p.set_defaults(run=_cmd_bench)
    p = sub.add_parser("compare-simulators",
                       help="the nominal io-pd and clf-qp walks in the hybrid simulator and in "
                            "MuJoCo: phase portraits, step lengths")
    p.add_argument("--steps", type=positive_int, default=30, help="steps (default 30)")
    p.add_argument("--out", required=True, type=out_path, help="output directory (created)")
    p.set_defaults(run=_cmd_compare_simulators)
    p = sub.add_parser("bench-model", help="time each generated function called from Python")
    p.add_argument("--out", required=True, type=out_path, help="output directory")
    p.add_argument("--calls", type=positive_int, default=10_000,
                   help="calls per function (default 10000)")
    p.set_defaults(run=_cmd_bench_model)
