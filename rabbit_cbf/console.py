"""Progress and messages on the console that never end a run.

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
