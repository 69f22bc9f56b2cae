"""campaign.json read back and the campaign's output directory: a tampered or foreign record is
refused (one line naming the file, the run and the field), `--resume` refuses changed gait
files and sums the sessions' wall times, a new campaign clears only what the previous one
provably wrote, a dead campaign is reported as such and its workers die with it, and the seed
and step limits are a campaign's own, refused at once."""

from __future__ import annotations

import copy
import errno
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from rabbit_cbf.runs import campaign, campaign_output, campaign_record
from rabbit_cbf.files import outputs
from rabbit_cbf.runs.campaign import CampaignSpec, parse_seeds, run_campaign
from rabbit_cbf.runs.campaign_record import table_row
from rabbit_cbf.cli import main
from rabbit_cbf.gaits.gait import GAITS_DIR
from rabbit_cbf.files.outputs import LOCK_NAME
from rabbit_cbf.runs import ControllerSpec, TerrainSpec, WalkSpec
from rabbit_cbf.runs.spec import MAX_STEPS

REPO = Path(__file__).resolve().parents[1]
BASE = ["campaign", "--seeds", "0-1", "--steps", "2", "--gaits", "nominal", "--controller",
        "clf-cbf-qp", "--jobs", "1"]
"""2 seeds x 2 steps in this process (a few seconds)."""
NOMINAL = ControllerSpec("clf-cbf-qp", "nominal")


def nominal_walk(steps: int) -> WalkSpec:
    """The walk of `BASE`'s campaign (footholds, clf-cbf-qp with the nominal gait)."""
    return WalkSpec(TerrainSpec("footholds"), NOMINAL, steps=steps)


def _code(argv) -> int:
    """main's exit status, whether it returns it or argparse exits with it."""
    try:
        return main(argv)
    except SystemExit as exc:
        return exc.code


def _one_error_line(capsys) -> str:
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1, lines
    return lines[0]


@pytest.fixture(scope="module")
def finished(tmp_path_factory):
    """A finished campaign (BASE) and its campaign.json record."""
    out = tmp_path_factory.mktemp("finished")
    assert main([*BASE, "--out", str(out)]) in (0, 1)
    return json.loads((out / "campaign.json").read_text()), out


def _write(directory: Path, record: dict) -> bytes:
    directory.mkdir(parents=True, exist_ok=True)
    text = (json.dumps(record, indent=2) + "\n").encode()
    (directory / "campaign.json").write_bytes(text)
    return text


# --- a record read back --------------------------------------------------------------------
def _steps_landed_99(record):
    record["runs"][0]["steps_landed"] = 99


def _seed_twice(record):
    record["runs"].append(copy.deepcopy(record["runs"][0]))


def _runs_as_dict(record):
    record["runs"] = {str(r["seed"]): r for r in record["runs"]}


def _no_sim_time(record):
    del record["runs"][1]["sim_time_s"]


def _null_torque(record):
    record["runs"][0]["max_abs_torque"] = None


TAMPERED = [(_steps_landed_99, "runs[0] (seed 0): steps_landed 99 > steps_tried 2"),
            (_seed_twice, "runs[2] (seed 0): seed 0 is listed twice"),
            (_runs_as_dict, "runs is an object, expected a list"),
            (_no_sim_time, "runs[1].sim_time_s is missing"),
            (_null_torque, "runs[0].max_abs_torque is null, expected a finite number >= 0")]


@pytest.mark.parametrize("tamper, message", TAMPERED, ids=[t.__name__ for t, _ in TAMPERED])
def test_a_tampered_record_is_refused(finished, tmp_path, capsys, tamper, message):
    """--resume and campaign-table refuse an edited campaign.json with one line naming the
    file, the run and the field (exit 2), and leave it as it was."""
    record = copy.deepcopy(finished[0])
    tamper(record)
    out = tmp_path / "c"
    text = _write(out, record)
    file = out / "campaign.json"
    assert _code([*BASE, "--resume", "--out", str(out)]) == 2
    line = _one_error_line(capsys)
    assert f"{file}: {message}" in line and "edited or is damaged" in line
    assert file.read_bytes() == text and not (out / "campaign.png").exists()
    assert _code(["campaign-table", str(out)]) == 2
    line = _one_error_line(capsys)
    assert f"{file}: {message}" in line
    with pytest.raises(ValueError, match="edited or is damaged"):
        campaign_record.check_campaign_record(record, file)


