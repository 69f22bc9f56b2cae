"""Loader for the compiled model in generated/: staleness checks, then ctypes bindings.

`load()` reads generated/manifest.json, refuses code that is missing, was built by another
CasADi version, from other codegen inputs, or whose shared library was altered, and binds every
function in the manifest once. A bound `CompiledFunction` owns preallocated input, output and
work buffers; calling it copies the inputs into its buffers, calls the C entry point and returns
*views* of its output buffers (overwritten by the next call: copy what you keep).

No casadi import here: this module is on the hot path. What codegen and this loader share (the
CasADi pin, the codegen input files and their hashes, the model hash) is owned by
`rabbit_model.contract` and re-exported here.
"""

from __future__ import annotations

import ctypes
import json
import os
import struct
from pathlib import Path

import numpy as np

from rabbit_cbf.errors import (GeneratedCallFailed, GeneratedCodeError, MissingGeneratedCode,
                               StaleGeneratedCode)
from rabbit_model.contract import (  # noqa: F401 (the contract, re-exported)
    CASADI_VERSION,
    DEFAULT_GENERATED_DIR,
    FIX,
    MANIFEST_NAME,
    REPO_ROOT,
    codegen_input_files,
    file_sha256,
    hash_codegen_inputs,
)

DEFAULT_CODEGEN_DIR = REPO_ROOT / "codegen"
GENERATED_DIR_ENV = "RABBIT_CBF_GENERATED_DIR"


