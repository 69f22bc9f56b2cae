"""Explicit terrain (--spacings), the walk specs, the controller's torque limit in the summary,
the contact record, and `rabbit-cbf campaign` (seeds, determinism, records, exit statuses)."""

from __future__ import annotations

import dataclasses
import hashlib
import json

import numpy as np
import pytest

from rabbit_model import parameters as par
from rabbit_cbf.control.barriers import NOMINAL_GAINS
from rabbit_cbf.runs.campaign import CampaignSpec, parse_seeds, run_campaign
from rabbit_cbf.cli import main
from rabbit_cbf.control import ClfQp
from rabbit_cbf.gaits.gait import GAITS_DIR, Gait
from rabbit_cbf.files.outputs import CAMPAIGN_FORMAT
from rabbit_cbf.runs import ControllerSpec, TerrainSpec, Walk, WalkSpec
from rabbit_cbf.runs.summary import contact_forces, ticks_at_limit
from rabbit_cbf.terrain import Footholds

CAMPAIGN = ["campaign", "--seeds", "0-1", "--steps", "3", "--gaits", "nominal",
            "--controller", "clf-cbf-qp"]
"""2 seeds x 3 steps: seed 0 lands all three, seed 1 ends early (measured), so both kinds of
record and exit status 1 are exercised."""


@pytest.fixture(scope="module")
def gait():
    return Gait.load()


def _without_timing(record: dict) -> dict:
    from rabbit_cbf.runs.campaign_record import TIMING_FIELDS

    record = json.loads(json.dumps(record))
    for field in TIMING_FIELDS:
        record.pop(field, None)
    for run in record["runs"]:
        run.pop("wall_time_s")
    return record


@pytest.fixture(scope="module")
def campaign(tmp_path_factory):
    """The same campaign command run twice into the same directory (2 worker processes)."""
    out = tmp_path_factory.mktemp("campaign")
    records, codes = [], []
    for _ in range(2):
        codes.append(main([*CAMPAIGN, "--jobs", "2", "--force", "--out", str(out)]))
        records.append(json.loads((out / "campaign.json").read_text()))
    return records, codes, out


# --- seeds ----------------------------------------------------------------------------------
@pytest.mark.parametrize("text, seeds", [
    ("0-4", (0, 1, 2, 3, 4)), ("0 1 2", (0, 1, 2)), ("0,3,7", (0, 3, 7)),
    ("7", (7,)), ("3-3", (3,)), ("0-2,10, 12", (0, 1, 2, 10, 12)), ("5 0", (5, 0))])
def test_seeds_are_parsed(text, seeds):
    assert parse_seeds(text) == seeds


@pytest.mark.parametrize("text, message", [
    ("", "no seeds"), ("a", "'a' is not a seed"), ("-1", "'-1' is not a seed"),
    ("3-1", "runs backwards; write 1-3"), ("1.5", "'1.5' is not a seed"),
    ("0-2,2", "seed 2 is listed twice")])
def test_bad_seeds_are_refused(text, message):
    with pytest.raises(ValueError, match=message):
        parse_seeds(text)


@pytest.mark.parametrize("seeds, message", [
    (["3-1"], "runs backwards"), (["x"], "'x' is not a seed"), (["0-2", "1"], "seed 1 is "
                                                                           "listed twice")])
def test_cli_refuses_bad_seeds(tmp_path, capsys, seeds, message):
    with pytest.raises(SystemExit) as exc:
        main(["campaign", "--seeds", *seeds, "--out", str(tmp_path)])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert "argument --seeds" in err and message in err
    assert not (tmp_path / "campaign.json").exists()


# --- explicit terrain -----------------------------------------------------------------------
def test_spacings_terrain_is_the_cumulative_sum():
    spacings = [0.30, 0.58, 0.45, 0.26]
    terrain = Footholds.from_spacings(spacings, 0.05)
    centres = np.cumsum(spacings)
    assert np.allclose(terrain.intervals, np.column_stack([centres - 0.025, centres + 0.025]),
                       atol=1e-15)
    assert np.allclose(terrain.centre_spacings(), spacings, atol=1e-12)
    record = terrain.record()
    assert record["seed"] is None and record["spacings"] == spacings
    assert (record["min_step"], record["max_step"]) == (0.26, 0.58)
    # The random terrain is the same construction on drawn spacings.
    drawn = np.random.default_rng(3).uniform(0.25, 0.60, 5)
    assert np.array_equal(Footholds.from_spacings(drawn, 0.04).intervals,
                          Footholds.random(5, 3).intervals)


