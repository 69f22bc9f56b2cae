"""The documentation is true: the README is a front door (at most 200 lines), every Python
block of README.md and docs/*.md is (part of) an example that tests/test_examples.py runs,
every `rabbit-cbf` command of the README parses with the real parser and is run here verbatim,
docs/cli.md is what the parser says today, and `rabbit-cbf --help` lists every command."""

from __future__ import annotations

import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

from rabbit_cbf.cli import build_parser, commands, main
from rabbit_cbf.cli.reference import COMMAND as REFERENCE_COMMAND, cli_reference

ROOT = Path(__file__).resolve().parent.parent
README = ROOT / "README.md"
DOCS = sorted((ROOT / "docs").glob("*.md"))
EXAMPLES = {p.name: p.read_text() for p in sorted((ROOT / "examples").glob("*.py"))}
README_MAX_LINES = 200


def code_blocks(text: str, language: str) -> list[str]:
    """The bodies of the fenced ```language blocks of a markdown text."""
    return re.findall(rf"^```{language}\n(.*?)^```$", text, flags=re.S | re.M)


def shell_commands(text: str, program: str) -> list[str]:
    """Every line of the ```sh blocks that runs `program`, without its trailing comment."""
    lines = [line.split("  #")[0].strip() for block in code_blocks(text, "sh")
             for line in block.splitlines()]
    return [line for line in lines if line.startswith(program + " ")]


def test_code_blocks_and_commands_are_found():
    text = "```sh\nrabbit-cbf walk --out x   # a walk\nmake demo\n```\n```python\nx = 1\n```\n"
    assert shell_commands(text, "rabbit-cbf") == ["rabbit-cbf walk --out x"]
    assert code_blocks(text, "python") == ["x = 1\n"]


def test_readme_is_a_front_door():
    lines = README.read_text().splitlines()
    assert len(lines) <= README_MAX_LINES, f"README.md has {len(lines)} lines"


def test_readme_has_one_place_for_the_headline_results():
    text = README.read_text()
    start, end = "<!-- results:headline:start -->", "<!-- results:headline:end -->"
    assert text.count(start) == 1 and text.count(end) == 1
    assert text.index(start) < text.index(end)


@pytest.mark.parametrize("doc", [README, *DOCS], ids=lambda p: p.relative_to(ROOT).as_posix())
def test_no_reference_a_user_cannot_follow(doc):
    """No DESIGN.md (not shipped) and no issue numbers (the tracker is not public)."""
    text = doc.read_text()
    assert not re.search(r"DESIGN\.md|\bissues? ?#?\d", text, flags=re.I), doc.name


@pytest.mark.parametrize("doc", [README, *DOCS], ids=lambda p: p.relative_to(ROOT).as_posix())
def test_every_python_block_is_an_example(doc):
    for block in code_blocks(doc.read_text(), "python"):
        assert any(block in source for source in EXAMPLES.values()), (
            f"{doc.name}: this block is in no examples/*.py (copy it there whole, so "
            f"tests/test_examples.py runs it):\n{block}")


@pytest.mark.parametrize("doc", [README, *DOCS], ids=lambda p: p.relative_to(ROOT).as_posix())
def test_every_relative_link_resolves(doc):
    targets = re.findall(r"\]\(([^)#\s]+)[^)]*\)", doc.read_text())
    missing = [t for t in targets if "://" not in t and not (doc.parent / t).exists()]
    assert missing == [], f"{doc.relative_to(ROOT)} links to missing {missing}"


README_COMMANDS = shell_commands(README.read_text(), "rabbit-cbf")


README_PROGRAMS = ("make", "rabbit-cbf", "python -m gaitopt.design")
"""What the README's shell lines may run: make targets, `rabbit-cbf` (each line parsed and
run below) and the gait design (its own test runs it)."""


def test_every_readme_shell_line_is_one_the_tests_know():
    lines = [line.split("  #")[0].strip() for block in code_blocks(README.read_text(), "sh")
             for line in block.splitlines() if line.strip()]
    unknown = [line for line in lines
               if not any(line.startswith(program + " ") for program in README_PROGRAMS)]
    assert unknown == [], f"README shell lines no test parses or runs: {unknown}"


def test_the_readme_gives_commands():
    assert len(README_COMMANDS) >= 4, README_COMMANDS


DOC_COMMANDS = sorted({line for doc in DOCS for line in shell_commands(doc.read_text(),
                                                                        "rabbit-cbf")})


@pytest.mark.parametrize("line", sorted(set(README_COMMANDS) | set(DOC_COMMANDS)))
def test_documented_command_parses(line):
    args = build_parser().parse_args(shlex.split(line)[1:])
    assert callable(args.run)


