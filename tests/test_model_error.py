"""Model error: the simulated robot (the truth) differs from the controller's model (its
belief); one generated model, two parameter vectors."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import random_states

from rabbit_model import parameters as par
from rabbit_model import state as st
from rabbit_cbf.control import IoPd
from rabbit_cbf.gaits.gait import Gait
from rabbit_cbf.runs import ControllerSpec, SimulatorSpec, TerrainSpec, Walk, WalkSpec
from rabbit_cbf.sim.hybrid import HybridSimulator
from rabbit_cbf.sim.model_error import ModelError


@pytest.mark.parametrize("mass, friction", [(1.1, 1.0), (0.9, 1.3), (1.25, 0.7)])
def test_the_plant_dynamics_are_the_scaled_robot(robot, mass, friction):
    """With the plant's parameters the generated stance dynamics solve
    (s M_links + R) ddq + s bias + f F(dq) = B u: every link's mass and inertia times s, the
    joint friction times f, the rotor inertia R unchanged (50 seeded states)."""
    error = ModelError(mass_scale=mass, friction_scale=friction)
    plant = error.plant_params(robot.model_params)
    bare = robot.model_params.copy()
    bare[0] = 0.0  # M without the rotor inertia: the links alone
    R = np.diag([par.REFLECTED_ROTOR_INERTIA] * 4 + [0.0])
    worst = 0.0
    for q, dq, u in zip(*random_states(21, 50)):
        ddq = robot.lib.stance_dynamics(q, dq, u, plant).copy()
        M_links = robot.lib.mass_matrix(q, bare).copy()
        lhs = (mass * M_links + R) @ ddq + mass * robot.bias(q, dq) + friction * robot.friction(dq)
        worst = max(worst, float(np.abs(lhs - robot.input_matrix() @ u).max()))
    assert worst < 1e-9, worst


def _payload_jacobian(q, offset):
    """d p / d q (2, 5) of the point `offset` m up the torso's axis from the hip, by hand:
    hip = L_t (sin a3, cos a3) + L_f (sin a1, cos a1) above the stance foot, a1 = q5 + q1,
    a3 = q5 + q1 + q3 (`rabbit_model.state`), and the point offset (sin q5, cos q5) above it."""
    q1, _, q3, _, q5 = q
    lt, lf = par.TIBIA.length, par.FEMUR.length
    a1, a3 = q5 + q1, q5 + q1 + q3
    d_a1 = np.array([lf * np.cos(a1), -lf * np.sin(a1)])
    d_a3 = np.array([lt * np.cos(a3), -lt * np.sin(a3)])
    d_q5 = np.array([offset * np.cos(q5), -offset * np.sin(q5)])
    J = np.zeros((2, 5))
    J[:, st.STANCE_HIP] = d_a1 + d_a3
    J[:, st.STANCE_KNEE] = d_a3
    J[:, st.TORSO] = d_a1 + d_a3 + d_q5
    return J


@pytest.mark.parametrize("payload, offset", [(5.0, par.TORSO.com_offset), (3.0, 0.44),
                                             (10.0, 0.0)])
def test_a_payload_makes_the_plants_m_the_hand_built_heavier_models(robot, payload, offset):
    """A point mass m_p on the torso's axis adds m_p J_p^T J_p to M (J_p: its position's
    Jacobian, built by hand): the plant's generated M equals that to 1e-12, relative, and its
    gravity is the heavier robot's (50 seeded states)."""
    plant = ModelError(torso_payload=payload, payload_offset=offset).plant_params(
        robot.model_params)
    worst = 0.0
    for q, dq, u in zip(*random_states(22, 50)):
        J = _payload_jacobian(q, offset)
        by_hand = robot.mass_matrix(q) + payload * J.T @ J
        M = robot.lib.mass_matrix(q, plant).copy()
        worst = max(worst, float(np.abs(M - by_hand).max() / np.abs(by_hand).max()))
        G = robot.lib.gravity(q, plant).copy()
        assert np.allclose(G, robot.gravity(q) + payload * par.GRAVITY * J[1], rtol=0,
                           atol=1e-10)
    assert worst < 1e-12, worst


def test_per_link_and_per_joint_errors_change_only_their_own_numbers(robot):
    belief = robot.model_params
    error = ModelError(mass_scale=1.1, link_mass_scale={"femur": 1.5},
                       joint_friction_scale=[("knee", 0.5)], friction_scale=2.0)
    truth = dict(zip(st.MODEL_PARAM_NAMES, error.plant_params(belief)))
    expected = dict(zip(st.MODEL_PARAM_NAMES, belief))
    for link, scale in (("torso", 1.1), ("femur", 1.65), ("tibia", 1.1)):
        expected[f"{link}_mass"] *= scale
        expected[f"{link}_inertia"] *= scale
    for name, scale in (("hip_viscous", 2.0), ("hip_coulomb", 2.0), ("knee_viscous", 1.0),
                        ("knee_coulomb", 1.0)):
        expected[name] *= scale
    assert truth == pytest.approx(expected, rel=1e-15)
    assert error.record()["link_mass_scale"] == {"femur": 1.5}
    assert ModelError(**error.record()) == error  # a record reads back
    assert np.array_equal(ModelError().plant_params(belief), belief)


def test_a_nominal_model_error_changes_nothing(robot):
    gait = Gait.load()
    plain = HybridSimulator(robot).run(IoPd(robot, gait), gait.q_plus, gait.dq_plus, 3)
    same = HybridSimulator(robot, model_error=ModelError()).run(IoPd(robot, gait), gait.q_plus,
                                                               gait.dq_plus, 3)
    for name in ("t", "q", "dq", "u", "impact_q"):
        assert np.array_equal(getattr(plain, name), getattr(same, name))


