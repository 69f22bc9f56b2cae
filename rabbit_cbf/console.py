"""Progress and messages on the console that never end a run, and how they name a step.

One step numbering everywhere: a step is named by its index, from 0. summary.json's
steps[].index, failure_record.step and planner[].step, the failure messages ("... (step 3,
t = ... s)"), `--ceiling-steps`, the figures (step_lengths.png's axis, the stick figure's
labels, the GIF's title) and the console all give step 3 for the fourth step; the console
adds the count for a reader counting from 1: "step 3 (4 of 30)" (`step_label`).

A reader that goes away (`rabbit-cbf walk ... | head -1`: EPIPE) stops the printing, not the
walk or the campaign: the stream's file descriptor is pointed at /dev/null, so later lines
(and the interpreter's flush at exit) go nowhere, and the command writes its files and exits
with its own status.

Long work (a campaign's runs, a map's points) reports through `progress_bar`: on a terminal
a tqdm bar (count, rate, ETA, and what the runs so far landed), with the runs that failed
written above it; in a log (stdout or stderr not a terminal), one line per run.
"""

from __future__ import annotations

import contextlib
import os
import sys


def say(*values, file=None) -> None:
    """print(*values, file=file or sys.stdout, flush=True), surviving a closed reader."""
    stream = sys.stdout if file is None else file
    try:
        print(*values, file=stream, flush=True)
    except BrokenPipeError:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, stream.fileno())
        os.close(devnull)


def step_label(index: int, steps: int, aligned: bool = False) -> str:
    """The console's name of step `index` (from 0) of a walk of `steps`: "step 3 (4 of 30)"
    (module docstring). aligned: pad both numbers to the width of `steps` (a column of
    steps)."""
    w = len(str(steps)) if aligned else 0
    return f"step {index:>{w}} ({index + 1:>{w}} of {steps})"


def on_a_terminal() -> bool:
    """Are both the messages (stdout) and a progress bar (stderr) on a terminal?"""
    return all(stream is not None and stream.isatty() for stream in (sys.stdout, sys.stderr))


@contextlib.contextmanager
def progress_bar(unit: str, total: int | None = None, bar: bool | None = None):
    """A progress callback for long work, one call per finished item (module docstring):
    `with progress_bar("run") as progress: ...; progress(update)`. `update` is the item's
    line (str() of it), optionally with a `total` (items this session), a `tally` (shown on
    the bar) and `failed` (also written above the bar). bar: draw a tqdm bar on stderr
    (default: `on_a_terminal()`); otherwise every update's line is said."""
    if not (on_a_terminal() if bar is None else bar):
        yield say
        return
    from tqdm import tqdm

    with tqdm(total=total, unit=unit, dynamic_ncols=True, file=sys.stderr) as shown:
        def progress(update) -> None:
            if getattr(update, "total", None) is not None and shown.total != update.total:
                shown.total = update.total
            if getattr(update, "failed", True):  # (a run's outcome: the bar has the rest)
                shown.write(str(getattr(update, "outcome", update)), file=sys.stdout)
            tally = getattr(update, "tally", None)
            if tally is not None:
                shown.set_postfix_str(tally, refresh=False)
            shown.update(1)

        yield progress