GAIT_DESIGN_COMMANDS = shell_commands(README.read_text(), "python -m gaitopt.design")
"""The README's gait design: run verbatim by `test_readme_commands_run_verbatim` (an IPOPT
design at the full grid: about 30 s on a quiet machine)."""


@pytest.mark.slow
def test_readme_commands_run_verbatim(tmp_path, monkeypatch):
    """Every command line of the README but `make`'s, in order, from a directory of its own:
    the gait design (`python` is this interpreter) and every `rabbit-cbf` line, each exits
    0; the walk of the designed gait reads the file the design wrote."""
    monkeypatch.chdir(tmp_path)
    assert [shlex.split(c)[:3] for c in GAIT_DESIGN_COMMANDS] == [
        ["python", "-m", "gaitopt.design"]]
    for design in GAIT_DESIGN_COMMANDS:
        done = subprocess.run([sys.executable, *shlex.split(design)[1:]], capture_output=True,
                              text=True, timeout=600)
        assert done.returncode == 0, f"{design}\n{done.stdout}\n{done.stderr}"
    for line in README_COMMANDS:
        assert main(shlex.split(line)[1:]) == 0, line


README_MAKE_TARGETS = sorted({line.split()[1] for line in shell_commands(README.read_text(),
                                                                          "make")})


def test_the_readmes_make_targets_are_run_by_a_test():
    """`make test` is what CI runs; `make demo` is run by the next test."""
    assert README_MAKE_TARGETS == ["demo", "test"], README_MAKE_TARGETS


@pytest.mark.slow
def test_make_demo_runs_and_says_what_it_showed(tmp_path):
    """`make demo` into a directory of its own (OUT=): it exits 0 (the paper's method ending
    early is said, not an error), writes the outputs the README describes, and its last line
    says what it showed and where to look. The venv is taken as it is (-o: not rebuilt)."""
    done = subprocess.run(["make", "-s", "-o", ".venv/.installed", "demo", f"OUT={tmp_path}"],
                          cwd=ROOT, capture_output=True, text=True, timeout=900)
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-3000:]
    last = done.stdout.strip().splitlines()[-1]
    assert last.startswith("demo: done.") and "ended early" in last, last
    assert f"Open {tmp_path}/demo/footholds/step_lengths.png first" in last, last
    for path in ("footholds/walk.gif", "footholds/step_lengths.png", "footholds/summary.json",
                 "seeds/step_lengths_seeds.png", "nominal/summary.json"):
        assert (tmp_path / "demo" / path).is_file(), path
    described = README.read_text()
    for name in ("walk.gif", "step_lengths.png", "stick_figure.png", "step_lengths_seeds.png"):
        assert f"`{name}`" in described, name


def test_cli_reference_is_current():
    assert (ROOT / "docs" / "cli.md").read_text() == cli_reference(), (
        f"docs/cli.md is out of date: run {REFERENCE_COMMAND}")


def test_cli_reference_holds_every_commands_help(capsys, monkeypatch):
    """Each command's section is its `--help` as the command line prints it (at the
    reference's width), so every option of every command is in docs/cli.md."""
    from rabbit_cbf.cli.reference import WIDTH

    text = cli_reference()
    monkeypatch.setenv("COLUMNS", str(WIDTH + 2))
    for name in commands():
        with pytest.raises(SystemExit):
            main([name, "--help"])
        shown = capsys.readouterr().out.rstrip()
        shown = re.sub(r"the CPU count, \d+\)", "the CPU count)", shown)
        assert f"## rabbit-cbf {name}\n" in text and shown in text, name
    assert "--spacings" in text and "--mass-scale" in text and "--seeds" in text


def test_help_lists_every_command(capsys):
    with pytest.raises(SystemExit) as exit_:
        main(["--help"])
    assert exit_.value.code == 0
    text = capsys.readouterr().out
    section = text[text.index("\ncommands:\n"):]
    listed = re.findall(r"^    (\S+)", section, flags=re.M)
    assert listed == list(commands()), listed
    assert {"walk", "rerun", "campaign", "campaign-table", "step-lengths", "fig5", "model",
            "library-check", "convention", "bench", "compare-simulators",
            "bench-model"} <= set(listed)
    for name in listed:  # each one listed is a command the parser takes
        with pytest.raises(SystemExit) as exit_:
            main([name, "--help"])
        assert exit_.value.code == 0, name
    with pytest.raises(SystemExit) as exit_:
        main(["no-such-command"])
    assert exit_.value.code == 2
