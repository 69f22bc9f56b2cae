"""CLF-CBF-QP over discrete footholds (paper Section 4.3): barriers, terrain, walks, command."""

from __future__ import annotations

import json

import numpy as np
import pytest
from PIL import Image

from rabbit_model import parameters as par
from rabbit_model import state as st
from rabbit_cbf.control import ClfCbfQp
from rabbit_cbf.control.barriers import BarrierGains, BarrierParams
from rabbit_cbf.figures.animation import GIF_FRAME_S, frame_ticks
from rabbit_cbf.gaits.gait import Gait
from rabbit_cbf.runs import ControllerSpec, TerrainSpec, Walk, WalkSpec
from rabbit_cbf.sim.hybrid import HybridSimulator
from rabbit_cbf.terrain import Footholds, check_foothold_parameters

NO_DISTURBANCE = np.zeros(5)
"""The barriers check's estimated disturbance (N m): none, as the controllers here run without
an estimator."""

U_MAX = par.TORQUE_LIMIT


@pytest.fixture(scope="module")
def gait():
    return Gait.load()


class CheckedClfCbfQp(ClfCbfQp):
    """Checks the CBF condition dh/dt >= -gamma h^3 of every active barrier for the torque
    actually applied, through the separately generated `barriers` function (not the QP rows).
    """

    def __init__(self, robot, gait, **kwargs):
        super().__init__(robot, gait, **kwargs)
        self.check_barriers = robot.lib.bind("barriers")
        self.model_params = robot.model_params
        self.worst = np.inf
        self.checked = 0

    def __call__(self, q, dq):
        u = super().__call__(q, dq)
        if self.log.outcome[-1] == 0:
            g, dg, h, dh = self.check_barriers(q, dq, u, self.barriers.vector,
                                               self.model_params, NO_DISTURBANCE)
            gamma = np.array([self.barriers[n] for n in ("far_gamma", "near_gamma",
                              "ceiling_gamma", "obstacle_gamma", "clearance_gamma")])
            margin = (dh + gamma * h**3) / np.maximum(1.0, np.abs(gamma * h**3) + np.abs(dh))
            active = np.isfinite(self.problem.h)  # the QP data's h: +inf for a barrier off
            if active.any():
                self.worst = min(self.worst, float(margin[active].min()))
                self.checked += 1
        return u


@pytest.fixture(scope="module")
def regular_walk(robot, gait):
    """30 steps over 4 cm footholds spaced exactly like the gait (0.45 m)."""
    walk = Walk(WalkSpec(TerrainSpec("footholds", spacings=(0.45,) * 30, width=0.04),
                         ControllerSpec("clf-cbf-qp", "nominal"), steps=30), robot, gait)
    ctrl = walk.controller = CheckedClfCbfQp(robot, gait, scenario=walk.scenario)
    record = walk.run(figures=False)
    return record.result, record.summary, ctrl


# --- barriers -------------------------------------------------------------------------------
def test_barrier_derivatives_match_finite_differences(robot, gait):
    """dg and dh/dt of the generated `barriers` against central differences along the flow."""
    params = BarrierParams()
    params.set_foothold(0.25, 0.29)
    params.set_ceiling(1.2)
    params.set_obstacle(0.1, 1.3, 0.2)
    barriers = robot.lib.bind("barriers")
    rk4 = robot.lib.bind("rk4_step")
    q, dq, u = gait.q_plus + 0.05, gait.dq_plus, np.array([10.0, -5.0, 3.0, 8.0])
    g, dg, h, dh = (x.copy() for x in barriers(q, dq, u, params.vector, robot.model_params,
                                                   NO_DISTURBANCE))
    step = 1e-6
    ends = []
    for sign in (1, -1):
        q1, dq1 = (x.copy() for x in rk4(q, dq, u, np.array([sign * step]), robot.model_params))
        ends.append([x.copy() for x in barriers(q1, dq1, u, params.vector, robot.model_params,
                                                NO_DISTURBANCE)])
    (g_p, _, h_p, _), (g_m, _, h_m, _) = ends
    assert np.allclose(dg, (g_p - g_m) / (2 * step), rtol=1e-6, atol=1e-8)
    assert np.allclose(dh, (h_p - h_m) / (2 * step), rtol=1e-6, atol=1e-6)


