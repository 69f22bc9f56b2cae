"""The command line of the gait design, `python -m gaitopt.design` (`gaitopt.design.main`):
one option per bound of `design.StepBounds`, each option's default read from `gaitopt.design`
(the bounds' one owner), bad values refused with one line and exit 2 (`design.check_design`),
the gait file written whole or not at all."""

from __future__ import annotations

import argparse
import shlex
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np

from gaitopt import design
from rabbit_cbf.files.outputs import write_json_atomically
from rabbit_model import parameters as par


def _parser() -> argparse.ArgumentParser:
    """The command line; every default is read from `design.StepBounds` and `design`'s
    constants."""
    default = design.StepBounds()
    # (no abbreviated options: the options given are recorded as the file's rebuild command)
    parser = argparse.ArgumentParser(prog="python -m gaitopt.design",
                                     description=design.__doc__, allow_abbrev=False,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--step-length", type=float, default=design.STEP_LENGTH, metavar="L",
                        help=f"m, the step length (default {design.STEP_LENGTH})")
    parser.add_argument("--speed", type=float, default=None, metavar="V",
                        help="m/s, the walking speed: fixes the step's period at L / V "
                             "(default: the optimiser chooses the period within --period)")
    parser.add_argument("--period", type=float, nargs=2, default=list(default.duration),
                        metavar=("MIN", "MAX"), help=f"s, the step duration range (default "
                        f"{default.duration[0]} {default.duration[1]}; ignored with --speed)")
    parser.add_argument("--torque-bound", type=float, default=default.torque, metavar="N_M",
                        help=f"N m, the joint torque bound along the gait (default "
                             f"{default.torque:g}; RABBIT's limit is {par.TORQUE_LIMIT:g}: "
                             f"the margin is the barrier controllers' room)")
    parser.add_argument("--min-normal-force", type=float, default=default.min_normal_force,
                        metavar="N", help=f"N, the stance foot's normal force floor (default "
                        f"{default.min_normal_force:g})")
    parser.add_argument("--friction-ratio", type=float, default=default.friction_ratio,
                        metavar="MU", help=f"the stance foot's and the impact's |t/n| bound "
                        f"(default {default.friction_ratio:g})")
    parser.add_argument("--clearance", type=float, default=default.clearance[0], metavar="M",
                        help=f"m, the swing foot's height at mid-step, a parabola in the "
                             f"step's phase (default {default.clearance[0]:g})")
    parser.add_argument("--grid", type=int, default=design.N_GRID, metavar="N",
                        help=f"RK4 steps in theta per step, the constraints checked at each "
                             f"(default {design.N_GRID}; fewer solve faster, coarser)")
    parser.add_argument("--out", type=Path, default=design.DEFAULT_OUT, metavar="PATH",
                        help="the gait file to write (default: the shipped "
                             "rabbit_cbf/gaits/nominal.json, what make gait writes)")
    parser.add_argument("--quiet", action="store_true", help="no IPOPT iteration log")
    return parser


def _given_arguments(argv: list[str]) -> list[str]:
    """The design options of `argv` (all but --out and --quiet): what rebuilds the file."""
    kept, skip = [], 0
    for arg in argv:
        if skip:
            skip -= 1
            continue
        name = arg.split("=", 1)[0]
        if name == "--quiet":
            continue
        if name == "--out":
            skip = 0 if "=" in arg else 1
            continue
        kept.append(arg)
    return kept


def main(argv: list[str] | None = None) -> int:
    """`python -m gaitopt.design`: 0 written, 1 IPOPT did not converge, 2 a bad option."""
    argv = sys.argv[1:] if argv is None else list(argv)
    args = _parser().parse_args(argv)  # (argparse: exit 2 on an unparsable value)
    bounds = replace(design.StepBounds(), torque=args.torque_bound,
                     min_normal_force=args.min_normal_force,
                     friction_ratio=args.friction_ratio,
                     impact_friction_ratio=args.friction_ratio,
                     clearance=(args.clearance, "phase"), duration=tuple(args.period))
    try:
        design.check_design(args.step_length, args.speed, bounds, args.grid)
    except ValueError as exc:
        print(f"gait: error: {exc}", file=sys.stderr)
        return 2
    given = _given_arguments(argv)
    if args.out.resolve() == Path(design.DEFAULT_OUT).resolve() and given:
        # The shipped nominal.json is make gait's 0.45 m gait (its errors say: run make gait);
        # a gait of other options goes to a file of its own.
        print(f"gait: error: {shlex.join(given)} designs another gait than the shipped "
              f"{design.DEFAULT_OUT}; give --out PATH (then: rabbit-cbf walk --gaits nominal "
              f"--gait PATH)", file=sys.stderr)
        return 2
    print(f"gait: solving the HZD gait NLP for a {args.step_length} m step with IPOPT ...",
          flush=True)
    arguments = given
    record = design.design_gait(args.step_length, verbose=not args.quiet, speed=args.speed,
                                bounds=bounds, n_grid=args.grid, arguments=arguments)
    if record["made_by"]["ipopt_status"] != "Solve_Succeeded":
        print(f"gait: error: IPOPT ended with {record['made_by']['ipopt_status']}: no gait "
              f"met these bounds; relax them (--speed, --period, --torque-bound, "
              f"--min-normal-force, --clearance) or choose another --step-length",
              file=sys.stderr)
        return 1
    args.out.parent.mkdir(parents=True, exist_ok=True)
    write_json_atomically(args.out, record)  # whole or not at all: Gait.load trusts it
    print(f"gait: period {record['period']:.3f} s, speed {record['speed']:.3f} m/s, peak torques "
          f"{np.round(record['peak_torque'], 1).tolist()} N m, "
          f"{record['made_by']['wall_time_s']} s; wrote {args.out}")
    rebuild = shlex.join(["python", "-m", "gaitopt.design", *arguments, "--out", str(args.out)])
    print(f"gait: walk it: rabbit-cbf walk --gaits nominal --gait {shlex.quote(str(args.out))}"
          f" --out DIR; rebuild it: {rebuild}")
    return 0
