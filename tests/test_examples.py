"""Every examples/*.py runs, as a user would run it: a fresh interpreter, this checkout's
package, an output directory given as its argument, from an empty working directory that it
must leave empty (an example writes only under the directory it is given)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
EXAMPLES = sorted((ROOT / "examples").glob("*.py"))
TIMEOUT_S = 600
"""A hang guard, not a speed check: each example takes well under a minute alone (measured:
1-9 s in a fresh clone on a quiet machine, own_gait.py 31 s on a loaded one)."""


def test_there_are_examples():
    names = {p.stem for p in EXAMPLES}
    assert {"api_tour", "own_spacings", "torque_limit_study", "model_error_sweep", "own_gait",
            "read_campaign"} <= names, names


def run_example(example: Path, cwd: Path, out: Path) -> subprocess.CompletedProcess:
    """`python examples/NAME.py OUT` in `cwd`, importing this checkout's package."""
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(
        [str(ROOT), *filter(None, [os.environ.get("PYTHONPATH")])]), "MPLBACKEND": "Agg"}
    done = subprocess.run([sys.executable, str(example), str(out)], cwd=cwd, env=env,
                          capture_output=True, text=True, timeout=TIMEOUT_S)
    assert done.returncode == 0, f"{example.name} failed:\n{done.stdout}\n{done.stderr}"
    return done


@pytest.mark.slow
@pytest.mark.parametrize("example", EXAMPLES, ids=lambda p: p.name)
def test_example_runs(example, tmp_path):
    cwd, out = tmp_path / "cwd", tmp_path / "out"
    cwd.mkdir()
    done = run_example(example, cwd, out)
    assert done.stdout.strip(), f"{example.name} printed nothing"
    assert list(cwd.iterdir()) == [], f"{example.name} wrote outside its output directory"
    assert any(out.rglob("*")), f"{example.name} wrote nothing into its output directory"


@pytest.mark.slow
@pytest.mark.parametrize("name", ["model_error_sweep.py", "read_campaign.py"])
def test_a_campaign_example_runs_again_into_its_directory(name, tmp_path):
    """A newcomer reruns an example: its campaigns are resumed (nothing walked twice, the same
    table), not refused as a finished campaign in the way."""
    first = run_example(ROOT / "examples" / name, tmp_path, tmp_path / "out")
    again = run_example(ROOT / "examples" / name, tmp_path, tmp_path / "out")
    assert again.stdout.splitlines()[0] == first.stdout.splitlines()[0]