def test_far_circle_tilt_is_the_gaits_touchdown_direction(robot, gait):
    _, v, _ = robot.swing_foot(gait.q_minus, gait.dq_minus)
    assert BarrierGains().far_tilt == pytest.approx(np.arctan2(v[0], -v[1]), abs=0.01)


def test_near_circle_keeps_the_foot_out_only_short_of_l_min(robot, gait):
    """The near foothold barrier is on while the swing foot is short of l_min and off beyond
    it (codegen/barriers.py: there the circle runs on just under the ground and would brake a
    foot descending onto the foothold); the far barrier stays on."""
    ctrl = ClfCbfQp(robot, gait)
    foot_x = robot.swing_foot(gait.q_minus, gait.dq_minus)[0][0]  # about 0.45 m ahead
    far, near = st.BARRIERS.index("foothold_far"), st.BARRIERS.index("foothold_near")
    for l_min, near_on in ((foot_x - 0.01, False), (foot_x + 0.01, True)):
        ctrl.barriers.set_foothold(l_min, l_min + 0.04)
        h = ctrl.evaluate(gait.q_minus, gait.dq_minus).h
        assert np.isfinite(h[far])
        assert np.isfinite(h[near]) == near_on, (l_min, foot_x)


def test_library_far_circle_is_no_steeper_than_the_steepest_short_step(robot):
    """The library's far circle is tilted 1.0 rad (barriers.LIBRARY_GAINS, chosen by the
    campaigns in its docstring): about the touchdown direction of the wide library's
    steepest short gait, P(0.15) at 0.99 rad, below the nominal 1.14 that cut across the
    short steps' descent, and far from the paper's vertical wall (0)."""
    from rabbit_cbf.control.barriers import LIBRARY_GAINS, NOMINAL_GAINS, default_gains
    from rabbit_cbf.gaits.library import GaitLibrary

    assert default_gains("library") is LIBRARY_GAINS and LIBRARY_GAINS.far_tilt == 1.0
    assert default_gains("nominal") is NOMINAL_GAINS and NOMINAL_GAINS.far_tilt == 1.14
    p = GaitLibrary.load("wide").periodic[0]
    assert p["step_length"] == pytest.approx(0.15)
    _, v, _ = robot.swing_foot(np.array(p["q_minus"]), np.array(p["dq_minus"]))
    assert np.arctan2(v[0], -v[1]) == pytest.approx(LIBRARY_GAINS.far_tilt, abs=0.02)


def test_barrier_parameters_are_checked():
    params = BarrierParams()
    with pytest.raises(ValueError, match="0 < l_min < l_max"):
        params.set_foothold(0.3, 0.2)
    with pytest.raises(ValueError, match="ceiling height"):
        params.set_ceiling(-1.0)
    with pytest.raises(ValueError, match="far_gamma_b"):
        BarrierGains(far_gamma_b=0.0)
    with pytest.raises(ValueError, match="far_tilt"):
        BarrierGains(far_tilt=2.0)
    assert BarrierGains(far_tilt=0.0).far_tilt == 0.0  # the paper's circle
    assert params["foothold_on"] == 0.0  # every barrier starts switched off


def test_reanchoring_changes_nothing_on_the_orbit(robot, gait):
    ctrl = ClfCbfQp(robot, gait)
    assert ctrl.reanchor_outputs(gait.q_plus, gait.dq_plus)
    assert np.abs(ctrl.vc.alpha - gait.alpha.ravel(order="F")).max() < 1e-9
    assert np.abs(ctrl.vc.theta_bounds - gait.theta_bounds).max() < 1e-12


