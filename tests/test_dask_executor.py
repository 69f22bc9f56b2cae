"""Campaigns and maps on Dask distributed (`--executor dask`, `runs.executors`), with real
clusters of worker processes: the same campaign.json as on processes (timing aside); a worker
killed by PID, a client interrupted (Ctrl-C) and resumed; a map; a scheduler and two workers
started by the `dask` command line; a worker with other generated code refused; an
unreachable scheduler refused in one line, --out untouched.

distributed is a test dependency ([test] extra): without it these tests fail, not skip."""

from __future__ import annotations

import contextlib
import json
import logging
import os
import shutil
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import distributed
import pytest

from rabbit_cbf.cli import EXIT_BAD_ARGS, EXIT_GENERATED_CODE, EXIT_INTERRUPTED, build_parser
from rabbit_cbf.cli import main
from rabbit_cbf.cli.campaigns import campaign_spec
from rabbit_cbf.errors import GeneratedCodeMismatch
from rabbit_cbf.model import generated
from rabbit_cbf.runs import campaign_workers
from rabbit_cbf.runs.campaign import run_campaign
from rabbit_cbf.runs.campaign_record import TIMING_FIELDS
from rabbit_cbf.runs.executors import DaskExecutor, ExecutorError, checked_call
from rabbit_cbf.runs.robustness_map import MAP_NAME

ROOT = Path(__file__).resolve().parent.parent
CAMPAIGN = ["campaign", "--seeds", "0-5", "--steps", "5", "--gaits", "nominal",
            "--estimator", "none"]
"""6 seeds x 5 steps, about a second a walk: one completes, five end early in three ways
(measured), so the records differ from seed to seed."""
DASK = str(Path(sys.executable).with_name("dask"))
"""The `dask` command line of this interpreter's environment."""


def comparable(record: dict, *also: str) -> dict:
    """campaign.json without what is not a function of the spec: its timing fields, the
    command line (it names the executor), and `also`."""
    record = json.loads(json.dumps(record))
    for field in (*TIMING_FIELDS, "command", *also):
        record.pop(field, None)
    for run in record["runs"]:
        run.pop("wall_time_s")
    return record


def read(out: Path) -> dict:
    return json.loads((out / "campaign.json").read_text())


@pytest.fixture(scope="module")
def reference(tmp_path_factory) -> dict:
    """The campaign on the default executor: 2 worker processes."""
    out = tmp_path_factory.mktemp("processes")
    assert main([*CAMPAIGN, "--jobs", "2", "--out", str(out)]) == 1  # (some end early)
    record = read(out)
    assert record["totals"]["runs"] == 6 and 0 < record["totals"]["runs_completed"] < 6
    return record


@pytest.fixture
def cluster():
    """A local cluster of 2 worker processes (one thread each) and a client of it."""
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  dashboard_address=":0", silence_logs=logging.ERROR) as c, \
            distributed.Client(c) as client:
        yield c, client


def child_env() -> dict:
    """This environment, this source tree first on the path (in CI the package is installed
    from it anyway)."""
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(p for p in (str(ROOT), env.get("PYTHONPATH")) if p)
    return env


def seeds_of(record: dict) -> list:
    return [run["seed"] for run in record["runs"]]


# --- the same campaign ----------------------------------------------------------------------
@pytest.mark.slow
def test_a_dask_campaign_is_the_processes_campaign(reference, tmp_path, capsys):
    out = tmp_path / "dask"
    assert main([*CAMPAIGN, "--jobs", "2", "--executor", "dask", "--out", str(out)]) == 1
    assert comparable(read(out)) == comparable(reference)
    lines = capsys.readouterr().out.splitlines()
    assert "; a local Dask cluster of 2 worker processes; dashboard http" in lines[0], lines[0]
    assert sum(line.startswith("[") for line in lines) == 6  # one line per run, as today


