"""docs/results.md, generated from the shipped campaign files, never by hand (`rabbit-cbf
results`, `make results`; the campaign make targets call it).

Every table row is one campaign's record, docs/results/campaigns/<row>/campaign.json
(`campaign_record.read_campaign`: whole and finished), written by the make target of its
section (`SECTIONS`); each table gives, per row, the command that made it (campaign.json's
`command`) and its date (the last session's `started_utc`). `write_results` writes the page
and, between `HEADLINE_START` and `HEADLINE_END` in the README (only if both are there), the
headline table: the paper's method against the library, on the paper's terrain and beyond.
The row labels live here, once.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from rabbit_model.contract import REPO_ROOT
from rabbit_cbf.files.outputs import publish_file
from rabbit_cbf.runs.campaign_output import CAMPAIGN_NAME, FIGURE_NAME
from rabbit_cbf.runs.campaign_record import (landing_error_cell, read_campaign,
                                             steps_landed_cell, table_header, table_row)

CAMPAIGNS_DIR = REPO_ROOT / "docs" / "results" / "campaigns"
"""Where the shipped campaigns are: <row>/campaign.json."""
RESULTS_FILE = REPO_ROOT / "docs" / "results.md"
README_FILE = REPO_ROOT / "README.md"
HEADLINE_START = "<!-- results:headline:start -->"
HEADLINE_END = "<!-- results:headline:end -->"
"""The README's markers around the headline table `write_results` writes there."""
NO_DATE = "date not recorded"
"""A row's date when its campaign.json's sessions carry no started_utc (older records)."""


@dataclass(frozen=True)
class Section:
    """One table of docs/results.md: its title, the make target that writes its campaigns,
    a sentence on what it shows, and its rows ((directory name, label), ...)."""

    title: str
    target: str
    about: str
    rows: tuple


ROBUST_ROWS = (("nominal", "none"), ("mass-0.8", "masses and inertias -20%"),
               ("mass-0.9", "masses and inertias -10%"), ("mass-1.1", "masses and inertias +10%"),
               ("mass-1.2", "masses and inertias +20%"),
               ("payload-5", "+5 kg on the torso, at its COM"),
               ("payload-3-high", "+3 kg on the torso, 0.2 m above its COM"),
               ("friction-0.5", "joint friction -50%"), ("friction-0.7", "joint friction -30%"),
               ("friction-1.3", "joint friction +30%"), ("friction-1.5", "joint friction +50%"),
               ("delay-1", "1 tick of input delay"), ("delay-2", "2 ticks of input delay"),
               ("noise-2", "noise 2 mrad, 20 mrad/s"),
               ("combined", "mass +10%, friction +30%, 1 tick of delay, noise 1 mrad, "
                            "10 mrad/s"))
"""The model-error rows (`make robustness-campaigns`: robust-<name> with the estimator,
robust-<name>-no-estimator without)."""
BEYOND_ROWS = (("mass-1.5", "masses and inertias +50%"), ("payload-10", "+10 kg on the torso"),
               ("friction-2.0", "joint friction x2"), ("delay-3", "3 ticks of input delay"),
               ("payload-3-high-noise-1", "+3 kg 0.2 m above the torso's COM, noise 1 mrad / "
                                          "10 mrad/s"))
MUJOCO_ROWS = (("mujoco-nominal", "none"), ("mujoco-friction-0.7", "joint friction -30%"),
               ("mujoco-friction-1.3", "joint friction +30%"),
               ("mujoco-mass-1.1", "masses and inertias +10%"),
               ("mujoco-payload-5", "+5 kg on the torso, at its COM"))


def _with_and_without(rows) -> tuple:
    """Each (name, label) as the row with the estimator and the row without it."""
    return tuple(pair for name, label in rows for pair in (
        (f"robust-{name}", label), (f"robust-{name}-no-estimator", f"{label}, no estimator")))