# --- terrain --------------------------------------------------------------------------------
def test_terrain_from_a_seed():
    a = Footholds.random(30, seed=4, min_step=0.25, max_step=0.60, width=0.04)
    assert np.array_equal(a.intervals, Footholds.random(30, 4, 0.25, 0.60, 0.04).intervals)
    assert not np.array_equal(a.intervals, Footholds.random(30, 5, 0.25, 0.60, 0.04).intervals)
    centres = np.r_[0.0, a.intervals.mean(axis=1)]
    assert np.all((np.diff(centres) >= 0.25) & (np.diff(centres) <= 0.60))
    assert np.allclose(np.diff(a.intervals, axis=1), 0.04)
    assert a.limits(0, 0.0) == pytest.approx(tuple(a.intervals[0]))


@pytest.mark.parametrize("args, message", [
    ((0.6, 0.25, 0.04), "larger than the maximum"), ((0.25, 0.6, 0.0), "width must be > 0"),
    ((0.25, 0.6, -0.1), "width must be > 0"), ((0.03, 0.6, 0.04), "would overlap"),
    ((float("nan"), 0.6, 0.04), "finite")])
def test_impossible_terrain_is_refused(args, message):
    with pytest.raises(ValueError, match=message):
        check_foothold_parameters(*args)


# --- walks ----------------------------------------------------------------------------------
def test_thirty_steps_on_regular_footholds(regular_walk):
    """Every step inside its 4 cm foothold, every torque within 150 N m, no failed QP tick,
    every impact valid, and the barriers never negative."""
    result, summary, _ = regular_walk
    assert summary["completed"], summary["failure"]
    assert len(summary["steps"]) == 30
    assert all(s["in_range"] and s["valid"] for s in summary["steps"])
    assert np.abs(result.u).max() <= U_MAX
    assert summary["qp"]["failures"] == 0
    assert summary["barriers"]["first_violation"] is None
    for step in summary["steps"]:
        assert step["l_max"] - step["l_min"] == pytest.approx(0.04, abs=1e-12)


def test_cbf_condition_holds_for_the_applied_torque(regular_walk):
    """On every solved tick with the foothold barriers on, dh/dt + gamma h^3 >= 0 for the
    applied torque, to 1e-7 of the terms' size (the QP's rows are met to its tolerance)."""
    _, summary, ctrl = regular_walk
    assert ctrl.checked == summary["qp"]["ticks"] > 20_000
    assert ctrl.worst >= -1e-7, ctrl.worst


@pytest.mark.slow
def test_scenario_params_record_the_footholds(robot, gait, tmp_path):
    Walk(WalkSpec(TerrainSpec("footholds", seed=7), ControllerSpec("clf-cbf-qp", "nominal"),
                  steps=3), robot, gait).run(tmp_path)
    on_disk = json.loads((tmp_path / "summary.json").read_text())
    params = on_disk["scenario_params"]
    assert params["seed"] == 7 and on_disk["seed"] == 7 and params["width"] == 0.04
    terrain = Footholds.random(3, 7, 0.25, 0.60, 0.04)
    assert np.allclose(params["footholds"], terrain.intervals)
    lengths = [s["step_length"] for s in on_disk["steps"]]
    for k, step in enumerate(on_disk["steps"]):
        stance_x = sum(lengths[:k])  # step k starts where the previous steps put its foot
        assert step["l_min"] == pytest.approx(params["footholds"][k][0] - stance_x, abs=1e-9)
    for png in ("stick_figure.png", "step_lengths.png", "footholds_5_steps.png",
                "barriers.png", "joints_torques.png", "phase_portrait.png"):
        assert (tmp_path / png).stat().st_size > 10_000, png
    traj = np.load(tmp_path / "trajectory.npz")
    with Image.open(tmp_path / "walk.gif") as gif:  # a frame every GIF_SPEED * GIF_FRAME_S s
        assert gif.n_frames == len(frame_ticks(traj["t"])) > 10
        assert gif.size[0] > 300 and gif.info["duration"] == round(1000 * GIF_FRAME_S)
    assert traj["barrier_h"].shape == (traj["t"].shape[0], len(st.BARRIERS))


