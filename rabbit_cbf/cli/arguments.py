"""Argument types shared by the subcommands (--out paths, positive counts, --seeds lists)
and the one-line report of a bad input (exit status 2)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from rabbit_cbf.cli import EXIT_BAD_ARGS
from rabbit_cbf.console import say


def out_path(text: str) -> Path:
    """--out: a non-empty path (an empty one would silently mean the working directory)."""
    from rabbit_cbf.files.outputs import check_out_path

    try:
        return check_out_path(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}") from None
    if value <= 0:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {value}")
    return value


class JoinSeeds(argparse.Action):
    """--seeds A-B C D,E: the tokens joined and parsed once (`campaign.parse_seeds`: each seed
    once, at most `campaign.MAX_SEEDS`, counted before any range is expanded)."""

    def __call__(self, parser, namespace, values, option_string=None):
        from rabbit_cbf.runs.campaign import parse_seeds

        try:
            seeds = parse_seeds(" ".join(values))
        except ValueError as exc:
            parser.error(f"argument --seeds: {exc}")
        setattr(namespace, self.dest, seeds)


def bad_input(command: str, exc: ValueError) -> int:
    say(f"rabbit-cbf {command}: error: {exc}", file=sys.stderr)
    return EXIT_BAD_ARGS

