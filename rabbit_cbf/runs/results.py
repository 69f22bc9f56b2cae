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
    Section("3. Model error and MuJoCo", "make robustness-campaigns",
            "The library with barriers over random footholds, the simulated robot differing "
            "from the controller's model, 20 seeds x 30 steps per row.",
            (("robust-nominal", "none"),
             ("robust-mass+10", "masses and inertias +10%"),
             ("robust-mass-10", "masses and inertias -10%"),
             ("robust-friction+30", "joint friction +30%"),
             ("robust-friction-30", "joint friction -30%"),
             ("robust-noise", "noise 1 mrad, 10 mrad/s"),
             ("robust-delay", "one tick of delay"),
             ("mujoco-library", "none, in MuJoCo"))),
)
"""docs/results.md's tables: each row's campaign directory and label (the options that make
it are in its `options` column, read from the campaign's record)."""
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


def _anchor(title: str) -> str:
    """GitHub's anchor of a heading: lower case, punctuation dropped, spaces as dashes."""
    kept = "".join(c for c in title.lower() if c.isalnum() or c in " -")
    return kept.replace(" ", "-")


def results_text(campaigns: Path | str = CAMPAIGNS_DIR) -> tuple[str, str]:
    """(docs/results.md, the README's headline block `readme_block`) from the campaigns
    under `campaigns` (`read_row`: every row must be there, finished)."""
    records = {row: read_row(Path(campaigns), row)
               for section in SECTIONS for row, _ in section.rows}
    headline = headline_table(records)
    titles = ["Headline", *(s.title for s in SECTIONS), "Columns"]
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
