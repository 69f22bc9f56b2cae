"""The contract of the generated code: what codegen records in generated/manifest.json and the
runtime loader (`rabbit_cbf.model.generated`) checks, and the model hash the gait files record
(written by gaitopt/, checked by `rabbit_cbf.gaits.library`). One owner for each, imported by
both sides; no casadi, rabbit_cbf, codegen or gaitopt import here.
"""

from __future__ import annotations

import hashlib
from pathlib import Path

CASADI_VERSION = "3.7.2"
"""The CasADi version codegen must use (also pinned in pyproject.toml; a test checks both)."""

REPO_ROOT = Path(__file__).resolve().parent.parent
DEFAULT_GENERATED_DIR = REPO_ROOT / "generated"
MANIFEST_NAME = "manifest.json"
FIX = "run: make codegen"
"""The fix every refusal of the generated code ends with (the loader's messages; codegen,
which is that fix, leaves it out of its own)."""

MODEL_DATA_FILES = ("rabbit_model/parameters.py", "rabbit_model/state.py")
"""The hand-written data compiled into the generated C: RABBIT's numbers and the state
layout."""


def codegen_input_files(repo_root: Path = REPO_ROOT) -> list[Path]:
    """The files whose content determines the generated code: every Python file under
    codegen/, sorted, then `MODEL_DATA_FILES`. Shared by codegen (which records their hash)
    and the loader (which recomputes it), so the two can never disagree about the list.
    (gaitopt/ writes gait files, not C: it is not an input.)"""
    root = Path(repo_root)
    files = sorted((root / "codegen").rglob("*.py"))
    files += [root / name for name in MODEL_DATA_FILES]
    return files


def file_sha256(path: Path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def hash_codegen_inputs(repo_root: Path = REPO_ROOT) -> tuple[str, dict[str, str]]:
    """(combined sha256, {relative path: sha256}) of `codegen_input_files(repo_root)`."""
    root = Path(repo_root)
    per_file = {
        p.relative_to(root).as_posix(): file_sha256(p)
        for p in codegen_input_files(root)
        if "__pycache__" not in p.parts
    }
    combined = hashlib.sha256(
        "".join(f"{name}\0{digest}\n" for name, digest in sorted(per_file.items())).encode()
    ).hexdigest()
    return combined, per_file


MODEL_INPUTS = ("codegen/model.py", "codegen/outputs.py", *MODEL_DATA_FILES)
"""The files that define the model a designed gait is valid for: the dynamics, the virtual
constraints' Bezier outputs, RABBIT's numbers and the coordinates. The gait libraries record
their hash (`hash_model_inputs`) and refuse to load under another: unlike
`hash_codegen_inputs`, adding a generated function (a new codegen file or an emit change)
does not invalidate them."""

CARRIED_MODEL_HASHES = {
    "85d69b81f5b46bfd8950faf57270370cd078f3b032bca90f790a4769f75f97c3":
        "6ae20ff99b305150e3a0b5481ac4529227cf4aaa18ae4a5086bb65b86cdf4af5",
}
"""{sha256 of `MODEL_INPUTS` now: the model hash it carries on}, for a change of the model
inputs that left the model alone. Issue 22 item 7 moved parameters.py and state.py from
rabbit_cbf/ to rabbit_model/ (byte for byte) and changed codegen/model.py and
codegen/outputs.py only where they name them (imports and docstrings); the shipped gait
libraries, built for 6ae20ff9... (those four files at rabbit_cbf/ and before the move), stay
valid. tests/test_layout.py checks the entry: the files with rabbit_model written back as
rabbit_cbf hash to the carried value. Any further edit of a model input misses this table and
changes the model hash."""


def model_inputs_sha256(repo_root: Path = REPO_ROOT, names: tuple = MODEL_INPUTS,
                        texts: dict[str, bytes] | None = None) -> str:
    """sha256 over `names` and their contents (read under `repo_root`, or `texts[name]`)."""
    root = Path(repo_root)
    digests = ((name, hashlib.sha256(texts[name]).hexdigest() if texts else
                file_sha256(root / name)) for name in names)
    return hashlib.sha256("".join(f"{n}\0{d}\n" for n, d in digests).encode()).hexdigest()


def hash_model_inputs(repo_root: Path = REPO_ROOT) -> str:
    """The model hash: sha256 over `MODEL_INPUTS` (names and contents), or the hash it
    carries on (`CARRIED_MODEL_HASHES`)."""
    raw = model_inputs_sha256(repo_root)
    return CARRIED_MODEL_HASHES.get(raw, raw)