SECTIONS = (
    Section("1. Footholds", "make campaigns",
            "Random footholds, 50 seeds x 30 steps per row, 4 cm wide and spacing [0.25, 0.60] m "
            "(the paper's) unless the options say otherwise.",
            (("nominal", "paper's method: one 0.45 m gait bent by the barriers"),
             ("library-no-barriers", "library, no foothold barriers"),
             ("library", "**library with barriers** (the default)"),
             ("library-no-reanchor", "ablation: no re-anchoring"),
             ("library-periodic", "ablation: periodic gaits only, by the next step"),
             ("library-width-0.02", "library with barriers, 2 cm footholds"),
             ("nominal-0.15-0.75", "paper's method, spacing [0.15, 0.75] m"),
             ("library-0.15-0.75", "library with barriers, spacing [0.15, 0.75] m"),
             ("library-wide", "wide library (grid 0.15-0.75 m), the paper's [0.25, 0.60] m"),
             ("library-wide-0.15-0.75", "**wide library, spacing [0.15, 0.75] m**"))),
    Section("2. Under a ceiling", "make ceiling-campaigns",
            "Random footholds under a 1.39 m ceiling (3.2 cm below the nominal head peak) over "
            "3 consecutive steps drawn per seed, 20 seeds x 30 steps per row.",
            (("ceiling-library", "clf-cbf-qp, library (crouched under the ceiling)"),
             ("ceiling-library-clf-qp", "clf-qp, library (no barriers)"),
             ("ceiling-nominal", "clf-cbf-qp, nominal (the paper's single gait)"))),
    Section("3. Model error, with and without the estimator", "make robustness-campaigns",
            "The library with barriers over random footholds, 20 seeds x 30 steps per row, the "
            "simulated robot differing from the controller's model as the row says; each error "
            "with the footholds default estimator (`momentum-friction-torso`) and without it "
            "(`--estimator none`). A momentum observer estimates the generalized force the "
            "controller's model lacks, from the measured momentum and the torque applied, and "
            "the joints' friction coefficients are identified from its residual by least "
            "squares; the QP plans with both: its CLF, barrier and contact rows predict the "
            "motion and the ground reaction of the robot that is there. It cancels what acts "
            "where the motors act: joint friction that is not the model's (the identified "
            "coefficients follow a joint's reversal at once, where the observer alone lags by "
            "about 40 ms), and the joint-space share of a mass error. What no generalized "
            "force cancels is a torso heavier about the hip than the gaits were designed "
            "for (a payload on it): swinging it through its pitch pushes the legs harder, "
            "they vault over the stance foot 20-45% faster than designed, and the short "
            "steps after long ones run out of torque and slip, with the payload known "
            "exactly to the QP too. So the same residual also gives the torso's inertia "
            "about the hip relative to the rest of the robot, once a step, and the planner "
            "scales the torso's swing by its inverse where it is known (more than 5% and "
            "three standard errors above 1; the swing only shrinks). It stops working where "
            "the measurement's noise hides the torso's share (its fit is then significant on "
            "some steps only: section 4's last pair) and where the error is in the legs "
            "alone, which the gaits do not adapt to.",
            _with_and_without(ROBUST_ROWS)),
    Section("4. Beyond: larger model errors", "make robustness-campaigns",
            "As section 3, errors past the ones the estimator is held to. The last pair is "
            "where the torso estimate stops working: under measurement noise its fit wanders "
            "and is significant on some steps only, so the torso's swing is scaled on and "
            "off, and a payload high on the torso slips on the short steps after long ones "
            "as it did before the estimate.",
            _with_and_without(BEYOND_ROWS)),
    Section("5. MuJoCo under model error", "make mujoco-campaigns",
            "As section 3, in MuJoCo (compliant contact, a real friction cone, impacts as "
            "contact events); a payload is the torso body's mass, COM and inertia.",
            _with_and_without(MUJOCO_ROWS)),
)
"""docs/results.md's tables: each row's campaign directory and label (the options that make
it are in its `options` column, read from the campaign's record)."""
MAPS = (("mass-friction", "6. Robustness map: mass x friction", "make robustness-map"),)
"""docs/results.md's maps: (directory under docs/results/maps/, title, the make target)."""
HEADLINE_ROWS = (("nominal", "the paper's method: one 0.45 m gait bent by the barriers"),
                 ("library", "the gait library with barriers"),
                 ("nominal-0.15-0.75", "the paper's method"),
                 ("library-wide-0.15-0.75", "the wide gait library with barriers"))
"""The headline table: the paper's method against the library, on the paper's terrain and
beyond it (rows of section 1)."""
COLUMNS = (
    "**options**: every option that differs from a campaign's defaults (`rabbit-cbf "
    "campaign --help`); **steps landed**: of runs x steps (a run ends at its first step off "
    "its foothold); **landing error**: median and max \\|landing - foothold centre\\| over "
    "the landed steps; **max \\|u\\|**, **min F_n**, **max \\|t/n\\|**: the largest torque, "
    "the smallest normal ground force and the largest friction ratio over every tick of "
    "every run; **failed QP ticks**: ticks whose QP failed (a fallback torque was applied); "
    "**ended by**: why the runs that ended early ended. Wall times are left out: they "
    "measure the machine's load as much as the campaign (each campaign.json records its "
    "own).")


def _target(row: str) -> str:
    for section in SECTIONS:
        if row in dict(section.rows):
            return section.target
    raise ValueError(f"{row!r} is no row of docs/results.md")


