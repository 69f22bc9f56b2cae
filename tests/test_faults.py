"""Faults and bad input (issue 13): every probe reproduced first, then the fixed behaviour.

Concurrent writers to one --out, a reused --out, an unwritable --out, Ctrl-C / SIGTERM
during a walk, absurd step counts, bad simulator settings; exit statuses 0/1/2/3/130.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import signal
import subprocess
import sys
import threading
import time

import numpy as np
import pytest

from rabbit_cbf.cli import main
from rabbit_cbf.gaits.gait import Gait
from rabbit_cbf.files.outputs import LOCK_NAME, OutputError, RunDirectory
from rabbit_cbf.runs import ControllerSpec, StartState, TerrainSpec, Walk, WalkSpec
from rabbit_cbf.runs.spec import MAX_STEPS
from rabbit_cbf.sim.loop import SimConfig


def complete_run(out) -> dict:
    """The run in `out` is whole: summary.json lists files that all exist and load."""
    summary = json.loads((out / "summary.json").read_text())
    for name in summary["files"]:
        assert (out / name).is_file(), name
    with np.load(out / "trajectory.npz") as traj:
        for key in traj.files:
            traj[key]  # a corrupt member raises (Bad CRC-32, truncated zip)
    leftovers = [p.name for p in out.iterdir()
                 if p.name not in summary["files"] and p.name != LOCK_NAME]
    assert leftovers == [], leftovers
    return summary


def test_two_writers_to_one_directory_never_corrupt_it(robot, tmp_path):
    """20 times: two threads walk into the same --out at once. One takes the directory, the
    other is refused with a message naming it (before simulating); the files are whole."""
    out = tmp_path / "shared"
    for attempt in range(20):
        errors, summaries = [], []

        def walk(summaries=summaries, errors=errors):
            try:
                summaries.append(Walk(WalkSpec(steps=1), robot).run(out, figures=False).summary)
            except OutputError as exc:
                errors.append(str(exc))

        threads = [threading.Thread(target=walk) for _ in range(2)]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
        assert len(summaries) >= 1, errors
        assert all("is in use by another rabbit-cbf run" in e for e in errors), errors
        complete_run(out)


@pytest.mark.slow
def test_a_reused_directory_holds_only_the_new_run(robot, tmp_path):
    """A footholds walk with figures, then a nominal walk without: the old figures go."""
    out = tmp_path / "reused"
    first = Walk(WalkSpec(TerrainSpec("footholds"), steps=2), robot).run(out).summary
    assert "step_lengths.png" in first["files"] and (out / "step_lengths.png").is_file()
    second = Walk(WalkSpec(steps=1), robot).run(out, figures=False).summary
    assert second["files"] == ["summary.json", "trajectory.npz"]
    assert complete_run(out)["files"] == second["files"]
    assert not (out / "step_lengths.png").exists()


@pytest.mark.parametrize("where", ["file", "proc"])
def test_an_unwritable_out_is_refused_before_the_walk(tmp_path, capsys, where):
    """An existing file or /proc/x: exit 2 and one line, at once (not after simulating)."""
    target = tmp_path / "a_file" if where == "file" else "/proc/rabbit-cbf-test"
    if where == "file":
        target.write_text("keep me")
    start = time.perf_counter()
    assert main(["walk", "--steps", "30", "--out", str(target)]) == 2
    assert time.perf_counter() - start < 5.0  # a 30-step walk takes far longer
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("rabbit-cbf walk: error: --out"), err
    if where == "file":
        assert target.read_text() == "keep me"


def test_steps_and_sim_settings_are_validated(robot):
    for steps in (2.5, 0, -1, MAX_STEPS + 1, 10**30, True, "3"):
        with pytest.raises(ValueError, match="steps must be"):
            Walk(WalkSpec(steps=steps), robot).run()  # a walk held in memory
    for field in ("max_step_duration", "control_dt"):
        for value in (float("nan"), float("inf"), 0.0, -1.0):
            with pytest.raises(ValueError, match=f"{field} must be a finite number > 0"):
                SimConfig(**{field: value})
    with pytest.raises(ValueError, match="substeps must be a whole number"):
        SimConfig(substeps=2.5)
    with pytest.raises(SystemExit) as exc:  # argparse's refusal: exit 2, no traceback
        main(["walk", "--steps", "1e30", "--out", "unused"])
    assert exc.value.code == 2
    assert main(["walk", "--steps", str(10**30), "--out", "unused"]) == 2


def test_failures_name_their_step_and_time(robot):
    gait = Gait.load()  # q0: the nominal planner's start state, the gait's q_plus
    summary = Walk(WalkSpec(steps=3, start=StartState(gait.q_plus, 0.6 * gait.dq_plus)),
                   robot).run().summary
    assert not summary["completed"]
    assert summary["failure"].endswith(" s)") and " (step 0, t = " in summary["failure"]


def test_an_interrupt_during_the_walk_writes_the_partial_run(robot, tmp_path):
    """SIGINT after the first step (in-process, from the progress callback): the walk stops at
    the next tick, its partial run is written whole, and says where it stopped."""
    out = tmp_path / "stopped"

    def progress(step):
        if step.index == 0:
            os.kill(os.getpid(), signal.SIGINT)

    summary = Walk(WalkSpec(steps=5), robot).run(out, progress, figures=False).summary
    assert summary["interrupted"] and not summary["completed"]
    assert summary["failure"].startswith("interrupted at step 1, t = ")
    assert summary["failure"].endswith("(SIGINT)")
    assert len(summary["steps"]) == 1
    on_disk = complete_run(out)
    assert on_disk["failure"] == summary["failure"]
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler  # restored


def _walk_process(out):
    return subprocess.Popen([sys.executable, "-m", "rabbit_cbf", "walk", "--steps", "100",
                             "--out", str(out)], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)


@pytest.mark.slow
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_signals_at_random_moments_leave_a_whole_run(tmp_path, sig):
    """A 100-step CLI walk (about 4 s of simulation, then the figures) signalled 2 s in and at
    two seeded random moments (start-up, simulation, writing figures):
    exit 130 with a whole partial run, or (signal before the handlers) no summary at all;
    never a summary.json beside a broken file."""
    rng = np.random.default_rng(int(sig))
    interrupted = 0
    for i, delay in enumerate([2.0, *rng.uniform(0.3, 6.0, 2)]):
        out = tmp_path / f"run{i}"
        proc = _walk_process(out)
        time.sleep(delay)
        proc.send_signal(sig)
        _, err = proc.communicate(timeout=120)
        assert "Traceback" not in err, err
        if (out / "summary.json").exists():
            summary = complete_run(out)
            assert proc.returncode == (130 if summary["interrupted"] else 0), err
            interrupted += summary["interrupted"]
        else:  # the signal came before the walk began: nothing written, nothing half
            assert proc.returncode == 130 and not any(out.glob("*.npz")), err
    assert interrupted >= 1  # at least one signal did land inside a walk


def test_generated_code_errors_exit_3(tmp_path, monkeypatch, capsys):
    monkeypatch.setenv("RABBIT_CBF_GENERATED_DIR", str(tmp_path / "missing"))
    assert main(["walk", "--steps", "1", "--out", str(tmp_path / "o")]) == 3
    assert "make codegen" in capsys.readouterr().err


def test_run_directory_refuses_a_second_holder(tmp_path):
    with RunDirectory(tmp_path / "d"):
        with pytest.raises(OutputError, match="in use by another rabbit-cbf run"):
            RunDirectory(tmp_path / "d")
    RunDirectory(tmp_path / "d").release()  # free again once released


@pytest.mark.parametrize("name", ["io-pd", "clf-qp", "clf-cbf-qp"])
def test_controllers_refuse_a_state_of_the_wrong_shape(robot, name):
    """A (1,) or scalar state was broadcast to all five joints; now it is refused."""
    gait = Gait.load()
    ctrl = ControllerSpec(name).build(robot, gait)
    assert ctrl(gait.q_plus, gait.dq_plus).shape == (4,)
    assert ctrl(list(gait.q_plus), tuple(gait.dq_plus)).shape == (4,)  # sequences are fine
    for q in (np.array([0.1]), 0.1, np.zeros(6), np.zeros((5, 1))):
        with pytest.raises(ValueError, match=r"q must have shape \(5,\)"):
            ctrl(q, gait.dq_plus)
    with pytest.raises(ValueError, match=r"dq must have shape \(5,\)"):
        ctrl(gait.q_plus, 0.0)


def test_torque_limits_must_be_positive(robot):
    from rabbit_cbf.control import ClfQp, IoPd

    gait = Gait.load()
    for limit in (-5, 0, float("nan"), float("inf"), True):
        with pytest.raises(ValueError, match="torque_limit must be a finite number > 0"):
            IoPd(robot, gait, torque_limit=limit)
        with pytest.raises(ValueError, match="torque_limit must be a finite number > 0"):
            ClfQp(robot, gait, torque_limit=limit)


def test_impact_refuses_a_foot_off_the_ground_or_moving_up(robot):
    gait = Gait.load()
    q, dq = gait.q_minus, gait.dq_minus
    assert robot.impact(q, dq).impulse[1] > 0
    with pytest.raises(ValueError, match="moving down"):
        robot.impact(q, -dq)  # the foot moving up
    high = q.copy()
    high[1] -= 0.3  # swing hip: the foot well above the ground
    z = robot.swing_foot(high, dq)[0][1]
    assert z > 0.05  # 9.6 cm
    with pytest.raises(ValueError, match="on the ground"):
        robot.impact(high, dq)
    robot.impact(high, dq, check=False)  # the analysis escape


def _repo_copy(tmp_path):
    """The source tree and generated/ copied, importable from the copy (PYTHONPATH)."""
    from rabbit_cbf.model import generated

    root = generated.REPO_ROOT
    ignore = shutil.ignore_patterns("__pycache__")
    for name in ("codegen", "rabbit_model", "rabbit_cbf", "generated"):
        shutil.copytree(root / name, tmp_path / name, ignore=ignore)
    shutil.copy(root / "Makefile", tmp_path / "Makefile")
    env = dict(os.environ, PYTHONPATH=str(tmp_path))
    env.pop("RABBIT_CBF_GENERATED_DIR", None)
    return tmp_path, env


def _loads(root, env) -> subprocess.CompletedProcess:
    """Load the copy's generated code in a child process (a crash there cannot take the test
    run down): returncode 0 if it loads, else the loader's message on stdout."""
    check = ("from rabbit_cbf.model import generated\n"
             "try:\n    generated.load()\n"
             "except generated.GeneratedCodeError as exc:\n    print(exc); raise SystemExit(3)\n")
    return subprocess.run([sys.executable, "-c", check], cwd=root, env=env,
                          capture_output=True, text=True, timeout=60)