@pytest.mark.slow
def test_a_worker_killed_mid_campaign_leaves_every_seed_once(reference, tmp_path):
    """A worker process is SIGKILLed (by PID) while it walks; its nanny starts it again,
    the scheduler gives its walk to a worker, and the campaign finishes whole. Everything
    goes through the campaign's own local cluster and client: a second cluster and client in
    this process, called while the campaign waits on its futures, mixed the two clients'
    event loops ("bound to a different event loop", seen under pytest-xdist)."""
    spec = campaign_spec(build_parser().parse_args([*CAMPAIGN, "--out", str(tmp_path)]))
    executor = DaskExecutor(2)
    killed, after = {}, {}

    def kill_a_busy_worker(line):
        # (on_error="ignore": the killed worker's connection may not be closed yet)
        pids = executor.client.run(os.getpid, on_error="ignore")
        if not killed:
            busy = [w for w, keys in executor.client.processing().items() if keys]
            killed[busy[0]] = pids[busy[0]]
            os.kill(pids[busy[0]], signal.SIGKILL)
        else:
            after.update(pids=set(pids.values()))

    record = run_campaign(spec, tmp_path / "c", progress=kill_a_busy_worker, figure=False,
                          jobs=executor)
    assert len(killed) == 1
    assert seeds_of(record) == list(range(6)) and seeds_of(read(tmp_path / "c")) == seeds_of(
        record)
    assert comparable(record, "files") == comparable(reference, "files")
    assert list(killed.values())[0] not in after["pids"]  # it was killed


