"""One spec, one run, one record (rabbit_cbf.runs): a recorded walk reruns itself bit for bit,
and the spec's torque limit is the limit in both plants."""

from __future__ import annotations

import json

import numpy as np
import pytest

from rabbit_cbf.cli import main
from rabbit_cbf.runs import (ControllerSpec, SimulatorSpec, StartState, TerrainSpec, Walk,
                             WalkSpec)
from rabbit_cbf.sim.loop import SimConfig
from rabbit_cbf.sim.model_error import ModelError

TRAJECTORY_ARRAYS = ("t", "q", "dq", "u", "stance_x", "impact_t", "impact_q", "impact_dq")

RERUN_GRID = {
    "io-pd, nominal": WalkSpec(steps=2),
    "clf-qp, a start state, 2 substeps": WalkSpec(
        controller=ControllerSpec("clf-qp"),
        simulator=SimulatorSpec(config=SimConfig(substeps=2)), steps=2,
        start=StartState((0.2, -0.35, 0.3, 0.25, 0.05), (0.5, 0.0, 0.0, 0.0, 1.2))),
    "clf-cbf-qp footholds, library, a barrier gain, no re-anchoring": WalkSpec(
        TerrainSpec("footholds", seed=4),
        ControllerSpec("clf-cbf-qp", barrier_gains={"far_gamma_b": 90.0}, reanchor=False),
        steps=2),
    "library-periodic, wide library, daqp, no foothold barriers": WalkSpec(
        TerrainSpec("footholds", seed=5, min_step=0.2, max_step=0.7),
        ControllerSpec("clf-cbf-qp", "library-periodic", library="wide", qp_backend="daqp",
                       foothold_barriers=False), steps=2),
    "nominal gait over spacings, torque limit 130": WalkSpec(
        TerrainSpec("footholds", spacings=(0.42, 0.47)),
        ControllerSpec("clf-cbf-qp", "nominal", torque_limit=130.0)),
    "ceiling, random ceiling steps": WalkSpec(
        TerrainSpec("footholds", seed=2, ceiling_height=1.39, ceiling_steps="random:1"),
        steps=5),
    "ceiling": WalkSpec(TerrainSpec("ceiling", ceiling_height=1.38, ceiling_steps=(1,)),
                        steps=2),
    "obstacle": WalkSpec(TerrainSpec("obstacle"), steps=2),
    "model error: mass, friction, noise, delay": WalkSpec(
        TerrainSpec("footholds", seed=1),
        simulator=SimulatorSpec(model_error=ModelError(
            mass_scale=1.05, friction_scale=0.9, noise_q=0.001, noise_dq=0.01, delay_ticks=1,
            noise_seed=7)), steps=2),
    "mujoco, torso COM shift": WalkSpec(
        controller=ControllerSpec("clf-qp"),
        simulator=SimulatorSpec("mujoco", model_error=ModelError(torso_com_shift=0.01)),
        steps=2),
}


def trajectory(path) -> dict:
    with np.load(path) as npz:
        return {name: npz[name] for name in npz.files}


@pytest.mark.slow
@pytest.mark.parametrize("name", list(RERUN_GRID))
def test_a_recorded_walk_reruns_itself_bit_for_bit(name, tmp_path):
    spec = RERUN_GRID[name]
    Walk(spec).run(tmp_path / "first", figures=False)
    recorded = WalkSpec.from_summary(tmp_path / "first" / "summary.json")
    assert recorded == spec
    Walk(recorded).run(tmp_path / "again", figures=False)
    first = trajectory(tmp_path / "first" / "trajectory.npz")
    again = trajectory(tmp_path / "again" / "trajectory.npz")
    assert sorted(first) == sorted(again) and set(TRAJECTORY_ARRAYS) <= set(first)
    for array in first:
        assert np.array_equal(first[array], again[array], equal_nan=True), array


@pytest.mark.slow
def test_the_cli_reruns_a_recorded_walk(tmp_path):
    assert main(["walk", "--scenario", "footholds", "--seed", "3", "--steps", "2",
                 "--barrier-gain", "far_gamma_b=95", "--out", str(tmp_path / "a")]) == 0
    assert main(["rerun", str(tmp_path / "a" / "summary.json"), "--out",
                 str(tmp_path / "b")]) == 0
    a, b = (trajectory(tmp_path / d / "trajectory.npz") for d in "ab")
    for array in TRAJECTORY_ARRAYS:
        assert np.array_equal(a[array], b[array]), array
    summary = json.loads((tmp_path / "b" / "summary.json").read_text())
    assert summary["spec"]["controller"]["barrier_gains"] == {"far_gamma_b": 95.0}


