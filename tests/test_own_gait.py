"""Your own gait, checked: a gait file records the model it was designed for and is refused
under another (`gait.check_model_hash`, the check the gait libraries use too); `python -m
gaitopt.design --step-length L [--speed V]` designs one, refusing bad values with exit 2; and
`rabbit-cbf walk --gait PATH` walks it (`ControllerSpec.gait`), recorded so that `rerun`
walks it again.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from rabbit_cbf.cli import EXIT_BAD_ARGS, main
from rabbit_cbf.errors import GaitFileError
from rabbit_cbf.gaits.gait import GAITS_DIR, NOMINAL_FILE, Gait, file_sha256
from rabbit_model.contract import model_hash, same_model
from rabbit_cbf.runs import ControllerSpec, TerrainSpec, WalkSpec

SHIPPED = GAITS_DIR / NOMINAL_FILE


def copy_of_nominal(path: Path, mutate=None) -> Path:
    """The shipped nominal.json copied to `path`, its record changed by `mutate(record)`."""
    if mutate is None:
        shutil.copy(SHIPPED, path)
        return path
    record = json.loads(SHIPPED.read_text())
    mutate(record)
    path.write_text(json.dumps(record, indent=2))
    return path


def other_model(record):
    record["made_by"]["model_hash"] = "0" * 64


def no_model(record):
    del record["made_by"]["model_hash"]


def stderr_line(capsys) -> str:
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1, lines
    return lines[0]


# ------------------------------------------------------------------ the model hash

def test_the_shipped_gait_records_this_model():
    assert same_model(Gait.load().record["made_by"]["model_hash"])


@pytest.mark.parametrize("fault, expected", [(other_model, "was built for another model"),
                                             (no_model, "made_by.model_hash is missing")])
def test_a_shipped_gait_of_another_model_is_refused_naming_make_gait(tmp_path, monkeypatch,
                                                                     capsys, fault, expected):
    """nominal.json (where the shipped one is) built for another model, or recording none
    (an older file): walk exits 2 with one line naming the file and `make gait`; nothing
    is simulated. Gait.load(check_model=False) still reads the file of another model."""
    path = copy_of_nominal(tmp_path / NOMINAL_FILE, fault)
    monkeypatch.setattr("rabbit_cbf.gaits.gait.GAITS_DIR", tmp_path)
    with pytest.raises(GaitFileError, match=expected):
        Gait.load()
    if fault is other_model:
        assert Gait.load(check_model=False).step_length == pytest.approx(0.45)
    out = tmp_path / "out"
    assert main(["walk", "--steps", "1", "--out", str(out)]) == EXIT_BAD_ARGS
    line = stderr_line(capsys)
    assert str(path) in line and expected in line and "run: make gait" in line, line
    assert not (out / "summary.json").exists()


def test_a_users_gait_of_another_model_names_its_own_rebuild_command(tmp_path, capsys):
    """--gait mine.json designed for another model: exit 2 naming mine.json and the design
    command with the options the file records (made_by.arguments)."""
    def designed_elsewhere(record):
        other_model(record)
        record["made_by"]["arguments"] = ["--step-length", "0.45", "--grid", "30"]

    path = copy_of_nominal(tmp_path / "mine.json", designed_elsewhere)
    out = tmp_path / "out"
    assert main(["walk", "--steps", "1", "--gait", str(path), "--out", str(out)]) \
        == EXIT_BAD_ARGS
    line = stderr_line(capsys)
    assert "was built for another model" in line, line
    assert (f"run: python -m gaitopt.design --step-length 0.45 --grid 30 --out {path}"
            in line), line
    assert not (out / "summary.json").exists()


# ------------------------------------------------------------------ the design command

@pytest.mark.parametrize("arguments, expected", [
    (["--step-length", "1.7"], "feet at most 1.60 m apart"),
    (["--step-length", "-0.3"], "give a step length in (0, 1.60) m"),
    (["--speed", "-0.5"], "give a walking speed > 0 m/s"),
    (["--torque-bound", "200"], "(0, 150] N m"),
    (["--min-normal-force", "400"], "[0, 314) N"),
    (["--friction-ratio", "0"], "give a ratio |t/n| > 0"),
    (["--clearance", "0.9"], "[0, 0.80) m"),
    (["--period", "0.9", "0.5"], "0 < MIN <= MAX"),
    (["--grid", "4"], "at least 10 RK4 steps"),
])
def test_the_design_refuses_bad_values_with_exit_2(tmp_path, capsys, arguments, expected):
    """Refused before IPOPT runs, one line naming the option; nothing written."""
    from gaitopt.design import main as design_main

    out = tmp_path / "g.json"
    assert design_main([*arguments, "--quiet", "--out", str(out)]) == 2
    line = stderr_line(capsys)
    assert line.startswith(f"gait: error: {arguments[0]} ") and expected in line, line
    assert not out.exists()


@pytest.fixture(scope="module")
def designed(tmp_path_factory):
    """A 0.35 m gait at 0.6 m/s on the coarsest grid (--grid 10: 20 s on a loaded machine,
    against 34 s for --grid 20 and 130 s for the nominal's 60), designed by the command
    line."""
    from gaitopt.design import main as design_main

    out = tmp_path_factory.mktemp("designed") / "short.json"
    arguments = ["--step-length", "0.35", "--speed", "0.6", "--grid", "10"]
    assert design_main([*arguments, "--quiet", "--out", str(out)]) == 0
    return out, arguments


def test_a_designed_gait_loads_with_its_step_length_speed_and_model(designed):
    path, arguments = designed
    gait = Gait.load(path)
    assert gait.step_length == 0.35
    assert gait.period == pytest.approx(0.35 / 0.6, abs=1e-6)  # --speed fixes the period
    made_by = gait.record["made_by"]
    assert made_by["ipopt_status"] == "Solve_Succeeded"
    assert made_by["model_hash"] == model_hash()
    assert made_by["arguments"] == arguments
    assert made_by["options"]["step_length"] == 0.35 and made_by["options"]["speed"] == 0.6
    assert made_by["options"]["n_grid"] == 10 and made_by["n_grid"] == 10


def test_walk_walks_a_designed_gait(designed, tmp_path):
    """The nominal gaits of a designed 0.35 m gait take 0.35 m steps."""
    path, _ = designed
    out = tmp_path / "walk"
    assert main(["walk", "--steps", "3", "--gait", str(path), "--out", str(out)]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["spec"]["controller"]["gait"] == str(path)
    lengths = [step["step_length"] for step in summary["steps"]]
    assert len(lengths) == 3 and np.allclose(lengths, 0.35, atol=0.01), lengths


# ------------------------------------------------------------------ walk --gait PATH

def test_walk_gait_copy_of_nominal_is_the_default_walk_bit_for_bit(tmp_path, monkeypatch):
    """walk --gait copy.json (a copy of the shipped gait, given relative to the working
    directory) walks the very trajectory of the default walk, records the file's absolute
    path in its spec, and `rerun` of that summary.json walks it again."""
    copy_of_nominal(tmp_path / "copy.json")
    monkeypatch.chdir(tmp_path)
    assert main(["walk", "--steps", "2", "--out", "default"]) == 0
    assert main(["walk", "--steps", "2", "--gait", "copy.json", "--out", "mine"]) == 0
    default, mine = (np.load(tmp_path / d / "trajectory.npz") for d in ("default", "mine"))
    assert sorted(default.files) == sorted(mine.files)
    for name in default.files:
        assert np.array_equal(default[name], mine[name]), name
    summary = json.loads((tmp_path / "mine" / "summary.json").read_text())
    assert summary["spec"]["controller"]["gait"] == str(tmp_path / "copy.json")
    assert json.loads((tmp_path / "default" / "summary.json").read_text())[
        "spec"]["controller"]["gait"] is None
    spec = WalkSpec.from_summary(tmp_path / "mine" / "summary.json")
    assert spec.controller.gait_file() == tmp_path / "copy.json"
    assert ControllerSpec().gait_file() == SHIPPED
    assert ControllerSpec().load_gait().sha256 == Gait.load().sha256
    assert main(["rerun", str(tmp_path / "mine" / "summary.json"), "--out", "again"]) == 0
    again = np.load(tmp_path / "again" / "trajectory.npz")
    for name in mine.files:
        assert np.array_equal(again[name], mine[name]), name


def test_a_walk_reuses_a_passed_gait_only_if_it_is_the_specs(tmp_path):
    """Walk(spec, robot, gait): a spec naming its own gait file walks that file's gait; a
    gait passed in is kept only when it was read from that file's bytes."""
    from rabbit_cbf.runs import Walk

    shipped = Gait.load()
    faster = copy_of_nominal(tmp_path / "other.json",
                             lambda r: r["made_by"].__setitem__("note", "another file"))
    walk = Walk(WalkSpec(controller=ControllerSpec(gait=str(faster)), steps=1), gait=shipped)
    assert walk.gait.sha256 != shipped.sha256 and walk.gait.sha256 == Gait.load(faster).sha256
    same = copy_of_nominal(tmp_path / "same.json")
    walk = Walk(WalkSpec(controller=ControllerSpec(gait=str(same)), steps=1), gait=shipped)
    assert walk.gait is shipped


@pytest.mark.parametrize("fault, expected", [
    ("missing", "does not exist"),
    ("truncated", "is not valid JSON"),
    ("library", "is a gait library, not a gait file"),
])
def test_walk_refuses_a_missing_or_malformed_gait_file(tmp_path, capsys, fault, expected):
    from rabbit_cbf.gaits.library import LIBRARY_FILE

    path = tmp_path / "bad.json"
    if fault == "truncated":
        path.write_text(SHIPPED.read_text()[:300])
    elif fault == "library":
        path = LIBRARY_FILE
    out = tmp_path / "out"
    assert main(["walk", "--steps", "1", "--gait", str(path), "--out", str(out)]) \
        == EXIT_BAD_ARGS
    line = stderr_line(capsys)
    assert str(path) in line and expected in line, line
    assert not (out / "summary.json").exists()


def test_a_gait_file_is_refused_with_library_gaits(tmp_path, capsys):
    """The library gaits plan every step from the library: --gait with them is refused
    (also when the library is the scenario's default), before anything runs."""
    path = copy_of_nominal(tmp_path / "copy.json")
    for arguments in (["--scenario", "footholds"], ["--gaits", "library"],
                      ["--scenario", "footholds", "--gaits", "library-periodic"]):
        out = tmp_path / "out"
        assert main(["walk", *arguments, "--steps", "1", "--gait", str(path), "--out",
                     str(out)]) == EXIT_BAD_ARGS
        line = stderr_line(capsys)
        assert "give --gaits nominal, or drop --gait" in line, line
        assert not (out / "summary.json").exists()
    with pytest.raises(ValueError, match="gait must be a gait file's path"):
        ControllerSpec(gait=3)
    # The footholds scenario with --gaits nominal walks the gait file.
    spec = WalkSpec(terrain=TerrainSpec("footholds", seed=0),
                    controller=ControllerSpec("clf-cbf-qp", "nominal", gait=str(path)))
    assert spec.controller.gait == str(path)


def test_the_library_builds_write_their_files_whole_or_not_at_all(tmp_path, monkeypatch, full_disk):
    """gaitopt.library.write_library (the gait libraries' and the crouch library's writer)
    goes through `outputs.publish_file`: a write that fails half-way leaves the previous
    file whole and no temporary file behind."""
    from gaitopt.library import write_library

    out = tmp_path / "library.json"
    write_library({"name": "first"}, out)
    previous = out.read_bytes()
    full_disk()  # every write_text from here on: half its data, then ENOSPC
    with pytest.raises(OSError, match="No space left on device"):
        write_library({"name": "second, never whole"}, out)
    monkeypatch.undo()
    assert out.read_bytes() == previous
    assert [p.name for p in tmp_path.iterdir()] == [out.name]
    crouch_source = (Path(__file__).resolve().parent.parent / "gaitopt" / "crouch.py").read_text()
    assert "write_library(" in crouch_source and "write_text(" not in crouch_source


def test_under_another_model_a_walk_with_its_own_gait_never_reads_the_shipped_one(
        tmp_path, monkeypatch, capsys):
    """Your own robot: after the model changed (here: its hash), the shipped nominal.json is
    refused, and `walk --gait mine.json` (designed for the new model) walks without it."""
    new_model = "f" * 64
    monkeypatch.setattr("rabbit_model.contract.model_hash", lambda: new_model)
    mine = copy_of_nominal(tmp_path / "mine.json",
                           lambda r: r["made_by"].__setitem__("model_hash", new_model))
    assert main(["walk", "--steps", "1", "--out", str(tmp_path / "shipped")]) == EXIT_BAD_ARGS
    assert "run: make gait" in stderr_line(capsys)
    assert main(["walk", "--steps", "1", "--gait", str(mine), "--out",
                 str(tmp_path / "mine")]) == 0


def test_a_design_of_other_options_is_not_written_over_the_shipped_gait(capsys):
    """`python -m gaitopt.design --step-length 0.35` without --out would replace the shipped
    0.45 m gait (whose errors say: run make gait): refused before IPOPT runs, the file kept."""
    from gaitopt import design
    from gaitopt.design_cli import main as design_main

    before = Path(design.DEFAULT_OUT).read_bytes()
    assert design_main(["--step-length", "0.35", "--quiet"]) == 2
    err = capsys.readouterr().err
    assert "give --out PATH" in err and "--step-length 0.35" in err, err
    assert Path(design.DEFAULT_OUT).read_bytes() == before


def test_a_rerun_refuses_a_gait_file_changed_since_the_walk(tmp_path, capsys):
    """summary.json records the sha256 of the gait file it walked (`nominal_gait`): after the
    file is redesigned, `rerun` would walk another gait, so it exits 2 naming the file and
    nothing is written; restored, it reruns."""
    mine = copy_of_nominal(tmp_path / "mine.json")
    assert main(["walk", "--steps", "1", "--gait", str(mine), "--no-figures", "--out",
                 str(tmp_path / "walk")]) == 0
    summary = json.loads((tmp_path / "walk" / "summary.json").read_text())
    assert summary["nominal_gait"] == {"file": str(mine), "sha256": file_sha256(mine)}
    original = mine.read_bytes()
    copy_of_nominal(mine, lambda r: r.__setitem__("description", "redesigned"))
    capsys.readouterr()
    assert main(["rerun", str(tmp_path / "walk" / "summary.json"), "--out",
                 str(tmp_path / "again")]) == EXIT_BAD_ARGS
    err = capsys.readouterr().err
    assert str(mine) in err and "a rerun would walk other gaits" in err, err
    assert not (tmp_path / "again").exists()
    mine.write_bytes(original)
    assert main(["rerun", str(tmp_path / "walk" / "summary.json"), "--out",
                 str(tmp_path / "again"), "--no-figures"]) == 0
