"""Faults and bad input, second round (issue 21): run directories delete only what they can
prove a rabbit-cbf run wrote, leftovers of dead runs are reclaimed, a closed pipe or an
interrupt never throws a run away, degenerate terrain and loosely typed specs are refused
before anything is simulated, and files are written whole (fsync, no temp left behind).

Every test here failed on ea0d972, the commit before these fixes (issue 21's note lists
them). The campaign records and the gait files have their own: test_campaign_records.py,
test_gait_files.py.
"""

from __future__ import annotations

import json
import os
import resource
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from rabbit_cbf.cli import main
from rabbit_cbf.files.outputs import (LOCK_NAME, STAGING_PREFIX, SUMMARY_FORMAT, OutputError,
                                publish_file, write_json_atomically)
from rabbit_cbf.runs import ControllerSpec, TerrainSpec, Walk, WalkSpec
from rabbit_cbf.sim.hybrid import HybridSimulator

from test_faults import complete_run

REPO = Path(__file__).resolve().parent.parent
CLI = [sys.executable, "-m", "rabbit_cbf"]


def cli_walk(*args: str, **popen) -> subprocess.Popen:
    """`rabbit-cbf walk ...` in a subprocess, its stdout a pipe read line by line."""
    return subprocess.Popen([*CLI, "walk", *args], cwd=REPO, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, **popen)


def read_until(proc: subprocess.Popen, text: str) -> None:
    for line in proc.stdout:
        if text in line:
            return
    raise AssertionError(f"the walk ended before printing {text!r}: {proc.stderr.read()}")