def test_campaign_table_refuses_a_done_campaign_without_runs(finished, tmp_path, capsys):
    record = copy.deepcopy(finished[0])
    record["runs"] = []
    out = tmp_path / "empty"
    _write(out, record)
    assert _code(["campaign-table", str(out)]) == 2
    line = _one_error_line(capsys)
    assert str(out / "campaign.json") in line and "2 of the spec's 2 seeds have no run" in line


def test_the_untampered_record_passes_and_a_run_without_ticks_fits_the_table(finished):
    record, out = finished
    assert campaign_record.check_campaign_record(copy.deepcopy(record),
                                                 out / "campaign.json") == record
    assert list(record)[0] == "format" and record["format"] == outputs.CAMPAIGN_FORMAT
    # min F_n and max |t/n| are null for a run without ticks: the table says "-" for them.
    record = copy.deepcopy(record)
    for run in record["runs"]:
        run["min_normal_force_N"] = run["max_friction_ratio"] = None
    campaign_record.check_campaign_record(record, "x")
    cells = [c.strip() for c in table_row(record, "row").strip("|").split(" | ")]
    assert cells[6] == cells[7] == "-"


def test_a_foreign_campaign_json_is_refused_and_kept(finished, tmp_path, capsys):
    """A campaign.json without rabbit-cbf's format (an older version's, someone else's) is
    neither overwritten by a new campaign nor resumed nor tabled."""
    record = copy.deepcopy(finished[0])
    record.pop("format", None)
    out = tmp_path / "foreign"
    text = _write(out, record)
    for extra in ([], ["--resume"]):
        assert _code([*BASE, *extra, "--out", str(out)]) == 2
        line = _one_error_line(capsys)
        assert str(out / "campaign.json") in line and "not written by rabbit-cbf" in line
    assert _code(["campaign-table", str(out)]) == 2
    assert "not written by rabbit-cbf" in _one_error_line(capsys)
    assert (out / "campaign.json").read_bytes() == text
    assert sorted(p.name for p in out.iterdir()) == ["campaign.json"]  # nothing written


# --- provenance and timing -----------------------------------------------------------------
def test_the_spec_records_the_gait_files_it_reads():
    sha = campaign.file_sha256(GAITS_DIR / "nominal.json")
    nominal = CampaignSpec(nominal_walk(2), (0,)).record()
    assert nominal["inputs"] == {"nominal_gait": sha, "library": None, "crouch_library": None}
    library = CampaignSpec(WalkSpec(TerrainSpec("footholds"), steps=2), (0,)).record()
    assert library["inputs"]["library"] == library["library"]["sha256"] is not None
    assert library["inputs"]["crouch_library"] is None
    ceiling = CampaignSpec(WalkSpec(TerrainSpec("footholds", ceiling_height=1.39,
                                                ceiling_steps="random:3"), steps=9), (0,))
    assert ceiling.record()["inputs"]["crouch_library"] == campaign.file_sha256(
        campaign.CROUCH_LIBRARY_FILE)


def test_resume_refuses_a_changed_nominal_gait(tmp_path, monkeypatch, capsys):
    """The nominal gait rewritten (as `make gait` does) between the sessions: the resumed
    seeds would walk another gait, so --resume is refused, naming the file; restored, the
    campaign resumes."""
    gait = tmp_path / "nominal.json"
    shipped = (GAITS_DIR / "nominal.json").read_bytes()
    gait.write_bytes(shipped)
    monkeypatch.setattr("rabbit_cbf.gaits.gait.GAITS_DIR", tmp_path)  # its nominal.json
    out = tmp_path / "c"
    argv = ["campaign", "--seeds", "0", "--steps", "1", "--gaits", "nominal", "--jobs", "1",
            "--out", str(out)]
    assert main(argv) in (0, 1)
    capsys.readouterr()
    gait.write_bytes(shipped + b"\n")
    before = (out / "campaign.json").read_bytes()
    assert main([*argv, "--resume"]) == 2
    line = _one_error_line(capsys)
    assert "another nominal gait" in line and str(gait) in line
    assert "without --resume into a new --out" in line and "restore the file" in line
    assert (out / "campaign.json").read_bytes() == before
    gait.write_bytes(shipped)
    assert main([*argv, "--resume"]) in (0, 1)