@pytest.mark.parametrize("spacings, width, message", [
    ([0.3, float("nan")], 0.04, r"spacing 1 \(step 1\) must be a finite number"),
    ([0.3, float("inf")], 0.04, "spacing 1 .* finite"),
    ([0.3, 0.04], 0.04, r"spacing 1 \(step 1\) is 0.04 m, not more than the foothold width"),
    ([-0.3], 0.04, "spacing 0 .* not more than"), ([], 0.04, "non-empty"),
    ([[0.3, 0.4]], 0.04, "non-empty list"), (["a"], 0.04, "list of numbers"),
    ([0.3], 0.0, "width must be a finite number > 0")])
def test_bad_spacings_are_refused(spacings, width, message):
    with pytest.raises(ValueError, match=message):
        Footholds.from_spacings(spacings, width)


@pytest.mark.parametrize("options, message", [
    (dict(spacings=(0.4, 0.5), seed=3), r"do not also give seed \(--seed\)"),
    (dict(spacings=(0.4, 0.5), min_step=0.3, max_step=0.5),
     r"min_step \(--min-step\), max_step \(--max-step\)"),
    (dict(scenario="nominal", spacings=(0.4,)), "describe a foothold walk"),
    (dict(min_step=0.5, max_step=0.3), "larger than the maximum"),
    (dict(seed=-2), "seed must be an integer >= 0"), (dict(scenario="moon"), "unknown scenario")])
def test_terrain_spec_refuses_bad_or_ignored_options(options, message):
    options = {"scenario": "footholds", **options}
    with pytest.raises(ValueError, match=message):
        TerrainSpec(**options)


def test_terrain_spec_fills_defaults_and_counts_steps():
    spec = TerrainSpec("footholds")
    assert (spec.seed, spec.min_step, spec.max_step, spec.width) == (0, 0.25, 0.60, 0.04)
    explicit = TerrainSpec("footholds", spacings=[0.4, 0.5, 0.45])
    assert explicit.seed is None and explicit.spacings == (0.4, 0.5, 0.45)
    assert explicit.default_steps == 3
    assert len(explicit.build(2).footholds) == 3  # a terrain longer than the walk is fine
    with pytest.raises(ValueError, match="4 steps need 4 footholds; the spacings give 3"):
        explicit.build(4)
    with pytest.raises(ValueError, match="--steps 3 or more"):
        TerrainSpec("footholds", with_obstacle=True).build(2)


def test_controller_spec_defaults_and_checks():
    assert ControllerSpec().resolve("footholds") == ControllerSpec("clf-cbf-qp", "library",
                                                                   estimator="momentum-friction-torso")
    assert ControllerSpec().resolve("nominal") == ControllerSpec("io-pd", "nominal",
                                                                 estimator="none")
    assert ControllerSpec().resolve("ceiling").estimator == "none"
    assert ControllerSpec(estimator="none").resolve("footholds").estimator == "none"
    assert ControllerSpec(gaits="nominal").resolve("ceiling").gaits == "nominal"
    for options, message in ((dict(name="pid"), "unknown controller"),
                             (dict(gaits="fancy"), "unknown gaits"),
                             (dict(torque_limit=0.0), "torque_limit must be a finite number > 0"),
                             (dict(torque_limit=float("nan")), "torque_limit")):
        with pytest.raises(ValueError, match=message):
            ControllerSpec(**options)


@pytest.mark.slow
def test_walk_over_spacings(robot, gait, tmp_path):
    """The Python API and the command line walk the same explicit terrain; --steps defaults to
    the number of spacings."""
    spacings = [0.45, 0.46]
    summary = Walk(WalkSpec(TerrainSpec("footholds", spacings=spacings),
                            ControllerSpec("clf-cbf-qp", "nominal")), robot, gait).run().summary
    assert len(summary["steps"]) == 2 and summary["completed"], summary["failure"]
    params = summary["scenario_params"]
    assert summary["seed"] is None and params["seed"] is None
    assert params["spacings"] == spacings
    assert np.allclose(np.mean(params["footholds"], axis=1), np.cumsum(spacings), atol=1e-15)
    out = tmp_path / "cli"
    assert main(["walk", "--scenario", "footholds", "--spacings", "0.45,0.46", "--gaits",
                 "nominal", "--out", str(out)]) == 0
    on_disk = json.loads((out / "summary.json").read_text())
    assert on_disk["gaits"] == "nominal" and on_disk["planner"] == []
    assert [s["step_length"] for s in on_disk["steps"]] == [s["step_length"] for s in
                                                            summary["steps"]]


