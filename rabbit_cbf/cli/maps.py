"""robustness-map: one campaign per point of a grid of two walk options, optionally twice
(`--compare OPTION=VALUE`), drawn side by side (`rabbit_cbf.runs.robustness_map`).

Each point's campaign is the campaign command's, with the map's options and the point's two
axis values: the axes and --compare name walk's options exactly (their flags without the
dashes), and are checked against the campaign parser's own options."""

from __future__ import annotations

import argparse
import contextlib
import copy
import sys
from pathlib import Path

from rabbit_cbf.cli import EXIT_FAILED, EXIT_INTERRUPTED, EXIT_OK
from rabbit_cbf.cli.arguments import bad_input, out_path
from rabbit_cbf.console import progress_bar, say

MAP_OWN = ("x", "y", "compare", "out", "jobs", "seeds", "help", "executor", "scheduler",
           "scheduler_file")
"""Options of the map itself, not of its points' walks (no axis or --compare)."""


def _walk_option(parser, option: str) -> argparse.Action:
    """The parser's action of walk option `option` (a flag without the dashes); ValueError if
    the campaign and walk take no such option, or if it is the map's own."""
    for action in parser._actions:  # (argparse's public API has no lookup by flag)
        if f"--{option}" in action.option_strings and action.dest not in MAP_OWN:
            return action
    raise ValueError(f"--{option} is not an option walk takes; an axis or --compare names one "
                     f"by its flag without the dashes, e.g. mass-scale, friction-scale, "
                     f"torso-payload, delay-ticks, estimator")


def _value(action: argparse.Action, text: str, option: str):
    """`text` as the value of `action` (its type and choices); ValueError otherwise."""
    if action.nargs not in (None, "?") and not isinstance(action, argparse._StoreConstAction):
        raise ValueError(f"--{option} takes {action.nargs} values; a map varies options of "
                         f"one value")
    if isinstance(action, argparse._StoreConstAction):  # a flag: true or false
        if text.lower() not in ("true", "false"):
            raise ValueError(f"--{option} is a flag: give {option}=true or {option}=false")
        return action.const if text.lower() == "true" else action.default
    try:
        value = action.type(text) if action.type else text
    except (argparse.ArgumentTypeError, ValueError, TypeError) as exc:
        raise ValueError(f"--{option} {text}: {exc}") from None
    if action.choices is not None and value not in action.choices:
        raise ValueError(f"--{option} {text}: choose from "
                         f"{', '.join(map(str, action.choices))}")
    return value


def _axis(parser, text: str, given: set):
    from rabbit_cbf.runs.robustness_map import Axis, parse_axis

    option, values = parse_axis(text)
    action = _walk_option(parser, option)
    if action.type not in (float, int):
        raise ValueError(f"--{option} is not a number; an axis varies a numeric walk option, "
                         f"e.g. mass-scale=0.7:1.3:7")
    if action.dest in given:
        raise ValueError(f"--{option} is an axis of the map; do not give it as an option too")
    if action.type is int:
        if any(v != round(v) for v in values):
            raise ValueError(f"--{option} takes whole numbers; the axis {text} gives "
                             f"{list(values)}")
        values = tuple(int(round(v)) for v in values)
    for v in values:
        _value(action, f"{v:g}" if isinstance(v, float) else str(v), option)
    return Axis(option, values), action.dest


def _given(parser, args) -> set:
    """The dests of the walk options given on the command line (not None, the parsers'
    default for a spec option; a flag set)."""
    return {action.dest for action in parser._actions if action.dest not in MAP_OWN
            and action.option_strings and getattr(args, action.dest, None) not in (None, [])
            and getattr(args, action.dest) != action.default}


