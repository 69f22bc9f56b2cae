"""`Rabbit`: the compiled RABBIT model behind a validated numpy interface (docs/formats.md).

Dynamics in the stance phase (stance foot pinned at the origin):

    M(q) ddq + bias(q, dq) + friction(dq) = B u,    B = input_matrix() = [I4; 0]

with bias = C(q, dq) dq + G(q). Inputs are checked once here (shape, finiteness); the generated
C behind it is called through preallocated buffers. Returned arrays are fresh copies.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from rabbit_cbf.model import generated
from rabbit_model import parameters as par
from rabbit_model import state as st


def as_vector(x, name: str, n: int) -> np.ndarray:
    """x as a finite float array of shape (n,); raise ValueError naming `name` otherwise."""
    arr = np.asarray(x, dtype=float)
    if arr.shape != (n,):
        raise ValueError(f"{name} must have shape ({n},), got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        bad = np.flatnonzero(~np.isfinite(arr)).tolist()
        raise ValueError(f"{name} must be finite, got NaN or inf at index {bad}: {arr.tolist()}")
    return arr


IMPACT_GROUND_TOL = 1e-6
"""m: how far from the ground the swing foot may be for `Rabbit.impact` (the simulator
locates touchdown to 1e-9 s, i.e. to well under a micrometre)."""


def finite_number(value, name: str, *, positive: bool = True, unit: str = "") -> float:
    """value as a float if it is a finite real number > 0 (positive) or >= 0; else
    ValueError naming `name` (booleans and strings are refused, not converted)."""
    import numbers

    bound = "> 0" if positive else ">= 0"
    if (isinstance(value, bool) or not isinstance(value, numbers.Real)
            or not math.isfinite(value) or not (value > 0 if positive else value >= 0)):
        raise ValueError(f"{name} must be a finite number {bound}{' ' + unit if unit else ''}, "
                         f"got {value!r}")
    return float(value)


@dataclass(frozen=True)
class ImpactResult:
    """State right after touchdown, legs already relabelled.

    q: (5,) rad, unchanged configuration with the legs swapped. dq: (5,) rad/s.
    impulse: (2,) (tangential, normal) impulse of the ground on the landing foot, N s, in the
    axes of `Rabbit.points` (tangential along +x, normal along +z).
    """

    q: np.ndarray
    dq: np.ndarray
    impulse: np.ndarray


class Rabbit:
    """The RABBIT model compiled from codegen/ (see `rabbit_model.state` for the coordinates).

    rotor_inertia: include the reflected rotor inertia (0.83 kg m^2 on each actuated joint).
    friction: include joint friction (viscous + smoothed Coulomb, `parameters.py`).
    generated_dir: where the compiled model lives (default: generated/ or
    $RABBIT_CBF_GENERATED_DIR). Raises MissingGeneratedCode / StaleGeneratedCode if it is
    missing or does not match codegen/.
    """

    def __init__(self, *, rotor_inertia: bool = True, friction: bool = True,
                 generated_dir: Path | str | None = None):
        self.lib = generated.load(generated_dir)
        self.rotor_inertia = bool(rotor_inertia)
        self.has_friction = bool(friction)
        self.model_params = np.array(par.model_params(rotor_inertia, friction))
        """Runtime parameter vector of the generated functions, `state.MODEL_PARAM_NAMES`."""
        self._B = self.lib.input_matrix().copy()
        self._B.setflags(write=False)

    def __repr__(self) -> str:
        return f"Rabbit(rotor_inertia={self.rotor_inertia}, friction={self.has_friction})"

    def mass_matrix(self, q) -> np.ndarray:
        """M(q), (5, 5), kg m^2 (rotor inertia on q1..q4 when enabled). q: (5,) rad."""
        return self.lib.mass_matrix(as_vector(q, "q", st.N_Q), self.model_params).copy()

    def bias(self, q, dq) -> np.ndarray:
        """C(q, dq) dq + G(q), (5,), N m; friction not included. q: (5,) rad, dq: (5,) rad/s."""
        return self.lib.bias(as_vector(q, "q", st.N_Q), as_vector(dq, "dq", st.N_Q),
                             self.model_params).copy()

    def gravity(self, q) -> np.ndarray:
        """G(q) = dV/dq, (5,), N m. q: (5,) rad."""
        return self.lib.gravity(as_vector(q, "q", st.N_Q), self.model_params).copy()

    def friction(self, dq) -> np.ndarray:
        """Joint friction torques Fv dq + Fs (2/pi) atan(k dq), (5,), N m (zero on q5).
        dq: (5,) rad/s. All zeros for Rabbit(friction=False)."""
        return self.lib.friction(as_vector(dq, "dq", st.N_Q), self.model_params).copy()

    def input_matrix(self) -> np.ndarray:
        """B, (5, 4): u = (u1..u4) drives q1..q4 (read-only)."""
        return self._B

    def stance_dynamics(self, q, dq, u) -> np.ndarray:
        """ddq = M^-1 (B u - bias - friction), (5,), rad/s^2. u: (4,) N m."""
        return self.lib.stance_dynamics(as_vector(q, "q", st.N_Q), as_vector(dq, "dq", st.N_Q),
                                        as_vector(u, "u", st.N_U), self.model_params).copy()

    def energy(self, q, dq) -> tuple[float, float]:
        """(kinetic, potential) energy, J; potential is zero at stance-foot height."""
        kinetic, potential = self.lib.energy(as_vector(q, "q", st.N_Q),
                                             as_vector(dq, "dq", st.N_Q), self.model_params)
        return float(kinetic[0]), float(potential[0])

    def impact(self, q_minus, dq_minus, *, check: bool = True,
               model_params=None) -> ImpactResult:
        """Rigid, plastic, no-slip impact of the swing foot, then leg relabelling.

        q_minus: (5,) rad, dq_minus: (5,) rad/s, the state on the guard just before touchdown:
        the swing foot within `IMPACT_GROUND_TOL` of the ground and moving down, else
        ValueError (an impact anywhere else is not a touchdown; its "impulse" would be
        meaningless). check=False skips that test, for analysis of arbitrary states.
        model_params: the generated functions' parameter vector to use instead of this
        model's (`state.MODEL_PARAM_NAMES`; a simulator's plant with a model error).
        """
        q_minus = as_vector(q_minus, "q_minus", st.N_Q)
        dq_minus = as_vector(dq_minus, "dq_minus", st.N_Q)
        if check:
            p, v, _ = self.lib.swing_foot(q_minus, dq_minus)
            if abs(p[1]) > IMPACT_GROUND_TOL or not v[1] < 0:
                raise ValueError(
                    f"impact: the swing foot must be on the ground (|z| <= "
                    f"{IMPACT_GROUND_TOL} m) and moving down, got z = {p[1]:.3g} m, vertical "
                    f"velocity {v[1]:.3g} m/s; pass check=False to apply the map anyway")
        params = self.model_params if model_params is None else as_vector(
            model_params, "model_params", len(st.MODEL_PARAM_NAMES))
        q_plus, dq_plus, impulse, _ = self.lib.impact(q_minus, dq_minus, params)
        return ImpactResult(q_plus.copy(), dq_plus.copy(), impulse.copy())

    def relabel(self, q, dq) -> tuple[np.ndarray, np.ndarray]:
        """Swap the legs' roles in (q, dq) without an impact; an involution."""
        q_r, dq_r = self.lib.relabel(as_vector(q, "q", st.N_Q), as_vector(dq, "dq", st.N_Q))
        return q_r.copy(), dq_r.copy()

    def swing_foot(self, q, dq) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(p_swing_foot (2,) m, v_swing_foot (2,) m/s, J_swing_foot (2, 5) m/rad)."""
        p, v, J = self.lib.swing_foot(as_vector(q, "q", st.N_Q), as_vector(dq, "dq", st.N_Q))
        return p.copy(), v.copy(), J.copy()

    def points(self, q) -> dict[str, np.ndarray]:
        """Named points, each (2,) = (x forward, z up) in m, stance foot at the origin.

        Keys: 'stance_foot', 'stance_knee', 'hip', 'torso_top', 'swing_knee', 'swing_foot'.
        """
        pts = self.lib.points(as_vector(q, "q", st.N_Q))
        return {name: pts[:, i].copy() for i, name in enumerate(st.POINT_NAMES)}
