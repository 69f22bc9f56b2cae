"""Ceiling and overhead-obstacle scenarios (paper Section 4.2, eq. 35-38, Fig. 5): crouched
library gaits planned under them, the barriers as the guarantee, honest results without."""

from __future__ import annotations

import json

import numpy as np
import pytest

from rabbit_model import parameters as par
from rabbit_cbf.control.barriers import BarrierParams
from rabbit_cbf.gaits.library import GaitLibrary
from rabbit_cbf.gaits.crouch import CrouchLibrary, HEAD_MARGIN
from rabbit_cbf.gaits.planner import LibraryPlanner
from rabbit_cbf.runs import ControllerSpec, TerrainSpec, Walk, WalkSpec
from rabbit_cbf.terrain import (DEFAULT_CEILING, DEFAULT_OBSTACLE, NOMINAL_HEAD_PEAK, Ceiling,
                                Obstacle)


@pytest.fixture(scope="module")
def gait():
    from rabbit_cbf.gaits.gait import Gait

    return Gait.load()


@pytest.fixture(scope="module")
def crouch():
    return CrouchLibrary.load(GaitLibrary.load())


SAFE_WALKS = {
    # name: TerrainSpec keywords; every walk 10 steps, clf-cbf-qp with library gaits.
    "ceiling 3 cm below the peak, steps 2-4": dict(scenario="ceiling"),
    "ceiling 8 cm below the peak, steps 3-6": dict(
        scenario="ceiling", ceiling_height=round(NOMINAL_HEAD_PEAK - 0.08, 4),
        ceiling_steps=(3, 4, 5, 6)),
    "default obstacle": dict(scenario="obstacle"),
    "obstacle over step 4, lowest point 6 cm below the peak": dict(
        scenario="obstacle", obstacle_center=(1.85, 1.46)),
}


def _check_physics(summary):
    """The walk completed without a slip, a lift-off, a failed QP tick or |u| > 150 N m, and
    every barrier (the head's included) kept h >= 0 from the tick it was switched on."""
    assert summary["completed"], summary["failure"]
    assert summary["qp"]["failures"] == 0
    assert summary["max_abs_torque"] <= par.TORQUE_LIMIT + 1e-9
    assert summary["contact"]["min_normal_force_N"] > 0
    assert summary["contact"]["max_friction_ratio"] <= par.GROUND_FRICTION
    assert summary["barriers"]["first_violation"] is None, summary["barriers"]
    assert summary["constraint_violated"] is None


@pytest.mark.slow
@pytest.mark.parametrize("name", SAFE_WALKS)
def test_clf_cbf_qp_keeps_the_head_clear_and_walks_on(robot, gait, name, tmp_path):
    """The clearance is recomputed here from trajectory.npz at every sample: below the
    ceiling in every sample of the ceiling steps, outside the obstacle's disc everywhere."""
    terrain = TerrainSpec(**SAFE_WALKS[name])
    summary = Walk(WalkSpec(terrain, ControllerSpec("clf-cbf-qp"), steps=10), robot,
                   gait).run(tmp_path, figures=False).summary
    _check_physics(summary)
    assert summary["gaits"] == "library"
    traj = np.load(tmp_path / "trajectory.npz")
    head = np.array([robot.points(q)["torso_top"] for q in traj["q"]])
    head[:, 0] += traj["stance_x"]
    scenario = terrain.build(10)
    if scenario.ceiling is not None:
        step = np.searchsorted(traj["impact_t"], traj["t"], side="right")
        under = np.isin(step, scenario.ceiling.steps)
        assert under.sum() > 1000  # three or four steps of 1 ms ticks
        gap = scenario.ceiling.height - head[under, 1]
        assert gap.min() >= 0
        assert summary["clearance"]["ceiling_min_m"] == pytest.approx(gap.min(), abs=1e-12)
    else:
        gap = np.linalg.norm(head - scenario.obstacle.center, axis=1) - scenario.obstacle.radius
        assert gap.min() >= 0
        assert summary["clearance"]["obstacle_min_m"] == pytest.approx(gap.min(), abs=1e-12)
    crouched = [p["crouch"] for p in summary["planner"]]
    assert any(end is not None for _, end in crouched), "no step was planned crouched"


@pytest.mark.slow
@pytest.mark.parametrize("name", SAFE_WALKS)
def test_without_barriers_or_crouching_the_head_hits_and_says_so(robot, gait, name):
    """clf-qp with the paper's nominal gait walks straight through: summary.json records the
    violation with its depth, step and time (and the CLI exits 1, below)."""
    summary = Walk(WalkSpec(TerrainSpec(**SAFE_WALKS[name]), ControllerSpec("clf-qp", "nominal"),
                            steps=10), robot, gait).run(figures=False).summary
    assert summary["completed"]
    (violation,) = summary["constraint_violated"]
    key = "ceiling" if "ceiling" in name else "obstacle"
    assert violation["constraint"] == key
    assert violation["depth_m"] == pytest.approx(-summary["clearance"][f"{key}_min_m"])
    assert violation["depth_m"] > 0.005
    assert violation["step"] == summary["clearance"][f"{key}_min_at"]["step"]


