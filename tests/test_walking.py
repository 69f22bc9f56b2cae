"""The nominal gait under io-pd: periodicity, stability, integration accuracy, failure reasons."""

from __future__ import annotations

import json

import numpy as np
import pytest

from rabbit_model import parameters as par
from rabbit_cbf.sim.analysis import fixed_point, return_map_jacobian
from rabbit_cbf.control import IoPd
from rabbit_cbf.gaits.gait import Gait
from rabbit_cbf.runs import StartState, Walk, WalkSpec
from rabbit_cbf.sim.hybrid import HybridSimulator
from rabbit_cbf.sim.loop import SimConfig


@pytest.fixture(scope="module")
def gait():
    return Gait.load()


@pytest.fixture(scope="module")
def walk50(robot, gait, tmp_path_factory):
    out = tmp_path_factory.mktemp("walk50")
    record = Walk(WalkSpec(steps=50), robot, gait).run(out)
    return record.result, record.summary, out


@pytest.mark.slow
def test_fifty_steps_from_the_fixed_point(walk50, gait):
    """Every step length within 1 mm of 0.45 m after the first 5; |u| <= 150 N m every tick."""
    result, summary, _ = walk50
    assert summary["completed"] and summary["failure"] is None
    assert len(summary["steps"]) == 50
    assert all(s["valid"] for s in summary["steps"])
    lengths = np.array([s["step_length"] for s in summary["steps"]])
    assert np.abs(lengths[5:] - 0.45).max() < 1e-3, lengths
    # io-pd clips at the limit, so the real check is that it never had to.
    assert summary["qp"]["saturated_ticks"] == 0
    assert np.abs(result.u).max() <= par.TORQUE_LIMIT


def test_walk_files_follow_the_design(walk50):
    result, summary, out = walk50
    del result
    on_disk = json.loads((out / "summary.json").read_text())
    assert on_disk["steps"] == summary["steps"]
    for key in ("scenario", "controller", "seed", "completed", "failure", "u_max",
                "max_abs_torque", "steps", "qp", "scenario_params"):
        assert key in on_disk
    traj = np.load(out / "trajectory.npz")
    n = traj["t"].shape[0]
    assert traj["q"].shape == (n, 5) and traj["u"].shape == (n, 4)
    assert traj["impact_q"].shape == (50, 5)
    assert all(np.all(np.isfinite(traj[k])) for k in traj.files)
    # steps[k] ends with impact k; its length is the swing foot's x at impact_q[k].
    for k, step in enumerate(summary["steps"]):
        assert step["duration"] > 0.5
        assert robot_points_x(traj["impact_q"][k]) == pytest.approx(step["step_length"],
                                                                   abs=1e-12)
    assert np.allclose(np.cumsum([s["duration"] for s in summary["steps"]]),
                       traj["impact_t"], atol=1e-9)
    # stance_x jumps by exactly the step length at each impact, never backwards.
    jumps = np.diff(traj["stance_x"])
    assert np.all(jumps >= 0)
    taken = jumps[jumps > 0]
    assert np.allclose(taken, [s["step_length"] for s in summary["steps"][:-1]], atol=1e-12)
    for png in ("stick_figure.png", "joints_torques.png", "phase_portrait.png"):
        assert (out / png).stat().st_size > 10_000


def robot_points_x(q):
    import rabbit_cbf as rc

    return float(rc.Rabbit().points(q)["swing_foot"][0])


def test_models_and_controllers_do_not_share_buffers(robot, gait):
    """Interleaving two models and two controllers in one process changes nothing."""
    import rabbit_cbf as rc

    solo = HybridSimulator(robot).run(IoPd(robot, gait), gait.q_plus, gait.dq_plus, 2)
    sim_a = HybridSimulator(robot)
    ctrl_a = IoPd(robot, gait)
    frictionless = rc.Rabbit(friction=False, rotor_inertia=False)
    sim_b = HybridSimulator(frictionless)
    other_gait = Gait(**{**gait.__dict__, "alpha": gait.alpha + 0.01})
    IoPd(frictionless, other_gait)  # a second controller with another gait
    frictionless.stance_dynamics(gait.q_plus, gait.dq_plus, np.zeros(4))
    sim_b.run(IoPd(frictionless, gait), gait.q_plus, gait.dq_plus, 1)
    again = sim_a.run(ctrl_a, gait.q_plus, gait.dq_plus, 2)
    assert np.array_equal(solo.q, again.q) and np.array_equal(solo.u, again.u)


def test_gait_fixed_point_is_hybrid_invariant(robot, gait):
    """The shipped pre-impact state maps onto the shipped post-impact state (tol. 1e-9)."""
    post = robot.impact(gait.q_minus, gait.dq_minus)
    assert np.abs(post.q - gait.q_plus).max() < 1e-9
    assert np.abs(post.dq - gait.dq_plus).max() < 1e-9
    vc = IoPd(robot, gait).vc.evaluate(gait.q_plus, gait.dq_plus)
    assert np.abs(vc["y"]).max() < 1e-9 and np.abs(vc["dy"]).max() < 1e-9
    assert abs(vc["s"][0]) < 1e-9


def test_perturbed_start_returns_to_the_orbit(robot, gait):
    """Torso +0.05 rad, velocities +10%: step lengths converge back to the gait's."""
    q0 = gait.q_plus.copy()
    q0[4] += 0.05
    record = Walk(WalkSpec(steps=15, start=StartState(q0, 1.1 * gait.dq_plus)), robot,
                  gait).run()
    result, summary = record.result, record.summary
    assert summary["completed"], summary["failure"]
    lengths = [s["step_length"] for s in summary["steps"]]
    assert abs(lengths[0] - 0.45) > 1e-3, "the perturbation should be visible at first"
    assert abs(lengths[-1] - 0.45) < 1e-3
    assert np.abs(result.impact_q[-1] - result.impact_q[-2]).max() < 1e-4


