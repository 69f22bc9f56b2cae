"""Emit CasADi functions as C into generated/, compile them, and write the manifest.

generated/ holds, after `make codegen`:

    rabbit_model.c / .h    C source of every model function (CasADi codegen + our banner)
    librabbit_model.so     the compiled shared library the runtime loads
    manifest.json          CasADi version, compiler and flags, codegen-input hashes, and each
                           function's inputs/outputs with shapes and instruction counts
"""

from __future__ import annotations

import datetime as _dt
import json
import os
import platform
import shutil
import subprocess
import sys
from pathlib import Path

import casadi as ca

from rabbit_model import parameters as par
from rabbit_model.contract import (
    CASADI_VERSION,
    MANIFEST_NAME,
    REPO_ROOT,
    file_sha256,
    hash_codegen_inputs,
)

COMPILER_FLAGS = ["-O2", "-fPIC", "-shared", "-std=c99"]
"""Flags for the shared library. -O2, not -O3/-march=native: portable and reproducible."""

BANNER = """\
/*
 * GENERATED FILE - DO NOT EDIT.
 * Produced by rabbit_cbf codegen (codegen/{producer}) with CasADi {casadi_version},
 * from codegen inputs with sha256 {inputs_hash}.
 * Regenerate with: make codegen
 */
"""


class CodegenError(RuntimeError):
    """Code generation or compilation failed; the message says which step."""


def _check_casadi_version() -> None:
    if ca.__version__ != CASADI_VERSION:
        raise CodegenError(
            f"codegen needs CasADi {CASADI_VERSION} (pinned in pyproject.toml), found "
            f"{ca.__version__}; run: make setup"
        )


def _function_spec(f: ca.Function) -> dict:
    return {
        "name": f.name(),
        "inputs": [{"name": f.name_in(i), "shape": list(f.size_in(i))} for i in range(f.n_in())],
        "outputs": [
            {"name": f.name_out(i), "shape": list(f.size_out(i))} for i in range(f.n_out())
        ],
        "n_instructions": int(f.n_instructions()),
    }


def _write_c(out_dir: Path, module: str, functions: list[ca.Function], banner: str) -> list[Path]:
    """Write <module>.c and <module>.h with the banner prepended; return their paths."""
    cg = ca.CodeGenerator(f"{module}.c", {"with_header": True, "casadi_real": "double"})
    for f in functions:
        cg.add(f)
    cg.generate(str(out_dir) + os.sep)
    paths = [out_dir / f"{module}.c", out_dir / f"{module}.h"]
    for path in paths:
        path.write_text(banner + path.read_text())
    return paths


def compiler() -> str:
    """The system C compiler: $CC, else gcc, else cc."""
    for candidate in (os.environ.get("CC"), "gcc", "cc"):
        if candidate and shutil.which(candidate):
            return candidate
    raise CodegenError("no C compiler found (tried $CC, gcc, cc); install gcc")


def _compile(sources: list[Path], library: Path) -> list[str]:
    cmd = [compiler(), *COMPILER_FLAGS, "-o", str(library), *map(str, sources), "-lm"]
    result = subprocess.run(cmd, capture_output=True, text=True)
    if result.returncode != 0:
        raise CodegenError(
            f"compiling {library.name} failed (exit {result.returncode}):\n  {' '.join(cmd)}\n"
            f"{result.stderr}"
        )
    return cmd


def generate(out_dir: Path, modules: dict[str, list[ca.Function]], library_name: str,
             extra_files: dict[str, str] | None = None) -> dict:
    """Emit each module's functions to C in out_dir, compile them into one library, write
    `extra_files` ({name: text}, e.g. the MuJoCo model), and write out_dir/manifest.json
    (written last: a half-finished run leaves no valid manifest; it records every file's
    sha256)."""
    _check_casadi_version()
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / MANIFEST_NAME).unlink(missing_ok=True)
    inputs_hash, per_file = hash_codegen_inputs(REPO_ROOT)

    c_files, specs = [], []
    for module, functions in modules.items():
        banner = BANNER.format(producer=f"{module}", casadi_version=ca.__version__,
                               inputs_hash=inputs_hash)
        c_files += _write_c(out_dir, module, functions, banner)
        specs += [dict(_function_spec(f), module=module) for f in functions]

    library = out_dir / library_name
    cmd = _compile([p for p in c_files if p.suffix == ".c"], library)
    extras = []
    for name, text in (extra_files or {}).items():
        path = out_dir / name
        path.write_text(text)
        extras.append({"file": name, "bytes": path.stat().st_size, "sha256": file_sha256(path)})
    manifest = {
        "generator": "rabbit_cbf codegen (python -m codegen); DO NOT EDIT, run: make codegen",
        "generated_at": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
        "casadi_version": ca.__version__,
        "python": sys.version.split()[0],
        "platform": platform.platform(),
        "compiler": cmd[0],
        "compiler_version": subprocess.run([cmd[0], "--version"], capture_output=True,
                                           text=True, check=True).stdout.splitlines()[0],
        "compiler_flags": COMPILER_FLAGS,
        "compile_command": cmd,
        "codegen_inputs_hash": inputs_hash,
        "codegen_inputs": per_file,
        "parameters": {
            "torso": vars(par.TORSO), "femur": vars(par.FEMUR), "tibia": vars(par.TIBIA),
            "gravity": par.GRAVITY,
        },
        "sources": [
            {"file": p.name, "bytes": p.stat().st_size, "sha256": file_sha256(p)} for p in c_files
        ],
        "library": {"file": library.name, "bytes": library.stat().st_size,
                    "sha256": file_sha256(library)},
        "extra_files": extras,
        "functions": specs,
    }
    (out_dir / MANIFEST_NAME).write_text(json.dumps(manifest, indent=2) + "\n")
    return manifest
