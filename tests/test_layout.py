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


def test_a_legacy_model_hash_names_this_model():
    """The shipped gait files record the file-text model hash of an older rabbit-cbf
    (`contract.LEGACY_MODEL_HASHES`); they are this model's while its numbers are the ones the
    entry names, and another model's as soon as one changes."""
    for legacy, numeric in contract.LEGACY_MODEL_HASHES.items():
        assert contract.same_model(legacy) == (contract.model_hash() == numeric)
    assert contract.same_model(contract.model_hash())
    assert not contract.same_model("0" * 64)


# --- the runtime's rooms and floors -----------------------------------------------------------
FLOORS = {
    "errors": 0, "console": 0, "options": 0, "timing": 0,
    "model": 1, "files": 1, "terrain": 1,
    "gaits": 2,
    "control": 3,
    "sim": 4,
    "figures": 5,
    "runs": 6,
    "bench": 7,
    "cli": 8,
    "__init__": 9, "__main__": 9,
}
"""The rooms of rabbit_cbf/ (a subpackage or a top-level module) and their floors: a room
imports only rooms on lower floors, so the rooms cannot import in a circle."""


def room_arrows(root: Path) -> set[tuple[str, str]]:
    """(room, room it imports) for every import between two rooms of rabbit_cbf/."""
    arrows = set()
    for name, modules in zone_imports(root, "rabbit_cbf").items():
        here = name.split("/")[1].removesuffix(".py")
        for module in modules:
            parts = module.split(".")
            if parts[0] == "rabbit_cbf" and len(parts) > 1 and parts[1] != here:
                arrows.add((here, parts[1]))
    return arrows


def test_every_room_has_a_floor_and_imports_only_below_it():
    rooms = {p.name.removesuffix(".py") for p in (ROOT / "rabbit_cbf").iterdir()
             if (p.suffix == ".py" or (p / "__init__.py").is_file())}
    assert rooms == set(FLOORS), f"rooms without a floor: {rooms - set(FLOORS)}"
    upward = sorted(f"{a} (floor {FLOORS[a]}) imports {b} (floor {FLOORS[b]})"
                    for a, b in room_arrows(ROOT) if FLOORS[b] >= FLOORS[a])
    assert upward == []


def test_the_floor_check_can_fail(tmp_path):
    (tmp_path / "rabbit_cbf" / "model").mkdir(parents=True)
    (tmp_path / "rabbit_cbf" / "model" / "x.py").write_text(
        "def f():\n    from rabbit_cbf.runs import run\n")
    assert room_arrows(tmp_path) == {("model", "runs")}


MAX_MODULE_LINES = 500


def test_no_module_is_over_500_lines():
    long = sorted(f"{p.relative_to(ROOT)}: {n} lines"
                  for zone in ("rabbit_cbf", "rabbit_model", "codegen", "gaitopt")
                  for p in (ROOT / zone).rglob("*.py")
                  if (n := len(p.read_text().splitlines())) > MAX_MODULE_LINES)
    assert long == []


MAX_ARGUMENTS = 8


def test_no_public_function_takes_more_than_8_arguments():
    """Public functions and methods (self / cls aside; __init__ counts, it is the class's)."""
    wide = []
    for zone in ("rabbit_cbf", "rabbit_model", "codegen", "gaitopt"):
        for path in (ROOT / zone).rglob("*.py"):
            for node in ast.walk(ast.parse(path.read_text())):
                if not isinstance(node, ast.FunctionDef) or (
                        node.name.startswith("_") and node.name != "__init__"):
                    continue
                a = node.args
                names = [x.arg for x in a.posonlyargs + a.args + a.kwonlyargs]
                n = len(names) - (names[:1] in (["self"], ["cls"]))
                if n > MAX_ARGUMENTS:
                    wide.append(f"{path.relative_to(ROOT)}: {node.name} takes {n}")
    assert sorted(wide) == []


def test_no_test_reads_a_private_name():
    """A test reads no attribute whose name starts with one underscore (dunders and a test
    class's own attributes of self aside)."""
    private = re.compile(r"\b(?!self\b)([A-Za-z_]\w*)\.(_[a-z]\w*)\b")
    found = []
    for path in sorted((ROOT / "tests").rglob("*.py")):
        for number, line in enumerate(path.read_text().splitlines(), 1):
            code = line.split("#", 1)[0]
            found += [f"{path.relative_to(ROOT)}:{number}: {m.group(0)}"
                      for m in private.finditer(code) if not m.group(2).startswith("__")]
    assert found == []
