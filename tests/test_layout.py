"""The zones of the source tree and what each may import (issue 22, item 7).

    rabbit_model/  RABBIT as built and the contract of the generated code: imports none of
                   the others, nor casadi (build time and run time both import it)
    codegen/       writes C from the symbolic model: imports nothing from the runtime
                   (rabbit_cbf/) or the gait optimisers (gaitopt/)
    gaitopt/       gait optimisation (IPOPT): may import codegen and rabbit_model, and from the
                   runtime only what it writes its files through (rabbit_cbf.files.outputs)

Imports are read with `ast` from every .py of a zone, function bodies included; a module run
in a child process (`python -c "..."`, a string) is not an import.
"""

from __future__ import annotations

import ast
import re
from pathlib import Path

import pytest

from rabbit_model import contract

ROOT = Path(__file__).resolve().parent.parent


def imported_modules(path: Path, package: str) -> set[str]:
    """Every module `path` (a module of `package`, dotted) imports, absolute names."""
    names = set()
    for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
        if isinstance(node, ast.Import):
            names |= {alias.name for alias in node.names}
        elif isinstance(node, ast.ImportFrom) and not node.level:
            names.add(node.module)
        elif isinstance(node, ast.ImportFrom):  # relative: from the package `level - 1` up
            parts = package.split(".")
            base = ".".join(parts[:len(parts) - node.level + 1])
            names |= ({f"{base}.{node.module}"} if node.module else
                      {f"{base}.{alias.name}" for alias in node.names})
    return names


def zone_imports(root: Path, zone: str) -> dict[str, set[str]]:
    """{file relative to root: the modules it imports} for every .py under root/zone."""
    out = {}
    for path in sorted((root / zone).rglob("*.py")):
        rel = path.relative_to(root)
        package = ".".join(rel.parent.parts)
        out[rel.as_posix()] = imported_modules(path, package)
    return out


def violations(root: Path, zone: str, forbidden: tuple[str, ...]) -> list[str]:
    """'file imports module' for every import of a `forbidden` top-level package in `zone`."""
    files = zone_imports(root, zone)
    assert files, f"no Python files under {root / zone}"
    return sorted(f"{name} imports {module}" for name, modules in files.items()
                  for module in modules if module.split(".")[0] in forbidden)


RULES = {
    "codegen": ("rabbit_cbf", "gaitopt"),
    "rabbit_model": ("rabbit_cbf", "codegen", "gaitopt", "casadi"),
}


@pytest.mark.parametrize("zone", list(RULES))
def test_zone_imports_none_of_what_it_must_not(zone):
    assert violations(ROOT, zone, RULES[zone]) == []


def test_the_rule_catches_deferred_and_relative_imports(tmp_path):
    """The check can fail: an import in a function body (as codegen/gait_library.py's of
    rabbit_cbf.model.generated, before the split), a plain one, and a relative one resolved to its
    package are all found."""
    (tmp_path / "codegen").mkdir()
    (tmp_path / "codegen" / "x.py").write_text(
        "import numpy\n\ndef f():\n    from rabbit_cbf.model.generated import REPO_ROOT\n")
    (tmp_path / "codegen" / "sub").mkdir()
    (tmp_path / "codegen" / "sub" / "w.py").write_text("from ..gaitopt import design\n")
    (tmp_path / "rabbit_model").mkdir()
    (tmp_path / "rabbit_model" / "y.py").write_text(
        "from . import state\n\ndef g():\n    import casadi as ca\n")
    assert violations(tmp_path, "codegen", RULES["codegen"]) == [
        "codegen/x.py imports rabbit_cbf.model.generated"]
    assert zone_imports(tmp_path, "codegen")["codegen/sub/w.py"] == {"codegen.gaitopt"}
    assert violations(tmp_path, "rabbit_model", RULES["rabbit_model"]) == [
        "rabbit_model/y.py imports casadi"]
    assert "rabbit_model.state" in zone_imports(tmp_path, "rabbit_model")["rabbit_model/y.py"]


def test_gaitopt_imports_of_the_runtime_stay_minimal():
    runtime = {module for modules in zone_imports(ROOT, "gaitopt").values()
               for module in modules if module.split(".")[0] == "rabbit_cbf"}
    assert runtime <= {"rabbit_cbf.files.outputs"}, runtime


def test_codegen_inputs_are_what_produces_c():
    """The codegen inputs: codegen/*.py and RABBIT's numbers and indices; not gaitopt/."""
    names = [p.relative_to(ROOT).as_posix() for p in contract.codegen_input_files(ROOT)]
    assert "rabbit_model/parameters.py" in names and "rabbit_model/state.py" in names
    assert "codegen/model.py" in names and "codegen/emit.py" in names
    assert not [n for n in names if not n.startswith(("codegen/", "rabbit_model/"))], names
    assert not [n for n in names if n.startswith("rabbit_model/")
                and n not in contract.MODEL_DATA_FILES], names


def test_a_carried_model_hash_is_the_same_model_moved():
    """Each `CARRIED_MODEL_HASHES` entry that applies now is the hash of the same files with
    rabbit_model written back as rabbit_cbf (their names and imports before issue 22 item 7)."""
    raw = contract.model_inputs_sha256(ROOT)
    if raw not in contract.CARRIED_MODEL_HASHES:
        assert contract.hash_model_inputs(ROOT) == raw
        return
    old = re.compile(r"rabbit_model(?=[./](parameters|state)\b| import (parameters|state)\b)")
    texts = {name.replace("rabbit_model/", "rabbit_cbf/"):
             old.sub("rabbit_cbf", (ROOT / name).read_text()).encode()
             for name in contract.MODEL_INPUTS}
    assert (contract.model_inputs_sha256(names=tuple(texts), texts=texts)
            == contract.CARRIED_MODEL_HASHES[raw] == contract.hash_model_inputs(ROOT))