def test_rerun_refuses_a_summary_without_a_spec(tmp_path, capsys):
    (tmp_path / "summary.json").write_text(json.dumps({"scenario": "nominal"}))
    assert main(["rerun", str(tmp_path / "summary.json"), "--out", str(tmp_path / "b")]) == 2
    assert "records no walk spec" in capsys.readouterr().err
    assert not (tmp_path / "b").exists()
    (tmp_path / "bad.json").write_text("{")
    assert main(["rerun", str(tmp_path / "bad.json"), "--out", str(tmp_path / "b")]) == 2
    assert "cannot read a walk's summary.json" in capsys.readouterr().err


def test_a_spec_record_reads_back_equal():
    for spec in RERUN_GRID.values():
        assert WalkSpec.from_record(json.loads(json.dumps(spec.record()))) == spec
    with pytest.raises(ValueError, match="not a recorded walk spec"):
        WalkSpec.from_record({"terrain": {}})


@pytest.mark.slow
@pytest.mark.parametrize("simulator", ["hybrid", "mujoco"])
def test_the_specs_torque_limit_is_the_limit_in_both_plants(simulator, tmp_path):
    """120 N m in the controller spec: the controller clips and the QP holds there, MuJoCo's
    motors clip there (their ctrlrange), and summary.json records it for both plants."""
    walk = Walk(WalkSpec(controller=ControllerSpec("clf-qp", torque_limit=120.0),
                         simulator=SimulatorSpec(simulator), steps=3))
    if simulator == "mujoco":
        assert np.array_equal(walk.simulator.model.actuator_ctrlrange,
                              np.tile([-120.0, 120.0], (4, 1)))
    summary = walk.run(tmp_path, figures=False).summary
    assert summary["u_max"] == summary["actuator_limit_N_m"] == 120.0
    assert summary["spec"]["controller"]["torque_limit"] == 120.0
    assert summary["max_abs_torque"] <= 120.0 + 1e-9
    # At 50 N m (below the walk's peak in both plants: 56 and 114 N m at 150) the limit is
    # active, and held.
    tight = Walk(WalkSpec(controller=ControllerSpec("clf-qp", torque_limit=50.0),
                          simulator=SimulatorSpec(simulator), steps=3)).run(figures=False)
    assert tight.summary["qp"]["saturated_ticks"] > 0
    assert np.abs(tight.result.u).max() <= 50.0 + 1e-9


def test_torque_limit_is_a_walk_and_campaign_option(tmp_path):
    assert main(["walk", "--controller", "clf-qp", "--steps", "1", "--torque-limit", "120",
                 "--out", str(tmp_path / "w")]) in (0, 1)
    summary = json.loads((tmp_path / "w" / "summary.json").read_text())
    assert summary["u_max"] == 120.0
    assert main(["walk", "--steps", "1", "--torque-limit", "-5", "--out",
                 str(tmp_path / "x")]) == 2
    assert main(["campaign", "--seeds", "0", "--steps", "1", "--jobs", "1",
                 "--torque-limit", "140", "--out", str(tmp_path / "c")]) in (0, 1)
    record = json.loads((tmp_path / "c" / "campaign.json").read_text())
    assert record["spec"]["torque_limit"] == 140.0 and record["runs"][0]["u_max"] == 140.0


@pytest.mark.parametrize("simulator", ["hybrid", "mujoco"])
def test_a_missed_foothold_is_judged_alike_in_both_plants(simulator):
    """One monitor judges both plants: a clf-qp walk of the nominal 0.45 m gait over footholds
    0.45 m and then 0.25 m apart misses the second, and both record it as fields."""
    spec = WalkSpec(TerrainSpec("footholds", spacings=(0.45, 0.25)),
                    ControllerSpec("clf-qp", "nominal"), SimulatorSpec(simulator))
    summary = Walk(spec).run(figures=False).summary
    record = summary["failure_record"]
    assert record["kind"] == "missed-foothold" and record["reason"] == "missed foothold"
    assert record["step"] == 1 and record["t"] > 0
    assert summary["failure"] == (f"missed foothold: {record['detail']} (step 1, "
                                  f"t = {record['t']:.4f} s)")
    assert record["detail"].startswith("step 1 landed ")


