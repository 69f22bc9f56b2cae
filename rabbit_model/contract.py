"""The contract of the generated code: what codegen records in generated/manifest.json and the
runtime loader (`rabbit_cbf.model.generated`) checks, and the model hash the gait files record
(`model_hash`: written by gaitopt/, checked by `rabbit_cbf.gaits.gait`). One owner for each,
imported by both sides; no casadi, rabbit_cbf, codegen or gaitopt import here.
"""

from __future__ import annotations

import hashlib
import json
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


MODEL_EQUATIONS = ("stance: Lagrange, stance foot pinned; impact: rigid, plastic, no slip, "
                   "legs relabelled; friction: Fv dq + Fs (2/pi) atan(k dq); outputs: "
                   "Bezier polynomials in theta")
"""The form of the equations codegen/model.py and codegen/outputs.py derive, in words. It is
part of the model hash: change it with the equations, so that gaits designed for the old ones
are refused."""

LEGACY_MODEL_HASHES = {
    "6ae20ff99b305150e3a0b5481ac4529227cf4aaa18ae4a5086bb65b86cdf4af5":
        "4481d93d7ff8e2167677b5e2bac878b35377d169aa2b76dbd95449eaed333e4c",
}
"""{model hash of an older rabbit-cbf: the numeric `model_hash` of the same model}. Gait files recorded a hash of the model's source files' text until the model hash
became numeric; 6ae20ff9... is this model's (RABBIT with the numbers of parameters.py), as
recorded by the shipped gait files, so they and a user's gait designed before the change stay
valid. A file recording it is accepted only while the numeric hash is still the entry's
value: any change of the numbers refuses it."""


def model_record() -> dict:
    """The numeric model the gait files are designed for: every number of
    `rabbit_model.parameters` that the dynamics use, the coordinates and the outputs' form."""
    from rabbit_model import parameters as par
    from rabbit_model import state as st

    return {"equations": MODEL_EQUATIONS, "gravity": par.GRAVITY,
            "links": {name: vars(link) for name, link in par.LINKS.items()},
            "model_params": dict(zip(st.MODEL_PARAM_NAMES, par.model_params())),
            "coordinates": list(st.Q_NAMES), "actuated": list(st.ACTUATED),
            "theta_coeffs": list(st.THETA_COEFFS), "bezier_degree": st.BEZIER_DEGREE}


def model_hash() -> str:
    """The model hash the gait files record (`made_by.model_hash`): sha256 of
    `model_record()` as canonical JSON (floats written exactly). It keys on the numbers, not
    on a file's text: rewriting the code that derives the model leaves it, changing a mass
    changes it."""
    text = json.dumps(model_record(), sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()


def same_model(recorded: str) -> bool:
    """Whether a gait file recording model hash `recorded` was designed for this model (this
    model's `model_hash`, or a `LEGACY_MODEL_HASHES` name of it)."""
    current = model_hash()
    return current in (recorded, LEGACY_MODEL_HASHES.get(recorded))
