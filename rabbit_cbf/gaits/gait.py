"""A periodic HZD gait: virtual-constraint coefficients and the orbit's boundary states.

Gait files are written by `make gait` (gaitopt/design.py) into rabbit_cbf/gaits/.

Every gait file is checked when it is read (`records.RecordCheck`, `gait_fields`): a missing or
truncated file, a missing key, a value of the wrong type or shape, a NaN or a bound out of
order is refused with one error naming the file, the field and the command that rebuilds
the file, before anything is simulated. The gait libraries (`rabbit_cbf.gaits.library`) are
read through the same checks.

Every gait file and library records the model it was designed for (`made_by.model_hash`, the
numeric model hash, `rabbit_model.contract.model_hash`) and is refused under
another model (`check_model_hash`): a gait of another robot would walk this one into the
ground. A file that records no model hash (a gait file designed before gait files recorded
it) is refused the same way, naming the command that rebuilds it: nothing says which robot
it is for.
"""

from __future__ import annotations

import dataclasses
import hashlib
import math
import shlex
from pathlib import Path

import numpy as np

from rabbit_model import state as st
from rabbit_cbf.errors import GaitFileError, MissingGaitFile
from rabbit_cbf.files.records import RecordCheck

GAITS_DIR = Path(__file__).resolve().parent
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


DESIGN_COMMAND = "python -m gaitopt.design"
"""The command that designs a gait file (`gaitopt/design.py`)."""


def check_model_hash(check: RecordCheck, record: dict, compare: bool = True) -> str:
    """The model hash `record` (a gait file's or a library's, read by `check`) was built for:
    its string `made_by.model_hash`. Refused (`check.fail`, naming the file and `check`'s
    rebuild command) if it records none (made_by or its model_hash missing: a file of an
    older rabbit-cbf, built for a model nothing names) or another model's than this one
    (`rabbit_model.contract.same_model`; compare=False: only that it records one)."""
    made_by = record.get("made_by")
    if not isinstance(made_by, dict) or "model_hash" not in made_by:
        check.fail("made_by.model_hash", "is missing: the file does not record the model it "
                                         "was built for (it may be another robot's)")
    built_for = check.string(made_by, "model_hash", "made_by")
    from rabbit_model import contract

    if compare and not contract.same_model(built_for):
        subject = " ".join(str(part) for part in (check.what, check.path) if part)
        raise check.error(f"{subject} was built for another model (model hash "
                          f"{built_for[:12]}..., this model's {contract.model_hash()[:12]}...); "
                          f"run: {check.command}")
    return built_for


def gait_command(path: Path, record=None) -> str:
    """The command that rebuilds gait file `path`: `make gait` for the shipped one; else the
    gait design (with the options it was designed with, `made_by.arguments` of its `record`
    if that is a list of strings) written to `path`, or to a new PATH for another shipped
    file (a library)."""
    resolved = path.resolve()
    if resolved == (GAITS_DIR / NOMINAL_FILE).resolve():
        return "make gait"
    target = "PATH" if resolved.parent == GAITS_DIR.resolve() else str(path)
    made_by = record.get("made_by") if isinstance(record, dict) else None
    arguments = made_by.get("arguments") if isinstance(made_by, dict) else None
    if not (isinstance(arguments, list) and all(isinstance(a, str) for a in arguments)):
        arguments = []  # (a file of an older design, or none read yet: the default design)
    return shlex.join([*DESIGN_COMMAND.split(), *arguments, "--out", target])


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
    def load(cls, path: Path | str | None = None, check_model: bool = True) -> "Gait":
        """Load and check a gait file (default: the shipped nominal 0.45 m gait,
        `GAITS_DIR / NOMINAL_FILE`). A missing file raises `MissingGaitFile` (a
        FileNotFoundError); a malformed one, one that holds no gait (a gait library), one
        that records no model hash or (check_model) one built for another model
        (`check_model_hash`), `GaitFileError` naming the file, the field and the command
        that rebuilds it (`gait_command`: `make gait` for the shipped one)."""
        path = Path(path) if path is not None else GAITS_DIR / NOMINAL_FILE
        check = RecordCheck(path, "gait file", gait_command(path), GaitFileError,
                            missing=MissingGaitFile,
                            advice=f"give a gait file written by {DESIGN_COMMAND} --step-length "
                                   f"L --out PATH (the shipped one: make gait)")
        record, sha256 = check.read(kind_of=file_kind)
        check.command = gait_command(path, record)
        check.remedy = f"run: {check.command}"
        gait = cls(**gait_fields(check, record), record=record, sha256=sha256)
        check_model_hash(check, record, compare=check_model)
        return gait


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


def torso_swing_scaled(alpha: np.ndarray, theta_bounds, scale: float) -> np.ndarray:
    """The gait alpha (4, 6) with the torso's pitch about its value at the step's start times
    `scale` (< 1: a smaller swing), the legs' absolute angles kept: the torso angle is
    q5 = theta - q1 - q3/2 on the gait, so each Bezier column j >= 2 adds
    (1 - scale) (q5_j - q5_0) to both hips (q1, q2 are relative to the torso). Columns 0 and
    1 (the step's initial pose and rate, as re-anchored) stay. Returns a copy."""
    alpha = np.array(alpha, dtype=float)
    degree = st.BEZIER_DEGREE
    theta = theta_bounds[0] + (theta_bounds[1] - theta_bounds[0]) * np.arange(degree + 1) / degree
    coeffs = np.asarray(st.THETA_COEFFS)
    act = list(st.ACTUATED)
    torso = (theta - coeffs[act] @ alpha) / coeffs[st.TORSO]  # q5's Bezier coefficients
    shift = (1.0 - scale) * (torso[2:] - torso[0])
    alpha[st.STANCE_HIP, 2:] += shift
    alpha[st.SWING_HIP, 2:] += shift
    return alpha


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