@pytest.mark.parametrize("extra, message", [
    (["--spacings", "0.45,0.46", "--seed", "3"], "do not also give seed (--seed)"),
    (["--spacings", "0.45,0.46", "--max-step", "0.5"], "do not also give max_step"),
    (["--spacings", "0.45,0.03"], "not more than the foothold width 0.04 m"),
    (["--spacings", "0.45,nan"], "must be a finite number"),
    (["--spacings", "0.45,0.46", "--steps", "3"], "3 steps need 3 footholds"),
    (["--spacings", "0.45", "--scenario", "nominal"], "use them with scenario 'footholds'")])
def test_cli_refuses_bad_spacings(tmp_path, capsys, extra, message):
    argv = ["walk", "--out", str(tmp_path), *extra]
    if "--scenario" not in extra:
        argv += ["--scenario", "footholds"]
    assert main(argv) == 2
    assert message in capsys.readouterr().err
    assert not (tmp_path / "summary.json").exists()


def test_cli_refuses_unreadable_spacings(tmp_path, capsys):
    with pytest.raises(SystemExit) as exc:
        main(["walk", "--scenario", "footholds", "--spacings", "0.4,abc", "--out",
              str(tmp_path)])
    assert exc.value.code == 2
    assert "comma-separated centre spacings" in capsys.readouterr().err


# --- the controller's torque limit and the contact record -----------------------------------
def test_u_max_is_the_controllers_torque_limit(robot, gait, tmp_path, monkeypatch):
    """summary.json's u_max, its saturated-tick count and the torque plot's limit line all
    come from the controller: a ClfQp built with 120 N m reports 120; a 45 N m limit (below
    the gait's 55.5 N m peak) saturates, and the ticks are counted at 45, not 150."""
    walk = Walk(WalkSpec(controller=ControllerSpec("clf-qp"), steps=1), robot, gait)
    walk.controller = ClfQp(robot, gait, torque_limit=120)
    summary = walk.run().summary
    assert summary["u_max"] == 120.0 and summary["controller"] == "clf-qp"
    from rabbit_cbf.figures import walk as plotting

    drawn = []
    original = plotting.plot_joints_and_torques
    monkeypatch.setattr(plotting, "plot_joints_and_torques",
                        lambda result, path, u_max: drawn.append(u_max) or original(
                            result, path, u_max))
    record = Walk(WalkSpec(controller=ControllerSpec("clf-qp", torque_limit=45), steps=2),
                  robot, gait).run(tmp_path)
    result, summary = record.result, record.summary
    assert summary["u_max"] == 45.0 and drawn == [45.0]
    assert np.abs(result.u).max() <= 45.0 + 1e-9
    at_45 = ticks_at_limit(result.u, 45.0)
    assert summary["qp"]["saturated_ticks"] == at_45 > 50
    assert ticks_at_limit(result.u, par.TORQUE_LIMIT) == 0


def test_contact_forces_balance_the_momentum(robot, gait):
    """Over one step of the periodic gait (from its fixed point) the ground's vertical
    impulse, the integral of F_n plus the landing impulse, equals m g T, and the horizontal
    one is zero: the robot's momentum is the same at both ends of the step. Trapezoid rule on
    the 1 ms ticks (measured errors 2e-4 relative and 1e-3 N s). summary.json's contact
    record is the extremes of the same forces."""
    record = Walk(WalkSpec(steps=1), robot, gait).run()
    result, summary = record.result, record.summary
    force = contact_forces(robot, result)
    t = np.r_[result.t, result.impact_t[0]]
    force = np.vstack([force, force[-1]])  # held to the touchdown inside the last tick
    impulse_t, impulse_n = result.steps[0].impulse
    mass = par.TORSO.mass + 2 * par.FEMUR.mass + 2 * par.TIBIA.mass
    assert np.trapezoid(force[:, 1], t) + impulse_n == pytest.approx(
        mass * par.GRAVITY * t[-1], rel=1e-3)
    assert abs(np.trapezoid(force[:, 0], t) + impulse_t) < 0.01
    contact = summary["contact"]
    assert contact["min_normal_force_N"] == force[:-1, 1].min() > 100
    assert contact["max_friction_ratio"] == pytest.approx(
        np.max(np.abs(force[:-1, 0]) / force[:-1, 1]), rel=1e-15)