@pytest.mark.parametrize("delay", [1, 3])
def test_delay_applies_an_earlier_ticks_torque_and_noise_reaches_only_the_controller(robot,
                                                                                    delay):
    gait = Gait.load()
    seen, computed = [], []
    inner = IoPd(robot, gait)

    class Recording:  # the inner controller, its ticks recorded (`control.Controller`)
        def __getattr__(self, name):
            return getattr(inner, name)

        def __call__(self, q, dq):
            seen.append(np.concatenate([q, dq]))
            computed.append(inner(q, dq))
            return computed[-1]

    error = ModelError(noise_q=1e-3, noise_dq=1e-2, delay_ticks=delay, noise_seed=4)
    result = HybridSimulator(robot, model_error=error).run(Recording(), gait.q_plus,
                                                            gait.dq_plus, 1)
    n = len(computed)
    for tick in range(delay):  # nothing earlier to apply
        assert np.array_equal(result.u[tick], computed[0])
    assert np.array_equal(result.u[delay:n], np.array(computed[: n - delay]))
    measured = np.array(seen)[:, : st.N_Q] - result.q[:n]
    assert 0.5e-3 < measured.std() < 2e-3  # the controller saw noisy angles, the plant not


def test_model_error_options_are_validated(tmp_path):
    from rabbit_cbf.cli import main

    for kwargs, message in (
            ({"mass_scale": 0}, "mass_scale must be a finite number > 0"),
            ({"friction_scale": float("nan")}, "friction_scale"), ({"noise_q": -1}, "noise_q"),
            ({"delay_ticks": 4}, r"delay_ticks must be one of \[0, 1, 2, 3\]"),
            ({"link_mass_scale": {"shin": 1.2}}, "no 'shin' in RABBIT's model; choose from "
                                                 "torso, femur, tibia"),
            ({"link_mass_scale": {"femur": 0.0}}, "link_mass_scale femur must be a finite "
                                                  "number > 0"),
            ({"joint_friction_scale": [("ankle", 1.2)]}, "choose from hip, knee"),
            ({"joint_friction_scale": [("hip", 1.2), ("hip", 1.3)]}, "hip is given twice"),
            ({"torso_payload": -1.0}, "torso_payload must be a finite number >= 0 kg"),
            ({"payload_offset": 0.9}, "payload_offset must be a finite number of m along "
                                      "the torso"),
            ({"torso_com_shift": 1.0}, "torso_com_shift")):
        with pytest.raises(ValueError, match=message):
            ModelError(**kwargs)
    out = str(tmp_path / "out")
    for bad in (["--mass-scale", "-1"], ["--link-mass-scale", "shin=1.2"],
                ["--link-mass-scale", "femur=inf"], ["--joint-friction-scale", "hip=0"],
                ["--joint-friction-scale", "ankle=1.1"], ["--torso-payload", "-2"],
                ["--delay-ticks", "4"], ["--link-mass-scale", "femur"]):
        try:
            status = main(["walk", "--steps", "1", *bad, "--out", out])
        except SystemExit as exc:  # argparse's own refusals (a choice, a malformed pair)
            status = exc.code
        assert status == 2, bad
    assert not (tmp_path / "out").exists()


@pytest.mark.slow
def test_mujoco_applies_the_model_error_to_its_model(robot):
    """MuJoCo scales the masses, inertias and damping and moves the torso COM of its own
    copy of the model, and a payload is a heavier torso with its COM moved; a 2 cm higher
    torso COM still walks the nominal gait."""
    from rabbit_cbf.sim.mujoco_plant import MujocoSimulator

    nominal = MujocoSimulator(robot)
    error = ModelError(mass_scale=1.1, friction_scale=0.7, torso_com_shift=0.02)
    changed = MujocoSimulator(robot, model_error=error)
    torso = nominal.model.body("torso").id
    assert np.isclose(changed.model.body_mass[torso], 1.1 * nominal.model.body_mass[torso])
    assert np.isclose(changed.model.body_ipos[torso][2], par.TORSO.com_offset + 0.02)
    assert np.allclose(changed.model.dof_damping, 0.7 * nominal.model.dof_damping)
    loaded = MujocoSimulator(robot, model_error=ModelError(torso_payload=3.0,
                                                           payload_offset=0.44))
    m, c = par.TORSO.mass, par.TORSO.com_offset
    assert loaded.model.body_mass[torso] == m + 3.0
    assert np.isclose(loaded.model.body_ipos[torso][2], (m * c + 3.0 * 0.44) / (m + 3.0))
    femur = nominal.model.body("femur_a").id
    assert loaded.model.body_mass[femur] == nominal.model.body_mass[femur]
    spec = WalkSpec(controller=ControllerSpec("clf-qp"),
                    simulator=SimulatorSpec("mujoco", model_error=ModelError(torso_com_shift=0.02)),
                    steps=5)
    summary = Walk(spec, robot).run(figures=False).summary
    assert summary["completed"] and summary["model_error"]["torso_com_shift"] == 0.02


def test_a_heavier_robot_walks_the_footholds(robot):
    """+10% on every link's mass and inertia: the library walk over seed 0's footholds still
    lands every step (the controller keeps the nominal model)."""
    spec = WalkSpec(TerrainSpec("footholds", seed=0), ControllerSpec(qp_backend="daqp"),
                    SimulatorSpec(model_error=ModelError(mass_scale=1.1)), 10)
    summary = Walk(spec, robot).run(figures=False).summary
    assert summary["completed"] and summary["model_error"]["mass_scale"] == 1.1