def test_a_failure_is_fields_and_the_campaign_counts_its_kind(tmp_path):
    from rabbit_cbf.runs.campaign_record import failure_reason
    from rabbit_cbf.sim.monitors import Failure

    walk = Walk(WalkSpec(steps=3))
    q0, dq0 = walk.planner.start_state()
    summary = Walk(WalkSpec(steps=3, start=StartState(q0, 0.6 * dq0))).run(
        figures=False).summary  # too slow a start: the swing foot drags (a scuff)
    record = summary["failure_record"]
    assert record["kind"] == "scuff" and summary["failure"].startswith("scuff: ")
    assert summary["failure"].endswith(f"(step {record['step']}, t = {record['t']:.4f} s)")
    assert failure_reason(summary) == record["reason"]
    assert failure_reason({"failure_record": None}) is None
    with pytest.raises(ValueError, match="unknown failure kind"):
        Failure("tripped")


def test_every_summary_field_is_defined_once_with_its_fold(tmp_path):
    """summary.json's fields are exactly `SUMMARY_FIELDS` (plus the run directory's `format`
    and `files`), and docs/formats.md documents each of them."""
    from pathlib import Path

    from rabbit_cbf.runs.summary import SUMMARY_FIELDS

    Walk(WalkSpec(TerrainSpec("obstacle"), steps=1)).run(tmp_path, figures=False)
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert set(summary) - {"format", "files"} == set(SUMMARY_FIELDS)
    for name, how in SUMMARY_FIELDS.items():
        if isinstance(how, dict) and summary[name] is not None:
            assert set(summary[name]) == set(how), name
    import re

    formats = (Path(__file__).resolve().parents[1] / "docs" / "formats.md").read_text()
    documented = {name for row in re.findall(r"^\| ([^|]+) \|", formats, re.M)
                  for name in re.findall(r"`(\w+)`", row)}
    missing = [name for name in SUMMARY_FIELDS if name not in documented]
    assert not missing, f"docs/formats.md does not document {missing}"


def test_a_replaced_controller_is_recorded_and_not_rerun(tmp_path):
    """A walk whose controller was set in Python (`Walk.controller`) says so in its spec
    record, and rerunning it is refused: its spec does not describe what ran."""
    from rabbit_cbf.control import IoPd

    walk = Walk(WalkSpec(steps=1))
    walk.controller = IoPd(walk.robot, walk.gait, torque_limit=140.0)
    walk.run(tmp_path / "a", figures=False)
    with pytest.raises(ValueError, match="controller set in Python"):
        WalkSpec.from_summary(tmp_path / "a" / "summary.json")
    Walk(WalkSpec(steps=1)).run(tmp_path / "b", figures=False)
    assert WalkSpec.from_summary(tmp_path / "b" / "summary.json") == WalkSpec(steps=1)


def test_shared_models_are_reloaded_when_their_files_change(tmp_path, monkeypatch):
    """Walks share one robot model and nominal gait per process, but a changed or missing
    generated directory loads again with its checks (a fresh process would)."""
    import shutil

    from rabbit_cbf.model import generated
    from rabbit_cbf.errors import MissingGeneratedCode
    from rabbit_cbf.runs.walk import shared_models

    assert shared_models() is shared_models()
    monkeypatch.setenv(generated.GENERATED_DIR_ENV, str(tmp_path / "nowhere"))
    with pytest.raises(MissingGeneratedCode):
        shared_models()
    copy = tmp_path / "generated"
    shutil.copytree(generated.DEFAULT_GENERATED_DIR, copy)
    monkeypatch.setenv(generated.GENERATED_DIR_ENV, str(copy))
    first = shared_models()
    assert shared_models() is first
    import os

    manifest = copy / generated.MANIFEST_NAME
    manifest.write_text(manifest.read_text())  # rewritten (a later mtime, whatever the clock)
    os.utime(manifest, ns=(manifest.stat().st_atime_ns, manifest.stat().st_mtime_ns + 10**9))
    assert shared_models() is not first  # checked and loaded again