# --- the campaign ---------------------------------------------------------------------------
@pytest.mark.slow
def test_campaign_is_deterministic(campaign):
    """The same command gives the same campaign.json, timing fields aside."""
    (first, second), codes, _ = campaign
    assert codes == [1, 1]  # seed 1 ends early
    assert _without_timing(first) == _without_timing(second)


def test_campaign_record(campaign):
    (record, _), _, out = campaign
    assert record["command"] == "rabbit-cbf " + " ".join(CAMPAIGN + ["--jobs", "2", "--force",
                                                                    "--out", str(out)])
    assert record["status"] == "done" and record["runs_planned"] == 2
    assert record["spec"] == {"scenario": "footholds", "seeds": [0, 1], "steps": 3,
                              "min_step": 0.25, "max_step": 0.60, "width": 0.04,
                              "spacings": None, "with_obstacle": False, "ceiling_height": None,
                              "ceiling_steps": None, "obstacle_center": None,
                              "obstacle_radius": None, "controller": "clf-cbf-qp",
                              "gaits": "nominal", "library": None, "gait": None,
                              "torque_limit": None,
                              "reanchor": True,
                              "barrier_gains": dataclasses.asdict(NOMINAL_GAINS),
                              "foothold_barriers": True, "qp_backend": "clarabel",
                              "estimator": "momentum-friction-torso", "predict_delay": False,
                              "simulator": "hybrid", "model_error": None,
                              "inputs": {"nominal_gait": hashlib.sha256(
                                  (GAITS_DIR / "nominal.json").read_bytes()).hexdigest(),
                                  "library": None, "crouch_library": None}}
    assert list(record)[0] == "format" and record["format"] == CAMPAIGN_FORMAT
    assert record["files"] == ["campaign.json", "campaign.png"]
    runs = record["runs"]
    assert [r["seed"] for r in runs] == [0, 1]
    ok, failed = runs
    assert ok["completed"] and ok["steps_landed"] == ok["steps_tried"] == 3
    assert ok["failure"] is None and ok["failing_step"] is None
    assert not failed["completed"] and failed["failure_reason"] == failed["failure"].split(":")[0]
    assert failed["steps_tried"] == failed["steps_landed"] + 1
    k = failed["failing_step"]["index"]
    assert k == failed["steps_landed"]
    assert failed["failing_step"]["previous_step_length"] == (
        failed["step_lengths"][k - 1] if k else pytest.approx(0.45, abs=0.01))
    terrain = Footholds.random(3, 1)
    assert failed["target_spacings"] == pytest.approx(terrain.centre_spacings(), abs=1e-12)
    assert failed["failing_step"]["target_spacing"] == failed["target_spacings"][k]
    for run in runs:
        assert run["u_max"] == 150.0 and 0 < run["max_abs_torque"] <= 150.0
        # A run that ends because the stance foot lifts off records that tick (F_n <= 0).
        lifted = run["failure_reason"] == "stance foot lifts off"
        assert (run["min_normal_force_N"] <= 0) == lifted and run["max_friction_ratio"] > 0
        assert isinstance(run["failed_qp_ticks"], int) and run["sim_time_s"] > 0.5
        assert len(run["step_lengths"]) == len(run["targets"])
    totals = record["totals"]
    landed = ok["steps_landed"] + failed["steps_landed"]
    assert totals["steps_landed"] == landed and totals["runs_completed"] == 1
    assert totals["step_success_rate"] == landed / 6
    assert totals["landed_over_tried"] == landed / (3 + failed["steps_tried"])
    assert totals["failures_by_reason"] == {failed["failure_reason"]: 1}
    assert (out / "campaign.png").stat().st_size > 20_000
    assert not (out / "runs").exists() and not (out / "campaign.json.tmp").exists()


