"""RABBIT's physical parameters: the single source of truth for codegen and runtime.

Values are RABBIT as built (Westervelt, Buche & Grizzle, IJRR 2004, Table 1). This module is
plain data (no casadi). `codegen/` compiles the geometry (link lengths) and gravity into the
generated C and hashes this file as one of its inputs, so editing it makes the generated code
stale until `make codegen` is rerun. The inertial parameters (each link's mass, COM offset and
inertia), the rotor inertia and the friction are *runtime* inputs of the generated functions
(`model_params`): a simulated robot that differs from the controller's model needs no other
code. The gait files record the hash of these numbers (`rabbit_model.contract.model_hash`).
"""

from __future__ import annotations

from dataclasses import dataclass

from rabbit_model import state as st

GRAVITY = 9.81
"""Gravitational acceleration, m/s^2."""


@dataclass(frozen=True)
class Link:
    """One rigid link of the planar chain.

    mass: kg. length: m. com_offset: distance of the centre of mass from the link's *upper*
    joint along the link, m (for the torso: above the hip). inertia: about the COM, kg m^2.
    """

    mass: float
    length: float
    com_offset: float
    inertia: float


TORSO = Link(mass=12.0, length=0.625, com_offset=0.24, inertia=1.33)
FEMUR = Link(mass=6.8, length=0.40, com_offset=0.11, inertia=0.47)
TIBIA = Link(mass=3.2, length=0.40, com_offset=0.24, inertia=0.20)
LINKS = dict(zip(st.BODY_LINKS, (TORSO, FEMUR, TIBIA)))
"""Each body link by its `state.BODY_LINKS` name."""

ROTOR_INERTIA = 3.32e-4
"""Rotor inertia of each of the four joint motors, kg m^2 (motor side)."""
GEAR_RATIO = 50.0
"""Harmonic-drive reduction between motor and joint."""
REFLECTED_ROTOR_INERTIA = ROTOR_INERTIA * GEAR_RATIO**2
"""Rotor inertia seen at the joint, kg m^2 (= 0.83); added to M's diagonal for q1..q4."""

HIP_VISCOUS = 16.5
"""Hip viscous friction Fv, N m s/rad (joint side)."""
HIP_COULOMB = 15.0
"""Hip Coulomb friction Fs, N m."""
KNEE_VISCOUS = 5.48
"""Knee viscous friction Fv, N m s/rad."""
KNEE_COULOMB = 8.84
"""Knee Coulomb friction Fs, N m."""
FRICTION_SMOOTHING = 20.0
"""Smoothing constant k of the Coulomb term Fs*(2/pi)*atan(k*dq), s/rad.

With k = 20 the Coulomb torque reaches 90% of Fs at |dq| = 0.32 rad/s, well below the joint
speeds of walking (1-4 rad/s), while keeping the stance ODE non-stiff for a 1e-4 s..1e-3 s step.
"""

TORQUE_LIMIT = 150.0
"""Joint torque limit |u_i|, N m."""
GROUND_FRICTION = 0.6
"""Ground friction coefficient used by the validity checks (no-slip requires |t/n| <= 0.6)."""


def model_params(rotor_inertia: bool = True, friction: bool = True) -> list[float]:
    """The nominal runtime parameter vector of the generated model functions, (15,), in
    `state.MODEL_PARAM_NAMES` order; switching a feature off zeroes its coefficients."""
    links = []
    for link in LINKS.values():
        links += [getattr(link, name) for name in st.LINK_PARAM_FIELDS]
    return [
        REFLECTED_ROTOR_INERTIA if rotor_inertia else 0.0,
        HIP_VISCOUS if friction else 0.0,
        HIP_COULOMB if friction else 0.0,
        KNEE_VISCOUS if friction else 0.0,
        KNEE_COULOMB if friction else 0.0,
        FRICTION_SMOOTHING,
        *links,
    ]
