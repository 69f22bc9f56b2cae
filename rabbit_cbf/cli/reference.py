"""docs/cli.md, the command-line reference, written from the `rabbit-cbf` parser itself:

    python -m rabbit_cbf.cli.reference --out docs/cli.md     (or without --out: to stdout)

Every command's `--help`, as `rabbit-cbf COMMAND --help` prints it, at a fixed width of
`WIDTH` columns. tests/test_docs.py checks the committed file equals what this writes, so a
new option shows up there or the test says to rerun this.
"""

from __future__ import annotations

import argparse
import os
import re
import sys
from contextlib import contextmanager
from pathlib import Path

from rabbit_cbf.cli import build_parser, command_parsers, commands

WIDTH = 100
"""Columns of the help text (argparse reads $COLUMNS; a terminal's own width would make the
file depend on who ran this)."""

COMMAND = "python -m rabbit_cbf.cli.reference --out docs/cli.md"

MACHINE_DEPENDENT = (
    # `campaign --jobs` defaults to this machine's CPU count and its help says the number.
    (re.compile(r"the CPU count, \d+\)"), "the CPU count)"),
)
"""(pattern, replacement) for help text that depends on the machine it is printed on."""


@contextmanager
def _columns(width: int):
    old = os.environ.get("COLUMNS")
    os.environ["COLUMNS"] = str(width + 2)  # argparse wraps at $COLUMNS - 2
    try:
        yield
    finally:
        if old is None:
            del os.environ["COLUMNS"]
        else:
            os.environ["COLUMNS"] = old


def _help_text(parser: argparse.ArgumentParser) -> str:
    text = parser.format_help().rstrip() + "\n"
    for pattern, replacement in MACHINE_DEPENDENT:
        text = pattern.sub(replacement, text)
    return text


def cli_reference() -> str:
    """docs/cli.md's text: the top-level help, then one section per command (in the order
    `rabbit-cbf --help` lists them), each its one-line help and its whole `--help`."""
    parser = build_parser()
    parsers = command_parsers(parser)
    with _columns(WIDTH):
        parts = ["# Command-line reference\n",
                 f"Written from the parser by `{COMMAND}`; do not edit by hand (a test "
                 "checks this file is current).\n",
                 "Commands: " + ", ".join(f"[`{name}`](#rabbit-cbf-{name})"
                                          for name in commands(parser)) + ".\n",
                 "## rabbit-cbf\n", "```text\n" + _help_text(parser) + "```\n"]
        for name, line in commands(parser).items():
            parts += [f"## rabbit-cbf {name}\n", f"{line[0].upper()}{line[1:]}.\n",
                      "```text\n" + _help_text(parsers[name]) + "```\n"]
    return "\n".join(parts)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m rabbit_cbf.cli.reference",
                                     description="Write docs/cli.md from the rabbit-cbf parser.")
    parser.add_argument("--out", type=Path, default=None,
                        help="the file to write (default: print to stdout)")
    args = parser.parse_args(argv)
    text = cli_reference()
    if args.out is None:
        sys.stdout.write(text)
    else:
        args.out.write_text(text)
        print(f"reference: wrote {args.out} ({len(commands())} commands)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