def test_campaign_table_prints_the_readme_row(campaign, tmp_path, capsys):
    """`rabbit-cbf campaign-table DIR=LABEL` prints the header and one row per campaign from
    its campaign.json; a missing or unfinished campaign is refused with exit 2."""
    (record, _), _, out = campaign
    assert main(["campaign-table", f"{out}=my row"]) == 0
    header, rule, row = capsys.readouterr().out.strip().splitlines()
    cells = [c.strip() for c in row.strip("|").split(" | ")]
    runs, t = record["runs"], record["totals"]
    planned = len(runs) * record["spec"]["steps"]
    assert cells[0] == "my row" and len(cells) == header.count(" | ") + 1
    assert cells[1] == "steps 3, gaits nominal"  # the options that are not the defaults
    assert cells[2] == f"{t['steps_landed']}/{planned} ({100 * t['steps_landed'] / planned:.1f}%)"
    assert cells[3] == f"{t['runs_completed']}/{len(runs)}"
    assert float(cells[5]) == pytest.approx(max(r["max_abs_torque"] for r in runs), abs=0.05)
    assert int(cells[8]) == sum(r["failed_qp_ticks"] for r in runs)
    assert cells[9] == ", ".join(f"{k} {n}" for k, n in t["failures_by_reason"].items())
    unfinished = tmp_path / "unfinished"
    unfinished.mkdir()
    (unfinished / "campaign.json").write_text(json.dumps({**record, "status": "running"}))
    for bad, message in ((unfinished, "not done"), (tmp_path / "none", "no campaign.json")):
        assert main(["campaign-table", str(bad)]) == 2
        assert message in capsys.readouterr().err


def test_campaign_run_equals_walk(campaign, robot, gait):
    """A campaign's run is `walk --seed S` with the same options."""
    (record, _), _, _ = campaign
    for run in record["runs"]:
        summary = Walk(WalkSpec(TerrainSpec("footholds", seed=run["seed"]),
                                ControllerSpec("clf-cbf-qp", "nominal"), steps=3), robot,
                       gait).run().summary
        lengths = [s["step_length"] for s in summary["steps"]]
        assert np.abs(np.array(lengths) - run["step_lengths"]).max() < 1e-12
        assert run["steps_landed"] == sum(s["in_range"] and s["valid"] for s in
                                          summary["steps"])
        assert run["failure"] == summary["failure"]
        assert run["max_abs_torque"] == summary["max_abs_torque"]


@pytest.mark.slow
def test_campaign_in_one_process_gives_the_same_runs(campaign, tmp_path):
    """--jobs 1 (no worker processes) gives the same runs and totals, and keeps each walk's
    files with --keep-runs; a campaign whose runs all complete exits 0."""
    (record, _), _, _ = campaign
    assert main([*CAMPAIGN, "--jobs", "1", "--keep-runs", "--out", str(tmp_path)]) == 1
    serial = _without_timing(json.loads((tmp_path / "campaign.json").read_text()))
    assert serial["runs"] == _without_timing(record)["runs"]
    assert serial["totals"] == record["totals"]
    kept = json.loads((tmp_path / "runs" / "seed_1" / "summary.json").read_text())
    assert [s["step_length"] for s in kept["steps"]] == serial["runs"][1]["step_lengths"]
    assert main(["campaign", "--seeds", "0", "--steps", "3", "--gaits", "nominal", "--out",
                 str(tmp_path / "one")]) == 0


def test_interrupted_campaign_keeps_its_finished_runs(tmp_path):
    spec = CampaignSpec(WalkSpec(TerrainSpec("footholds"), ControllerSpec("clf-cbf-qp", "nominal"),
                                 steps=1), (0, 1, 2))

    def interrupt(line):
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        run_campaign(spec, tmp_path, jobs=1, progress=interrupt)
    record = json.loads((tmp_path / "campaign.json").read_text())
    assert record["status"] == "interrupted"
    assert [r["seed"] for r in record["runs"]] == [0] and record["totals"]["runs"] == 1
    # --resume runs only seeds 1 and 2 and gives the campaign a fresh one would give.
    lines = []
    resumed = run_campaign(spec, tmp_path, jobs=1, existing="resume",
                           progress=lambda update: lines.append(str(update)))
    assert resumed["runs_resumed"] == 1 and len(lines) == 2
    assert [line.split(":")[0].split()[-1] for line in lines] == ["1", "2"]
    fresh = run_campaign(spec, tmp_path / "fresh", jobs=1, progress=None)
    assert _without_timing(resumed)["runs"] == _without_timing(fresh)["runs"]
    assert resumed["totals"] == fresh["totals"] and resumed["status"] == "done"


def test_resume_refuses_other_options_or_no_campaign(tmp_path, capsys):
    base = ["campaign", "--seeds", "0", "--steps", "1", "--gaits", "nominal", "--jobs", "1"]
    assert main([*base, "--resume", "--out", str(tmp_path / "none")]) == 2
    assert "does not exist; start the campaign without --resume" in capsys.readouterr().err
    main([*base, "--out", str(tmp_path / "c")])
    assert main([*base, "--width", "0.03", "--resume", "--out", str(tmp_path / "c")]) == 2
    assert "was run with other options (width differ)" in capsys.readouterr().err
    assert main([*base, "--resume", "--out", str(tmp_path / "c")]) in (0, 1)
    assert "resuming: 1 of 1 runs already done" in capsys.readouterr().out


