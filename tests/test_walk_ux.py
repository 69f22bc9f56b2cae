"""What a walk says and draws (issue 23, item 3): one step numbering on the console and in
summary.json, a warning for a step clamped to the gait library's grid, and --no-figures /
--no-gif. (How fast the figures are is measured, not asserted: see the issue's note.)"""

from __future__ import annotations

import json
import re

import numpy as np
import pytest

from rabbit_cbf.cli import main
from rabbit_cbf.console import step_label
from rabbit_cbf.gaits.library import GaitLibrary
from rabbit_cbf.gaits.planner import LibraryPlanner, StepContext, clamp_warning, shipped_grids
from rabbit_cbf.runs import Figures
from rabbit_cbf.runs.walk import first_figure

STEP_LINE = re.compile(r"^  step +(\d+) \( *(\d+) of (\d+)\): length (\d+\.\d+) m, "
                       r"foothold \[(\d+\.\d+), (\d+\.\d+)\] m (hit|MISSED)")


def walk_lines(capsys, *options: str) -> tuple[int, list[str]]:
    """(exit status, stdout lines) of `rabbit-cbf walk OPTIONS` run in this process."""
    status = main(["walk", *options])
    return status, capsys.readouterr().out.splitlines()


# --- one step numbering ----------------------------------------------------------------------
def test_step_label_counts_from_0_and_gives_the_count():
    assert step_label(3, 30) == "step 3 (4 of 30)"
    assert step_label(3, 30, aligned=True) == "step  3 ( 4 of 30)"
    assert step_label(0, 1) == "step 0 (1 of 1)"


def test_a_failing_walk_names_the_same_step_on_the_console_and_in_summary(tmp_path, capsys):
    """The nominal gait's 0.45 m steps land the first three 0.45 m footholds and miss the
    fourth (0.30 m). Its console line, the closing line and summary.json all name step 3
    (the console printed "step 4/4: ... MISSED", then "(step 3, ...)" for it)."""
    status, lines = walk_lines(
        capsys, "--scenario", "footholds", "--spacings", "0.45,0.45,0.45,0.30",
        "--controller", "clf-qp", "--gaits", "nominal", "--no-figures", "--out",
        str(tmp_path))
    assert status == 1
    steps = [STEP_LINE.match(line) for line in lines if line.startswith("  step")]
    assert all(steps) and [int(m[1]) for m in steps] == [0, 1, 2, 3]
    assert [int(m[2]) for m in steps] == [1, 2, 3, 4] and {m[3] for m in steps} == {"4"}
    missed = steps[-1]
    assert missed[7] == "MISSED" and [m[7] for m in steps[:-1]] == ["hit"] * 3
    summary = json.loads((tmp_path / "summary.json").read_text())
    k = int(missed[1])
    assert k == 3 == summary["failure_record"]["step"] == summary["steps"][-1]["index"]
    closing = [line for line in lines if line.startswith("walk: ended early")]
    assert len(closing) == 1
    assert closing[0].startswith(f"walk: ended early in step {k} ({k + 1} of 4): missed "
                                 f"foothold")
    assert f"(step {k}, t = " in closing[0] and f"(step {k}, t = " in summary["failure"]
    # Lengths and footholds at one precision (3 decimals, mm), as summary.json's numbers.
    record = summary["steps"][-1]
    assert missed[4] == f"{record['step_length']:.3f}"
    assert (missed[5], missed[6]) == (f"{record['l_min']:.3f}", f"{record['l_max']:.3f}")


# --- a step clamped to the gait library's grid -------------------------------------------------
def test_a_clamped_step_is_warned_naming_the_step_the_length_and_the_grid(tmp_path, capsys):
    """The issue's case: a 0.9 m spacing is beyond every shipped library (the walk ended
    with "stance foot lifts off", and only planner[1].clamped said why)."""
    status, lines = walk_lines(
        capsys, "--scenario", "footholds", "--spacings", "0.3,0.9", "--library", "wide",
        "--steps", "2", "--no-figures", "--out", str(tmp_path))
    summary = json.loads((tmp_path / "summary.json").read_text())
    plan = summary["planner"][1]
    assert plan["step"] == 1 and plan["clamped"] == ["L_next"]
    warnings = [line for line in lines if "warning" in line]
    assert len(warnings) == 1, lines
    assert warnings[0].startswith(
        f"walk: warning: step 1: planned length {plan['L_next']:.3f} m (L_next) is outside "
        f"the wide library's step grid 0.150-0.750 m, planned as 0.750 m; no shipped library "
        f"covers it (standard 0.200-0.650 m, wide 0.150-0.750 m): build one with "
        f"python -m gaitopt.library --grid A:B")
    # The warning comes before the walk's end, where it explains it.
    assert lines.index(warnings[0]) < next(i for i, line in enumerate(lines)
                                           if line.startswith("walk: ended early"))
    assert status == 1


@pytest.fixture(scope="module")
def standard():
    return GaitLibrary.load("standard")