@pytest.mark.slow
def test_an_interrupted_client_resumes_to_the_same_campaign(reference, tmp_path):
    """Ctrl-C (SIGINT to the command's process group, workers included) after two runs: exit
    130, the finished runs kept, no worker's traceback; --resume runs only the others."""
    out = tmp_path / "c"
    command = [sys.executable, "-m", "rabbit_cbf", *CAMPAIGN, "--jobs", "2",
               "--executor", "dask", "--out", str(out)]
    child = subprocess.Popen(command, env=child_env(), start_new_session=True, text=True,
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and child.poll() is None:
            try:
                if len(read(out)["runs"]) >= 2:
                    break
            except (OSError, ValueError):
                pass
            time.sleep(0.05)
        os.killpg(child.pid, signal.SIGINT)
        _, err = child.communicate(timeout=60)
    finally:
        if child.poll() is None:
            os.killpg(child.pid, signal.SIGKILL)
    assert child.returncode == EXIT_INTERRUPTED, err
    assert "Traceback" not in err and "rerun with --resume" in err, err
    interrupted = read(out)
    kept = len(interrupted["runs"])
    assert interrupted["status"] == "interrupted" and 2 <= kept < 6
    assert main([*CAMPAIGN, "--jobs", "2", "--executor", "dask", "--resume",
                 "--out", str(out)]) == 1
    resumed = read(out)
    assert resumed["runs_resumed"] == kept and [s["runs"] for s in resumed["sessions"]] == [
        kept, 6 - kept]
    assert comparable(resumed, "runs_resumed") == comparable(reference, "runs_resumed")


def worker_log_levels() -> list[int]:
    return [logger.getEffectiveLevel() for logger in campaign_workers.dask_loggers()]


@pytest.mark.slow
def test_a_local_clusters_workers_log_only_critical_lines():
    """The race behind a CI failure: on Ctrl-C a worker's heartbeat found the scheduler gone
    before its nanny stopped it, and printed its traceback on the campaign's console."""
    with DaskExecutor(2) as executor:
        levels = executor.client.run(worker_log_levels)
    assert len(levels) == 2 and all(
        min(worker) == logging.CRITICAL for worker in levels.values()), levels


# --- a map ----------------------------------------------------------------------------------
@pytest.mark.slow
def test_a_map_runs_on_dask(tmp_path):
    base = ["robustness-map", "--x", "mass-scale=1.0:1.1:2", "--y", "friction-scale=1.0:1.3:2",
            "--seeds", "0", "--steps", "2", "--gaits", "nominal", "--estimator", "none"]
    assert main([*base, "--jobs", "1", "--out", str(tmp_path / "processes")]) in (0, 1)
    assert main([*base, "--jobs", "2", "--executor", "dask",
                 "--out", str(tmp_path / "dask")]) in (0, 1)
    maps = [json.loads((tmp_path / name / MAP_NAME).read_text())
            for name in ("processes", "dask")]
    assert maps[1]["status"] == "done" and len(maps[1]["points"]) == 4
    assert [{k: v for k, v in p.items() if k != "wall_time_s"} for p in maps[0]["points"]] == [
        {k: v for k, v in p.items() if k != "wall_time_s"} for p in maps[1]["points"]]
    for point in maps[1]["points"]:
        runs = [comparable(json.loads((tmp_path / name / point["campaign"]).read_text()))
                for name in ("processes", "dask")]
        assert runs[0] == runs[1]
    assert (tmp_path / "dask" / "map.png").is_file()


# --- a cluster started by hand --------------------------------------------------------------
@pytest.fixture
def hand_started_cluster(tmp_path):
    """`dask scheduler --scheduler-file F` and two `dask worker --scheduler-file F`, each its
    own process (group); killed, group by group, afterwards."""
    file = tmp_path / "scheduler.json"
    children = []

    def start(*args):
        children.append(subprocess.Popen([DASK, *args], env=child_env(), cwd=tmp_path,
                                         start_new_session=True, stdout=subprocess.DEVNULL,
                                         stderr=subprocess.DEVNULL))

    try:
        start("scheduler", "--scheduler-file", str(file), "--port", "0", "--no-dashboard")
        for name in ("a", "b"):
            start("worker", "--scheduler-file", str(file), "--nthreads", "1",
                  "--name", name, "--no-dashboard")
        with distributed.Client(scheduler_file=str(file), timeout=60) as client:
            client.wait_for_workers(2, timeout=60)
            yield file, client, children[0]
    finally:
        for child in children:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(child.pid, signal.SIGKILL)
            child.wait(timeout=30)


@pytest.mark.slow
def test_a_campaign_on_a_scheduler_and_workers_started_by_the_dask_command(
        reference, hand_started_cluster, tmp_path, capsys):
    file, client, _ = hand_started_cluster
    out = tmp_path / "c"
    assert main([*CAMPAIGN, "--executor", "dask", "--scheduler-file", str(file),
                 "--out", str(out)]) == 1
    assert comparable(read(out)) == comparable(reference)
    first = capsys.readouterr().out.splitlines()[0]
    assert f"the Dask scheduler at {client.scheduler.address}, 2 workers" in first, first


@pytest.mark.slow
def test_a_scheduler_lost_mid_campaign_stops_it_in_one_line(hand_started_cluster, tmp_path):
    """The scheduler's process is killed after the first run: `ExecutorError` (the CLI's exit
    2, one line) saying the finished runs are kept and to --resume; campaign.json has them."""
    file, client, scheduler = hand_started_cluster
    spec = campaign_spec(build_parser().parse_args([*CAMPAIGN, "--out", str(tmp_path)]))

    def kill_the_scheduler(line):
        if scheduler.poll() is None:
            os.killpg(scheduler.pid, signal.SIGKILL)
            scheduler.wait()

    with pytest.raises(ExecutorError, match="the Dask scheduler went away") as refused:
        run_campaign(spec, tmp_path / "c", progress=kill_the_scheduler, figure=False,
                     jobs=DaskExecutor(scheduler_file=file))
    assert "\n" not in str(refused.value) and "--resume" in str(refused.value)
    record = read(tmp_path / "c")
    assert record["status"] == "error" and 1 <= len(record["runs"]) < 6


# --- refusals -------------------------------------------------------------------------------
def other_generated_code(tmp_path) -> tuple[Path, str]:
    """A copy of generated/ whose shared library is another build (a byte appended, its
    manifest's sha256 updated: the loader's checks pass), and its hash."""
    copy = tmp_path / "generated"
    shutil.copytree(Path(os.environ.get(generated.GENERATED_DIR_ENV,
                                        generated.DEFAULT_GENERATED_DIR)), copy)
    manifest = json.loads((copy / "manifest.json").read_text())
    library = copy / manifest["library"]["file"]
    library.write_bytes(library.read_bytes() + b"\0")
    manifest["library"]["sha256"] = generated.file_sha256(library)
    (copy / "manifest.json").write_text(json.dumps(manifest))
    assert generated.code_hash(copy) == manifest["library"]["sha256"]
    return copy, manifest["library"]["sha256"]


def test_a_worker_with_other_generated_code_is_refused(tmp_path, capsys):
    """Its worker process reads another generated/ ($RABBIT_CBF_GENERATED_DIR): the campaign
    refuses it before anything runs (exit 3, one line with both hashes, --out untouched), and
    a walk sent to it refuses to run."""
    copy, theirs = other_generated_code(tmp_path)
    ours = generated.code_hash()
    assert theirs != ours
    out = tmp_path / "c"
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=True,
                                  dashboard_address=":0", silence_logs=logging.ERROR,
                                  env={generated.GENERATED_DIR_ENV: str(copy)}) as c:
        status = main([*CAMPAIGN, "--executor", "dask", "--scheduler", c.scheduler_address,
                       "--out", str(out)])
        err = capsys.readouterr().err
        assert status == EXIT_GENERATED_CODE, err
        assert len(err.strip().splitlines()) == 1, err
        assert f"its librabbit_model.so sha256 is {theirs}, this client's {ours}" in err, err
        assert not out.exists()
        with distributed.Client(c) as client:  # a worker that joined after the check
            with pytest.raises(GeneratedCodeMismatch, match=f"sha256 is {theirs}"):
                client.submit(checked_call, int, ours, "3").result(timeout=60)
            assert client.submit(checked_call, int, theirs, "3").result(timeout=60) == 3


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_an_unreachable_scheduler_is_refused_within_10_s(tmp_path):
    address = f"tcp://127.0.0.1:{free_port()}"  # nothing listens there
    out = tmp_path / "c"
    start = time.monotonic()
    done = subprocess.run([sys.executable, "-m", "rabbit_cbf", *CAMPAIGN, "--executor", "dask",
                           "--scheduler", address, "--out", str(out)],
                          env=child_env(), capture_output=True, text=True, timeout=60)
    elapsed = time.monotonic() - start
    assert done.returncode == EXIT_BAD_ARGS, done.stderr
    assert elapsed < 10, elapsed
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and f"cannot reach the Dask scheduler at {address}" in lines[0], \
        done.stderr
    assert not out.exists()


