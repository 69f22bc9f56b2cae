"""Records read back are checked before they are trusted: one checker for every JSON record
rabbit-cbf reads (gait files and libraries, `rabbit_cbf.gaits.gait`, `rabbit_cbf.gaits.library`;
campaign.json, `rabbit_cbf.runs.campaign`).

A fault (a missing or truncated file, a missing key, a value of the wrong type, shape or
sign, a NaN, a grid out of order) raises one error whose message names the file, the field
(`field_name`: `transitions[17].alpha`, `runs[3].sim_time_s`), what is wrong and what to do.
"""

from __future__ import annotations

import hashlib
import json
import math
from pathlib import Path
from typing import NoReturn

import numpy as np


def json_type(value) -> str:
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
    """Reads a record (a JSON file written by rabbit-cbf: a gait file, a gait library,
    campaign.json) and its fields, each checked; the first fault raises one `error` whose
    message names the file, the field, what is wrong and what to do: e.g. "gait library
    lib.json: transitions[17].alpha is not finite (nan at [2, 3]); run: make gait-library".

    path: the file (None: a record not read from a file). what: what the file must hold ("gait
    file", "gait library", "crouch library"; "": named by its path alone). command: the
    command that rebuilds the file; remedy: what the message ends with (default "run:
    <command>"). error: the exception class; missing: the class for a file that does not exist
    (default: error). advice: what to do with a file of another kind (default: the remedy).

    The field methods take (obj, key, where) and check obj[key], the field named
    `field_name(where, key)`; the `as_*` methods check a value already read, the field
    given by its name or as (where, key). Names are formatted only for a message: a whole
    library's checks cost a few ms.
    """

    def __init__(self, path: Path | None, what: str, command: str | None = None,
                 error: type = ValueError, missing: type | None = None,
                 advice: str | None = None, remedy: str | None = None):
        self.path, self.what, self.command = path, what, command
        self.error, self.missing = error, missing or error
        self.remedy = remedy or f"run: {command}"
        self.advice = advice or self.remedy

    def fail(self, field, problem: str) -> NoReturn:
        """Raise the error for `field` (a name or (where, key); "": the whole file);
        `problem` says what is wrong."""
        name = field_name(*field) if isinstance(field, tuple) else field
        subject = " ".join(str(part) for part in (self.what, self.path or "(record)") if part)
        raise self.error(f"{subject}{': ' + name if name else ''} {problem}; "
                         f"{self.remedy}") from None

    def read(self, kind_of=None) -> tuple[dict, str]:
        """(record, sha256) of the file: it must exist, be whole JSON and hold an object.
        kind_of: callable(record) -> what the record holds, or None: a record of another
        kind than `what` (a gait file given as a library) is refused with `advice`."""
        path = self.path
        if not path.is_file():
            raise self.missing(f"{' '.join(p for p in (self.what, str(path)) if p)} does not "
                               f"exist (or is not a file); {self.remedy}")
        data = path.read_bytes()
        try:
            record = json.loads(data)
        except ValueError as exc:  # JSONDecodeError, UnicodeDecodeError
            self.fail("", f"is not valid JSON, truncated or corrupted ({exc})")
        if not isinstance(record, dict):
            self.fail("", f"holds {json_type(record)}, expected a JSON object")
        kind = None if kind_of is None else kind_of(record)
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
            self.fail(field, f"is {json_type(value)}, expected an object")
        return value

    def sequence(self, obj: dict, key, where: str = "") -> list:
        """obj[key], a JSON list."""
        return self.as_sequence(self.get(obj, key, where), (where, key))

    def as_sequence(self, value, field) -> list:
        if type(value) is not list:
            self.fail(field, f"is {json_type(value)}, expected a list")
        return value

    def number(self, obj: dict, key, where: str = "", positive: bool = False,
               non_negative: bool = False, nullable: bool = False) -> float | None:
        """obj[key], a finite number (> 0 if positive, >= 0 if non_negative; null allowed if
        nullable, returned as None), as a float."""
        value = self.get(obj, key, where)
        if value is None and nullable:
            return None
        expected = (f"a finite number{' > 0' if positive else ' >= 0' if non_negative else ''}"
                    f"{' or null' if nullable else ''}")
        if type(value) is not float and type(value) is not int:  # (a bool is no number)
            self.fail((where, key), f"is {json_type(value)}, expected {expected}")
        if not math.isfinite(value) or (positive and not value > 0) or (
                non_negative and value < 0):
            self.fail((where, key), f"is {value!r}, expected {expected}")
        return float(value)

    def count(self, obj: dict, key, where: str = "", minimum: int = 0) -> int:
        """obj[key], an integer >= minimum."""
        return self.as_count(self.get(obj, key, where), (where, key), minimum)

    def as_count(self, value, field, minimum: int = 0) -> int:
        if type(value) is not int or value < minimum:
            self.fail(field, f"is {json_type(value)}, expected an integer >= {minimum}")
        return value

    def flag(self, obj: dict, key, where: str = "") -> bool:
        """obj[key], a JSON bool."""
        value = self.get(obj, key, where)
        if type(value) is not bool:
            self.fail((where, key), f"is {json_type(value)}, expected true or false")
        return value

    def string(self, obj: dict, key, where: str = "") -> str:
        """obj[key], a JSON string."""
        value = self.get(obj, key, where)
        if type(value) is not str:
            self.fail((where, key), f"is {json_type(value)}, expected a string")
        return value

    def array(self, obj: dict, key, where: str = "", shape: tuple = (),
              increasing: bool = False) -> np.ndarray:
        """obj[key] as a finite float array of `shape` (None: any length), strictly
        increasing if `increasing` (1-D arrays: theta_bounds, a grid)."""
        return self.as_array(self.get(obj, key, where), (where, key), shape, increasing)

    def as_array(self, value, field, shape: tuple, increasing: bool = False) -> np.ndarray:
        if type(value) is not list:
            self._bad_array(field, shape, f"is {json_type(value)}")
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
