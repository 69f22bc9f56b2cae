"""Ceiling and overhead-obstacle scenarios (paper Section 4.2, eq. 35-38, Fig. 5)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from rabbit_cbf.barriers import BarrierParams
from rabbit_cbf.terrain import Ceiling, Obstacle
from rabbit_cbf.walk import DEFAULT_CEILING, DEFAULT_OBSTACLE, run_walk


@pytest.fixture(scope="module")
def gait():
    from rabbit_cbf.gait import Gait

    return Gait.load()


@pytest.mark.parametrize("scenario, key", [("ceiling", "ceiling_min_m"),
                                           ("obstacle", "obstacle_min_m")])
def test_without_barriers_the_head_hits(robot, gait, scenario, key):
    """clf-qp walks the gait unchanged, and the default ceiling / obstacle are in its way:
    the clearance (computed from the trajectory) is negative."""
    _, summary = run_walk(scenario, "clf-qp", steps=6, robot=robot, gait=gait, figures=False)
    assert summary["completed"]
    assert summary["clearance"][key] < -0.01, summary["clearance"]


def test_head_clearance_is_measured_from_the_trajectory(robot, gait, tmp_path):
    """The summary's clearance equals one computed here from trajectory.npz: steps 2-4 run
    from the 2nd impact to the 5th (step k ends with impact k, counting from 0)."""
    _, summary = run_walk("ceiling", "clf-qp", steps=6, robot=robot, gait=gait,
                          figures=False, out=tmp_path)
    traj = np.load(tmp_path / "trajectory.npz")
    head_z = np.array([robot.points(q)["torso_top"][1] for q in traj["q"]])
    t, impacts = traj["t"], traj["impact_t"]
    under = (t >= impacts[1]) & (t < impacts[4])
    assert DEFAULT_CEILING.steps == (2, 3, 4)
    expected = DEFAULT_CEILING.height - head_z[under].max()
    assert summary["clearance"]["ceiling_min_m"] == pytest.approx(expected, abs=1e-12)


def test_scenario_params_and_figure(robot, gait, tmp_path):
    _, summary = run_walk("obstacle", "clf-cbf-qp", steps=4, robot=robot, gait=gait,
                          out=tmp_path)
    params = json.loads((tmp_path / "summary.json").read_text())["scenario_params"]
    assert params["obstacle_center"] == [DEFAULT_OBSTACLE.x,
                                         DEFAULT_OBSTACLE.z + DEFAULT_OBSTACLE.radius]
    assert params["obstacle_radius"] == DEFAULT_OBSTACLE.radius
    assert (tmp_path / "head_constraint.png").stat().st_size > 10_000
    _, summary = run_walk("ceiling", "clf-qp", steps=2, robot=robot, gait=gait, figures=False)
    assert summary["scenario_params"] == {"ceiling_height": 1.39, "ceiling_steps": [2, 3, 4]}


def test_footholds_with_an_obstacle(robot, gait):
    _, summary = run_walk("footholds", "clf-cbf-qp", steps=3, seed=1, robot=robot, gait=gait,
                          figures=False, with_obstacle=True)
    params = summary["scenario_params"]
    assert len(params["footholds"]) == 3
    foothold = np.mean(params["footholds"][2])
    assert params["obstacle_center"][0] == pytest.approx(foothold + 0.04)
    assert np.isfinite(summary["clearance"]["obstacle_min_m"])


def test_head_barrier_parameters_are_checked():
    with pytest.raises(ValueError, match="ceiling height"):
        Ceiling(0.0, (1,))
    for steps in ((), 5, (True,), (1.5,), np.array([2, 3])):
        with pytest.raises(ValueError, match="ceiling steps"):
            Ceiling(1.3, steps)
    with pytest.raises(ValueError, match="radius"):
        Obstacle(1.0, 1.4, 0.0)
    with pytest.raises(ValueError, match="obstacle needs"):
        BarrierParams().set_obstacle(0.1, float("nan"), 0.1)


def test_cli_with_obstacle_needs_footholds(tmp_path, capsys):
    from rabbit_cbf.cli import main

    assert main(["walk", "--scenario", "ceiling", "--with-obstacle", "--out",
                 str(tmp_path)]) == 2
    assert "--scenario footholds" in capsys.readouterr().err