def test_a_gait_file_changed_mid_campaign_stops_it(tmp_path, monkeypatch):
    """`make gait` while a campaign runs: the next run refuses to walk another gait version
    (InputChanged, naming the file), so one campaign.json never mixes two gaits."""
    gait = tmp_path / "nominal.json"
    gait.write_bytes((GAITS_DIR / "nominal.json").read_bytes())
    monkeypatch.setattr("rabbit_cbf.gaits.gait.GAITS_DIR", tmp_path)  # its nominal.json
    spec = CampaignSpec(WalkSpec(TerrainSpec("footholds"), ControllerSpec(gaits="nominal"),
                                 steps=1), seeds=(0,))
    inputs = spec.record()["inputs"]
    gait.write_bytes(gait.read_bytes() + b"\n")
    with pytest.raises(campaign.InputChanged, match=f"{gait}: sha256 .* recorded"):
        campaign.run_seed(spec, 0, inputs=inputs)


def test_a_no_op_resume_keeps_the_wall_time(finished, tmp_path):
    """Resuming a finished campaign runs nothing: the wall time stays the sum over both
    sessions, and the real-time factor is every run's simulated time over it."""
    record, out = finished
    again = tmp_path / "again"
    again.mkdir()
    shutil.copy(out / "campaign.json", again / "campaign.json")
    assert main([*BASE, "--resume", "--out", str(again)]) in (0, 1)
    resumed = json.loads((again / "campaign.json").read_text())
    assert resumed["runs"] == record["runs"] and resumed["runs_resumed"] == 2
    assert resumed["sessions"][:-1] == record["sessions"] and resumed["sessions"][-1]["runs"] == 0
    assert resumed["wall_time_s"] == pytest.approx(sum(s["wall_time_s"]
                                                       for s in resumed["sessions"]))
    assert resumed["wall_time_s"] >= record["wall_time_s"] > 0
    simulated = sum(r["sim_time_s"] for r in record["runs"])
    assert resumed["real_time_factor"] == pytest.approx(simulated / resumed["wall_time_s"])
    assert resumed["real_time_factor"] > 0


def test_an_interrupted_and_resumed_campaign_sums_its_sessions(tmp_path):
    spec = CampaignSpec(nominal_walk(1), (0, 1))

    def interrupt(line):
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        run_campaign(spec, tmp_path, jobs=1, progress=interrupt, figure=False)
    first = json.loads((tmp_path / "campaign.json").read_text())
    resumed = run_campaign(spec, tmp_path, jobs=1, progress=None, figure=False,
                           existing="resume")
    assert [s["runs"] for s in resumed["sessions"]] == [1, 1]
    assert resumed["sessions"][0] == first["sessions"][0]
    assert resumed["wall_time_s"] == pytest.approx(first["wall_time_s"]
                                                   + resumed["sessions"][1]["wall_time_s"])
    assert resumed["real_time_factor"] == pytest.approx(
        sum(r["sim_time_s"] for r in resumed["runs"]) / resumed["wall_time_s"])


# --- the output directory ------------------------------------------------------------------
def test_a_new_campaign_clears_the_old_campaigns_outputs(tmp_path, capsys):
    """A campaign replacing another (--force) removes the previous campaign.png and each kept
    walk of the previous campaign's seeds it can prove rabbit-cbf wrote; foreign files and a
    walk that is not the previous campaign's (a user's own `walk --out OUT/runs/seed_7`) are
    kept, and what it keeps of the previous seeds is said."""
    out = tmp_path / "c"
    assert main([*BASE, "--keep-runs", "--out", str(out)]) in (0, 1)
    runs = out / "runs"
    assert (out / "campaign.png").is_file() and (runs / "seed_0" / "summary.json").is_file()
    (runs / "seed_1" / "notes.txt").write_text("mine")
    users = runs / "seed_7"
    shutil.copytree(runs / "seed_0", users)  # a marked walk, but not the campaign's
    (runs / "README").write_text("mine too")
    capsys.readouterr()
    record = run_campaign(CampaignSpec(nominal_walk(1), (3,)), out, jobs=1,
                          figure=False, progress=None, existing="replace")
    assert not (out / "campaign.png").exists() and not (runs / "seed_0").exists()
    assert sorted(p.name for p in (runs / "seed_1").iterdir()) == [LOCK_NAME, "notes.txt"]
    assert (users / "summary.json").is_file() and (users / "trajectory.npz").is_file()
    assert (runs / "README").read_text() == "mine too"
    err = capsys.readouterr().err
    assert "seed_1" in err and "notes.txt" in err and "seed_7" not in err
    assert record["files"] == ["campaign.json"] and [r["seed"] for r in record["runs"]] == [3]