class CompiledFunction:
    """One generated C function bound through ctypes with preallocated buffers.

    spec: the function's manifest entry: name, inputs/outputs as [{"name", "shape"}]. Work
    buffers are sized by the library's own <name>_work(). Matrices cross the boundary column-major (CasADi's
    layout); outputs are returned as (rows, cols) views in Fortran order, vectors as (n,) views.
    """

    def __init__(self, lib: ctypes.CDLL, spec: dict):
        self.name = spec["name"]
        self.input_names = tuple(i["name"] for i in spec["inputs"])
        self.output_names = tuple(o["name"] for o in spec["outputs"])
        try:
            self.input_shapes = tuple(tuple(int(d) for d in i["shape"]) for i in spec["inputs"])
            self.output_shapes = tuple(tuple(int(d) for d in o["shape"])
                                       for o in spec["outputs"])
        except (KeyError, TypeError, ValueError) as exc:
            raise StaleGeneratedCode(f"{MANIFEST_NAME}: {self.name!r} has a malformed shape "
                                     f"({exc}); {FIX}") from None
        try:
            fn = getattr(lib, self.name)
            work = getattr(lib, self.name + "_work")
        except AttributeError as exc:
            raise StaleGeneratedCode(
                f"function {self.name!r} is in {MANIFEST_NAME} but not in the shared library; "
                f"{FIX}"
            ) from exc
        fn.argtypes = [ctypes.c_void_p] * 4 + [ctypes.c_int]
        fn.restype = ctypes.c_int
        n_in, n_out = getattr(lib, self.name + "_n_in"), getattr(lib, self.name + "_n_out")
        n_in.restype = n_out.restype = ctypes.c_longlong
        if (n_in(), n_out()) != (len(self.input_shapes), len(self.output_shapes)):
            raise StaleGeneratedCode(
                f"{self.name!r} in the shared library has {n_in()} inputs and {n_out()} outputs,"
                f" {MANIFEST_NAME} says {len(self.input_shapes)} and {len(self.output_shapes)}; "
                f"{FIX}"
            )
        self._check_sparsity(lib)
        # Work sizes of the *generated C* (they differ from casadi.Function's own).
        sizes = [ctypes.c_longlong() for _ in range(4)]
        work.argtypes = [ctypes.POINTER(ctypes.c_longlong)] * 4
        work.restype = ctypes.c_int
        work(*sizes)
        sz_arg, sz_res, sz_iw, sz_w = (s.value for s in sizes)
        self.inputs = [np.zeros(int(np.prod(s))) for s in self.input_shapes]
        flat_outputs = [np.zeros(int(np.prod(s))) for s in self.output_shapes]
        self.outputs = [
            buf if s[1] == 1 else buf.reshape(s, order="F")
            for buf, s in zip(flat_outputs, self.output_shapes)
        ]
        self._iw = np.zeros(max(sz_iw, 1), dtype=np.int64)
        self._w = np.zeros(max(sz_w, 1))
        args = (ctypes.c_void_p * max(sz_arg, 1))(*[b.ctypes.data for b in self.inputs])
        res = (ctypes.c_void_p * max(sz_res, 1))(*[b.ctypes.data for b in flat_outputs])
        # Keep the pointer arrays alive for as long as this object; bind the call once.
        self._args = args
        self._keepalive = [args, res, flat_outputs]
        self._call_args = (
            ctypes.cast(args, ctypes.c_void_p),
            ctypes.cast(res, ctypes.c_void_p),
            ctypes.c_void_p(self._iw.ctypes.data),
            ctypes.c_void_p(self._w.ctypes.data),
            0,
        )
        self._fn = fn

    def _check_sparsity(self, lib: ctypes.CDLL) -> None:
        """Compare every input and output shape in the manifest with the library's own
        exported sparsity (`<name>_sparsity_in/out`, CasADi's compressed format: nrow, ncol,
        then 1 for dense or the column pointers and row indices). The buffers are sized from
        the manifest, so a mismatch would let the C write past them: refused before any
        call."""
        for kind, shapes in (("in", self.input_shapes), ("out", self.output_shapes)):
            try:
                sparsity = getattr(lib, f"{self.name}_sparsity_{kind}")
            except AttributeError as exc:
                raise StaleGeneratedCode(f"{self.name!r}: the shared library exports no "
                                         f"sparsity_{kind}; {FIX}") from exc
            sparsity.argtypes = [ctypes.c_longlong]
            sparsity.restype = ctypes.POINTER(ctypes.c_longlong)
            for i, shape in enumerate(shapes):
                sp = sparsity(i)
                if not sp:
                    raise StaleGeneratedCode(f"{self.name!r} has no {kind}put {i} in the shared "
                                             f"library; {FIX}")
                nrow, ncol = sp[0], sp[1]
                dense = sp[2] == 1 or sp[2 + ncol] == nrow * ncol
                if (len(shape) != 2 or (nrow, ncol) != tuple(shape) or not dense):
                    names = self.input_names if kind == "in" else self.output_names
                    raise StaleGeneratedCode(
                        f"{MANIFEST_NAME} says {self.name!r} {kind}put {names[i]!r} has shape "
                        f"{list(shape)}, the shared library says {[nrow, ncol]}"
                        f"{'' if dense else ' (sparse)'} (an edited manifest?); {FIX}")

    def share_input(self, index: int, array: np.ndarray) -> None:
        """Read input `index` straight from `array` from now on (no copy per call), e.g. another
        function's output buffer. `array` must be float64 and hold the input's entries in
        CasADi's column-major order in one block of memory (a flat buffer, or a Fortran-order
        view of one)."""
        flat = array.reshape(-1, order="F")
        size = int(np.prod(self.input_shapes[index]))
        if (array.dtype != np.float64 or flat.size != size or not np.shares_memory(flat, array)
                or not flat.flags.c_contiguous):
            raise ValueError(f"{self.name}: input {self.input_names[index]!r} needs a float64 "
                             f"block of {size} values in column-major order")
        self.inputs[index] = flat
        self._args[index] = flat.ctypes.data
        self._keepalive.append(array)

    def call(self) -> None:
        """Evaluate on whatever is in `self.inputs` (the hot path: no copies, no checks)."""
        if self._fn(*self._call_args):
            raise GeneratedCallFailed(f"generated function {self.name!r} returned an error")

    def __call__(self, *args):
        """Copy `args` into the input buffers (flattened column-major), evaluate, return outputs.

        Returns one array, or a tuple of arrays for several outputs; they are views of this
        function's buffers and are overwritten by the next call. Every input must be given: a
        missing one would otherwise be whatever its buffer last held.
        """
        if len(args) != len(self.inputs):
            raise TypeError(f"{self.name}() takes {len(self.inputs)} inputs "
                            f"({', '.join(self.input_names)}), got {len(args)}")
        for buf, x in zip(self.inputs, args):
            buf[:] = np.ravel(x, order="F")
        self.call()
        return self.outputs[0] if len(self.outputs) == 1 else tuple(self.outputs)