def test_unreachable_foothold_ends_the_run_with_a_reason(robot, gait, tmp_path):
    """A foothold 0.95 m past the first: not an exception, a reason in summary.json. (Today
    the robot falls reaching for it, "stance foot slips"; a miss would be as good.)"""
    # Footholds centred at 0.45, 1.40 and 1.85 m; the spec's clf-cbf-qp (nominal gaits)
    # gets them as its barriers.
    walk = Walk(WalkSpec(TerrainSpec("footholds", spacings=(0.45, 0.95, 0.45), width=0.04),
                         ControllerSpec("clf-cbf-qp", "nominal"), steps=3), robot, gait)
    assert np.allclose(walk.scenario.footholds.intervals.mean(axis=1), [0.45, 1.40, 1.85])
    walk.run(tmp_path, figures=False)
    on_disk = json.loads((tmp_path / "summary.json").read_text())
    assert not on_disk["completed"]
    reasons = ("missed foothold", "stance foot slips", "stance foot lifts off", "fall",
               "invalid impact", "scuff")
    assert on_disk["failure"].startswith(reasons), on_disk["failure"]
    assert on_disk["steps"][0]["in_range"] is True
    assert not any(s["in_range"] for s in on_disk["steps"][1:])


def test_without_barriers_the_footholds_are_missed(robot, gait):
    """clf-qp on seed 0's terrain: the gait's own 0.45 m steps miss a foothold early."""
    summary = Walk(WalkSpec(TerrainSpec("footholds", seed=0), ControllerSpec("clf-qp", "nominal"),
                            steps=30), robot, gait).run(figures=False).summary
    assert not summary["completed"]
    assert summary["failure"].startswith("missed foothold")
    assert len(summary["steps"]) <= 5


# --- command line ---------------------------------------------------------------------------
@pytest.mark.parametrize("extra, message", [
    (["--min-step", "0.6", "--max-step", "0.3"], "larger than the maximum"),
    (["--width", "0"], "width must be > 0"), (["--width", "-0.02"], "width must be > 0"),
    (["--with-obstacle"], "--steps 3 or more")])
def test_cli_refuses_impossible_terrain(tmp_path, capsys, extra, message):
    from rabbit_cbf.cli import main

    code = main(["walk", "--scenario", "footholds", "--steps", "2", "--out", str(tmp_path),
                 *extra])
    assert code == 2
    assert message in capsys.readouterr().err
    assert not (tmp_path / "summary.json").exists()


def test_cli_refuses_a_negative_seed(tmp_path, capsys):
    from rabbit_cbf.cli import main

    with pytest.raises(SystemExit) as exc:
        main(["walk", "--scenario", "footholds", "--seed", "-1", "--out", str(tmp_path)])
    assert exc.value.code == 2
    assert "integer >= 0" in capsys.readouterr().err


def test_cli_refuses_terrain_options_without_footholds(tmp_path, capsys):
    from rabbit_cbf.cli import main

    assert main(["walk", "--width", "0.04", "--out", str(tmp_path)]) == 2
    assert "--scenario footholds" in capsys.readouterr().err