def _break_manifest_shape(root):
    path = root / "generated" / "manifest.json"
    manifest = json.loads(path.read_text())
    spec = next(f for f in manifest["functions"] if f["name"] == "mass_matrix")
    spec["outputs"][0]["shape"] = [2, 2]  # the C writes 25 numbers into a 4-number buffer
    path.write_text(json.dumps(manifest))


def _truncate_and_restamp(root):
    lib = root / "generated" / "librabbit_model.so"
    lib.write_bytes(lib.read_bytes()[:200_000])
    path = root / "generated" / "manifest.json"
    manifest = json.loads(path.read_text())
    manifest["library"]["sha256"] = hashlib.sha256(lib.read_bytes()).hexdigest()
    path.write_text(json.dumps(manifest))


BROKEN_STATES = {
    "deleted library": (lambda r: (r / "generated" / "librabbit_model.so").unlink(),
                        "does not exist"),
    "corrupted library": (lambda r: (r / "generated" / "librabbit_model.so").write_bytes(
        b"\0" * 1000), "does not match the sha256"),
    "edited manifest shape": (_break_manifest_shape, "says 'mass_matrix' output 'M' has shape "
                              "[2, 2], the shared library says [5, 5]"),
    "truncated library, re-stamped": (_truncate_and_restamp, "is truncated"),
    "new file in a codegen subfolder": (
        lambda r: ((r / "codegen" / "extra").mkdir(),
                   (r / "codegen" / "extra" / "more.py").write_text("X = 1\n")),
        "changed: codegen/extra/more.py"),
}


