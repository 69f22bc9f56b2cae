"""A periodic HZD gait: virtual-constraint coefficients and the orbit's boundary states.

Gait files are written by `make gait` (codegen/gait_design.py) into rabbit_cbf/gaits/.

Every gait file is checked when it is read (`RecordCheck`, `gait_fields`): a missing or
truncated file, a missing key, a value of the wrong type or shape, a NaN or a bound out of
order is refused with one error naming the file, the field and the command that rebuilds
the file, before anything is simulated. The gait libraries (`rabbit_cbf.gait_library`) are
read through the same checks.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
from pathlib import Path
from typing import NoReturn

import numpy as np

from rabbit_cbf import state as st
from rabbit_cbf.errors import GaitFileError, MissingGaitFile

GAITS_DIR = Path(__file__).resolve().parent / "gaits"
NOMINAL_FILE = "nominal.json"
"""The shipped nominal gait's file name in `GAITS_DIR` (`make gait`)."""

GAIT_ARRAYS = {"alpha": (st.N_U, st.N_ALPHA), "theta_bounds": (2,),
               "q_minus": (st.N_Q,), "dq_minus": (st.N_Q,),
               "q_plus": (st.N_Q,), "dq_plus": (st.N_Q,)}
"""The array fields of a gait record (a gait file, or a library's periodic gait) and their
shapes: alpha (4, 6) rad, theta_bounds (2,) rad, the boundary states (5,) rad and rad/s."""
GAIT_NUMBERS = ("step_length", "period", "speed")
"""The number fields of a gait record, each finite and > 0: m, s, m/s."""


def file_sha256(path: Path | str) -> str:
    """The sha256 (hex) of the file at `path`: the provenance of a gait file."""
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def file_kind(record) -> str | None:
    """What a parsed JSON file holds, by its keys: "gait library" (transitions), "crouch
    library" (levels), "gait file" (alpha: one gait), or None (none of these)."""
    if not isinstance(record, dict):
        return None
    for key, kind in (("transitions", "gait library"), ("levels", "crouch library"),
                      ("alpha", "gait file")):
        if key in record:
            return kind
    return None


def _json_type(value) -> str:
    """The JSON name of a parsed value's type (for messages)."""
    if isinstance(value, bool):
        return "a bool"
    if isinstance(value, (int, float)):
        return f"the number {value!r}"
    if value is None:
        return "null"
    return {dict: "an object", list: "a list", str: "a string"}.get(type(value),
                                                                    type(value).__name__)


def field_name(where: str, key) -> str:
    """The name of field `key` inside `where`: transitions[17], transitions[17].alpha,
    speed_grid["0.45"] (where "" is the file's top level)."""
    if isinstance(key, int):
        return f"{where}[{key}]"
    if not key.isidentifier():
        return f"{where}[{json.dumps(key)}]"
    return f"{where}.{key}" if where else key


