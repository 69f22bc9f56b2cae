"""Campaigns for studies: --spacings and --torque-limit on campaign, --resume adding seeds, a
finished campaign kept unless --force, the options that differ from the defaults named in
the table and campaign.png, the landing-error column, and campaign-table --plot."""

from __future__ import annotations

import copy
import json

import numpy as np
import pytest

from rabbit_cbf.cli import main
from rabbit_cbf.runs import ControllerSpec, SimulatorSpec, TerrainSpec, Walk, WalkSpec
from rabbit_cbf.runs.campaign import CampaignSpec, run_campaign
from rabbit_cbf.runs.campaign_options import changed_options, option_value
from rabbit_cbf.runs.campaign_record import (TIMING_FIELDS, landing_error_cell, landing_errors,
                                             table_row)

SMALL = ["campaign", "--seeds", "0-1", "--steps", "2", "--gaits", "nominal", "--controller",
         "clf-cbf-qp", "--jobs", "1"]
"""2 seeds x 2 steps of the nominal gait with barriers: a few seconds."""
LOW_LIMIT = 45.0
"""N m: below the nominal gait's 55.5 N m peak, so the limit shows in max |u|."""


def _record(out) -> dict:
    return json.loads((out / "campaign.json").read_text())


def _one_error_line(capsys) -> str:
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1, lines
    return lines[0]


@pytest.fixture(scope="module")
def small(tmp_path_factory):
    """A finished SMALL campaign: its directory and record."""
    out = tmp_path_factory.mktemp("small")
    assert main([*SMALL, "--out", str(out)]) in (0, 1)
    return out, _record(out)


def _same_campaign(record: dict) -> dict:
    """A campaign record without what says how its sessions ran it (timing, the command,
    the runs resumed)."""
    record = copy.deepcopy(record)
    for name in (*TIMING_FIELDS, "command", "runs_resumed"):
        record.pop(name)
    for run in record["runs"]:
        run.pop("wall_time_s")
    return record


# --- the torque limit ----------------------------------------------------------------------
def test_torque_limit_reaches_the_record_and_the_plant_in_walk_and_campaign(tmp_path):
    """A 45 N m limit: walk's summary records it (u_max, actuator_limit_N_m) and no tick
    applies more (the gait peaks at 55.5 N m: it saturates); the same in each campaign run;
    MuJoCo's motors clip there too."""
    limit = ["--torque-limit", f"{LOW_LIMIT:g}"]
    assert main(["walk", "--controller", "clf-qp", "--steps", "1", *limit, "--out",
                 str(tmp_path / "w")]) in (0, 1)
    summary = json.loads((tmp_path / "w" / "summary.json").read_text())
    assert summary["u_max"] == summary["actuator_limit_N_m"] == LOW_LIMIT
    assert summary["max_abs_torque"] == pytest.approx(LOW_LIMIT, abs=1e-9)
    assert summary["qp"]["saturated_ticks"] > 50
    assert main([*SMALL, "--seeds", "0", *limit, "--out", str(tmp_path / "c")]) in (0, 1)
    record = _record(tmp_path / "c")
    assert record["spec"]["torque_limit"] == LOW_LIMIT
    assert "torque limit 45" in changed_options(record["spec"])
    for run in record["runs"]:
        assert run["u_max"] == LOW_LIMIT
        assert run["max_abs_torque"] == pytest.approx(LOW_LIMIT, abs=1e-9)
    mujoco = Walk(WalkSpec(controller=ControllerSpec("clf-qp", torque_limit=LOW_LIMIT),
                           simulator=SimulatorSpec("mujoco"), steps=1))
    assert np.array_equal(mujoco.simulator.model.actuator_ctrlrange,
                          [[-LOW_LIMIT, LOW_LIMIT]] * 4)


def test_without_a_limit_the_gait_goes_past_45_n_m(small):
    """(What makes the test above able to fail: the default limit lets the torque past 45.)"""
    _, record = small
    assert max(run["max_abs_torque"] for run in record["runs"]) > LOW_LIMIT + 5


