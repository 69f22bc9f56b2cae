"""`python -m codegen [--out DIR]`: derive, emit and compile RABBIT's model (make codegen)."""

from __future__ import annotations

import argparse
import subprocess
import sys
import time
from pathlib import Path

from codegen import emit, modules
from codegen.mjcf import rabbit_mjcf
from rabbit_model.contract import DEFAULT_GENERATED_DIR, FIX

LIBRARY_NAME = "librabbit_model.so"
MJCF_NAME = "rabbit.xml"
"""The MuJoCo model (codegen/mjcf.py), beside the library in generated/."""


def stale_reason(generated_dir: Path) -> str | None:
    """Why the runtime would refuse `generated_dir` (its loader's own message), or None. Runs
    in a child process: a library that loads but is broken must not take this one down, and a
    process can load a given library path only once. The loader's advice to run make codegen
    is left out: this is make codegen."""
    check = ("import sys; from rabbit_cbf.model import generated\n"
             "try:\n    generated.load(sys.argv[1])\n"
             "except generated.GeneratedCodeError as exc:\n    print(exc); sys.exit(1)\n")
    result = subprocess.run([sys.executable, "-c", check, str(generated_dir)],
                            capture_output=True, text=True)
    if result.returncode == 0:
        return None
    lines = (result.stdout + result.stderr).strip().splitlines()
    if not lines:
        return f"the check exited with status {result.returncode}"
    # The loader's message ends with its fix, "run: make codegen": what is running now.
    return lines[-1].removesuffix(f"; {FIX}").removesuffix(f" {FIX}")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m codegen", description=__doc__)
    parser.add_argument("--out", type=Path, default=DEFAULT_GENERATED_DIR,
                        help="output directory (default: generated/)")
    parser.add_argument("--if-stale", action="store_true", dest="if_stale",
                        help="first check the generated code exactly as the runtime loader "
                             "does (manifest, library hash, codegen inputs, every function's "
                             "shapes) and rebuild only if that check fails (make codegen)")
    args = parser.parse_args(argv)
    if args.if_stale:
        reason = stale_reason(args.out)
        if reason is None:
            print(f"codegen: {args.out} is up to date (checked as the runtime loads it)")
            return 0
        print(f"codegen: rebuilding: {reason}", flush=True)
    start = time.perf_counter()
    print("codegen: deriving the symbolic model ...", flush=True)
    mods = modules()
    print(f"codegen: emitting C and compiling into {args.out} ...", flush=True)
    try:
        manifest = emit.generate(args.out, mods, LIBRARY_NAME,
                                 extra_files={MJCF_NAME: rabbit_mjcf()})
    except emit.CodegenError as exc:
        print(f"codegen: error: {exc}", file=sys.stderr)
        return 1
    c_bytes = sum(s["bytes"] for s in manifest["sources"])
    print(f"codegen: {len(manifest['functions'])} functions, {c_bytes / 1024:.0f} KiB of C, "
          f"{manifest['library']['file']} in {time.perf_counter() - start:.1f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