def read_row(campaigns: Path, row: str) -> dict:
    """The finished campaign of row `row` (campaigns/<row>/campaign.json); a missing one is a
    ValueError naming the make target that writes it."""
    path = Path(campaigns) / row / CAMPAIGN_NAME
    if not path.is_file():
        raise ValueError(f"{path}: no such campaign (the {row!r} row of docs/results.md); "
                         f"`{_target(row)}` writes it")
    return read_campaign(path)


def row_date(record: dict) -> str:
    """"2026-12-17 20:56 UTC": when the campaign's last session started; `NO_DATE` if its
    record does not say."""
    sessions = record.get("sessions") or [{}]
    started = sessions[-1].get("started_utc")
    if not isinstance(started, str) or len(started) < 16:
        return NO_DATE
    return f"{started[:10]} {started[11:16]} UTC"


def _terrain(spec: dict) -> str:
    return f"[{spec['min_step']:.2f}, {spec['max_step']:.2f}] m, {100 * spec['width']:g} cm"


def readme_block(records: dict) -> str:
    """What the README shows between its markers: a line saying where the headline table
    comes from, and the table (`headline_table`)."""
    seeds = sorted({len(records[row]["runs"]) for row, _ in HEADLINE_ROWS})
    steps = sorted({records[row]["spec"]["steps"] for row, _ in HEADLINE_ROWS})
    return (f"Random footholds, {' / '.join(map(str, seeds))} seeds x "
            f"{' / '.join(map(str, steps))} steps per row, from [docs/results.md]"
            f"(docs/results.md) (`make results`), where each row's command and date are:\n\n"
            + headline_table(records))


def headline_table(records: dict) -> str:
    """The headline table (`HEADLINE_ROWS`) from {row: campaign record}."""
    lines = ["| method | footholds (spacing, width) | steps landed | runs completed | "
             "landing error median / max (mm) |", "|---|---|---|---|---|"]
    for row, label in HEADLINE_ROWS:
        record = records[row]
        t = record["totals"]
        lines.append(f"| {label} | {_terrain(record['spec'])} | {steps_landed_cell(record)} | "
                     f"{t['runs_completed']}/{t['runs']} | {landing_error_cell(record)} |")
    return "\n".join(lines)


def _section(section: Section, records: dict) -> list[str]:
    lines = [f"## {section.title}", "", f"{section.about} Written by `{section.target}`.", "",
             table_header(wall=False, first="row")]
    lines += [table_row(records[row], label, wall=False) for row, label in section.rows]
    if section.target == "make ceiling-campaigns":
        lines += ["", "| row | smallest head clearance (cm) | runs with the head through the "
                  "ceiling |", "|---|---|---|"]
        for row, label in section.rows:
            t = records[row]["totals"]
            least = "-" if t["ceiling_min_m"] is None else f"{100 * t['ceiling_min_m']:+.2f}"
            lines.append(f"| {label} | {least} | {t['runs_violating_a_constraint']} |")
    lines += ["", "Made by (row: date, command):", ""]
    lines += [f"- `{row}`: {row_date(records[row])}, `{records[row]['command']}`"
              for row, _ in section.rows]
    return lines + [""]


def read_map(maps: Path, name: str, target: str) -> dict:
    """The finished map `maps`/<name>/map.json; a missing or unfinished one is a ValueError
    naming the make target that writes it."""
    import json

    path = Path(maps) / name / "map.json"
    if not path.is_file():
        raise ValueError(f"{path}: no such robustness map; `{target}` writes it")
    record = json.loads(path.read_text())
    if record.get("status") != "done":
        raise ValueError(f"{path}: the map is not finished; run `{target}` again to finish it")
    return record


def _map_section(maps: Path, name: str, title: str, target: str, record: dict) -> list[str]:
    from rabbit_cbf.figures.studies import landed_grid

    x, y = record["x"], record["y"]
    corner = record["corner_campaigns"][0]
    landed = sum(p["steps_landed"] for p in record["points"])
    lines = [f"## {title}", "",
             f"Steps landed at each point of `--{x['option']}` x `--{y['option']}`, "
             f"{len(corner['seeds'])} seeds x {corner['steps']} steps per point "
             f"({landed} steps landed over the map), each variant a map. Written by "
             f"`{target}`; each point's campaign.json is in docs/results/maps/{name}/.", "",
             f"![{name}](results/maps/{name}/map.png)", ""]
    for i, variant in enumerate(record["variants"]):
        grid, _ = landed_grid(record, i)
        lines += [f"**{variant['label']}** (steps landed, %; rows --{y['option']}, columns "
                  f"--{x['option']}):", "",
                  "| | " + " | ".join(f"{v:g}" for v in x["values"]) + " |",
                  "|---" * (len(x["values"]) + 1) + "|"]
        for row in reversed(range(len(y["values"]))):
            cells = " | ".join("-" if grid[row, col] != grid[row, col]
                               else f"{100 * grid[row, col]:.0f}"
                               for col in range(len(x["values"])))
            lines.append(f"| {y['values'][row]:g} | {cells} |")
        lines.append("")
    lines += [f"Made by: {map_date(Path(maps) / name, record)}, `{record['command']}`", ""]
    return lines