@pytest.mark.slow
@pytest.mark.parametrize("state", list(BROKEN_STATES))
def test_make_codegen_recovers_from_every_broken_state(tmp_path, state):
    """Each broken generated/ is refused with a message (no crash, checked in a child
    process), and `make codegen` (in the copy) then rebuilds it, after which it loads."""
    root, env = _repo_copy(tmp_path)
    assert _loads(root, env).returncode == 0
    breaker, message = BROKEN_STATES[state]
    breaker(root)
    refused = _loads(root, env)
    assert refused.returncode == 3, (refused.returncode, refused.stdout, refused.stderr)
    assert message in refused.stdout and "make codegen" in refused.stdout, refused.stdout
    made = subprocess.run(["make", "-s", "codegen", f"PY={sys.executable}", "STAMP="],
                          cwd=root, env=env, capture_output=True, text=True, timeout=300)
    assert made.returncode == 0, made.stdout + made.stderr
    assert "rebuilding" in made.stdout, made.stdout
    assert "run: make codegen" not in made.stdout, made.stdout  # (this is make codegen)
    assert _loads(root, env).returncode == 0


def test_a_streamed_walk_is_the_same_walk(robot, tmp_path, monkeypatch):
    """A walk longer than `streaming.STREAM_STEPS` runs in parts whose records go to disk as
    each part ends; with parts of 3 steps, 7 library steps over footholds give the same
    trajectory.npz bit for bit and the same summary.json (timing and the streaming record
    aside) as one part, the files whole. An interrupt in the second part writes the partial
    walk whole too."""
    import rabbit_cbf.runs.walk as walk_module

    spec = WalkSpec(TerrainSpec("footholds", seed=1), ControllerSpec(qp_backend="daqp"),
                    steps=7)
    Walk(spec, robot).run(tmp_path / "plain", figures=False)
    monkeypatch.setattr(walk_module, "STREAM_STEPS", 3)
    record = Walk(spec, robot).run(tmp_path / "streamed", figures=False)
    result, streamed = record.result, record.summary
    assert result is None and streamed["streamed"]["steps_recorded"] == 7
    with np.load(tmp_path / "plain" / "trajectory.npz") as a, \
            np.load(tmp_path / "streamed" / "trajectory.npz") as b:
        assert sorted(a.files) == sorted(b.files)
        for key in a.files:
            assert np.array_equal(a[key], b[key], equal_nan=True), key
    one, parts = (complete_run(tmp_path / name) for name in ("plain", "streamed"))
    timing = {"wall_time_s", "real_time_factor", "streamed", "files"}
    for key in set(one) | set(parts):
        if key in timing:
            continue
        if key == "qp":
            for name in one["qp"]:
                if name in ("solve_us", "tick_us"):
                    continue  # from a 0.1%-bin histogram when streamed
                if name == "iterations":
                    assert parts["qp"][name] == pytest.approx(one["qp"][name], rel=1e-12)
                else:
                    assert parts["qp"][name] == one["qp"][name], name
        else:
            assert parts[key] == one[key], key
    for stat in ("median", "p99"):
        assert parts["qp"]["tick_us"][stat] > 0

    def progress(step):
        if step.index == 4:
            os.kill(os.getpid(), signal.SIGINT)

    stopped = Walk(spec, robot).run(tmp_path / "stopped", progress, figures=False).summary
    on_disk = complete_run(tmp_path / "stopped")
    assert stopped["interrupted"] and on_disk["failure"].startswith("interrupted at step 5")
    assert len(on_disk["steps"]) == 5


def test_a_campaign_keeping_long_runs_streams_them(tmp_path, monkeypatch):
    """--keep-runs with walks longer than a streaming part: each kept walk streams, and the
    campaign still gets every step's record."""
    import rabbit_cbf.runs.walk as walk_module
    from rabbit_cbf.runs.campaign import CampaignSpec, run_campaign

    monkeypatch.setattr(walk_module, "STREAM_STEPS", 2)
    spec = CampaignSpec(WalkSpec(TerrainSpec("footholds"), ControllerSpec(qp_backend="daqp"),
                                 steps=5), (0,))
    record = run_campaign(spec, tmp_path, jobs=1, keep_runs=True, progress=None,
                          figure=False)
    assert record["runs"][0]["steps_landed"] == 5
    kept = complete_run(tmp_path / "runs" / "seed_0")
    assert kept["streamed"]["steps_recorded"] == 5 and len(kept["steps"]) == 5
