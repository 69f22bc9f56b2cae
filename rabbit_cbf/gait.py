"""A periodic HZD gait: virtual-constraint coefficients and the orbit's boundary states.

Gait files are written by `make gait` (codegen/gait_design.py) into rabbit_cbf/gaits/.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from rabbit_cbf import state as st

GAITS_DIR = Path(__file__).resolve().parent / "gaits"


@dataclass(frozen=True)
class Gait:
    """alpha: (4, 6) Bezier coefficients of y_d for q1..q4, rad.
    theta_bounds: (2,) theta at the start and end of the step, rad.
    q_minus, dq_minus: (5,) pre-impact state of the periodic orbit; q_plus, dq_plus: post-impact.
    step_length: m. period: s. speed: m/s. record: the whole gait file.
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

    @classmethod
    def load(cls, path: Path | str | None = None) -> "Gait":
        """Load a gait file (default: the shipped nominal 0.45 m gait)."""
        path = Path(path) if path is not None else GAITS_DIR / "nominal.json"
        if not path.is_file():
            raise FileNotFoundError(f"gait file {path} does not exist; run: make gait")
        rec = json.loads(path.read_text())
        alpha = np.array(rec["alpha"], dtype=float)
        if alpha.shape != (st.N_U, st.N_ALPHA):
            raise ValueError(f"{path}: alpha must have shape ({st.N_U}, {st.N_ALPHA}) for Bezier "
                             f"degree {st.BEZIER_DEGREE}, got {alpha.shape}")
        vec = {k: np.array(rec[k], dtype=float) for k in
               ("theta_bounds", "q_minus", "dq_minus", "q_plus", "dq_plus")}
        if not vec["theta_bounds"][1] > vec["theta_bounds"][0]:
            raise ValueError(f"{path}: theta_bounds must increase, got {vec['theta_bounds']}")
        return cls(alpha=alpha, step_length=float(rec["step_length"]),
                   period=float(rec["period"]), speed=float(rec["speed"]), record=rec, **vec)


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
