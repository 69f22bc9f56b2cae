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
"""

from __future__ import annotations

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