def map_date(folder: Path, record: dict) -> str:
    """When a map's first point's campaign started (`row_date` of the earliest), the map's
    date: its points' campaign.json files say."""
    dates = sorted(row_date(read_campaign(Path(folder) / point["campaign"]))
                   for point in record["points"])
    known = [d for d in dates if d != NO_DATE]
    return known[0] if known else NO_DATE


def _anchor(title: str) -> str:
    """GitHub's anchor of a heading: lower case, punctuation dropped, spaces as dashes."""
    kept = "".join(c for c in title.lower() if c.isalnum() or c in " -")
    return kept.replace(" ", "-")


def results_text(campaigns: Path | str = CAMPAIGNS_DIR,
                 maps: Path | str | None = None) -> tuple[str, str]:
    """(docs/results.md, the README's headline block `readme_block`) from the campaigns
    under `campaigns` (`read_row`: every row must be there, finished) and the maps under
    `maps` (default: maps/ beside `campaigns`, docs/results/maps/ for the shipped ones)."""
    records = {row: read_row(Path(campaigns), row)
               for section in SECTIONS for row, _ in section.rows}
    maps = Path(maps) if maps is not None else Path(campaigns).parent / "maps"
    map_records = {name: read_map(maps, name, target) for name, _, target in MAPS}
    headline = headline_table(records)
    titles = ["Headline", *(s.title for s in SECTIONS), *(t for _, t, _ in MAPS), "Columns"]
    lines = ["# Results", "",
             "Generated by `rabbit-cbf results` (`make results`) from the campaign records "
             "docs/results/campaigns/<row>/campaign.json, which the make target named in each "
             "section writes; do not edit by hand. Each row's command and date follow its "
             "table.", "", "## Contents", ""]
    lines += [f"- [{title}](#{_anchor(title)})" for title in titles]
    lines += ["", "## Headline", "",
              "The paper's method (one gait, bent by the barriers) against the gait library, "
              "on the paper's terrain and beyond it (rows of section 1).", "", headline, ""]
    for section in SECTIONS:
        lines += _section(section, records)
    for name, title, target in MAPS:
        lines += _map_section(maps, name, title, target, map_records[name])
    lines += ["## Columns", "", COLUMNS, ""]
    return "\n".join(lines), readme_block(records)


def readme_with_headline(readme: str, headline: str) -> str:
    """`readme` with the text between `HEADLINE_START` and `HEADLINE_END` replaced by
    `headline` (`readme_block`); unchanged if the markers are not both there, in that
    order."""
    start, end = readme.find(HEADLINE_START), readme.find(HEADLINE_END)
    if start < 0 or end < start:
        return readme
    head = readme[:start + len(HEADLINE_START)]
    return f"{head}\n{headline}\n{readme[end:]}"


def _write_text(path: Path, text: str) -> None:
    publish_file(path, lambda tmp: Path(tmp).write_text(text))


def redraw_figures(campaigns: Path | str = CAMPAIGNS_DIR) -> list[Path]:
    """Draw every row's campaign.png again from its campaign.json (`plot_campaign`, titled
    with the options that differ from the defaults), so the shipped figures are those of the
    shipped records drawn by this code (`make results`). Returns the files written."""
    from rabbit_cbf.figures.studies import plot_campaign
    from rabbit_cbf.runs.campaign_options import changed_options

    written = []
    for section in SECTIONS:
        for row, _ in section.rows:
            record = read_row(Path(campaigns), row)
            path = Path(campaigns) / row / FIGURE_NAME
            publish_file(path, lambda tmp, r=record: plot_campaign(
                r, tmp, changed_options(r["spec"])))
            written.append(path)
    return written


def write_results(out: Path | str = RESULTS_FILE, campaigns: Path | str = CAMPAIGNS_DIR,
                  readme: Path | str | None = README_FILE) -> str:
    """Write docs/results.md (`results_text`) to `out` and the headline block into `readme`
    between its markers (`readme_with_headline`; None or a README without the markers: not
    touched). Returns the text written to `out`."""
    text, headline = results_text(campaigns)
    _write_text(Path(out), text)
    if readme is not None and Path(readme).is_file():
        before = Path(readme).read_text()
        after = readme_with_headline(before, headline)
        if after != before:
            _write_text(Path(readme), after)
    return text