@pytest.mark.slow
@pytest.mark.parametrize("controller", ["clf-qp", "io-pd"])
def test_cli_reports_a_violation_and_exits_1(tmp_path, capsys, controller):
    from rabbit_cbf.cli import main

    assert main(["walk", "--scenario", "ceiling", "--controller", controller, "--gaits",
                 "nominal", "--steps", "6", "--out", str(tmp_path)]) == 1
    out = capsys.readouterr().out
    assert "CONSTRAINT VIOLATED: the head went" in out and "into the ceiling in step" in out
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["constraint_violated"][0]["constraint"] == "ceiling"


def test_the_crouch_library_keeps_its_bounds(crouch):
    """Every crouched gait obeys the library's bounds; the periodic and `within` gaits keep
    the head below their level at every grid point (checked here on 31 samples per gait)."""
    from rabbit_cbf.gaits.gait import poses_on_gait
    from rabbit_cbf.model.robot import Rabbit

    robot = Rabbit()
    bounds = crouch.record["made_by"]["bounds"]
    assert crouch.levels[-1] + HEAD_MARGIN <= NOMINAL_HEAD_PEAK - 0.08  # the 8 cm ceiling
    for level in crouch.record["levels"]:
        h = level["head_max"]
        for entry in [*level["periodic"], *[e for t in level["tables"].values() for e in t
                                            if e["converged"]]]:
            assert max(entry["peak_torque"]) <= bounds["torque"] + 1e-6
            assert entry["min_normal_force"] >= bounds["min_normal_force"] - 1e-6
            assert entry["max_friction_ratio"] <= bounds["friction_ratio"] + 1e-6
        for name, g in crouch.tables[h]["within"].grid_gaits():
            heads = [robot.points(q)["torso_top"][1]
                     for q in poses_on_gait(g.alpha, g.theta_bounds, 31)]
            assert max(heads) <= h + 1e-6, (h, name)
        assert crouch.tables[h]["within"].converged.any()


@pytest.mark.slow
def test_crouched_grid_gaits_walk_their_step_under_the_clf_qp(robot, crouch):
    """Each crouched grid gait that the 0.45 m scenarios use (L_prev or L_next = 0.45 m, every
    level and table) from its exact start, one step under the CLF-QP on the full model: lands
    within 5 mm of its step length, |u| <= 150 N m, stance foot pressed, |t/n| <= 0.6."""
    from rabbit_cbf.control import ClfQp
    from rabbit_cbf.gaits.gait import Gait
    from rabbit_cbf.sim.hybrid import HybridSimulator
    from rabbit_cbf.runs.summary import contact_summary

    ctrl, sim = ClfQp(robot, Gait.load()), HybridSimulator(robot)
    bad, n = [], 0
    for h in crouch.levels:
        for table in ("enter", "within", "leave"):
            for name, gait in crouch.tables[h][table].grid_gaits():
                if "0.45" not in name:
                    continue
                ctrl.set_gait(gait)
                result = sim.run(ctrl, gait.q_plus, gait.dq_plus, 1)
                contact = contact_summary(robot, result)
                n += 1
                if not (result.completed
                        and abs(result.steps[0].step_length - gait.step_length) <= 5e-3
                        and np.abs(result.u).max() <= par.TORQUE_LIMIT
                        and contact["min_normal_force_N"] > 0
                        and contact["max_friction_ratio"] <= par.GROUND_FRICTION):
                    bad.append((h, table, name, result.failure, contact))
    assert n >= 3 * 3 * 10
    assert not bad, f"{len(bad)}/{n} crouched grid gaits fail: {bad[:5]}"


@pytest.mark.slow
def test_make_crouch_library_reproduces_a_shipped_gait(crouch):
    """Rebuild P_h(0.45) of the first level as `make crouch-library` does (warm-started from
    the normal library's P(0.45)) and compare with the file."""
    from dataclasses import replace

    from gaitopt import sweep as gl
    from gaitopt.design import StepNlp

    level = crouch.record["levels"][0]
    h = level["head_max"]
    normal = {p["step_length"]: p for p in crouch.normal.record["periodic"]}
    bounds = replace(gl.bounds_for("periodic"), head_max=h)
    fresh = StepNlp(bounds, "periodic", n_grid=gl.N_GRID, expand=True,
                    max_iter=gl.MAX_ITER).solve(0.45, guess=normal[0.45])
    assert gl.converged(fresh)
    shipped = next(p for p in level["periodic"] if p["step_length"] == 0.45)
    assert np.allclose(fresh["alpha"], shipped["alpha"], atol=1e-6)
    assert fresh["period"] == pytest.approx(shipped["period"], abs=1e-6)