def test_a_foreign_walk_in_a_previous_seeds_directory_is_kept(tmp_path, capsys):
    """runs/seed_0 of the previous campaign holding a summary.json rabbit-cbf did not write:
    kept, and said so."""
    out = tmp_path / "c"
    assert main([*BASE, "--keep-runs", "--out", str(out)]) in (0, 1)
    foreign = out / "runs" / "seed_0" / "summary.json"
    foreign.write_text('{"not": "rabbit-cbf"}')
    capsys.readouterr()
    run_campaign(CampaignSpec(nominal_walk(1), (3,)), out, jobs=1, figure=False,
                 progress=None, existing="replace")
    assert foreign.read_text() == '{"not": "rabbit-cbf"}'
    assert "seed_0" in capsys.readouterr().err


def test_a_dead_campaigns_temporary_files_are_reclaimed(tmp_path):
    out = tmp_path / "c"
    out.mkdir()
    for name in (".campaign.json.4242.tmp", ".campaign.4242.tmp.json", ".campaign.4242.tmp.png"):
        (out / name).write_text("half written")
    (out / ".notes.4242.tmp").write_text("not the campaign's")
    run_campaign(CampaignSpec(nominal_walk(1), (0,)), out, jobs=1, figure=False,
                 progress=None)
    assert sorted(p.name for p in out.iterdir()) == [".notes.4242.tmp", LOCK_NAME,
                                                    "campaign.json"]


def test_a_campaign_that_could_not_write_is_not_reported_running(tmp_path, monkeypatch,
                                                                 capsys):
    """campaign.json can no longer be written (disk full): the campaign stops with the error;
    its last record says "running", and campaign-table says no process holds it; --resume
    finishes it."""
    real, calls = campaign.write_json_atomically, []

    def disk_full_after_the_first(path, record):
        calls.append(record["status"])
        if len(calls) > 1:
            raise OSError(errno.ENOSPC, "No space left on device")
        real(path, record)

    monkeypatch.setattr(campaign, "write_json_atomically", disk_full_after_the_first)
    spec = CampaignSpec(nominal_walk(2), (0, 1))
    out = tmp_path / "c"
    with pytest.raises(OSError, match="No space left"):
        run_campaign(spec, out, jobs=1, figure=False, progress=None)
    assert json.loads((out / "campaign.json").read_text())["status"] == "running"
    assert main(["campaign-table", str(out)]) == 2
    line = _one_error_line(capsys)
    assert "says 'running' but no rabbit-cbf process holds" in line and "--resume" in line
    # While a campaign holds the directory, a running campaign is just not done yet.
    with campaign_output.campaign_directory(out):
        assert main(["campaign-table", str(out)]) == 2
        line = _one_error_line(capsys)
        assert "'running', not done" in line and "no rabbit-cbf process" not in line
    monkeypatch.setattr(campaign, "write_json_atomically", real)
    assert run_campaign(spec, out, jobs=1, figure=False, progress=None,
                        existing="resume")["status"] == "done"


def _workers(parent: int) -> list[int]:
    """The pool workers among `parent`'s child processes (from /proc)."""
    found = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
            cmdline = (stat.parent / "cmdline").read_bytes()
        except (OSError, IndexError):
            continue
        if int(fields[1]) == parent and b"spawn_main" in cmdline:
            found.append(int(stat.parent.name))
    return found


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except (OSError, IndexError):
        return False
    return state not in ("Z", "X")