@pytest.mark.parametrize("extra, message", [
    (["--scheduler", "tcp://127.0.0.1:8786"], "--scheduler is a Dask cluster's: add "
                                              "--executor dask"),
    (["--scheduler-file", "s.json"], "--scheduler-file is a Dask cluster's"),
    (["--executor", "dask", "--scheduler", "tcp://h:1", "--scheduler-file", "s.json"],
     "give one of them"),
    (["--executor", "dask", "--scheduler-file", "missing.json"],
     "missing.json: no such file; start the scheduler first (dask scheduler "
     "--scheduler-file"),
])
@pytest.mark.parametrize("command", ["campaign", "robustness-map"])
def test_executor_options_that_do_not_go_together_are_refused(tmp_path, capsys, monkeypatch,
                                                              extra, message, command):
    monkeypatch.chdir(tmp_path)
    args = (CAMPAIGN[1:] if command == "campaign" else
            ["--x", "mass-scale=1:1.1:2", "--y", "friction-scale=1:1.1:2", "--seeds", "0"])
    assert main([command, *args, *extra, "--out", "out"]) == EXIT_BAD_ARGS
    err = capsys.readouterr().err
    assert message in err and len(err.strip().splitlines()) == 1, err
    assert not (tmp_path / "out").exists()


class TwiceExecutor:
    """An executor that gives every result twice (as a worker lost after its result was sent
    could): the campaign records each seed once."""

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return False

    def results(self, fn, tasks):
        return contextlib.nullcontext(run for task in tasks for run in (fn(task),) * 2)


def test_a_seed_an_executor_gives_twice_is_recorded_once(tmp_path):
    args = build_parser().parse_args(["campaign", "--seeds", "0-1", "--steps", "1", "--gaits",
                                      "nominal", "--estimator", "none", "--out", "x"])
    lines = []
    record = run_campaign(campaign_spec(args), tmp_path, progress=lines.append, figure=False,
                          jobs=TwiceExecutor())
    assert seeds_of(record) == [0, 1] and record["totals"]["runs"] == 2 and len(lines) == 2