# --- --spacings ----------------------------------------------------------------------------
def test_a_campaign_over_explicit_spacings(tmp_path, capsys):
    """--spacings: every seed walks the same footholds (one step per spacing); the seed draws
    only the noise, so seed 0's run is `walk --spacings ... --noise ...` (noise seed 0) and
    seed 1's differs."""
    spacings = "0.30,0.52,0.41"
    noise = ["--noise", "0.001", "0.01"]
    argv = ["campaign", "--seeds", "0-1", "--spacings", spacings, *noise, "--jobs", "1"]
    assert main([*argv, "--out", str(tmp_path / "c")]) == 0
    record = _record(tmp_path / "c")
    assert record["spec"]["spacings"] == [0.30, 0.52, 0.41] and record["spec"]["steps"] == 3
    assert record["spec"]["min_step"] is None and record["spec"]["max_step"] is None
    assert [r["seed"] for r in record["runs"]] == [0, 1]
    for run in record["runs"]:
        assert run["target_spacings"] == pytest.approx([0.30, 0.52, 0.41], abs=1e-12)
    assert "3 explicit spacings" in capsys.readouterr().out
    assert main(["walk", "--scenario", "footholds", "--spacings", spacings, *noise, "--out",
                 str(tmp_path / "w")]) == 0
    walked = json.loads((tmp_path / "w" / "summary.json").read_text())
    seed0, seed1 = record["runs"]
    assert seed0["step_lengths"] == [s["step_length"] for s in walked["steps"]]
    assert seed1["step_lengths"] != seed0["step_lengths"]
    assert "spacings 0.3 0.52 0.41" in changed_options(record["spec"])
    assert not any(label.startswith("steps") for label in changed_options(record["spec"]))
    assert main(["campaign", "--seeds", "0-1", "--spacings", spacings, "--jobs", "1",
                 "--out", str(tmp_path / "same")]) == 0
    assert "without --noise the same walk" in capsys.readouterr().err


# --- --resume adds seeds; --force --------------------------------------------------------------
def test_resume_adds_seeds_and_equals_one_campaign_over_them_all(small, tmp_path):
    """A finished 2-seed campaign resumed with seeds 0-3 runs only seeds 2 and 3, and its
    record is that of one campaign over seeds 0-3 (timing and the session's command aside)."""
    out, record = small
    grown = tmp_path / "grown"
    grown.mkdir()
    (grown / "campaign.json").write_text(json.dumps(record))
    more = [*SMALL[:2], "0-3", *SMALL[3:]]
    assert main([*more, "--resume", "--out", str(grown)]) in (0, 1)
    resumed = _record(grown)
    assert resumed["runs_resumed"] == 2 and [s["runs"] for s in resumed["sessions"]] == [2, 2]
    assert resumed["runs"][:2] == record["runs"]
    assert main([*more, "--out", str(tmp_path / "fresh")]) in (0, 1)
    assert _same_campaign(resumed) == _same_campaign(_record(tmp_path / "fresh"))


def test_resume_refuses_dropped_seeds_and_other_options(small, tmp_path, capsys):
    out, record = small
    copy_ = tmp_path / "c"
    copy_.mkdir()
    text = json.dumps(record)
    (copy_ / "campaign.json").write_text(text)
    fewer = [*SMALL[:2], "1-3", *SMALL[3:]]
    assert main([*fewer, "--resume", "--out", str(copy_)]) == 2
    line = _one_error_line(capsys)
    assert "seeds this campaign lacks (seed 0)" in line and "can only add seeds" in line
    more = [*SMALL[:2], "0-3", *SMALL[3:]]
    assert main([*more, "--steps", "3", "--resume", "--out", str(copy_)]) == 2
    assert "other options (steps differ)" in _one_error_line(capsys)
    assert (copy_ / "campaign.json").read_text() == text


def test_a_campaign_in_out_is_kept_unless_forced(small, tmp_path, capsys):
    """A new campaign into an --out that holds one (finished or interrupted) is refused, exit
    2, one line naming the directory and --resume, --force and another --out; the record is
    untouched. --force replaces it; --resume with --force is refused by the parser."""
    _, record = small
    out = tmp_path / "c"
    out.mkdir()
    for status in ("done", "interrupted"):
        text = json.dumps({**record, "status": status})
        (out / "campaign.json").write_text(text)
        assert main([*SMALL, "--out", str(out)]) == 2
        line = _one_error_line(capsys)
        assert f"{out} already holds a campaign ('{status}'" in line
        assert "--resume" in line and "--force" in line and "another --out" in line
        assert (out / "campaign.json").read_text() == text
    spec = CampaignSpec(WalkSpec(TerrainSpec("footholds"), ControllerSpec("clf-cbf-qp",
                                                                          "nominal"), steps=1),
                        (5,))
    with pytest.raises(ValueError, match="already holds a campaign"):
        run_campaign(spec, out, jobs=1, progress=None, figure=False)
    assert main([*SMALL, "--seeds", "1", "--force", "--out", str(out)]) in (0, 1)
    assert [r["seed"] for r in _record(out)["runs"]] == [1]
    with pytest.raises(SystemExit) as exited:
        main([*SMALL, "--force", "--resume", "--out", str(out)])
    assert exited.value.code == 2