def test_generated_cbf_qp_rows_equal_the_formulas(robot, gait):
    """At 20 states: every row of the CLF-CBF-QP rebuilt from other generated functions
    (`barriers` for dh/dt, `stance_dynamics` + `stance_force` for the contact force, both
    affine in u, so their response to each column of LgLf_y^-1 is exact), normalised like the
    generated rows; switched-off rows must read exactly 0 <= 1."""
    ctrl = ClfCbfQp(robot, gait)
    assert ctrl.n_rows == len(st.CLF_CBF_QP_ROWS) == 17
    ctrl.barriers.set_foothold(0.40, 0.46)
    ctrl.barriers.set_ceiling(1.45)
    ctrl.barriers.set_obstacle(0.2, 1.45, 0.1)
    barriers = robot.lib.bind("barriers")
    force = robot.lib.bind("stance_force")
    params, mp = ctrl.barriers.vector, robot.model_params
    gamma = np.array([ctrl.barriers[n] for n in ("far_gamma", "near_gamma", "ceiling_gamma",
                                                 "obstacle_gamma", "clearance_gamma")])
    mu_f, f_min = ctrl.contact
    rng = np.random.default_rng(1)
    switched_off = 0
    for trial in range(20):
        base_q, base_dq = (gait.q_minus, gait.dq_minus) if trial % 2 else (gait.q_plus,
                                                                           gait.dq_plus)
        q, dq = base_q + rng.uniform(-0.03, 0.03, 5), base_dq + rng.uniform(-0.3, 0.3, 5)
        problem = ctrl.evaluate(q, dq)
        A, b = ctrl.qp.A_matrix(problem.A_data).toarray(), problem.b.copy()
        u_star, L_inv = problem.u_star.copy(), problem.LgLf_inv.copy()

        def dh(u):
            return barriers(q, dq, u, params, mp, NO_DISTURBANCE)[3].copy()

        def grf(u):
            return force(q, dq, robot.stance_dynamics(q, dq, u), mp).copy()

        h = barriers(q, dq, u_star, params, mp, NO_DISTURBANCE)[2].copy()
        dh0, F0 = dh(u_star), grf(u_star)
        J = np.column_stack([dh(u_star + L_inv[:, i]) - dh0 for i in range(4)])
        Fm = np.column_stack([grf(u_star + L_inv[:, i]) - F0 for i in range(4)])
        rows = [(-J[k], dh0[k] + gamma[k] * h[k] ** 3) for k in range(5)]
        rows += [(-Fm[1], F0[1] - f_min), (Fm[0] - mu_f * Fm[1], mu_f * F0[1] - F0[0]),
                 (-Fm[0] - mu_f * Fm[1], mu_f * F0[1] + F0[0])]
        rows += [(L_inv[k], 150 - u_star[k]) for k in range(4)]
        rows += [(-L_inv[k], 150 + u_star[k]) for k in range(4)]
        for i, (a, rhs) in enumerate(rows, start=1):
            if i <= 5 and not np.isfinite(problem.h[i - 1]):  # off (clearance: l_f >= 0)
                assert np.all(A[i] == 0) and b[i] == 1
                switched_off += 1
                continue
            n = np.linalg.norm(a)
            assert np.allclose(A[i, :4], a / n, rtol=1e-6, atol=1e-8), (trial, i)
            assert b[i] == pytest.approx(rhs / n, rel=1e-6, abs=1e-8), (trial, i)
        assert np.all(A[1:, 4] == 0)
    assert switched_off > 0


def test_a_reused_controller_starts_every_run_afresh(robot, gait):
    ctrl = ClfCbfQp(robot, gait)
    sim = HybridSimulator(robot)
    for _ in range(2):
        result = sim.run(ctrl, gait.q_plus, gait.dq_plus, 1)
        assert ctrl.report()["ticks"] == len(result.t)


def test_walks_refuse_inconsistent_terrain(robot, gait):
    footholds = Footholds.from_centres(np.array([0.45, 0.9]), 0.04)
    with pytest.raises(ValueError, match="3 steps need 3 footholds"):
        Walk(WalkSpec(TerrainSpec("footholds", spacings=(0.45, 0.45), width=0.04),
                      ControllerSpec("clf-cbf-qp"), steps=3), robot, gait)
    with pytest.raises(ValueError, match="do not also give seed"):
        TerrainSpec("footholds", spacings=(0.45, 0.45), width=0.04, seed=3)
    with pytest.raises(ValueError, match="has no foothold"):
        footholds.limits(2, 0.0)