def test_families_enter_stay_and_leave(crouch):
    """A ceiling over steps 2-4 crouches the ends of steps 1-4: step 1 enters, 2-4 stay,
    5 leaves; two stretches of different height take the tighter level; too low is refused."""
    lib = crouch.normal
    room = [np.inf] * 8
    for k in (2, 3, 4):
        room[k] = 1.39
    planner = LibraryPlanner(lib, crouch=crouch, head_room=room)
    level = crouch.level_for(1.39)
    assert level is not None and level + HEAD_MARGIN <= 1.39
    assert [planner.family(k) for k in range(-1, 8)] == [None, None] + [level] * 4 + [None] * 3
    assert crouch.table(None, level) is crouch.tables[level]["enter"]
    assert crouch.table(level, None) is crouch.tables[level]["leave"]
    room[5] = crouch.lowest_passable
    families = crouch.families(room)
    assert set(families[2:7]) == {crouch.levels[-1]}
    assert crouch.level_for(np.inf) is None and crouch.level_for(2.0) is None
    with pytest.raises(ValueError, match="step 3: head room 1.2000 m is below what the "
                                         "crouched gaits can pass"):
        crouch.families([np.inf, np.inf, np.inf, 1.2])
    # A ceiling over step 0: the walk starts crouched.
    start = LibraryPlanner(lib, crouch=crouch, head_room=[1.39, 1.39]).start_state()
    assert robot_head(start[0]) < 1.39 - HEAD_MARGIN + 1e-9


def robot_head(q) -> float:
    from rabbit_cbf.model.robot import Rabbit

    return float(Rabbit().points(q)["torso_top"][1])


def test_head_room_follows_the_ceiling_steps_and_the_obstacle():
    scenario = TerrainSpec("ceiling", ceiling_height=1.36, ceiling_steps=(1, 2)).build(5)
    assert scenario.head_room(5) == [np.inf, 1.36, 1.36, np.inf, np.inf]
    scenario = TerrainSpec("obstacle").build(8)
    room = scenario.head_room(8)
    assert [k for k, r in enumerate(room) if r < np.inf] == [2, 3, 4]
    assert room[3] == pytest.approx(DEFAULT_OBSTACLE.z)
    far = TerrainSpec("obstacle", obstacle_center=(10.0, 1.45)).build(8)
    assert far.head_room(8) == [np.inf] * 8


def test_random_ceiling_steps_are_drawn_from_the_seed_and_recorded():
    a = TerrainSpec("footholds", seed=4, ceiling_steps="random:3").build(30)
    b = TerrainSpec("footholds", seed=4, ceiling_steps="random:3").build(30)
    assert a.ceiling == b.ceiling and a.ceiling.height == DEFAULT_CEILING.height
    steps = a.ceiling.steps
    assert len(steps) == 3 and np.all(np.diff(steps) == 1) and 2 <= steps[0] <= 30 - 5
    assert a.params()["ceiling_steps"] == list(steps)
    assert a.footholds.intervals.tolist() == TerrainSpec("footholds", seed=4).build(
        30).footholds.intervals.tolist()  # the ceiling does not change the terrain
    drawn = {TerrainSpec("footholds", seed=s, ceiling_steps="random:3").build(30).ceiling.steps
             for s in range(10)}
    assert len(drawn) >= 3  # the position varies with the seed


@pytest.mark.parametrize("args, message", [
    (["--scenario", "nominal", "--ceiling-height", "1.3"], "use them with scenario 'ceiling'"),
    (["--scenario", "ceiling", "--obstacle-radius", "0.1"], "use them with scenario 'obstacle'"),
    (["--scenario", "ceiling", "--ceiling-height", "1.2"], "lowest passable ceiling"),
    (["--scenario", "ceiling", "--ceiling-steps", "12"], "beyond the walk's 10 steps"),
    (["--scenario", "ceiling", "--ceiling-steps", "random:2", "3"], "one random:N"),
    (["--scenario", "ceiling", "--ceiling-steps", "x"], "step index >= 0 or random:N"),
    (["--scenario", "obstacle", "--obstacle-center", "1.4", "0.05"], "blocks every path"),
    (["--scenario", "obstacle", "--obstacle-center", "1.4", "1.30"], "lowest passable"),
    (["--scenario", "footholds", "--with-obstacle", "--obstacle-center", "1", "1.5"],
     "give one of them"),
    (["--scenario", "footholds", "--obstacle-radius", "0.2"], "needs an obstacle"),
])
def test_bad_head_options_are_refused_before_walking(tmp_path, capsys, args, message):
    from rabbit_cbf.cli import main

    try:
        status = main(["walk", *args, "--out", str(tmp_path / "run")])
    except SystemExit as exc:  # argparse's own refusals
        status = exc.code
    assert status == 2
    assert message in capsys.readouterr().err
    assert not (tmp_path / "run").exists()