@pytest.mark.parametrize("extra, message", [
    (["--min-step", "0.6", "--max-step", "0.3"], "larger than the maximum"),
    (["--width", "0"], "width must be > 0"),
    (["--with-obstacle", "--steps", "2"], "--steps 3 or more")])
def test_cli_campaign_refuses_impossible_terrain(tmp_path, capsys, extra, message):
    assert main(["campaign", "--seeds", "0-1", "--out", str(tmp_path), *extra]) == 2
    assert message in capsys.readouterr().err
    assert not (tmp_path / "campaign.json").exists()


def test_cli_campaign_refuses_bad_numbers(tmp_path):
    for extra in (["--steps", "0"], ["--jobs", "0"], ["--scenario", "nominal"]):
        with pytest.raises(SystemExit) as exc:
            main(["campaign", "--seeds", "0", "--out", str(tmp_path), *extra])
        assert exc.value.code == 2


def test_controller_spec_barrier_options_are_checked():
    from rabbit_cbf.control.barriers import LIBRARY_GAINS, NOMINAL_GAINS

    spec = ControllerSpec("clf-cbf-qp", "library", barrier_gains={"far_gamma_b": 100})
    assert spec.gains().far_gamma_b == 100.0
    assert spec.gains().near_gamma_b == LIBRARY_GAINS.near_gamma_b
    assert ControllerSpec("clf-cbf-qp", "nominal").gains() == NOMINAL_GAINS
    with pytest.raises(ValueError, match="unknown barrier gain"):
        ControllerSpec("clf-cbf-qp", barrier_gains={"far_gama_b": 1.0})
    with pytest.raises(ValueError, match="must be a finite number > 0"):
        ControllerSpec("clf-cbf-qp", barrier_gains={"far_gamma_b": -1.0})
    with pytest.raises(ValueError, match="options of the clf-cbf-qp"):
        ControllerSpec("clf-qp", foothold_barriers=False)


def test_cli_refuses_a_malformed_barrier_gain(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["walk", "--scenario", "footholds", "--barrier-gain", "far_gamma_b",
                  "--out", "/tmp/never-written"])
    assert exc.value.code == 2
    assert "NAME=VALUE" in capsys.readouterr().err


def test_options_that_would_change_nothing_are_refused():
    with pytest.raises(ValueError, match="changes nothing"):
        ControllerSpec("clf-qp", "nominal", reanchor=False).resolve("footholds")
    ControllerSpec("clf-qp", "library", reanchor=False).resolve("footholds")  # the planner's
    with pytest.raises(ValueError, match="is for the footholds scenario"):
        ControllerSpec("clf-cbf-qp", foothold_barriers=False).resolve("ceiling")
    with pytest.raises(ValueError, match="not of io-pd"):
        ControllerSpec(barrier_gains={"far_gamma_b": 50}).resolve("nominal")
    assert main(["walk", "--scenario", "nominal", "--no-reanchor", "--out",
                 "/tmp/never-written"]) == 2


@pytest.mark.slow
def test_a_campaign_under_a_random_ceiling_records_each_seeds_ceiling(tmp_path):
    """Footholds with a ceiling over 3 random steps: each seed draws its own ceiling steps
    (recorded per run, the same as `walk --seed S` with the options), and the totals carry
    the smallest head clearance."""
    spec = CampaignSpec(WalkSpec(TerrainSpec("footholds", ceiling_height=1.39,
                                             ceiling_steps="random:3"),
                                 ControllerSpec("clf-cbf-qp"), steps=9), (0, 3))
    assert spec.record()["ceiling_steps"] == "random:3"
    record = run_campaign(spec, tmp_path, jobs=1)
    for run in record["runs"]:
        expected = spec.walk_of(run["seed"]).terrain.build(9).ceiling.steps
        assert run["ceiling_steps"] == list(expected)
        assert run["ceiling_min_m"] is not None
    assert record["totals"]["ceiling_min_m"] == min(r["ceiling_min_m"] for r in record["runs"])
    assert record["totals"]["runs_violating_a_constraint"] == sum(
        1 for r in record["runs"] if r["constraint_violated"])
    with pytest.raises(ValueError, match="lowest passable"):
        CampaignSpec(WalkSpec(TerrainSpec("footholds", ceiling_height=1.2, ceiling_steps=(3, 4)),
                              steps=9), (0,))
