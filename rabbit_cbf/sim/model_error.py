"""How the simulated robot (the plant, the truth) differs from the controller's model (its
belief): `ModelError`, applied by both simulators.

The generated functions take RABBIT's inertial and friction numbers as a runtime vector
(`state.MODEL_PARAM_NAMES`), so the plant is the same compiled code with another vector:
`ModelError.plant_params(belief)` builds it. Per link kind (`state.BODY_LINKS`: the torso,
both femurs, both tibias) the mass and inertia scale together (a uniformly denser link); a
torso payload is a point mass on the torso's axis, which moves the torso's COM and adds to
its inertia about the new COM (parallel axes). Per joint kind (`state.JOINTS`: both hips,
both knees) the viscous and Coulomb friction scale together. The controller's measurement can
be noisy and its torque late (`measured_controller` in `rabbit_cbf.sim.loop`).
"""

from __future__ import annotations

import dataclasses
import math
import numbers
from dataclasses import dataclass, field

import numpy as np

from rabbit_cbf.model.robot import finite_number
from rabbit_cbf.options import FIELD_DEFAULT, option, name_value
from rabbit_model import parameters as par
from rabbit_model import state as st

DELAY_TICKS = (0, 1, 2, 3)
"""The input delays a `ModelError` can give, in control ticks."""
FRICTION_PARAMS = {joint: (f"{joint}_viscous", f"{joint}_coulomb") for joint in st.JOINTS}
"""The model-parameter names of each joint kind's friction."""


def _scales(value, what: str, names: tuple) -> tuple:
    """value ({name: scale} or ((name, scale), ...)) as sorted ((name, float), ...); a
    ValueError names a name not in `names`, a repeated one, or a scale that is not a finite
    number > 0."""
    try:
        pairs = list(value.items()) if isinstance(value, dict) else [tuple(p) for p in value]
        if any(len(p) != 2 for p in pairs):
            raise ValueError
    except (TypeError, ValueError):
        raise ValueError(f"{what} must be NAME=SCALE pairs, got {value!r}") from None
    seen = {}
    for name, scale in pairs:
        if name not in names:
            raise ValueError(f"{what}: no {name!r} in RABBIT's model; choose from "
                             f"{', '.join(names)}")
        if name in seen:
            raise ValueError(f"{what}: {name} is given twice")
        seen[name] = finite_number(scale, f"{what} {name}")
    return tuple(sorted(seen.items()))