@pytest.mark.slow
@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
def test_a_killed_campaign_takes_its_workers_with_it(tmp_path, capsys):
    """kill -9 of a campaign while its workers walk: no worker is left walking, and an
    immediate --resume --keep-runs finishes the campaign."""
    out = tmp_path / "k"
    argv = ["campaign", "--seeds", "0-3", "--steps", "20", "--jobs", "2", "--keep-runs",
            "--out", str(out)]
    proc = subprocess.Popen([sys.executable, "-m", "rabbit_cbf", *argv], cwd=REPO,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    workers: list[int] = []
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and proc.poll() is None:
            workers = _workers(proc.pid)
            if (len(workers) == 2 and (out / "campaign.json").is_file()
                    and all((out / "runs" / f"seed_{s}").is_dir() for s in (0, 1))):
                break
            time.sleep(0.05)
        else:
            pytest.fail("the campaign's workers did not start walking")
        time.sleep(0.5)  # mid-walk
        workers = _workers(proc.pid)
    finally:
        proc.kill()
        proc.wait()
    time.sleep(2)
    alive = [pid for pid in workers if _alive(pid)]
    for pid in alive:  # (left by a campaign whose workers outlive it)
        os.kill(pid, signal.SIGKILL)
    assert len(workers) == 2 and not alive
    assert json.loads((out / "campaign.json").read_text())["status"] == "running"
    assert main(["campaign-table", str(out)]) == 2
    assert "no rabbit-cbf process holds" in _one_error_line(capsys)
    assert main([*argv, "--resume"]) in (0, 1)
    record = json.loads((out / "campaign.json").read_text())
    assert record["status"] == "done" and [r["seed"] for r in record["runs"]] == [0, 1, 2, 3]
    for seed in range(4):
        assert (out / "runs" / f"seed_{seed}" / "summary.json").is_file()


# --- the limits ----------------------------------------------------------------------------
HUGE_SEEDS = """
import json, sys, time, tracemalloc
import rabbit_cbf.runs.campaign
from rabbit_cbf.cli import main
tracemalloc.start()
start = time.perf_counter()
try:
    code = main(["campaign", "--seeds", "0-99999999", "--out", sys.argv[1]])
except SystemExit as exc:
    code = exc.code
print(json.dumps({"code": code, "seconds": time.perf_counter() - start,
                  "peak_bytes": tracemalloc.get_traced_memory()[1]}))
"""


def test_a_huge_seed_range_is_refused_at_once(tmp_path):
    """`--seeds 0-99999999` is refused before the range is expanded: in well under a second,
    with no memory to speak of (run in a child process limited to 1 GiB of data)."""
    import resource

    def limit():
        resource.setrlimit(resource.RLIMIT_DATA, (2**30, 2**30))

    done = subprocess.run([sys.executable, "-c", HUGE_SEEDS, str(tmp_path / "c")], cwd=REPO,
                          capture_output=True, text=True, timeout=60, preexec_fn=limit)
    assert done.returncode == 0, done.stderr[-2000:]
    result = json.loads(done.stdout.strip().splitlines()[-1])
    assert result["code"] == 2 and result["seconds"] < 1.0
    assert result["peak_bytes"] < 20 * 2**20
    assert f"at most {campaign.MAX_SEEDS}" in done.stderr
    assert "split a bigger study" in done.stderr
    assert not (tmp_path / "c").exists()


def test_the_seed_count_is_capped(capsys):
    cap = campaign.MAX_SEEDS
    assert len(parse_seeds(f"0-{cap - 1}")) == cap
    for text in (f"0-{cap}", f"5 0-{cap - 1}"):
        with pytest.raises(ValueError, match=f"{cap + 1} seeds; a campaign runs at most {cap}"):
            parse_seeds(text)
    with pytest.raises(ValueError, match=f"at most {cap}"):
        CampaignSpec(WalkSpec(TerrainSpec("footholds"), steps=30), range(10**12))
    # Joined --seeds tokens, each within the cap, together over it.
    assert _code(["campaign", "--seeds", f"0-{cap - 1}", f"{cap}", "--out",
                  "/tmp/never-written"]) == 2
    assert f"at most {cap}" in capsys.readouterr().err


@pytest.mark.slow
def test_ten_thousand_seeds_are_checked_in_seconds():
    """The spec's pre-check of every seed (under a random ceiling, so with the crouched
    planner) is cheap: the planner is checked once per distinct run of steps under something,
    not once per seed. (An alarm stops a slow check.)"""

    def too_slow(signum, frame):
        raise TimeoutError("the pre-check of 10,000 seeds took more than 30 s")

    previous = signal.signal(signal.SIGALRM, too_slow)
    signal.alarm(30)
    try:
        start = time.perf_counter()
        spec = CampaignSpec(WalkSpec(TerrainSpec("footholds", ceiling_height=1.39,
                                                 ceiling_steps="random:3"), steps=30),
                            tuple(range(10_000)))
        elapsed = time.perf_counter() - start
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, previous)
    assert len(spec.seeds) == 10_000 and elapsed < 15.0  # measured 3.5 s on 2 busy cores
    with pytest.raises(ValueError, match="lowest passable"):
        CampaignSpec(WalkSpec(TerrainSpec("footholds", ceiling_height=1.2,
                                          ceiling_steps="random:3"), steps=9),
                     tuple(range(50)))


def test_campaign_steps_limit_is_the_campaigns(tmp_path, capsys):
    """A campaign's walks are held in memory: --steps above runs.spec.MAX_STEPS is refused with a
    campaign's reason, not the API's "give out=" advice."""
    assert main(["campaign", "--seeds", "0", "--steps", "5000", "--out",
                 str(tmp_path / "c")]) == 2
    line = _one_error_line(capsys)
    assert f"must be in [1, {MAX_STEPS}] for a campaign, got 5000" in line
    assert "a campaign's walks are held in memory" in line and "out=" not in line
    assert not (tmp_path / "c").exists()