class RecordCheck:
    """Reads a gait file and its fields, each checked; the first fault raises one `error`
    whose message names the file, the field, what is wrong and `command` (which rebuilds the
    file): e.g. "gait library lib.json: transitions[17].alpha is not finite (nan at [2, 3]);
    run: make gait-library".

    path: the file (None: a record not read from a file). what: "gait file", "gait library"
    or "crouch library" (what the file must hold, `file_kind`). error: the exception class
    (`GaitFileError` for a gait, `GaitLibraryError` for a library); missing: the class for a
    file that does not exist (default: error). advice: what to do with a file of another
    kind (default: run `command`).

    The field methods take (obj, key, where) and check obj[key], the field named
    `field_name(where, key)`; the `as_*` methods check a value already read, the field
    given by its name or as (where, key). Names are formatted only for a message: a whole
    library's checks cost a few ms.
    """

    def __init__(self, path: Path | None, what: str, command: str, error: type = GaitFileError,
                 missing: type | None = None, advice: str | None = None):
        self.path, self.what, self.command = path, what, command
        self.error, self.missing = error, missing or error
        self.advice = advice or f"run: {command}"

    def fail(self, field, problem: str) -> NoReturn:
        """Raise the error for `field` (a name or (where, key); "": the whole file);
        `problem` says what is wrong."""
        name = field_name(*field) if isinstance(field, tuple) else field
        subject = f"{self.what} {self.path or '(record)'}" + (f": {name}" if name else "")
        raise self.error(f"{subject} {problem}; run: {self.command}") from None

    def read(self) -> tuple[dict, str]:
        """(record, sha256) of the file: it must exist, be whole JSON, hold an object and
        not be a file of another kind (`file_kind`: a gait file given as a library)."""
        path = self.path
        if not path.is_file():
            raise self.missing(f"{self.what} {path} does not exist (or is not a file); run: "
                               f"{self.command}")
        data = path.read_bytes()
        try:
            record = json.loads(data)
        except ValueError as exc:  # JSONDecodeError, UnicodeDecodeError
            self.fail("", f"is not valid JSON, truncated or corrupted ({exc})")
        if not isinstance(record, dict):
            self.fail("", f"holds {_json_type(record)}, expected a JSON object")
        kind = file_kind(record)
        if kind is not None and kind != self.what:
            raise self.error(f"{path} is a {kind}, not a {self.what}; {self.advice}")
        return record, hashlib.sha256(data).hexdigest()

    def get(self, obj: dict, key, where: str = ""):
        """obj[key] (obj an object, checked by the caller), or the error "is missing"."""
        try:
            return obj[key]
        except KeyError:
            self.fail((where, key), "is missing")

    def mapping(self, obj: dict, key, where: str = "") -> dict:
        """obj[key], a JSON object."""
        return self.as_mapping(self.get(obj, key, where), (where, key))

    def as_mapping(self, value, field) -> dict:
        if type(value) is not dict:
            self.fail(field, f"is {_json_type(value)}, expected an object")
        return value

    def sequence(self, obj: dict, key, where: str = "") -> list:
        """obj[key], a JSON list."""
        return self.as_sequence(self.get(obj, key, where), (where, key))

    def as_sequence(self, value, field) -> list:
        if type(value) is not list:
            self.fail(field, f"is {_json_type(value)}, expected a list")
        return value

    def number(self, obj: dict, key, where: str = "", positive: bool = False) -> float:
        """obj[key], a finite number (> 0 if positive), as a float."""
        value = self.get(obj, key, where)
        if type(value) is not float and type(value) is not int:  # (a bool is no number)
            self.fail((where, key), f"is {_json_type(value)}, expected a number")
        if not math.isfinite(value) or (positive and not value > 0):
            self.fail((where, key), f"is {value!r}, expected a finite number"
                                    f"{' > 0' if positive else ''}")
        return float(value)

    def flag(self, obj: dict, key, where: str = "") -> bool:
        """obj[key], a JSON bool."""
        value = self.get(obj, key, where)
        if type(value) is not bool:
            self.fail((where, key), f"is {_json_type(value)}, expected true or false")
        return value

    def string(self, obj: dict, key, where: str = "") -> str:
        """obj[key], a JSON string."""
        value = self.get(obj, key, where)
        if type(value) is not str:
            self.fail((where, key), f"is {_json_type(value)}, expected a string")
        return value

    def array(self, obj: dict, key, where: str = "", shape: tuple = (),
              increasing: bool = False) -> np.ndarray:
        """obj[key] as a finite float array of `shape` (None: any length), strictly
        increasing if `increasing` (1-D arrays: theta_bounds, a grid)."""
        return self.as_array(self.get(obj, key, where), (where, key), shape, increasing)

    def as_array(self, value, field, shape: tuple, increasing: bool = False) -> np.ndarray:
        if type(value) is not list:
            self._bad_array(field, shape, f"is {_json_type(value)}")
        try:
            arr = np.asarray(value)
        except ValueError:  # nested lists of unequal lengths
            self._bad_array(field, shape, "is ragged (lists of unequal lengths)")
        if arr.dtype.kind not in "iuf":
            self._bad_array(field, shape, "holds values that are not numbers")
        if arr.shape != shape and (arr.ndim != len(shape) or any(
                n is not None and n != m for n, m in zip(shape, arr.shape))):
            self._bad_array(field, shape, f"has shape {arr.shape}")
        if arr.dtype != np.float64:
            arr = arr.astype(float)
        # The fast test: a NaN or an infinity makes the sum of squares one (a huge value
        # may too, which the exact test then passes).
        if not math.isfinite(np.vdot(arr, arr)) and not np.isfinite(arr).all():
            at = [int(i) for i in np.argwhere(~np.isfinite(arr))[0]]
            self.fail(field, f"is not finite ({arr[tuple(at)]} at {at})")
        if increasing and not all(a < b for a, b in zip(value, value[1:])):  # 1-D: numbers
            k = next(k for k in range(1, len(value)) if not value[k - 1] < value[k])
            self.fail(field, f"must increase strictly, but {value[k]!r} at [{k}] follows "
                             f"{value[k - 1]!r}")
        return arr

    def _bad_array(self, field, shape: tuple, problem: str) -> NoReturn:
        dims = ", ".join("n" if n is None else str(n) for n in shape)
        self.fail(field, f"{problem}, expected a ({dims}{',' if len(shape) == 1 else ''}) "
                         f"array of numbers")

    def grid(self, obj: dict, key, where: str = "") -> np.ndarray:
        """obj[key], a grid: a list of one or more finite numbers, strictly increasing."""
        return self.as_grid(self.get(obj, key, where), (where, key))

    def as_grid(self, value, field) -> np.ndarray:
        arr = self.as_array(value, field, (None,), increasing=True)
        if not arr.size:
            self.fail(field, "is empty, expected one or more values")
        return arr


def gait_fields(check: RecordCheck, record, where: str = "") -> dict:
    """The gait of `record` (a gait file, or `where` = "periodic[3]" of a library), checked by
    `check`: {name: value} of `GAIT_ARRAYS` (finite float arrays of their shapes, theta_bounds
    increasing) and `GAIT_NUMBERS` (finite floats > 0): the keyword arguments of `Gait`."""
    if where:
        check.as_mapping(record, where)
    fields = {key: check.array(record, key, where, shape, increasing=key == "theta_bounds")
              for key, shape in GAIT_ARRAYS.items()}
    for key in GAIT_NUMBERS:
        fields[key] = check.number(record, key, where, positive=True)
    return fields


