"""Bad input and missing or stale generated code give clear errors (messages matched)."""

from __future__ import annotations

import json
import re
import shutil
import tomllib
from pathlib import Path

import numpy as np
import pytest

import rabbit_cbf as rc
from rabbit_cbf.model import generated


def test_wrong_shape_is_refused(robot):
    with pytest.raises(ValueError, match=r"q must have shape \(5,\), got \(7,\)"):
        robot.mass_matrix(np.zeros(7))
    with pytest.raises(ValueError, match=r"dq must have shape \(5,\), got \(5, 1\)"):
        robot.bias(np.zeros(5), np.zeros((5, 1)))
    with pytest.raises(ValueError, match=r"q_minus must have shape \(5,\), got \(\)"):
        robot.impact(0.0, np.zeros(5))


def test_non_finite_state_is_refused(robot):
    q = np.zeros(5)
    q[2] = np.nan
    with pytest.raises(ValueError, match=r"q must be finite, got NaN or inf at index \[2\]"):
        robot.points(q)
    with pytest.raises(ValueError, match=r"dq must be finite, got NaN or inf at index \[0, 4\]"):
        robot.friction([np.inf, 0, 0, 0, -np.inf])


def test_missing_generated_dir(tmp_path):
    missing = tmp_path / "generated"
    with pytest.raises(rc.MissingGeneratedCode,
                       match=re.escape(f"{missing} does not exist; run: make codegen")):
        rc.Rabbit(generated_dir=missing)


def test_missing_manifest(tmp_path):
    (tmp_path / "generated").mkdir()
    with pytest.raises(rc.MissingGeneratedCode, match=r"manifest\.json does not exist; run: "
                       r"make codegen"):
        generated.load(tmp_path / "generated")


@pytest.fixture
def tree_copy(tmp_path):
    """A copy of the codegen inputs and of generated/, to edit without touching the repo."""
    root = generated.REPO_ROOT
    shutil.copytree(root / "codegen", tmp_path / "codegen",
                    ignore=shutil.ignore_patterns("__pycache__"))
    (tmp_path / "rabbit_model").mkdir()
    for name in ("parameters.py", "state.py"):
        shutil.copy(root / "rabbit_model" / name, tmp_path / "rabbit_model" / name)
    shutil.copytree(root / "generated", tmp_path / "generated")
    return tmp_path


def test_copy_of_fresh_tree_loads(tree_copy):
    lib = generated.load(tree_copy / "generated", codegen_root=tree_copy)
    assert "mass_matrix" in lib.functions


def test_edited_codegen_input_makes_code_stale(tree_copy):
    model = tree_copy / "codegen" / "model.py"
    model.write_text(model.read_text() + "\n# an edit\n")
    with pytest.raises(rc.StaleGeneratedCode,
                       match=r"generated/manifest\.json was built from codegen inputs .* "
                             r"\(changed: codegen/model\.py\); run: make codegen"):
        generated.load(tree_copy / "generated", codegen_root=tree_copy)


def test_edited_parameter_makes_code_stale(tree_copy):
    params = tree_copy / "rabbit_model" / "parameters.py"
    params.write_text(params.read_text().replace("mass=12.0", "mass=12.5"))
    with pytest.raises(rc.StaleGeneratedCode, match=r"changed: rabbit_model/parameters\.py"):
        generated.load(tree_copy / "generated", codegen_root=tree_copy)


def _edit_manifest(tree, edit) -> None:
    """Apply edit(manifest dict) to the copied tree's generated/manifest.json."""
    manifest_path = tree / "generated" / "manifest.json"
    manifest = json.loads(manifest_path.read_text())
    edit(manifest)
    manifest_path.write_text(json.dumps(manifest))


def test_other_casadi_version_is_refused(tree_copy):
    _edit_manifest(tree_copy, lambda m: m.update(casadi_version="3.6.0"))
    with pytest.raises(rc.StaleGeneratedCode,
                       match=rf"built by CasADi 3\.6\.0, this rabbit_cbf expects CasADi "
                             rf"{re.escape(generated.CASADI_VERSION)}; run: make codegen"):
        generated.load(tree_copy / "generated", codegen_root=tree_copy)


def test_altered_library_is_refused(tree_copy):
    library = tree_copy / "generated" / "librabbit_model.so"
    library.write_bytes(library.read_bytes() + b"\0")
    with pytest.raises(rc.StaleGeneratedCode, match=r"librabbit_model\.so does not match the "
                       r"sha256 recorded in .*manifest\.json.*; run: make codegen"):
        generated.load(tree_copy / "generated", codegen_root=tree_copy)


def test_casadi_pin_matches_pyproject():
    pyproject = tomllib.loads((generated.REPO_ROOT / "pyproject.toml").read_text())
    pins = [d for extra in pyproject["project"]["optional-dependencies"].values() for d in extra
            if d.startswith("casadi")]
    assert pins and all(p == f"casadi=={generated.CASADI_VERSION}" for p in pins), pins


def test_every_generated_file_has_the_banner():
    for path in Path(generated.DEFAULT_GENERATED_DIR).glob("*.[ch]"):
        head = path.read_text()[:400]
        assert "GENERATED FILE - DO NOT EDIT" in head and "make codegen" in head, path.name


def test_manifest_without_library_entry_is_refused(tree_copy):
    _edit_manifest(tree_copy, lambda m: m.pop("library"))
    with pytest.raises(rc.StaleGeneratedCode, match=r"manifest\.json lacks the entry 'library'"
                       r".*; run: make codegen"):
        generated.load(tree_copy / "generated", codegen_root=tree_copy)
