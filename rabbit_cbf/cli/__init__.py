"""Command line: `rabbit-cbf <command>` (also `python -m rabbit_cbf`).

`rabbit-cbf COMMAND --help` gives a command's options; docs/cli.md has them all (written from
this parser by `python -m rabbit_cbf.cli.reference --out docs/cli.md`).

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
    from rabbit_cbf.cli import maps, tools, walks

    parser = argparse.ArgumentParser(prog="rabbit-cbf", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    # argparse lists the commands below from the subparsers themselves, each with its help:
    # the list cannot drift from what the parser accepts.
    sub = parser.add_subparsers(dest="command", required=True, title="commands",
                                metavar="COMMAND")
    walks.add_commands(sub)
    maps.add_commands(sub)
    tools.add_commands(sub)
    return parser


def _subcommands_action(parser: argparse.ArgumentParser):
    (sub,) = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
    return sub


def commands(parser: argparse.ArgumentParser | None = None) -> dict[str, str]:
    """{command name: its one-line help}, in the order `rabbit-cbf --help` lists them, read
    from `parser`'s subcommands (default: `build_parser()`)."""
    sub = _subcommands_action(parser or build_parser())
    return {choice.dest: choice.help or "" for choice in sub._choices_actions}


def command_parsers(parser: argparse.ArgumentParser) -> dict[str, argparse.ArgumentParser]:
    """{command name: its own parser} of `parser` (`rabbit-cbf NAME --help` prints its help)."""
    return dict(_subcommands_action(parser).choices)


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