def _gait_command(path: Path) -> str:
    """The command that rebuilds gait file `path`: `make gait` for the shipped one; else the
    gait design written to `path`, or to a new PATH for another shipped file (a library)."""
    resolved = path.resolve()
    if resolved == (GAITS_DIR / NOMINAL_FILE).resolve():
        return "make gait"
    target = "PATH" if resolved.parent == GAITS_DIR.resolve() else str(path)
    return f"python -m codegen.gait_design --out {target}"


@dataclasses.dataclass(frozen=True)
class Gait:
    """alpha: (4, 6) Bezier coefficients of y_d for q1..q4, rad.
    theta_bounds: (2,) theta at the start and end of the step, rad.
    q_minus, dq_minus: (5,) pre-impact state of the periodic orbit; q_plus, dq_plus: post-impact.
    step_length: m. period: s. speed: m/s. record: the whole gait file.
    sha256: the gait file's sha256 (hex; set by `load`, None for a gait not read from a file):
    its provenance in a campaign spec.
    """

    alpha: np.ndarray
    theta_bounds: np.ndarray
    q_minus: np.ndarray
    dq_minus: np.ndarray
    q_plus: np.ndarray
    dq_plus: np.ndarray
    step_length: float
    period: float
    speed: float
    record: dict
    sha256: str | None = dataclasses.field(default=None, compare=False)

    @classmethod
    def load(cls, path: Path | str | None = None) -> "Gait":
        """Load and check a gait file (default: the shipped nominal 0.45 m gait,
        `GAITS_DIR / NOMINAL_FILE`). A missing file raises `MissingGaitFile` (a
        FileNotFoundError); a malformed one, or one that holds no gait (a gait library),
        `GaitFileError` naming the file, the field and `make gait`."""
        path = Path(path) if path is not None else GAITS_DIR / NOMINAL_FILE
        check = RecordCheck(path, "gait file", _gait_command(path), GaitFileError,
                            missing=MissingGaitFile,
                            advice="give a gait file written by python -m codegen.gait_design "
                                   "--out PATH (the shipped one: make gait)")
        record, sha256 = check.read()
        return cls(**gait_fields(check, record), record=record, sha256=sha256)


def reanchored(alpha: np.ndarray, theta_bounds, q: np.ndarray, dq: np.ndarray):
    """The gait (alpha (4, 6), theta_bounds (2,)) re-anchored on the state (q, dq) (5,) so that
    y = dy = 0 there (Westervelt, Grizzle, Canudas de Wit 2003).

    theta_start becomes theta(q), and the first two Bezier coefficients of every output come
    from the state: alpha_0 = q_act, alpha_1 = alpha_0 + (theta_end - theta_start) / M
    dq_act / dtheta. alpha_2..alpha_5 stay, so the outputs blend back onto the gait within the
    step. On the gait's own orbit this changes nothing. Returns (alpha, theta_bounds) copies,
    or None if theta is not increasing or already past theta_end (nothing to anchor on).
    """
    theta = float(np.dot(st.THETA_COEFFS, q))
    dtheta = float(np.dot(st.THETA_COEFFS, dq))
    theta_end = float(theta_bounds[1])
    if not (dtheta > 0 and theta < theta_end):
        return None
    alpha = np.array(alpha, dtype=float)
    q_act, dq_act = np.asarray(q)[list(st.ACTUATED)], np.asarray(dq)[list(st.ACTUATED)]
    alpha[:, 0] = q_act
    alpha[:, 1] = q_act + (theta_end - theta) / st.BEZIER_DEGREE * dq_act / dtheta
    return alpha, np.array([theta, theta_end])


def poses_on_gait(alpha: np.ndarray, theta_bounds, n: int = 31) -> np.ndarray:
    """(n, 5) configurations q (rad) on the gait's zero-dynamics surface at n evenly spaced
    theta from theta_bounds[0] to theta_bounds[1]: q_act = y_d(s) (the Bezier outputs, alpha
    (4, 6)), and the torso angle from theta = THETA_COEFFS . q."""
    s = np.linspace(0.0, 1.0, n)
    k = np.arange(st.N_ALPHA)
    binom = np.array([math.comb(st.BEZIER_DEGREE, int(i)) for i in k], dtype=float)
    basis = binom * s[:, None] ** k * (1.0 - s[:, None]) ** (st.BEZIER_DEGREE - k)  # (n, 6)
    q = np.zeros((n, st.N_Q))
    act = list(st.ACTUATED)
    q[:, act] = basis @ np.asarray(alpha, dtype=float).T
    theta = theta_bounds[0] + s * (theta_bounds[1] - theta_bounds[0])
    coeffs = np.asarray(st.THETA_COEFFS)
    rest = [i for i in range(st.N_Q) if i not in act]  # the unactuated torso angle
    q[:, rest[0]] = (theta - q[:, act] @ coeffs[act]) / coeffs[rest[0]]
    return q