def test_the_nominal_gait_is_not_refused_a_low_ceiling(robot, gait):
    """Without the library there is no crouch to plan: the walk goes ahead and reports."""
    summary = Walk(WalkSpec(TerrainSpec("ceiling", ceiling_height=1.2), ControllerSpec(
        "clf-qp", "nominal"), steps=4), robot, gait).run(figures=False).summary
    assert summary["constraint_violated"][0]["depth_m"] > 0.15


def test_footholds_with_a_ceiling(robot, gait):
    summary = Walk(WalkSpec(TerrainSpec("footholds", seed=1, ceiling_steps=(3, 4, 5)),
                            ControllerSpec("clf-cbf-qp"), steps=8), robot,
                   gait).run(figures=False).summary
    params = summary["scenario_params"]
    assert len(params["footholds"]) == 8 and params["ceiling_steps"] == [3, 4, 5]
    assert np.isfinite(summary["clearance"]["ceiling_min_m"])


def test_footholds_with_an_obstacle(robot, gait):
    summary = Walk(WalkSpec(TerrainSpec("footholds", seed=1, with_obstacle=True),
                            ControllerSpec("clf-cbf-qp"), steps=4), robot,
                   gait).run(figures=False).summary
    params = summary["scenario_params"]
    assert len(params["footholds"]) == 4
    foothold = np.mean(params["footholds"][2])
    assert params["obstacle_center"][0] == pytest.approx(foothold + 0.04)
    assert np.isfinite(summary["clearance"]["obstacle_min_m"])


@pytest.mark.slow
def test_scenario_params_and_figure(robot, gait, tmp_path):
    Walk(WalkSpec(TerrainSpec("obstacle"), ControllerSpec("clf-cbf-qp"), steps=4), robot,
         gait).run(tmp_path)
    params = json.loads((tmp_path / "summary.json").read_text())["scenario_params"]
    assert params["obstacle_center"] == [DEFAULT_OBSTACLE.x,
                                         DEFAULT_OBSTACLE.z + DEFAULT_OBSTACLE.radius]
    assert params["obstacle_radius"] == DEFAULT_OBSTACLE.radius
    assert (tmp_path / "head_constraint.png").stat().st_size > 10_000
    summary = Walk(WalkSpec(TerrainSpec("ceiling"), ControllerSpec("clf-qp"), steps=2), robot,
                   gait).run(figures=False).summary
    assert summary["scenario_params"] == {"ceiling_height": 1.39, "ceiling_steps": [2, 3, 4]}


def test_head_barrier_parameters_are_checked():
    with pytest.raises(ValueError, match="ceiling height"):
        Ceiling(0.0, (1,))
    for steps in ((), 5, (True,), (1.5,), np.array([2, 3])):
        with pytest.raises(ValueError, match="ceiling steps"):
            Ceiling(1.3, steps)
    with pytest.raises(ValueError, match="radius"):
        Obstacle(1.0, 1.4, 0.0)
    with pytest.raises(ValueError, match="blocks every path"):
        Obstacle(1.0, -0.1, 0.2)
    with pytest.raises(ValueError, match="obstacle needs"):
        BarrierParams().set_obstacle(0.1, float("nan"), 0.1)


def test_cli_with_obstacle_needs_footholds(tmp_path, capsys):
    from rabbit_cbf.cli import main

    assert main(["walk", "--scenario", "ceiling", "--with-obstacle", "--out",
                 str(tmp_path)]) == 2
    assert "--scenario footholds" in capsys.readouterr().err


@pytest.mark.slow
def test_fig5_command_draws_both_panels_from_its_runs(tmp_path, capsys):
    from rabbit_cbf.cli import main

    assert main(["fig5", "--steps", "6", "--out", str(tmp_path)]) == 0
    assert (tmp_path / "fig5.png").stat().st_size > 20_000
    out = capsys.readouterr().out
    for scenario in ("ceiling", "obstacle"):
        safe = json.loads((tmp_path / f"{scenario}-clf-cbf-qp" / "summary.json").read_text())
        base = json.loads((tmp_path / f"{scenario}-clf-qp" / "summary.json").read_text())
        assert safe["constraint_violated"] is None and safe["completed"]
        assert base["constraint_violated"] and base["gaits"] == "nominal"
        assert f"{scenario}, clf-qp (nominal gaits)" in out
