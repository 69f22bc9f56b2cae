"""`python -m codegen [--out DIR]`: derive, emit and compile RABBIT's model (make codegen)."""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from codegen import emit, modules
from rabbit_cbf.generated import DEFAULT_GENERATED_DIR

LIBRARY_NAME = "librabbit_model.so"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m codegen", description=__doc__)
    parser.add_argument("--out", type=Path, default=DEFAULT_GENERATED_DIR,
                        help="output directory (default: generated/)")
    args = parser.parse_args(argv)
    start = time.perf_counter()
    print("codegen: deriving the symbolic model ...", flush=True)
    mods = modules()
    print(f"codegen: emitting C and compiling into {args.out} ...", flush=True)
    try:
        manifest = emit.generate(args.out, mods, LIBRARY_NAME)
    except emit.CodegenError as exc:
        print(f"codegen: error: {exc}", file=sys.stderr)
        return 1
    c_bytes = sum(s["bytes"] for s in manifest["sources"])
    print(f"codegen: {len(manifest['functions'])} functions, {c_bytes / 1024:.0f} KiB of C, "
          f"{manifest['library']['file']} in {time.perf_counter() - start:.1f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
