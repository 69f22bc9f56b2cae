"""Progress of long work (`console.progress_bar`): on a terminal a tqdm bar with the runs'
tally and the failed runs written above it; in a log one line per run, as before."""

from __future__ import annotations

import fcntl
import os
import pty
import struct
import subprocess
import sys
import termios
from pathlib import Path

from rabbit_cbf.console import progress_bar
from rabbit_cbf.runs.campaign_record import RunProgress, totals

ROOT = Path(__file__).resolve().parents[1]


def run(seed: int, landed: int, steps: int = 4) -> dict:
    return {"seed": seed, "steps_landed": landed, "steps_tried": min(landed + 1, steps),
            "completed": landed == steps, "wall_time_s": 1.5,
            "failure_reason": None if landed == steps else "missed foothold"}


def updates(steps: int = 4) -> list[RunProgress]:
    runs = [run(0, 4), run(1, 2), run(2, 4)]
    return [RunProgress(r, i + 1, len(runs), 2.0 * (i + 1), steps, totals(runs[:i + 1], steps))
            for i, r in enumerate(runs)]


def test_a_runs_line_says_its_outcome_the_tally_and_the_eta():
    line = str(updates()[1])
    assert line == ("[2/3] seed 1: 2/3 steps landed (of 4), ended: missed foothold; 1.5 s; "
                    "so far 6/8 steps landed, 1 failure, 30.0 runs/min; ETA 2 s"), line
    assert str(updates()[2]).endswith("so far 10/12 steps landed, 1 failure, 30.0 runs/min; "
                                      "ETA done")


def test_in_a_log_every_run_is_one_line(capsys):
    with progress_bar("run", bar=False) as progress:
        for update in updates():
            progress(update)
    out, err = capsys.readouterr()
    assert out.splitlines() == [str(u) for u in updates()] and err == ""


def test_on_a_terminal_a_bar_counts_the_runs_and_writes_the_failures_above_it(capsys):
    with progress_bar("run", bar=True) as progress:
        for update in updates():
            progress(update)
    out, err = capsys.readouterr()
    assert out.splitlines() == [updates()[1].outcome]  # the failed run only
    last = err.replace("\r", "\n").strip().splitlines()[-1]
    assert "3/3" in last and "so far 10/12 steps landed, 1 failure" in last, err


def test_a_campaign_on_a_terminal_draws_the_bar(tmp_path):
    """The command itself, its stdout and stderr a pseudo-terminal."""
    leader, follower = pty.openpty()
    fcntl.ioctl(follower, termios.TIOCSWINSZ, struct.pack("HHHH", 40, 160, 0, 0))  # rows, cols
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(
        p for p in (str(ROOT), os.environ.get("PYTHONPATH")) if p)}
    child = subprocess.Popen(
        [sys.executable, "-m", "rabbit_cbf", "campaign", "--seeds", "0-1", "--steps", "1",
         "--gaits", "nominal", "--estimator", "none", "--jobs", "1", "--out",
         str(tmp_path / "c")], stdout=follower, stderr=follower, env=env)
    os.close(follower)
    shown = b""
    while True:
        try:
            chunk = os.read(leader, 4096)
        except OSError:  # (EIO: the child closed the terminal)
            break
        if not chunk:
            break
        shown += chunk
    assert child.wait(timeout=120) in (0, 1)
    text = shown.decode(errors="replace")
    assert "2/2" in text and "so far 2/2 steps landed, 0 failures" in text, text
    assert "[1/2]" not in text  # (the lines of a log: not on a terminal)