# --- a run directory deletes only what it can prove it wrote ---------------------------------
def test_a_foreign_summary_listing_tracked_files_deletes_nothing(tmp_path, capsys):
    """The probe: a summary.json rabbit-cbf did not write, listing the project's files, and
    `walk --out .`. The walk is refused (exit 2, one line) and every file is kept."""
    kept = {name: (REPO / name).read_bytes() for name in ("Makefile", "pyproject.toml",
                                                            "README.md")}
    for name, data in kept.items():
        (tmp_path / name).write_bytes(data)
    foreign = json.dumps({"files": list(kept)})
    (tmp_path / "summary.json").write_text(foreign)
    assert main(["walk", "--steps", "1", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "summary.json was not written by rabbit-cbf" in err[0], err
    for name, data in kept.items():
        assert (tmp_path / name).read_bytes() == data, name
    assert (tmp_path / "summary.json").read_text() == foreign


def test_a_marked_summary_gets_only_walk_outputs_deleted(robot, tmp_path):
    """Even our own record only ever gets the walk's own output names deleted: a listed
    Makefile, a path outside the directory and a symlink's target stay."""
    out = tmp_path / "out"
    out.mkdir()
    (out / "Makefile").write_text("mine")
    (tmp_path / "outside.txt").write_text("mine")
    (out / "walk.gif").write_text("an older run's")
    (out / "summary.json").write_text(json.dumps({
        "format": SUMMARY_FORMAT,
        "files": ["Makefile", "../outside.txt", str(tmp_path / "outside.txt"), "walk.gif",
                  "summary.json"]}))
    summary = Walk(WalkSpec(steps=1), robot).run(out, figures=False).summary
    assert (out / "Makefile").read_text() == "mine"
    assert (tmp_path / "outside.txt").read_text() == "mine"
    assert not (out / "walk.gif").exists()  # ours: listed by a marked record, a walk output
    assert summary["format"] == SUMMARY_FORMAT
    assert json.loads((out / "summary.json").read_text())["format"] == SUMMARY_FORMAT


@pytest.mark.parametrize("command", [["walk"], ["campaign", "--seeds", "0"], ["bench"]])
def test_an_empty_out_is_refused(command, capsys):
    """`--out ""` would silently mean the working directory."""
    with pytest.raises(SystemExit) as exc:
        main([*command, "--out", ""])
    assert exc.value.code == 2
    assert "--out: the output directory must be a non-empty path" in capsys.readouterr().err
    with pytest.raises(OutputError, match="non-empty path"):
        Walk(WalkSpec(steps=1)).run(out="")


@pytest.fixture
def no_simulation(monkeypatch):
    """Any simulation fails the test: a refusal must come before it."""
    def simulate(*args, **kwargs):
        raise AssertionError("simulated before refusing")

    monkeypatch.setattr(HybridSimulator, "run", simulate)


def test_a_directory_in_the_way_is_refused_before_simulating(tmp_path, capsys,
                                                             no_simulation):
    """D/trajectory.npz/ (a directory) was found only after the simulation, and the message
    named the staging path."""
    (tmp_path / "trajectory.npz").mkdir()
    assert main(["walk", "--scenario", "footholds", "--steps", "30",
                 "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and f"{tmp_path / 'trajectory.npz'} is in the way" in err[0], err
    assert STAGING_PREFIX not in err[0]
    assert not (tmp_path / "summary.json").exists()


# --- nothing left behind ---------------------------------------------------------------------
@pytest.mark.slow
def test_a_killed_walks_staging_is_reclaimed_by_the_next_run(robot, tmp_path):
    """kill -9 while the figures are drawn leaves the staging folder; the next walk into the
    same --out reclaims it (and a dead writer's temporary files of the walk's own names),
    and keeps a user's file that only looks like one."""
    proc = cli_walk("--scenario", "footholds", "--steps", "10", "--out", str(tmp_path))
    read_until(proc, "walk: drawing ")  # (printed as the figures start, into the staging)
    deadline = time.monotonic() + 60
    while not [p for p in tmp_path.iterdir() if p.name.startswith(STAGING_PREFIX)]:
        assert time.monotonic() < deadline and proc.poll() is None, "no staging folder"
        time.sleep(0.05)
    proc.kill()
    proc.wait()
    assert [p for p in tmp_path.iterdir() if p.name.startswith(STAGING_PREFIX)]
    (tmp_path / ".summary.json.4242.tmp").write_text("{\"half\": ")  # an older version's
    (tmp_path / ".trajectory.4242.tmp.npz").write_bytes(b"PK")
    (tmp_path / ".notes.4242.tmp").write_text("a user's")
    Walk(WalkSpec(steps=1), robot).run(tmp_path, figures=False)
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(
        [".notes.4242.tmp", LOCK_NAME, "summary.json", "trajectory.npz"])
    complete_run_files = json.loads((tmp_path / "summary.json").read_text())["files"]
    assert complete_run_files == ["summary.json", "trajectory.npz"]


def test_a_failed_write_leaves_no_temporary_file_and_the_old_file_whole(tmp_path):
    """`ulimit -f`: the write fails part way. The old campaign.json stays whole, and no
    .campaign.json.<pid>.tmp is left (it was, and stayed even after a resume)."""
    path = tmp_path / "campaign.json"
    write_json_atomically(path, {"status": "old"})
    script = (f"import resource, signal, json\n"
              f"signal.signal(signal.SIGXFSZ, signal.SIG_IGN)\n"
              f"resource.setrlimit(resource.RLIMIT_FSIZE, (4096, {resource.RLIM_INFINITY}))\n"
              f"from rabbit_cbf.files.outputs import write_json_atomically\n"
              f"try:\n"
              f"    write_json_atomically({str(path)!r}, {{'runs': list(range(100000))}})\n"
              f"except OSError as exc:\n"
              f"    print('failed', exc.errno)\n")
    done = subprocess.run([sys.executable, "-c", script], cwd=REPO, capture_output=True,
                          text=True, check=True)
    assert done.stdout.startswith("failed"), done
    assert json.loads(path.read_text()) == {"status": "old"}
    assert sorted(p.name for p in tmp_path.iterdir()) == ["campaign.json"]


def test_files_are_fsynced_before_the_rename(tmp_path, monkeypatch):
    """The file and its directory are fsynced: a rename that survives a power cut never
    points at an empty file."""
    synced = []
    real_fsync = os.fsync
    monkeypatch.setattr(os, "fsync", lambda fd: (synced.append(os.readlink(
        f"/proc/self/fd/{fd}")), real_fsync(fd))[1])
    publish_file(tmp_path / "a.json", lambda tmp: Path(tmp).write_text("{}"))
    assert len(synced) == 2 and synced[1] == str(tmp_path), synced
    assert Path(synced[0]).name.startswith(".a.") and synced[0].endswith(".tmp.json")


# --- progress output never kills a run -------------------------------------------------------
@pytest.mark.slow
def test_a_closed_pipe_stops_the_printing_not_the_walk(tmp_path):
    """`walk ... | head -1` ended the walk with "error: Broken pipe", exit 2, nothing
    written. Now the walk goes on and writes its whole run, with its own exit status."""
    proc = cli_walk("--scenario", "footholds", "--steps", "3", "--out", str(tmp_path))
    proc.stdout.readline()
    proc.stdout.close()  # what `head -1` does after its line
    assert proc.wait(timeout=300) == 0, proc.stderr.read()
    err = proc.stderr.read()
    assert "Broken pipe" not in err and "Traceback" not in err, err
    summary = complete_run(tmp_path)
    assert summary["completed"] and len(summary["steps"]) == 3


@pytest.mark.slow
def test_a_closed_pipe_does_not_end_a_campaign(tmp_path):
    """`campaign ... | head -1` ended `status: error` after 2 runs."""
    proc = subprocess.Popen([*CLI, "campaign", "--seeds", "0-2", "--steps", "2", "--jobs", "1",
                             "--out", str(tmp_path)], cwd=REPO, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    proc.stdout.readline()
    proc.stdout.close()
    assert proc.wait(timeout=300) == 0, proc.stderr.read()
    record = json.loads((tmp_path / "campaign.json").read_text())
    assert record["status"] == "done" and [r["seed"] for r in record["runs"]] == [0, 1, 2]


@pytest.mark.slow
def test_an_interrupt_stops_the_figures_too(tmp_path):
    """A SIGINT while the figures are drawn (10 steps: 7 figures, the GIF last) ends the
    command within a figure, exit 130, with the run written."""
    proc = cli_walk("--scenario", "footholds", "--steps", "10", "--out", str(tmp_path))
    read_until(proc, "walk: drawing 7 figures")  # (printed as the first one starts)
    start = time.perf_counter()
    proc.send_signal(signal.SIGINT)
    assert proc.wait(timeout=60) == 130
    assert time.perf_counter() - start < 6.0
    summary = complete_run(tmp_path)
    assert summary["interrupted"] and summary["completed"]
    assert "walk.gif" not in summary["files"]


# --- cheap checks before expensive work ------------------------------------------------------
WALK = ["walk", "--scenario", "footholds", "--steps", "2"]
CAMPAIGN = ["campaign", "--seeds", "0", "--steps", "2"]  # (no --spacings: seeds draw terrain)


@pytest.mark.parametrize("command, terrain, message", [
    (WALK, ["--width", "1e-17"], "the foothold width is 1e-17 m, outside [0.001, 1.6] m"),
    (WALK, ["--spacings", "0.45,1e16"], "spacing 1 (step 1) is 1e+16 m, more than 1.6 m"),
    (WALK, ["--spacings", "1e308,1e308"], "spacing 0 (step 0) is 1e+308 m, more than 1.6 m"),
    (WALK, ["--min-step", "1e16", "--max-step", "1e16"], "min_step is 1e+16 m, outside"),
    (CAMPAIGN, ["--width", "1e-17"], "the foothold width is 1e-17 m, outside"),
    (CAMPAIGN, ["--min-step", "1e16", "--max-step", "1e16"], "min_step is 1e+16 m, outside"),
])
def test_degenerate_terrain_is_refused_before_anything_runs(tmp_path, capsys, command,
                                                            terrain, message, no_simulation):
    """Each crashed mid-walk with a traceback (`--spacings 0.45,1e16` after simulating
    step 1)."""
    assert main([*command, *terrain, "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and message in err[0], err
    assert not (tmp_path / "summary.json").exists()
    assert not (tmp_path / "campaign.json").exists()


@pytest.mark.parametrize("options, message", [
    (dict(reanchor="no"), "reanchor must be True or False, got 'no'"),
    (dict(foothold_barriers=0), "foothold_barriers must be True or False, got 0"),
    (dict(barrier_gains={"far_gamma_b": None}), "barrier gain far_gamma_b must be a finite "
                                                "number, got None"),
    (dict(barrier_gains={"far_gamma_b": "abc"}), "barrier gain far_gamma_b must be a finite "
                                                 "number, got 'abc'"),
    (dict(barrier_gains=[("near_gamma", float("nan"))]), "barrier gain near_gamma must be a "
                                                         "finite number, got nan"),
    (dict(barrier_gains=5), "barrier_gains must be (name, value) pairs"),
    (dict(name=["clf-qp"]), r"unknown controller ['clf-qp']"),
    (dict(gaits=["library"]), r"unknown gaits ['library']"),
    (dict(qp_backend=1), "qp_backend must be a backend name, got 1"),
    (dict(library=3), "library must be a library name or a file path, got 3"),
])
def test_controller_spec_fields_are_strictly_typed(options, message):
    """`reanchor="no"` was accepted with re-anchoring left on; a gain of None or "abc" gave a
    TypeError or a message naming no gain; a list as a name gave "unhashable"."""
    with pytest.raises(ValueError) as exc:
        ControllerSpec(**options)
    assert message in str(exc.value)


def test_terrain_spec_numbers_are_bounded():
    """The same bounds through the Python API."""
    for options in (dict(width=1e-17), dict(min_step=0.3, max_step=1e16),
                    dict(spacings=(0.45, 1e16))):
        with pytest.raises(ValueError, match="m, (outside|more than)"):
            TerrainSpec("footholds", **options)
    TerrainSpec("footholds", width=0.001, min_step=0.2, max_step=1.6)  # the edges are fine


def test_an_interrupt_during_a_streamed_walks_figures_is_recorded(robot, tmp_path,
                                                                  monkeypatch):
    """A streamed walk whose first part ends early (a 1.5 m spacing: the step fails) and a
    Ctrl-C while that part's figures are drawn: the figures stop and the summary says
    interrupted (it said only "ended early", exit 1, with figures silently missing)."""
    import rabbit_cbf.figures.walk as plotting
    import rabbit_cbf.runs.walk as walk_module

    monkeypatch.setattr(walk_module, "STREAM_STEPS", 2)
    draw = plotting.walk_figures

    def interrupted_figures(*args, **kwargs):
        os.kill(os.getpid(), signal.SIGINT)  # as Ctrl-C: the walk's handler asks it to stop
        return draw(*args, **kwargs)

    monkeypatch.setattr(plotting, "walk_figures", interrupted_figures)
    summary = Walk(WalkSpec(TerrainSpec("footholds", spacings=(0.45, 1.5, 0.45)), steps=3),
                   robot).run(tmp_path).summary
    assert not summary["completed"] and "(step 1, " in summary["failure"]
    assert summary["interrupted"]
    assert json.loads((tmp_path / "summary.json").read_text())["interrupted"]
    assert not any(name.endswith((".png", ".gif")) for name in summary["files"])