@pytest.mark.slow
def test_return_map_eigenvalues_inside_unit_circle(robot, gait):
    sim = HybridSimulator(robot)
    ctrl = IoPd(robot, gait)
    q, dq, change = fixed_point(sim, ctrl, gait.q_minus, gait.dq_minus, iterations=15)
    assert change < 1e-6
    eig = np.linalg.eigvals(return_map_jacobian(sim, ctrl, q, dq))
    print("return-map eigenvalue magnitudes:", np.sort(np.abs(eig))[::-1])
    assert np.abs(eig).max() < 1.0


def test_halving_the_integration_step(robot, gait):
    """Impact times change < 1e-6 s and step lengths < 0.1 mm when the RK4 step is halved."""
    ctrl = IoPd(robot, gait)
    runs = [HybridSimulator(robot, SimConfig(substeps=n)).run(ctrl, gait.q_plus, gait.dq_plus, 5)
            for n in (4, 8)]
    coarse, fine = runs
    assert np.abs(coarse.impact_t - fine.impact_t).max() < 1e-6
    assert np.abs(np.array([s.step_length for s in coarse.steps])
                  - np.array([s.step_length for s in fine.steps])).max() < 1e-4


def test_one_call_tick_equals_the_substep_loop(robot, gait):
    """The generated `sim_tick` (the check and 4 RK4 substeps in one C call) and the substep
    by substep loop give the same walk bit for bit: ticks, impacts, step lengths, and the
    failure of a walk that falls (io-pd from a badly perturbed start)."""
    def walk(one_call: bool, dq0):
        sim = HybridSimulator(robot)
        assert sim.tick_substeps == sim.config.substeps == 4
        if not one_call:
            sim.tick_substeps = None  # forces the substep loop
        return sim.run(IoPd(robot, gait), gait.q_plus, dq0, 4)

    for dq0 in (gait.dq_plus, 0.6 * gait.dq_plus):
        fast, slow = walk(True, dq0), walk(False, dq0)
        for name in ("t", "q", "dq", "u", "stance_x", "impact_t", "impact_q", "impact_dq"):
            assert np.array_equal(getattr(fast, name), getattr(slow, name)), name
        assert [s.step_length for s in fast.steps] == [s.step_length for s in slow.steps]
        assert fast.failure == slow.failure
    assert fast.failure is not None  # the second start does fail, so both failure paths ran


def _near_guard(robot, q, height):
    """q with the swing knee adjusted so the swing foot is `height` m above the ground."""
    q = q.copy()
    for _ in range(5):
        p, _, J = robot.swing_foot(q, np.zeros(5))
        q[3] += (height - p[1]) / J[1, 3]
    return q


def test_negative_normal_impulse_ends_the_run(robot, gait, tmp_path):
    """Foot 0.1 mm above the ground, sliding back at 1.5 m/s while barely descending
    (0.05 m/s): stopping it would need the ground to pull. The stance foot is firmly loaded
    (the state was found by a seeded search over such velocities)."""
    q0 = _near_guard(robot, gait.q_minus, 1e-4)
    dq0 = np.array([-0.372, 1.445, 0.601, 0.892, -0.657])
    Walk(WalkSpec(steps=3, start=StartState(q0, dq0)), robot, gait).run(tmp_path,
                                                                         figures=False)
    on_disk = json.loads((tmp_path / "summary.json").read_text())
    assert not on_disk["completed"]
    assert on_disk["failure"].startswith("invalid impact: normal impulse")
    assert on_disk["steps"][0]["impulse"][1] < 0
    assert on_disk["steps"][0]["valid"] is False


def test_scuff_ends_the_run(robot, gait, tmp_path):
    """The swing foot just behind the stance foot, moving down: a scuff, not a step."""
    q0 = _near_guard(robot, gait.q_plus, 1e-3)
    Walk(WalkSpec(steps=3, start=StartState(q0, -gait.dq_plus)), robot, gait).run(
        tmp_path, figures=False)
    on_disk = json.loads((tmp_path / "summary.json").read_text())
    assert not on_disk["completed"]
    assert on_disk["failure"].startswith("scuff: swing foot touched the ground at x = -")
    assert on_disk["steps"] == []


def test_cli_walk_exit_status(tmp_path):
    from rabbit_cbf.cli import main

    assert main(["walk", "--steps", "2", "--out", str(tmp_path / "ok")]) == 0
    assert json.loads((tmp_path / "ok" / "summary.json").read_text())["completed"]
    with pytest.raises(SystemExit) as exc:
        main(["walk", "--steps", "0", "--out", str(tmp_path / "bad")])
    assert exc.value.code == 2


def test_cli_bench_model_times_every_function(tmp_path):
    from rabbit_cbf.cli import main

    assert main(["bench-model", "--calls", "50", "--out", str(tmp_path)]) == 0
    report = json.loads((tmp_path / "model_calls.json").read_text())
    assert "virtual_constraints" in report["functions"] and "rk4_step" in report["functions"]
    assert all(r["hot_us"]["median"] > 0 for r in report["functions"].values())


def test_swing_foot_below_ground_without_touchdown_ends_the_run(robot, gait):
    """A foot that never crossed the guard moving down must not walk underground."""
    q0 = _near_guard(robot, gait.q_plus, -5e-3)
    summary = Walk(WalkSpec(steps=2, start=StartState(q0, gait.dq_plus)), robot,
                   gait).run().summary
    assert not summary["completed"]
    assert summary["failure"].startswith("scuff: swing foot 5.0 mm below the ground")