@dataclass(frozen=True)
class ModelError:
    """How the plant differs from the model the controller uses (the module docstring).

    mass_scale: every link's mass and inertia times this (the rotor inertia, the friction and
        the geometry stay).
    link_mass_scale: ((link, scale), ...), one link kind's (`state.BODY_LINKS`) mass and
        inertia times scale, on top of mass_scale.
    torso_payload: kg, a point mass on the torso's axis, payload_offset m from the hip (by
        default at the torso's COM).
    friction_scale: the joint friction (viscous and Coulomb) times this.
    joint_friction_scale: ((joint, scale), ...), one joint kind's (`state.JOINTS`) friction
        times scale, on top of friction_scale.
    noise_q, noise_dq: standard deviation of the zero-mean Gaussian noise on the angles (rad)
        and rates (rad/s) the controller is given (the plant keeps the true state), drawn
        from `noise_seed`.
    delay_ticks: one of `DELAY_TICKS`: the torque applied in a tick is the one computed that
        many ticks before.
    torso_com_shift: m, the torso's centre of mass moved along the torso (up > 0).
    """

    mass_scale: float = field(default=1.0, metadata=option(
        "--mass-scale", "every link's mass and inertia times this (e.g. 1.1 for +10%%)",
        shown=FIELD_DEFAULT, type=float))
    link_mass_scale: tuple = field(default=(), metadata=option(
        "--link-mass-scale", f"one link's mass and inertia times SCALE, on top of "
        f"--mass-scale (repeatable); LINK is one of {', '.join(st.BODY_LINKS)} (both legs)",
        type=name_value, action="append", metavar="LINK=SCALE"))
    torso_payload: float = field(default=0.0, metadata=option(
        "--torso-payload", "kg, a point mass on the torso", shown=FIELD_DEFAULT, type=float,
        metavar="KG"))
    payload_offset: float = field(default=par.TORSO.com_offset, metadata=option(
        "--payload-offset", "m, where the payload sits along the torso from the hip (default "
        f"{par.TORSO.com_offset:g}: the torso's COM)", type=float, metavar="D"))
    friction_scale: float = field(default=1.0, metadata=option(
        "--friction-scale", "the joint friction times this (e.g. 0.7 for -30%%)",
        shown=FIELD_DEFAULT, type=float))
    joint_friction_scale: tuple = field(default=(), metadata=option(
        "--joint-friction-scale", f"one joint's friction times SCALE, on top of "
        f"--friction-scale (repeatable); JOINT is one of {', '.join(st.JOINTS)} (both legs)",
        type=name_value, action="append", metavar="JOINT=SCALE"))
    noise_q: float = field(default=0.0, metadata=option(
        "--noise", "Gaussian noise on the angles (rad) and rates (rad/s) the controller "
        "measures", shown=FIELD_DEFAULT, pair=("noise_q", "noise_dq"), type=float, nargs=2,
        metavar=("Q_STD", "DQ_STD")))
    noise_dq: float = 0.0
    delay_ticks: int = field(default=0, metadata=option(
        "--delay-ticks", "the torque is applied this many ticks late", shown=FIELD_DEFAULT,
        type=int, choices=DELAY_TICKS))
    noise_seed: int = 0
    """The noise generator's seed (a walk: its terrain seed; a campaign: each run's seed)."""
    torso_com_shift: float = field(default=0.0, metadata=option(
        "--torso-com-shift", "m, the torso's COM moved along the torso (up > 0)",
        shown=FIELD_DEFAULT, type=float))

    def __post_init__(self):
        for name in ("mass_scale", "friction_scale"):
            finite_number(getattr(self, name), name)
        for name in ("noise_q", "noise_dq", "torso_payload"):
            finite_number(getattr(self, name), name, positive=False,
                          unit="kg" if name == "torso_payload" else "")
        object.__setattr__(self, "link_mass_scale",
                           _scales(self.link_mass_scale, "link_mass_scale", st.BODY_LINKS))
        object.__setattr__(self, "joint_friction_scale",
                           _scales(self.joint_friction_scale, "joint_friction_scale",
                                   st.JOINTS))
        if (isinstance(self.delay_ticks, bool) or not isinstance(self.delay_ticks, numbers.Integral)
                or self.delay_ticks not in DELAY_TICKS):
            raise ValueError(f"delay_ticks must be one of {list(DELAY_TICKS)}, got "
                             f"{self.delay_ticks!r}")
        length = par.TORSO.length
        for name, low in (("torso_com_shift", -length), ("payload_offset", 0.0)):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, numbers.Real) or not (
                    math.isfinite(value) and low <= value <= length):
                raise ValueError(f"{name} must be a finite number of m along the torso "
                                 f"({low:g} to {length:g}), got {value!r}")

    @property
    def is_nominal(self) -> bool:
        return self == ModelError(noise_seed=self.noise_seed)

    def plant_params(self, model_params) -> np.ndarray:
        """The plant's (truth's) model parameter vector (15,) (`state.MODEL_PARAM_NAMES`) for a
        controller whose model is `model_params` (the belief): a copy, changed as this error
        says. With no inertial or friction error it equals the belief exactly."""
        p = np.array(model_params, dtype=float)
        index = st.MODEL_PARAM
        links = dict(self.link_mass_scale)
        for link in st.BODY_LINKS:
            scale = self.mass_scale * links.get(link, 1.0)
            if scale != 1.0:
                p[index[f"{link}_mass"]] *= scale
                p[index[f"{link}_inertia"]] *= scale
        p[index["torso_com_offset"]] += self.torso_com_shift
        if self.torso_payload:
            m, c, inertia = (p[index[f"torso_{name}"]] for name in st.LINK_PARAM_FIELDS)
            mp, d = self.torso_payload, self.payload_offset
            total = m + mp
            com = (m * c + mp * d) / total
            p[index["torso_mass"]] = total
            p[index["torso_com_offset"]] = com
            # Parallel axes: the torso's own inertia and the point mass, about the new COM.
            p[index["torso_inertia"]] = inertia + m * (c - com) ** 2 + mp * (d - com) ** 2
        joints = dict(self.joint_friction_scale)
        for joint, names in FRICTION_PARAMS.items():
            scale = self.friction_scale * joints.get(joint, 1.0)
            if scale != 1.0:
                for name in names:
                    p[index[name]] *= scale
        return p

    def record(self) -> dict:
        record = dataclasses.asdict(self)
        record["link_mass_scale"] = dict(self.link_mass_scale)
        record["joint_friction_scale"] = dict(self.joint_friction_scale)
        return record
