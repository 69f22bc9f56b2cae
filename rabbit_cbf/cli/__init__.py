"""Command line: `rabbit-cbf <command>` (also `python -m rabbit_cbf`).

Commands available now:
  walk         simulate a walk, write summary.json, trajectory.npz and figures
  campaign     one foothold walk per seed in worker processes, write campaign.json and .png
  model        print the compiled model's key numbers and draw the angle convention (the demo)
  step-lengths foothold walks for several seeds and their step lengths (paper Fig. 6)
  library-check the gait library: its grid figure, and random off-grid step pairs walked
               with and without barriers (landing errors)
  convention   draw the angle-convention figure
  bench        time the clf-qp control tick against a naive baseline, write bench.json
  bench-model  per-call time of each generated function called from Python
  compare-simulators  the nominal walks in the hybrid simulator and in MuJoCo (a figure)

Exit status (every command):
  0    done (a walk completed, every campaign run completed, no constraint violated)
  1    a walk ended early, or the head went through a ceiling or an obstacle
  2    bad input: an option, a value, or an output path that cannot be written
       (one line on stderr says which, before anything is simulated)
  3    the generated code is missing or stale (the message gives `make codegen`)
  130  interrupted (Ctrl-C or SIGTERM): the partial run is written whole
"""

from __future__ import annotations

import argparse
import shlex
import signal
import sys
import threading

from rabbit_cbf.console import say

EXIT_OK, EXIT_FAILED, EXIT_BAD_ARGS, EXIT_GENERATED_CODE = 0, 1, 2, 3
EXIT_INTERRUPTED = 130
"""Ctrl-C (128 + SIGINT, the shell's convention); a campaign keeps its finished runs."""


def build_parser() -> argparse.ArgumentParser:
    """The `rabbit-cbf` parser: every subcommand (`walks`, then `tools`), each with its `run`."""
    from rabbit_cbf.cli import tools, walks

    parser = argparse.ArgumentParser(prog="rabbit-cbf", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="command", required=True)
    walks.add_commands(sub)
    tools.add_commands(sub)
    return parser


def _terminate_as_interrupt(signum, frame):
    raise KeyboardInterrupt


def main(argv: list[str] | None = None) -> int:
    if (threading.current_thread() is threading.main_thread()
            and signal.getsignal(signal.SIGTERM) is signal.SIG_DFL):
        # SIGTERM outside a walk's own handlers ends the command like Ctrl-C (exit 130).
        signal.signal(signal.SIGTERM, _terminate_as_interrupt)
    parser = build_parser()
    argv = sys.argv[1:] if argv is None else list(argv)
    args = parser.parse_args(argv)  # exits with status 2 on bad arguments
    args.command_line = shlex.join(["rabbit-cbf", *argv])  # recorded by campaign
    from rabbit_cbf.errors import GaitFileError, GeneratedCodeError

    try:
        return args.run(args)
    except GaitFileError as exc:  # a broken or missing nominal gait: bad input, one line
        say(f"rabbit-cbf {args.command}: error: {exc}", file=sys.stderr)
        return EXIT_BAD_ARGS
    except GeneratedCodeError as exc:
        say(f"rabbit-cbf: error: {exc}", file=sys.stderr)
        return EXIT_GENERATED_CODE
    except KeyboardInterrupt:  # before a walk's own handlers, or a second Ctrl-C
        say(f"rabbit-cbf {args.command}: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    except OSError as exc:  # an output path that cannot be written, a file that went away
        detail = exc.strerror or str(exc)
        if exc.filename:
            detail = f"{exc.filename}: {detail}"
        say(f"rabbit-cbf {args.command}: error: {detail}", file=sys.stderr)
        return EXIT_BAD_ARGS
