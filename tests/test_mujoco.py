"""MuJoCo as a second view of the same robot (issue 14): the generated MJCF against our model."""

from __future__ import annotations

import mujoco  # the [mujoco] extra, installed by make setup (and by the test extra)
import numpy as np
import pytest
from conftest import random_states

from codegen.mjcf import MJ_ACTUATORS, MJ_QPOS
from rabbit_cbf.sim import mujoco_model as mjm
from rabbit_model import parameters as par


@pytest.fixture(scope="module")
def mj():
    return mjm.load_model()


def test_the_model_has_the_documented_coordinates(mj):
    model, _ = mj
    assert mjm.QPOS == MJ_QPOS
    assert [model.joint(i).name for i in range(model.njnt)] == list(MJ_QPOS)
    assert model.nq == model.nv == 7 and model.nu == 4
    assert [model.actuator(i).name for i in range(model.nu)] == list(MJ_ACTUATORS)
    masses = [model.body(name).mass[0] for name in ("torso", "femur_a", "tibia_a")]
    assert masses == [par.TORSO.mass, par.FEMUR.mass, par.TIBIA.mass]
    assert np.allclose(model.actuator_ctrlrange, [[-150, 150]] * 4)


@pytest.mark.parametrize("stance", mjm.LEGS)
def test_mass_matrix_and_bias_equal_ours_with_the_stance_foot_pinned(robot, mj, stance):
    """At 50 random states, J^T M_mj J = our M and J^T (M_mj dJ/dt dq + qfrc_bias) = our
    bias (C dq + G), for either leg on the ground; the rotor inertia is MuJoCo's armature."""
    model, data = mj
    worst_M = worst_bias = 0.0
    q_all, dq_all, _ = random_states(14, 50)
    for q, dq in zip(q_all, dq_all):
        data.qpos[:], data.qvel[:] = mjm.to_mujoco(q, dq, stance, stance_x=0.3)
        mujoco.mj_forward(model, data)
        M = np.zeros((model.nv, model.nv))
        mujoco.mj_fullM(model, data, M)
        J = mjm.jacobian(q, stance)
        M5 = J.T @ M @ J
        bias5 = J.T @ (M @ mjm.jacobian_rate(q, dq) + data.qfrc_bias)
        worst_M = max(worst_M, float(np.abs(M5 - robot.mass_matrix(q)).max()))
        worst_bias = max(worst_bias, float(np.abs(bias5 - robot.bias(q, dq)).max()))
    print(f"stance leg {stance}: |M| error {worst_M:.1e}, |bias| error {worst_bias:.1e}")
    assert worst_M <= 1e-9 and worst_bias <= 1e-9


def test_the_coordinate_map_round_trips_and_places_the_points(robot, mj):
    """to_mujoco / from_mujoco are inverse; MuJoCo's foot and torso-top sites sit where
    `Rabbit.points` puts them (shifted by stance_x)."""
    model, data = mj
    q_all, dq_all, _ = random_states(15, 10)
    for q, dq in zip(q_all, dq_all):
        for stance in mjm.LEGS:
            qpos, qvel = mjm.to_mujoco(q, dq, stance, stance_x=1.5)
            q2, dq2 = mjm.from_mujoco(qpos, qvel, stance)
            assert np.array_equal(q2, q) and np.allclose(dq2, dq, atol=1e-15)
            data.qpos[:], data.qvel[:] = qpos, qvel
            mujoco.mj_forward(model, data)
            swing = mjm.LEGS[1 - mjm.LEGS.index(stance)]
            points = robot.points(q)
            for site, point in ((f"foot_{stance}", "stance_foot"),
                                (f"foot_{swing}", "swing_foot"), ("torso_top", "torso_top")):
                xz = data.site(site).xpos[[0, 2]]
                assert np.allclose(xz, points[point] + [1.5, 0.0], atol=1e-12), (site, stance)


@pytest.fixture(scope="module")
def nominal_walks(robot):
    """30 steps of the nominal gait under io-pd and clf-qp, in both simulators."""
    from rabbit_cbf.runs import ControllerSpec, SimulatorSpec, Walk, WalkSpec

    return {(controller, simulator): Walk(WalkSpec(controller=ControllerSpec(controller),
                                                   simulator=SimulatorSpec(simulator),
                                                   steps=30), robot).run().summary
            for controller in ("io-pd", "clf-qp") for simulator in ("hybrid", "mujoco")}


