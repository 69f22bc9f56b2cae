"""Model error (issue 14): the simulated robot differs from the controller's model."""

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
from rabbit_cbf.sim.loop import ModelError


@pytest.mark.parametrize("mass, friction", [(1.1, 1.0), (0.9, 1.3), (1.25, 0.7)])
def test_the_plant_dynamics_are_the_scaled_robot(robot, mass, friction):
    """With the plant's parameters and u / s, the generated stance dynamics solve
    (s M_links + R) ddq + s bias + f F(dq) = B u: every link's mass and inertia times s, the
    joint friction times f, the rotor inertia R unchanged (50 seeded states)."""
    error = ModelError(mass_scale=mass, friction_scale=friction)
    plant = error.plant_params(robot.model_params)
    bare = robot.model_params.copy()
    bare[0] = 0.0  # M without the rotor inertia: the links alone
    R = np.diag([par.REFLECTED_ROTOR_INERTIA] * 4 + [0.0])
    worst = 0.0
    for q, dq, u in zip(*random_states(21, 50)):
        ddq = robot.lib.stance_dynamics(q, dq, u / mass, plant).copy()
        M_links = robot.lib.mass_matrix(q, bare).copy()
        lhs = (mass * M_links + R) @ ddq + mass * robot.bias(q, dq) + friction * robot.friction(dq)
        worst = max(worst, float(np.abs(lhs - robot.input_matrix() @ u).max()))
    assert worst < 1e-9, worst


def test_a_nominal_model_error_changes_nothing(robot):
    gait = Gait.load()
    plain = HybridSimulator(robot).run(IoPd(robot, gait), gait.q_plus, gait.dq_plus, 3)
    same = HybridSimulator(robot, model_error=ModelError()).run(IoPd(robot, gait), gait.q_plus,
                                                               gait.dq_plus, 3)
    for name in ("t", "q", "dq", "u", "impact_q"):
        assert np.array_equal(getattr(plain, name), getattr(same, name))


def test_delay_applies_the_last_ticks_torque_and_noise_reaches_only_the_controller(robot):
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

    error = ModelError(noise_q=1e-3, noise_dq=1e-2, delay_ticks=1, noise_seed=4)
    result = HybridSimulator(robot, model_error=error).run(Recording(), gait.q_plus,
                                                            gait.dq_plus, 1)
    n = len(computed)
    assert np.array_equal(result.u[0], computed[0])  # nothing earlier to apply
    assert np.array_equal(result.u[1:n], np.array(computed[: n - 1]))
    measured = np.array(seen)[:, : st.N_Q] - result.q[:n]
    assert 0.5e-3 < measured.std() < 2e-3  # the controller saw noisy angles, the plant not


def test_model_error_options_are_validated(tmp_path):
    from rabbit_cbf.cli import main

    for kwargs in ({"mass_scale": 0}, {"friction_scale": float("nan")}, {"noise_q": -1},
                   {"delay_ticks": 2}):
        with pytest.raises(ValueError):
            ModelError(**kwargs)
    with pytest.raises(ValueError, match="use the mujoco simulator"):
        WalkSpec(simulator=SimulatorSpec("hybrid", model_error=ModelError(torso_com_shift=0.02)),
                 steps=1)
    assert main(["walk", "--steps", "1", "--mass-scale", "-1", "--out", str(tmp_path)]) == 2
    assert main(["walk", "--steps", "1", "--torso-com-shift", "0.02", "--out",
                 str(tmp_path)]) == 2
    with pytest.raises(ValueError, match="torso_com_shift"):
        ModelError(torso_com_shift=1.0)


@pytest.mark.slow
def test_mujoco_applies_the_model_error_to_its_model(robot):
    """MuJoCo scales the masses, inertias and damping and moves the torso COM of its own
    copy of the model; a 2 cm higher torso COM still walks the nominal gait."""
    from rabbit_cbf.sim.mujoco_plant import MujocoSimulator

    nominal = MujocoSimulator(robot)
    error = ModelError(mass_scale=1.1, friction_scale=0.7, torso_com_shift=0.02)
    changed = MujocoSimulator(robot, model_error=error)
    torso = nominal.model.body("torso").id
    assert np.isclose(changed.model.body_mass[torso], 1.1 * nominal.model.body_mass[torso])
    assert np.isclose(changed.model.body_ipos[torso][2], par.TORSO.com_offset + 0.02)
    assert np.allclose(changed.model.dof_damping, 0.7 * nominal.model.dof_damping)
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
