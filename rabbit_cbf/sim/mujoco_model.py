"""RABBIT in MuJoCo: the generated model (generated/rabbit.xml, `codegen/mjcf.py`) and the one
place that maps between its coordinates and the hybrid model's.

MuJoCo's generalised coordinates are qpos = (x_hip, z_hip, torso, hip_a, knee_a, hip_b,
knee_b) (`codegen.mjcf.MJ_QPOS`): a floating torso and two legs "a" and "b". The hybrid model's
q = (q1 stance hip, q2 swing hip, q3 stance knee, q4 swing knee, q5 torso) (`state`) has the
stance foot pinned at the origin. With leg `stance` on the ground at world x `stance_x`:

    torso = q5, hip_<stance> = q1, knee_<stance> = q3, hip_<swing> = q2, knee_<swing> = q4,
    (x_hip, z_hip) = (stance_x, 0) + hip(q),  hip(q) = Lt (sin a_t, cos a_t) + Lf (sin a_f, cos a_f)

with a_f = q5 + q1, a_t = q5 + q1 + q3 the stance femur's and tibia's absolute angles. The
velocity map is qvel = J(q) dq (`jacobian`), J (7, 5). Imports mujoco (the `[mujoco]` extra).
"""

from __future__ import annotations

import numpy as np

from rabbit_model import parameters as par
from rabbit_model import state as st

LEGS = ("a", "b")
SWING_LEG = {"a": "b", "b": "a"}
"""The swing leg, by stance leg."""
QPOS = ("x_hip", "z_hip", "torso", "hip_a", "knee_a", "hip_b", "knee_b")
"""MuJoCo's qpos order (the same tuple as `codegen.mjcf.MJ_QPOS`; a test checks it)."""
MJCF_NAME = "rabbit.xml"


def load_model(generated_dir=None):
    """(mujoco.MjModel, mujoco.MjData) of generated/rabbit.xml, checked against the manifest
    like the compiled library (`generated.generated_file`)."""
    try:
        import mujoco
    except ImportError as exc:
        raise RuntimeError(f"the MuJoCo simulator needs mujoco ({exc}); install the mujoco "
                           f"extra: pip install -e '.[mujoco]' (make setup does)") from None
    from rabbit_cbf.model import generated

    model = mujoco.MjModel.from_xml_path(str(generated.generated_file(MJCF_NAME, generated_dir)))
    return model, mujoco.MjData(model)


def _leg_indices(stance: str) -> np.ndarray:
    swing = SWING_LEG[stance]
    names = (f"hip_{stance}", f"hip_{swing}", f"knee_{stance}", f"knee_{swing}", "torso")
    indices = np.array([QPOS.index(n) for n in names])
    indices.flags.writeable = False
    return indices


_LEG_INDICES = {leg: _leg_indices(leg) for leg in LEGS}


def leg_indices(stance: str) -> np.ndarray:
    """(7,) -> (5,) selection (read-only): the qpos index of each hybrid coordinate q1..q5
    when leg `stance` ("a" or "b") is on the ground."""
    try:
        return _LEG_INDICES[stance]
    except (KeyError, TypeError):
        raise ValueError(f"stance leg must be one of {LEGS}, got {stance!r}") from None


def _stance_angles(q):
    a_f = q[st.TORSO] + q[st.STANCE_HIP]
    return a_f, a_f + q[st.STANCE_KNEE]


def hip_position(q: np.ndarray) -> np.ndarray:
    """The hip (x, z) relative to the stance foot (2,), m."""
    a_f, a_t = _stance_angles(q)
    return (par.TIBIA.length * np.array([np.sin(a_t), np.cos(a_t)])
            + par.FEMUR.length * np.array([np.sin(a_f), np.cos(a_f)]))


def jacobian(q: np.ndarray, stance: str) -> np.ndarray:
    """J (7, 5) = d qpos / d q for stance leg `stance`."""
    a_f, a_t = _stance_angles(q)
    Lf, Lt = par.FEMUR.length, par.TIBIA.length
    on_a_f = np.zeros(st.N_Q)
    on_a_f[[st.TORSO, st.STANCE_HIP]] = 1.0
    on_a_t = on_a_f.copy()
    on_a_t[st.STANCE_KNEE] = 1.0
    J = np.zeros((len(QPOS), st.N_Q))
    J[0] = Lt * np.cos(a_t) * on_a_t + Lf * np.cos(a_f) * on_a_f
    J[1] = -Lt * np.sin(a_t) * on_a_t - Lf * np.sin(a_f) * on_a_f
    J[leg_indices(stance), np.arange(st.N_Q)] = 1.0
    return J


def jacobian_rate(q: np.ndarray, dq: np.ndarray) -> np.ndarray:
    """dJ/dt dq (7,): the qpos acceleration at ddq = 0 (only the hip rows are non-zero)."""
    a_f, a_t = _stance_angles(q)
    w_f = dq[st.TORSO] + dq[st.STANCE_HIP]
    w_t = w_f + dq[st.STANCE_KNEE]
    out = np.zeros(len(QPOS))
    out[0] = -par.TIBIA.length * np.sin(a_t) * w_t**2 - par.FEMUR.length * np.sin(a_f) * w_f**2
    out[1] = -par.TIBIA.length * np.cos(a_t) * w_t**2 - par.FEMUR.length * np.cos(a_f) * w_f**2
    return out


def to_mujoco(q, dq, stance: str, stance_x: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """(qpos (7,), qvel (7,)) of the hybrid state (q, dq) with leg `stance` at world x
    `stance_x` (the foot point at z = 0)."""
    q, dq = np.asarray(q, dtype=float), np.asarray(dq, dtype=float)
    qpos = np.zeros(len(QPOS))
    qpos[leg_indices(stance)] = q
    qpos[:2] = hip_position(q) + np.array([stance_x, 0.0])
    return qpos, jacobian(q, stance) @ dq


def from_mujoco(qpos, qvel, stance: str) -> tuple[np.ndarray, np.ndarray]:
    """(q (5,), dq (5,)) of the hybrid model for stance leg `stance` (the relative angles
    only: valid whether or not that foot is exactly on the ground)."""
    idx = leg_indices(stance)
    return np.asarray(qpos, dtype=float)[idx], np.asarray(qvel, dtype=float)[idx]
