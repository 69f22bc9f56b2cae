"""The campaign commands' own parts: the campaign's spec and what it does with a campaign
already in its --out (`campaign_spec`, `existing_campaign`; the campaign command itself is
in `walks`), campaign-table (with --plot: steps landed against an option that varies across
the campaigns) and results (docs/results.md from the shipped campaign files)."""

from __future__ import annotations

import sys
from pathlib import Path

from rabbit_cbf.cli import EXIT_OK
from rabbit_cbf.cli.arguments import bad_input, out_path
from rabbit_cbf.cli.specs import controller_spec, simulator_spec, terrain_spec
from rabbit_cbf.console import say


def campaign_spec(args):
    """The `CampaignSpec` of campaign's options: --steps, else one step per --spacings entry,
    else `campaign.CAMPAIGN_STEPS`."""
    from rabbit_cbf.runs import WalkSpec
    from rabbit_cbf.runs.campaign import CAMPAIGN_STEPS, CampaignSpec

    terrain = terrain_spec(args)
    steps = args.steps if args.steps is not None else (
        None if terrain.spacings is not None else CAMPAIGN_STEPS)
    spec = CampaignSpec(WalkSpec(terrain, controller_spec(args), simulator_spec(args), steps),
                        args.seeds)
    error = spec.walk.simulator.model_error
    if terrain.spacings is not None and len(spec.seeds) > 1 and not (error.noise_q
                                                                      or error.noise_dq):
        say("campaign: note: over explicit spacings every seed walks the same footholds, and "
            "without --noise the same walk", file=sys.stderr)
    return spec


def executor_of(args, seeds: int):
    """The executor of --executor, --jobs (at most one worker per seed), --scheduler and
    --scheduler-file (`executors.make_executor`; `ExecutorError` for options that do not go
    together). Not opened yet."""
    from rabbit_cbf.runs.executors import make_executor

    return make_executor(args.executor, min(args.jobs, max(seeds, 1)), args.scheduler,
                         args.scheduler_file)


def existing_campaign(args, spec) -> str:
    """`run_campaign`'s `existing` for campaign's --resume / --force, checked now, before
    any worker starts: --resume needs the same campaign in --out (more seeds allowed) and
    says what it keeps; without either, a campaign in --out is refused (`CampaignExists`)."""
    from rabbit_cbf.runs.campaign_output import refuse_existing
    from rabbit_cbf.runs.campaign_record import added_seeds, resumed_record

    out = Path(args.out)
    if args.resume:
        earlier = resumed_record(spec, out)
        seeds = set(spec.seeds)
        kept = sum(1 for run in earlier["runs"] if run["seed"] in seeds)
        added = added_seeds(spec, earlier)
        say(f"campaign: resuming: {kept} of {len(spec.seeds)} runs already done"
            + (f"; {len(added)} seeds added to the {len(earlier['spec']['seeds'])} it planned"
               if added else ""))
        return "resume"
    if args.force:
        return "replace"
    refuse_existing(out)
    return "refuse"


def _cmd_campaign_table(args) -> int:
    from rabbit_cbf.runs.campaign_record import TABLE_HEADER, read_campaign, table_row

    if (args.plot is None) != (args.plot_file is None):
        return bad_input("campaign-table", ValueError(
            "--plot OPTION and --plot-file PATH.png go together: give both"))
    rows, records = [], []
    for item in args.campaigns:
        path, _, label = item.partition("=")
        try:
            record = read_campaign(path)
        except ValueError as exc:
            return bad_input("campaign-table", exc)
        records.append((label or Path(path).name, record))
        rows.append(table_row(record, label or Path(path).name))
    if args.plot is not None:
        try:
            _plot_sweep(records, args.plot, args.plot_file)
        except ValueError as exc:
            return bad_input("campaign-table", exc)
    say(TABLE_HEADER)
    say("\n".join(rows))
    if args.plot is not None:
        say(f"wrote {args.plot_file}")
    return EXIT_OK


def _plot_sweep(records: list, name: str, path: Path) -> None:
    """Steps landed (%) of each (label, record) against option `name` (`option_value`), drawn
    to `path`; ValueError if `name` is no option, or if it does not vary."""
    from rabbit_cbf.figures.studies import plot_option_sweep
    from rabbit_cbf.runs.campaign_options import option_value
    from rabbit_cbf.runs.campaign_record import steps_landed

    if path.suffix != ".png":
        raise ValueError(f"--plot-file {path}: give a .png path")
    name = name.lstrip("-")
    points = []
    for label, record in records:
        points.append((option_value(record["spec"], name), steps_landed(record)[2], label))
    values = {repr(value) for value, _, _ in points}
    if len(values) < 2:
        raise ValueError(f"--plot {name}: the option does not vary across the campaigns given "
                         f"(all {points[0][0]!r}); give campaigns that differ in it")
    plot_option_sweep(points, name, path)


def _cmd_results(args) -> int:
    from rabbit_cbf.runs.results import CAMPAIGNS_DIR, README_FILE, redraw_figures, write_results

    if args.readme is None and Path(args.campaigns).resolve() == CAMPAIGNS_DIR.resolve():
        args.readme = README_FILE  # (the shipped campaigns' headline: the repository's README)
    try:
        write_results(args.out, args.campaigns, args.readme)
        if args.figures:
            redrawn = redraw_figures(args.campaigns)
            say(f"results: drew {len(redrawn)} campaign.png files again from their records")
    except ValueError as exc:
        return bad_input("results", exc)
    say(f"results: wrote {args.out}"
        + ("" if args.readme is None else f" (and the headline table into {args.readme}, if "
                                          f"it has the markers)"))
    return EXIT_OK


def add_commands(sub) -> None:
    """Add campaign-table and results to the subparsers `sub`."""
    from rabbit_cbf.runs.results import CAMPAIGNS_DIR, RESULTS_FILE

    p = sub.add_parser("campaign-table",
                       help="print finished campaigns as a markdown table (and, --plot, steps "
                            "landed against an option they vary)")
    p.add_argument("campaigns", nargs="+", metavar="DIR[=LABEL]",
                   help="a campaign's --out directory (or its campaign.json), optionally "
                        "with the row's label after '=' (default: the directory's name)")
    p.add_argument("--plot", metavar="OPTION",
                   help="draw steps landed (%%) against this campaign option, which must vary "
                        "across the campaigns given: its flag without the dashes, e.g. "
                        "mass-scale, width, min-step, torque-limit, gaits")
    p.add_argument("--plot-file", dest="plot_file", type=out_path, metavar="PATH.png",
                   help="where --plot draws")
    p.set_defaults(run=_cmd_campaign_table)
    p = sub.add_parser("results", help="write docs/results.md (and the README's headline "
                                       "table) from the shipped campaign files")
    p.add_argument("--out", type=out_path, default=RESULTS_FILE,
                   help="the page to write (default the repository's docs/results.md)")
    p.add_argument("--campaigns", type=Path, default=CAMPAIGNS_DIR, metavar="DIR",
                   help="the campaigns, DIR/<row>/campaign.json (default the repository's "
                        "docs/results/campaigns)")
    p.add_argument("--readme", type=Path, default=None,
                   help="the README whose headline table (between <!-- results:headline:start "
                        "--> and <!-- results:headline:end -->) is rewritten (default: the "
                        "repository's README.md for the shipped --campaigns, none for others)")
    p.add_argument("--figures", action="store_true",
                   help="also draw each row's campaign.png again from its campaign.json "
                        "(make results does)")
    p.set_defaults(run=_cmd_results)