def _cmd_robustness_map(args) -> int:
    from rabbit_cbf.cli.campaigns import campaign_spec, executor_of
    from rabbit_cbf.errors import GaitLibraryError
    from rabbit_cbf.runs.campaign_options import option_value
    from rabbit_cbf.runs.robustness_map import FIGURE_NAME, MAP_NAME, RobustnessMap, Variant
    from rabbit_cbf.runs.robustness_map import run_map

    parser = args.map_parser
    try:
        given = _given(parser, args)
        x, x_dest = _axis(parser, args.x, given)
        y, y_dest = _axis(parser, args.y, given)
        if x.option == y.option:
            raise ValueError(f"--x and --y both vary --{x.option}; give two options")
        overrides = [{}]
        if args.compare is not None:
            option, sep, text = args.compare.partition("=")
            option = option.strip().lstrip("-")
            if not sep:
                raise ValueError(f"--compare is OPTION=VALUE, e.g. estimator=none; got "
                                 f"{args.compare!r}")
            action = _walk_option(parser, option)
            if action.dest in (x_dest, y_dest):
                raise ValueError(f"--compare {option}: it is an axis of the map")
            overrides.append({action.dest: _value(action, text, option)})

        def campaign_of(i: int, xv, yv):
            point = copy.copy(args)
            for dest, value in ((x_dest, xv), (y_dest, yv), *overrides[i].items()):
                setattr(point, dest, value)
            return campaign_spec(point)

        variants = []
        for i, changed in enumerate(overrides):
            if args.compare is None:
                variants.append(Variant("this map", "points"))
                continue
            option = args.compare.partition("=")[0].strip().lstrip("-")
            value = option_value(campaign_of(i, x.values[0], y.values[0]).record(), option)
            text = f"{value:g}" if isinstance(value, float) else str(value)
            variants.append(Variant(f"{option} {text}", f"{option}={text}"))
        if len({v.folder for v in variants}) < len(variants):
            raise ValueError(f"--compare {args.compare}: the map already runs with it; give "
                             f"another value")
        plan = RobustnessMap(x, y, variants, campaign_of, args.command_line)
        plan.identity()  # every variant's campaign spec built (and refused) now
        n = len(variants) * len(x.values) * len(y.values)
        seeds = len(campaign_of(0, x.values[0], y.values[0]).seeds)
        executor = executor_of(args, args.jobs)  # (options that do not go together: now)
        if args.executor == "processes":
            executor = None  # each point's campaign starts its own pool (`run_map`)
    except (ValueError, GaitLibraryError) as exc:
        return bad_input("robustness-map", exc)

    try:
        with executor or contextlib.nullcontext():  # a scheduler reached before --out
            where = (f"{args.jobs} worker processes" if executor is None
                     else executor.describe())
            say(f"robustness-map: {len(x.values)} x {len(y.values)} points ({x.option} x "
                f"{y.option})"
                + (f", twice ({' / '.join(v.label for v in variants)})" if len(variants) > 1
                   else "")
                + f": {n} campaigns of {seeds} seeds; {where}")
            with progress_bar("point", total=n) as progress:
                record = run_map(plan, args.out, jobs=executor or args.jobs, progress=progress)
    except ValueError as exc:
        return bad_input("robustness-map", exc)
    except KeyboardInterrupt:
        say(f"robustness-map: interrupted; {Path(args.out) / MAP_NAME} keeps the finished "
            f"points; run the same command again to finish it", file=sys.stderr)
        return EXIT_INTERRUPTED
    landed = sum(p["steps_landed"] for p in record["points"])
    planned = sum(p["steps_planned"] for p in record["points"])
    say(f"robustness-map: {landed}/{planned} steps landed over the map; wrote "
        f"{Path(args.out) / MAP_NAME}, {Path(args.out) / FIGURE_NAME}")
    return EXIT_OK if landed == planned else EXIT_FAILED


def add_commands(sub) -> None:
    """Add robustness-map to the subparsers `sub`."""
    from rabbit_cbf.cli.walks import add_campaign_options

    p = sub.add_parser("robustness-map",
                       help="a campaign per point of a grid of two walk options (e.g. mass x "
                            "friction), drawn as a heatmap of the steps landed; resumable")
    p.add_argument("--x", required=True, metavar="OPTION=START:STOP:N",
                   help="the horizontal axis: a numeric walk option and N values from START "
                        "to STOP, e.g. mass-scale=0.7:1.3:7")
    p.add_argument("--y", required=True, metavar="OPTION=START:STOP:N",
                   help="the vertical axis, e.g. friction-scale=0.5:1.5:5")
    p.add_argument("--compare", metavar="OPTION=VALUE",
                   help="run the map a second time with this walk option changed, drawn "
                        "beside the first, e.g. estimator=none")
    add_campaign_options(p)
    p.add_argument("--out", required=True, type=out_path,
                   help="output directory (map.json, map.png, each point's campaign); run "
                        "the same command again to resume it")
    p.set_defaults(run=_cmd_robustness_map, map_parser=p)