class GeneratedLibrary:
    """All functions of generated/manifest.json, bound; attribute access by function name.

    Each `GeneratedLibrary` (one per `load()` call, so one per `Rabbit`) owns its buffers. A
    component that keeps inputs preloaded between calls (a simulator, a controller) takes a
    private copy with `bind(name)`, so nobody else can overwrite its buffers.
    """

    def __init__(self, generated_dir: Path, manifest: dict, lib: ctypes.CDLL):
        self.generated_dir = generated_dir
        self.manifest = manifest
        self._lib = lib
        self._specs = {spec["name"]: spec for spec in manifest["functions"]}
        self.functions = {name: CompiledFunction(lib, spec) for name, spec in self._specs.items()}

    def bind(self, name: str) -> CompiledFunction:
        """A new binding of function `name` with its own input, output and work buffers."""
        if name not in self._specs:
            raise AttributeError(f"no generated function {name!r}; have {sorted(self._specs)}")
        return CompiledFunction(self._lib, self._specs[name])

    def __getattr__(self, name: str) -> CompiledFunction:
        try:
            return self.__dict__["functions"][name]
        except KeyError:
            raise AttributeError(
                f"no generated function {name!r}; have {sorted(self.__dict__['functions'])}"
            ) from None


def _read_manifest(generated_dir: Path) -> dict:
    manifest_path = generated_dir / MANIFEST_NAME
    if not generated_dir.is_dir():
        raise MissingGeneratedCode(
            f"generated code directory {generated_dir} does not exist; {FIX}"
        )
    if not manifest_path.is_file():
        raise MissingGeneratedCode(f"{manifest_path} does not exist; {FIX}")
    try:
        return json.loads(manifest_path.read_text())
    except json.JSONDecodeError as exc:
        raise StaleGeneratedCode(f"{manifest_path} is not valid JSON ({exc}); {FIX}") from exc


def check_manifest(generated_dir: Path, manifest: dict, codegen_root: Path | None) -> Path:
    """Raise if the generated code is stale; return the path of its shared library.

    codegen_root: the source tree holding codegen/ (None, or a tree without codegen/, skips the
    input-hash comparison, e.g. for an installed copy without sources).
    """
    manifest_path = generated_dir / MANIFEST_NAME
    built_with = manifest.get("casadi_version")
    if built_with != CASADI_VERSION:
        raise StaleGeneratedCode(
            f"{manifest_path} was built by CasADi {built_with}, this rabbit_cbf expects "
            f"CasADi {CASADI_VERSION}; {FIX}"
        )
    if codegen_root is not None and (Path(codegen_root) / "codegen").is_dir():
        now, per_file = hash_codegen_inputs(codegen_root)
        recorded = manifest.get("codegen_inputs_hash")
        if now != recorded:
            then = manifest.get("codegen_inputs", {})
            changed = sorted(
                name for name in set(per_file) | set(then) if per_file.get(name) != then.get(name)
            )
            raise StaleGeneratedCode(
                f"{manifest_path} was built from codegen inputs {str(recorded)[:12]}..., "
                f"the inputs now hash to {now[:12]}... (changed: {', '.join(changed)}); {FIX}"
            )
    try:
        library = generated_dir / manifest["library"]["file"]
        recorded_sha = manifest["library"]["sha256"]
        [(spec["name"], spec["inputs"], spec["outputs"]) for spec in manifest["functions"]]
    except (KeyError, TypeError) as exc:
        raise StaleGeneratedCode(
            f"{manifest_path} lacks the entry {exc} (an old or hand-edited manifest); {FIX}"
        ) from exc
    if not library.is_file():
        raise MissingGeneratedCode(f"{library} does not exist; {FIX}")
    if file_sha256(library) != recorded_sha:
        raise StaleGeneratedCode(
            f"{library} does not match the sha256 recorded in {manifest_path} "
            f"(rebuilt or edited by hand?); {FIX}"
        )
    return library


def check_elf(library: Path) -> None:
    """Refuse a shared library whose file is shorter than its own ELF headers say (a
    truncated copy): dlopen would map segments past the end of the file, and the first access
    there kills the process with SIGBUS instead of raising."""
    data = Path(library).read_bytes()
    if len(data) < 64 or data[:4] != b"\x7fELF" or data[4] != 2:
        raise StaleGeneratedCode(f"{library} is not a 64-bit ELF shared library; {FIX}")
    order = "<" if data[5] == 1 else ">"
    e_phoff, e_shoff = struct.unpack_from(order + "QQ", data, 0x20)
    e_phentsize, e_phnum, e_shentsize, e_shnum = struct.unpack_from(order + "HHHH", data, 0x36)
    end = max(e_phoff + e_phentsize * e_phnum, e_shoff + e_shentsize * e_shnum)
    if end > len(data):
        raise StaleGeneratedCode(f"{library} is truncated ({len(data)} bytes, its headers "
                                 f"need {end}); {FIX}")
    for i in range(e_phnum):
        p_type, _, p_offset = struct.unpack_from(order + "IIQ", data, e_phoff + i * e_phentsize)
        p_filesz = struct.unpack_from(order + "Q", data, e_phoff + i * e_phentsize + 32)[0]
        if p_type == 1 and p_offset + p_filesz > len(data):  # PT_LOAD
            raise StaleGeneratedCode(f"{library} is truncated ({len(data)} bytes, a segment "
                                     f"ends at {p_offset + p_filesz}); {FIX}")