# --- the options named, the landing error ---------------------------------------------------
def test_the_options_that_differ_from_the_defaults_are_named():
    """From the recorded spec: a default campaign names none; each option changed is named
    once (the barrier gains only where they differ from the recorded gaits' own)."""
    default = CampaignSpec(WalkSpec(TerrainSpec("footholds"), steps=30), (0,)).record()
    assert changed_options(default) == []
    older = {k: v for k, v in default.items() if k != "spacings"}  # an older record
    assert changed_options(older) == []
    error = {"mass_scale": 1.1, "friction_scale": 1.0, "noise_q": 0.0, "noise_dq": 0.0,
             "delay_ticks": 0, "torso_com_shift": 0.0}
    assert changed_options({**default, "model_error": error}) == ["mass x1.1"]
    nominal = CampaignSpec(WalkSpec(TerrainSpec("footholds", width=0.02),
                                    ControllerSpec(gaits="nominal", torque_limit=100,
                                                   barrier_gains={"far_gamma_b": 50}),
                                    steps=3), (0,)).record()
    assert changed_options(nominal) == ["width 0.02", "steps 3", "gaits nominal",
                                        "torque limit 100", "barrier gain far_gamma_b=50"]
    wide = CampaignSpec(WalkSpec(TerrainSpec("footholds", min_step=0.15, max_step=0.75),
                                 ControllerSpec(library="wide", reanchor=False), steps=30),
                        (0,)).record()
    assert changed_options(wide) == ["min step 0.15", "max step 0.75", "no reanchor",
                                     "library wide"]
    assert option_value(wide, "min-step") == 0.15 and option_value(default, "min-step") == 0.25
    assert option_value(default, "torque-limit") == 150.0  # the default the help states
    with pytest.raises(ValueError, match="'bogus' is not a campaign option; choose one of"):
        option_value(default, "bogus")


def test_campaign_png_is_titled_with_the_options(small, tmp_path, monkeypatch):
    import rabbit_cbf.figures.studies as studies

    drawn = []
    original = studies.plot_campaign
    monkeypatch.setattr(studies, "plot_campaign", lambda record, path, options: (
        drawn.append(options), original(record, path, options))[1])
    assert main([*SMALL, "--seeds", "0", "--mass-scale", "1.1", "--out",
                 str(tmp_path)]) in (0, 1)
    assert drawn == [["steps 2", "gaits nominal", "mass x1.1"]]
    assert (tmp_path / "campaign.png").stat().st_size > 20_000


def test_the_landing_error_column_from_a_hand_made_record(small):
    """|landing - centre| over the landed steps only: run A lands 2 of 3 steps (errors 10 mm
    and 0; its third, missed, is not counted), run B 1 (5 mm): median 5.0, max 10.0 mm."""
    _, real = small
    record = copy.deepcopy(real)
    a, b = record["runs"]
    a.update(steps_landed=2, step_lengths=[0.41, 0.52, 0.70],
             targets=[[0.38, 0.42], [0.50, 0.54], [0.10, 0.20]])
    b.update(steps_landed=1, step_lengths=[0.305, 0.9], targets=[[0.28, 0.32], [0.3, 0.34]])
    assert landing_errors(record) == pytest.approx([0.01, 0.0, 0.005], abs=1e-12)
    assert landing_error_cell(record) == "5.0 / 10.0"
    cells = [c.strip() for c in table_row(record, "hand-made").strip("|").split(" | ")]
    assert cells[4] == "5.0 / 10.0"
    for run in record["runs"]:
        run["steps_landed"] = 0
    assert landing_error_cell(record) == "-"


# --- campaign-table --plot ------------------------------------------------------------------
def _variant(small, tmp_path, name: str, **error) -> str:
    """A copy of the small campaign whose spec records another model error."""
    _, record = small
    record = copy.deepcopy(record)
    record["spec"]["model_error"] = {"mass_scale": 1.0, "friction_scale": 1.0, "noise_q": 0.0,
                                     "noise_dq": 0.0, "delay_ticks": 0, "torso_com_shift": 0.0,
                                     **error}
    out = tmp_path / name
    out.mkdir()
    (out / "campaign.json").write_text(json.dumps(record))
    return str(out)


def test_campaign_table_plots_steps_landed_against_an_option(small, tmp_path, capsys):
    out, _ = small
    heavier = _variant(small, tmp_path, "heavier", mass_scale=1.1)
    lighter = _variant(small, tmp_path, "lighter", mass_scale=0.9)
    figure = tmp_path / "sweep.png"
    assert main(["campaign-table", f"{out}=nominal", heavier, lighter, "--plot", "mass-scale",
                 "--plot-file", str(figure)]) == 0
    printed = capsys.readouterr().out
    assert "| heavier | steps 2, gaits nominal, mass x1.1 |" in printed
    assert figure.stat().st_size > 10_000
    for plot, message in (("width", "--plot width: the option does not vary across the "
                                    "campaigns given (all 0.04)"),
                          ("bogus", "'bogus' is not a campaign option; choose one of")):
        assert main(["campaign-table", str(out), heavier, "--plot", plot, "--plot-file",
                     str(tmp_path / "no.png")]) == 2
        assert message in _one_error_line(capsys)
    assert not (tmp_path / "no.png").exists()
    assert main(["campaign-table", str(out), heavier, "--plot", "mass-scale"]) == 2
    assert "go together" in _one_error_line(capsys)