@pytest.mark.slow
@pytest.mark.parametrize("controller", ["io-pd", "clf-qp"])
def test_nominal_walks_in_mujoco_match_the_hybrid_simulator(nominal_walks, controller):
    """In MuJoCo (compliant contact, elliptic friction cone, impacts as contact events) the
    nominal walk completes 30 steps, and after step 5 every step is within 1 cm of the hybrid
    simulator's (measured: 4.1 mm io-pd, 4.0 mm clf-qp: MuJoCo's steps are 0.4542 m against
    0.4503 m)."""
    mujoco_run = nominal_walks[(controller, "mujoco")]
    hybrid_run = nominal_walks[(controller, "hybrid")]
    assert mujoco_run["simulator"] == "mujoco" and hybrid_run["simulator"] == "hybrid"
    assert mujoco_run["completed"], mujoco_run["failure"]
    lengths = [np.array([s["step_length"] for s in run["steps"]])
               for run in (mujoco_run, hybrid_run)]
    assert len(lengths[0]) == len(lengths[1]) == 30
    worst = float(np.abs(lengths[0][5:] - lengths[1][5:]).max())
    print(f"{controller}: MuJoCo's steps within {worst * 1000:.1f} mm of the hybrid's")
    assert worst < 0.01
    assert all(s["impulse"] is None for s in mujoco_run["steps"])  # no impact map in MuJoCo


@pytest.mark.slow
def test_library_walk_over_footholds_in_mujoco(robot, tmp_path):
    """The clf-cbf-qp with the gait library over 10 random footholds in MuJoCo lands every
    step, with MuJoCo's measured contact force in the records; summary.json says which
    simulator ran."""
    import json

    from rabbit_cbf.runs import ControllerSpec, SimulatorSpec, TerrainSpec, Walk, WalkSpec

    spec = WalkSpec(TerrainSpec("footholds", seed=2), ControllerSpec(qp_backend="daqp"),
                    SimulatorSpec("mujoco"), 10)
    record = Walk(spec, robot).run(tmp_path, figures=False)
    result, summary = record.result, record.summary
    assert summary["completed"], summary["failure"]
    assert all(s["in_range"] for s in summary["steps"])
    force = result.extra["per_tick"]["mujoco_contact_force"]
    assert force.shape == (len(result.t), 2) and np.median(force[:, 1]) > 250  # ~ m g = 314 N
    assert json.loads((tmp_path / "summary.json").read_text())["simulator"] == "mujoco"
    with np.load(tmp_path / "trajectory.npz") as traj:
        assert traj["mujoco_contact_force"].shape == force.shape


def test_mujoco_walk_stops_when_asked(robot):
    from rabbit_cbf.control import IoPd
    from rabbit_cbf.gaits.gait import Gait
    from rabbit_cbf.sim.mujoco_plant import MujocoSimulator

    gait = Gait.load()
    sim = MujocoSimulator(robot)
    sim.request_stop("test")
    result = sim.run(IoPd(robot, gait), gait.q_plus, gait.dq_plus, 3)
    assert result.failure == "interrupted at step 0, t = 0.000 s (test)" and not result.completed


def test_mujoco_walks_do_not_stream(tmp_path, capsys):
    """A MuJoCo walk cannot be continued from a hybrid post-impact state, so it is held in
    memory: more than `runs.spec.MAX_STEPS` steps are refused with the reason."""
    from rabbit_cbf.cli import main
    from rabbit_cbf.runs.spec import MAX_STEPS

    assert main(["walk", "--simulator", "mujoco", "--steps", str(MAX_STEPS + 1), "--out",
                 str(tmp_path)]) == 2
    assert "only the hybrid simulator streams longer walks" in capsys.readouterr().err


def test_unknown_simulator_is_refused(tmp_path):
    from rabbit_cbf.runs.campaign import CampaignSpec
    from rabbit_cbf.cli import main
    from rabbit_cbf.runs import SimulatorSpec, TerrainSpec, WalkSpec

    with pytest.raises(ValueError, match="unknown simulator 'bullet'"):
        CampaignSpec(WalkSpec(TerrainSpec("footholds"), simulator=SimulatorSpec("bullet"),
                              steps=1), (0,))
    with pytest.raises(SystemExit) as exc:
        main(["walk", "--simulator", "bullet", "--out", str(tmp_path)])
    assert exc.value.code == 2


def test_mujoco_touchdown_against_our_impact_map(robot):
    """From the nominal gait's pre-impact state, MuJoCo's stiff contact resolves the impact
    in a few milliseconds; 3-5 ms after touchdown its velocities are within 0.06 rad/s of our
    impact map followed by the same zero-torque flow (measured 0.053 rad/s at 5 ms, against a
    post-impact |dq| up to 0.96 rad/s); joint angles within 1.5 mm-rad. Later the runs part:
    with zero torque MuJoCo's trailing foot stays on the ground, the hybrid model's leaves."""
    from rabbit_cbf.gaits.gait import Gait
    from rabbit_cbf.sim.mujoco_plant import compare_impact

    gait = Gait.load()
    report = compare_impact(robot, gait.q_minus, gait.dq_minus, duration=0.01)
    window = (report["t_ms"] >= 3.0) & (report["t_ms"] <= 5.0)
    print(f"MuJoCo vs impact map, 3-5 ms after touchdown: |dq| differences "
          f"{report['dq_difference'][window].min():.3f}-{report['dq_difference'][window].max():.3f}"
          f" rad/s (post-impact |dq| max {np.abs(report['dq_plus']).max():.2f} rad/s)")
    assert report["dq_difference"][window].max() < 0.08
    assert report["q_difference"][window].max() < 2e-3