def generated_file(name: str, generated_dir: Path | str | None = None,
                   codegen_root: Path | str | None = REPO_ROOT) -> Path:
    """The path of `name`, a file codegen wrote beside the library (e.g. the MuJoCo model
    rabbit.xml), after the same checks as `load` plus its own sha256 in the manifest."""
    if generated_dir is None:
        generated_dir = os.environ.get(GENERATED_DIR_ENV, DEFAULT_GENERATED_DIR)
    generated_dir = Path(generated_dir).resolve()
    manifest = _read_manifest(generated_dir)
    check_manifest(generated_dir, manifest, None if codegen_root is None else Path(codegen_root))
    entry = next((e for e in manifest.get("extra_files", []) if e.get("file") == name), None)
    path = generated_dir / name
    if entry is None:
        raise StaleGeneratedCode(f"{MANIFEST_NAME} lists no {name} (generated by an older "
                                 f"codegen); {FIX}")
    if not path.is_file():
        raise MissingGeneratedCode(f"{path} does not exist; {FIX}")
    if file_sha256(path) != entry.get("sha256"):
        raise StaleGeneratedCode(f"{path} does not match the sha256 recorded in "
                                 f"{MANIFEST_NAME} (edited by hand?); {FIX}")
    return path


def code_hash(generated_dir: Path | str | None = None,
              codegen_root: Path | str | None = REPO_ROOT) -> str:
    """The identity of this process's generated code: the sha256 of its shared library, after
    the same checks as `load` (so it is the sha256 of the file on disk, not only the
    manifest's word). Two processes with the same hash run the same compiled model; a
    campaign's client refuses workers whose hash is not its own (`runs.executors`)."""
    if generated_dir is None:
        generated_dir = os.environ.get(GENERATED_DIR_ENV, DEFAULT_GENERATED_DIR)
    generated_dir = Path(generated_dir).resolve()
    manifest = _read_manifest(generated_dir)
    check_manifest(generated_dir, manifest, None if codegen_root is None else Path(codegen_root))
    return manifest["library"]["sha256"]


_LOADED: dict[str, tuple[str, ctypes.CDLL]] = {}
"""Shared libraries opened by this process: path -> (sha256, handle). dlopen returns the first
handle for a path, so a library rebuilt at the same path cannot be reloaded in-process."""


def load(generated_dir: Path | str | None = None, codegen_root: Path | str | None = REPO_ROOT):
    """Check the generated code and bind it; returns a new `GeneratedLibrary` (own buffers).

    generated_dir: defaults to $RABBIT_CBF_GENERATED_DIR, else generated/ of the source tree.
    codegen_root: tree whose codegen/ the manifest's input hash is checked against.
    Raises MissingGeneratedCode or StaleGeneratedCode with the file and `make codegen`.
    """
    if generated_dir is None:
        generated_dir = os.environ.get(GENERATED_DIR_ENV, DEFAULT_GENERATED_DIR)
    generated_dir = Path(generated_dir).resolve()
    manifest = _read_manifest(generated_dir)
    library = check_manifest(generated_dir, manifest, None if codegen_root is None
                             else Path(codegen_root))
    sha = manifest["library"]["sha256"]
    loaded = _LOADED.get(str(library))
    if loaded is None:
        check_elf(library)
        try:
            handle = ctypes.CDLL(str(library))
        except OSError as exc:  # truncated, not a shared library, wrong architecture
            raise StaleGeneratedCode(f"{library} cannot be loaded ({exc}); {FIX}") from None
        loaded = _LOADED[str(library)] = (sha, handle)
    elif loaded[0] != sha:
        raise StaleGeneratedCode(
            f"{library} was rebuilt after this process loaded it (the old code is still "
            f"mapped); restart Python to use the new build"
        )
    return GeneratedLibrary(generated_dir, manifest, loaded[1])