def test_the_warning_names_the_shipped_library_that_covers_the_length(standard):
    assert shipped_grids() == {"standard": (0.20, 0.65), "wide": (0.15, 0.75)}
    beyond = {"step": 4, "L_prev": 0.45, "c_in": 1.0, "L_next": 0.7, "clamped": ["L_next"]}
    assert clamp_warning(beyond, standard, standard) == (
        "warning: step 4: planned length 0.700 m (L_next) is outside the standard library's "
        "step grid 0.200-0.650 m, planned as 0.650 m; --library wide covers it")
    short = {"step": 2, "L_prev": 0.17, "c_in": 1.0, "L_next": 0.45, "clamped": ["L_prev"]}
    assert clamp_warning(short, standard, standard) == (
        "warning: step 2: the previous step's length 0.170 m (L_prev) is outside the standard "
        "library's step grid 0.200-0.650 m, planned as 0.200 m; --library wide covers it")
    fast = {"step": 0, "L_prev": 0.45, "c_in": 9.0, "L_next": 0.45, "clamped": ["c_in"]}
    text = clamp_warning(fast, standard, standard)
    assert text.startswith("warning: step 0: speed factor c_in 9.000 is outside the standard "
                           "library's speed grid ") and text.endswith("at L_prev 0.450 m, "
                                                                      "planned from its edge")


def test_a_crouched_familys_clamp_gives_no_library_advice(tmp_path, capsys):
    """Under a ceiling the crouched family's grid (0.40-0.50 m) is the limit, which no
    --library changes: the warning says so, and names no library (the issue's review found
    "--library standard covers it" said by a standard-library walk)."""
    status, lines = walk_lines(capsys, "--scenario", "footholds", "--spacings",
                               "0.45,0.3,0.45,0.45", "--ceiling-height", "1.36",
                               "--ceiling-steps", "1", "--no-figures", "--out", str(tmp_path))
    warnings = [line for line in lines if "crouched family" in line]
    assert warnings and all("--library does not change them" in line
                            and "covers it" not in line for line in warnings), lines


def test_the_planner_warns_only_for_a_clamped_plan(standard):
    """`LibraryPlanner.on_clamp` (set by `Walk.run(notes=...)`) hears of every clamped plan
    and of no other."""
    heard = []
    planner = LibraryPlanner(standard)
    planner.on_clamp = heard.append
    q, dq = planner.start_state()
    for k, centre in enumerate((0.45, 0.70)):
        target = (centre - 0.02, centre + 0.02)
        planner.plan(StepContext(k, q, dq, 0.0, None if k == 0 else 0.45, target))
    assert [plan["clamped"] for plan in planner.record()] == [[], ["L_next"]]
    assert len(heard) == 1 and heard[0].startswith("warning: step 1: planned length 0.700 m")


# --- which figures ---------------------------------------------------------------------------
def test_figures_of_takes_the_enum_a_bool_or_its_value():
    assert Figures.of(True) is Figures.ALL and Figures.of(False) is Figures.NONE
    assert Figures.of("no-gif") is Figures.NO_GIF and Figures.of(Figures.NONE) is Figures.NONE
    for bad in ("gif", None, 1):
        with pytest.raises(ValueError, match="figures must be one of"):
            Figures.of(bad)


def test_no_figures_writes_no_png_and_no_gif_writes_no_gif(tmp_path, capsys):
    """One foothold step each: --no-figures writes the records only (and says nothing of
    figures); --no-gif every PNG but walk.gif, a line per figure, and which to open first;
    rerun takes the options too."""
    walk = ["--scenario", "footholds", "--steps", "1"]
    status, lines = walk_lines(capsys, *walk, "--no-figures", "--out", str(tmp_path / "none"))
    assert status == 0
    assert sorted(p.name for p in (tmp_path / "none").iterdir()
                  if not p.name.startswith(".")) == ["summary.json", "trajectory.npz"]
    assert not [line for line in lines if "drawing" in line or "open first" in line]

    status, lines = walk_lines(capsys, *walk, "--no-gif", "--out", str(tmp_path / "pngs"))
    assert status == 0
    files = json.loads((tmp_path / "pngs" / "summary.json").read_text())["files"]
    pngs = [name for name in files if name.endswith(".png")]
    assert "walk.gif" not in files and not (tmp_path / "pngs" / "walk.gif").exists()
    assert {"stick_figure.png", "step_lengths.png", "footholds_5_steps.png"} <= set(pngs)
    assert all((tmp_path / "pngs" / name).stat().st_size > 10_000 for name in pngs)
    n = len(pngs)
    drawing = lines.index(f"walk: drawing {n} figures ...")
    drawn = lines[drawing + 1:drawing + 1 + n]
    assert sorted(line.split()[-1] for line in drawn) == sorted(pngs)
    assert [line.split()[0] for line in drawn] == [f"{i}/{n}" for i in range(1, n + 1)]
    assert lines[-1] == (f"walk: open first {tmp_path / 'pngs' / 'step_lengths.png'} (each "
                         f"step's length against its foothold)")

    assert main(["rerun", str(tmp_path / "pngs" / "summary.json"), "--no-figures",
                 "--out", str(tmp_path / "rerun")]) == 0
    assert not [p for p in (tmp_path / "rerun").iterdir() if p.suffix in (".png", ".gif")]
    rerun = np.load(tmp_path / "rerun" / "trajectory.npz")
    assert np.array_equal(rerun["q"], np.load(tmp_path / "pngs" / "trajectory.npz")["q"])


def test_no_figures_and_no_gif_are_one_or_the_other(tmp_path, capsys):
    with pytest.raises(SystemExit) as exc:
        main(["walk", "--no-figures", "--no-gif", "--out", str(tmp_path)])
    assert exc.value.code == 2
    assert "not allowed with argument" in capsys.readouterr().err


def test_the_figure_to_open_first():
    assert first_figure(["summary.json", "stick_figure.png", "step_lengths.png",
                         "walk.gif"]) == ("step_lengths.png",
                                          "each step's length against its foothold")
    assert first_figure(["stick_figure.png", "head_constraint.png"])[0] == "head_constraint.png"
    assert first_figure(["summary.json", "trajectory.npz"]) is None
