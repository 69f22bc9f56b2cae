"""The gait library: every grid gait walks, interpolation lands, the shipped file is rebuilt."""

from __future__ import annotations

import numpy as np
import pytest

from rabbit_model import parameters as par
from rabbit_cbf.control import ClfQp
from rabbit_cbf.gaits.gait import Gait, reanchored
from rabbit_cbf.gaits.library import GaitLibrary, bracket
from rabbit_cbf.gaits.planner import LibraryPlanner
from rabbit_cbf.gaits.planner import StepContext
from rabbit_cbf.sim.hybrid import HybridSimulator
from rabbit_cbf.runs.summary import contact_summary


TERRAIN = {"standard": (0.25, 0.60), "wide": (0.15, 0.75)}
"""m: the spacings each shipped library is for (the grid reaches 0.05 m beyond the standard
one's; the wide one's ends are its terrain's ends)."""
REACHABLE_FAILURES = {"standard": set(),
                      "wide": {(0.55, 2, 0.15), (0.60, 2, 0.15)}}
"""(L_prev, speed index, L_next) of the transitions inside each library's terrain that a walk
can reach (c_in inside the speed band) and IPOPT did not solve, even warm-started from every
neighbour in c_in and L_prev: the wide library's fastest starts after 0.55 and 0.60 m into
0.15 m (the planner substitutes the nearest converged corner, and says so)."""


@pytest.fixture(scope="module")
def library():
    return GaitLibrary.load()


@pytest.fixture(scope="module", params=list(TERRAIN))
def each_library(request):
    return request.param, GaitLibrary.load(request.param)


def test_library_covers_the_terrain_and_records_its_provenance(each_library):
    name, library = each_library
    lo, hi = TERRAIN[name]
    rec = library.record
    assert library.step_grid[0] <= lo + 1e-9 and library.step_grid[-1] >= hi - 1e-9
    made = rec["made_by"]
    for key in ("model_hash", "casadi_version", "n_grid", "bounds", "build_wall_time_s"):
        assert key in made
    from rabbit_model.contract import same_model

    assert same_model(made["model_hash"]), \
        "the library was built for another model: run make gait-library"
    bounds = made["bounds"]
    for entry in [*rec["periodic"], *[e for e in rec["transitions"] if e["converged"]]]:
        assert max(entry["peak_torque"]) <= bounds["torque"] + 1e-6
        assert entry["min_normal_force"] >= bounds["min_normal_force"] - 1e-6
        assert entry["max_friction_ratio"] <= bounds["friction_ratio"] + 1e-6
        assert entry["impact_friction_ratio"] <= bounds["impact_friction_ratio"] + 1e-6
    # Every start a library walk can reach (c_in >= the band's lower end, since every
    # transition leaves at c_out >= it) reaches every L_next of the random terrain's range.
    inside = (library.step_grid >= lo - 1e-9) & (library.step_grid <= hi + 1e-9)
    band_low = made["speed_band"][0]
    reachable = library.speed_grid >= band_low - 1e-9
    failed = {(round(float(library.step_grid[i]), 2), int(j), round(float(library.step_grid[m]), 2))
              for i, j, m in np.argwhere(~library.converged)
              if reachable[i, j] and inside[m]}
    assert failed == REACHABLE_FAILURES[name], "reachable transitions that failed"


@pytest.mark.slow
def test_every_grid_gait_walks_its_step_under_the_clf_qp(robot, each_library):
    """Library validity: each grid gait from its exact start state, one step under the
    CLF-QP on the full model: lands within 5 mm of its step length, |u| <= 150 N m, the
    stance foot pressed down and |t/n| <= 0.6 at every tick."""
    _, library = each_library
    nominal = Gait.load()
    ctrl = ClfQp(robot, nominal)
    sim = HybridSimulator(robot)
    bad = []
    n = 0
    for name, gait in library.grid_gaits():
        ctrl.set_gait(gait)
        result = sim.run(ctrl, gait.q_plus, gait.dq_plus, 1)
        n += 1
        contact = contact_summary(robot, result)
        ok = (result.completed and abs(result.steps[0].step_length - gait.step_length) <= 5e-3
              and np.abs(result.u).max() <= par.TORQUE_LIMIT
              and contact["min_normal_force_N"] > 0 and contact["max_friction_ratio"] <= 0.6)
        if not ok:
            bad.append((name, result.failure, [s.step_length for s in result.steps],
                        float(np.abs(result.u).max()), contact))
    assert n >= 10 + 0.9 * library.converged.size
    assert not bad, f"{len(bad)}/{n} grid gaits fail: {bad[:5]}"


def test_interpolation_reproduces_grid_entries_and_blends_between_them(library):
    i, j, m = 3, 1, 6
    L_prev, c, L_next = library.step_grid[i], library.speed_grid[i, j], library.step_grid[m]
    alpha, tb, plan = library.interpolate(L_prev, c, L_next)
    assert np.array_equal(alpha, library.alpha[i, j, m]) and plan["corners"] == [[i, j, m, 1.0]]
    # Halfway in L_next: the mean of the two neighbours.
    alpha, tb, plan = library.interpolate(L_prev, c, 0.5 * (L_next + library.step_grid[m + 1]))
    expected = 0.5 * (library.alpha[i, j, m] + library.alpha[i, j, m + 1])
    assert np.allclose(alpha, expected, atol=1e-12)
    assert len(plan["corners"]) == 2 and not plan["clamped"]
    # Outside the grid: clamped and said so.
    _, _, plan = library.interpolate(0.9, 5.0, 0.1)
    assert set(plan["clamped"]) == {"L_prev", "c_in", "L_next"}
    assert bracket(np.array([0.2, 0.3]), 0.25) == (0, 1, pytest.approx(0.5), False)


def test_planner_reanchors_on_the_actual_state(library):
    q, dq = library.periodic_state(0.45)
    q = q + np.array([0.01, -0.02, 0.015, 0.0, 0.005])
    dq = 1.07 * dq
    planner = LibraryPlanner(library)
    gait = planner.plan(StepContext(0, q, dq, 0.0, 0.43, (0.50, 0.54)))
    plan = planner.record()[0]
    assert plan["L_prev"] == 0.43 and plan["L_next"] == pytest.approx(0.52)
    assert plan["reanchored"]
    assert np.allclose(gait.alpha[:, 0], q[:4]) and gait.theta_bounds[0] == pytest.approx(
        q[4] + q[0] + q[2] / 2)
    raw, tb, _ = library.interpolate(0.43, plan["c_in"], 0.52)
    assert np.allclose(gait.alpha[:, 2:], raw[:, 2:])  # only the first two columns move
    assert reanchored(raw, tb, q, -dq) is None  # theta moving backwards: nothing to anchor
    unanchored = LibraryPlanner(library, reanchor=False).plan(
        StepContext(0, q, dq, 0.0, 0.43, (0.50, 0.54)))
    assert np.array_equal(unanchored.alpha, raw)


def test_a_start_too_slow_for_its_row_is_planned_at_its_own_speed(library):
    """No transition from 0.25 m at c_in 0.75 converged (the whole speed row). A corner there
    is substituted by the nearest converged one in (L_prev, c_in, L_next), speed weighted like
    step length: a neighbouring L_prev at its slowest speed, not 0.25 m's own at 0.905."""
    i = int(np.argmin(np.abs(library.step_grid - 0.25)))
    assert not library.converged[i, 0].any()
    ii, jj, mm = library.nearest_converged(i, 0, i + 1)
    assert (ii, mm) != (i, i + 1) and abs(ii - i) == 1 and mm == i + 1
    assert abs(library.speed_grid[ii, jj] - library.speed_grid[i, 0]) <= 0.05
    _, _, plan = library.interpolate(0.256, 0.787, 0.291)  # seed 43's step 26
    assert plan["substituted"] == 2
    planned_from = sum(w * library.speed_grid[a, b] for a, b, _, w in plan["corners"])
    assert planned_from == pytest.approx(0.787, abs=0.01)  # 0.89 with 0.25 m's own row


@pytest.mark.slow
@pytest.mark.parametrize("terrain", [
    {"spacings": (0.70, 0.70)},  # a long first step: a tilted far circle landed it 2 cm short
    {"seed": 25, "min_step": 0.15, "max_step": 0.75},  # 0.15 m then 0.28 m: the near circle
])                                                     # braked both touchdowns (a slip)
def test_the_wide_library_walks_the_long_and_short_ends(robot, terrain):
    """Two cases the barriers broke over [0.15, 0.75] m (`codegen/barriers.py`, far circle
    of `barriers.LIBRARY_GAINS`), now landing inside every foothold."""
    from rabbit_cbf.runs import ControllerSpec, TerrainSpec, Walk, WalkSpec

    steps = len(terrain.get("spacings", ())) or 4
    spec = WalkSpec(TerrainSpec("footholds", **terrain),
                    ControllerSpec("clf-cbf-qp", "library", library="wide"), steps=steps)
    summary = Walk(spec, robot).run(figures=False).summary
    assert summary["completed"], summary["failure"]
    assert all(s["in_range"] and s["valid"] for s in summary["steps"])


@pytest.mark.slow
def test_off_grid_pairs_land(robot):
    """A sample of the interpolation check (`rabbit-cbf library-check` runs 200 pairs)."""
    from rabbit_cbf.bench.library_check import check_pair, random_pairs, summarize_pairs

    results = [check_pair(a, b, robot=robot) for a, b in random_pairs(12, seed=1)]
    summary = summarize_pairs(results)
    assert summary["clf_qp_completed"] == 12
    assert summary["clf_qp_landing_error_m"]["max"] < 0.02
    assert summary["clf_cbf_qp_in_foothold"] == 12


@pytest.mark.slow
def test_make_gait_library_reproduces_a_shipped_gait(library):
    """Rebuild one transition as `make gait-library` does (its first warm start, the periodic
    gait of its row) and one periodic gait from its cold start; compare with the file."""
    from gaitopt import sweep as gl
    from gaitopt.design import StepNlp

    P = {p["step_length"]: p for p in library.record["periodic"]}
    start_L = 0.45  # the periodic chain starts cold here
    fresh = StepNlp(gl.bounds_for("periodic"), "periodic", n_grid=gl.N_GRID,
                    expand=True).solve(start_L)
    assert gl.converged(fresh)
    assert np.allclose(fresh["alpha"], P[start_L]["alpha"], atol=1e-6)
    i = int(np.argmin(np.abs(library.step_grid - start_L)))
    c_in = float(library.speed_grid[i, 0])
    P_full = P[start_L]
    start, end = gl.boundaries(P_full, c_in, P_full)
    nlp = StepNlp(gl.bounds_for("transition"), "transition", n_grid=gl.N_GRID, expand=True)
    rebuilt = nlp.solve(start_L, start=start, end=end, guess=P_full)
    assert gl.converged(rebuilt)
    shipped = next(e for e in library.record["transitions"] if e["L_prev"] == start_L
                   and e["L_next"] == start_L and e["c_in"] == c_in)
    assert np.allclose(rebuilt["alpha"], shipped["alpha"], atol=1e-6)
    assert rebuilt["speed_factor"] == pytest.approx(shipped["c_out"], abs=1e-6)


WORST_CASES = {
    "alternating 0.25/0.60": [0.25, 0.60] * 15,
    "ramps 0.25 -> 0.60 -> 0.25": list(np.r_[np.linspace(0.25, 0.60, 8), np.linspace(0.55, 0.25, 7),
                                       np.linspace(0.30, 0.60, 8), np.linspace(0.55, 0.25, 7)]),
    "ten 0.60, ten 0.25, ten 0.45": [0.60] * 10 + [0.25] * 10 + [0.45] * 10,
}


@pytest.mark.slow
@pytest.mark.parametrize("name", list(WORST_CASES))
def test_worst_case_spacings_land_every_step(robot, name):
    """The library's hardest terrains (`walk --spacings ...`): 30 steps, every one inside
    its 4 cm foothold, every physical check on, |u| <= 150 N m. (A failed QP tick, answered
    by the soft-barrier fallback, is allowed here; "ten 0.60, ten 0.25, ten 0.45" has 2.)"""
    from rabbit_cbf.runs import ControllerSpec, TerrainSpec, Walk, WalkSpec

    spacings = tuple(float(x) for x in WORST_CASES[name])
    spec = WalkSpec(TerrainSpec("footholds", spacings=spacings),
                    ControllerSpec("clf-cbf-qp", "library"), steps=len(spacings))
    summary = Walk(spec, robot).run(figures=False).summary
    assert summary["completed"], summary["failure"]
    assert all(s["in_range"] and s["valid"] for s in summary["steps"])
    assert summary["max_abs_torque"] <= par.TORQUE_LIMIT


@pytest.mark.slow
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_fig6_seeds_land_every_step_without_a_failed_tick(robot, seed):
    """Paper Fig. 6's terrains (seeds 0-2, [0.25, 0.60] m, 4 cm): 30/30, no failed QP tick."""
    from rabbit_cbf.runs import ControllerSpec, TerrainSpec, Walk, WalkSpec

    spec = WalkSpec(TerrainSpec("footholds", seed=seed), ControllerSpec(), steps=30)
    summary = Walk(spec, robot).run(figures=False).summary
    assert summary["gaits"] == "library" and summary["controller"] == "clf-cbf-qp"
    assert summary["library"]["file"] == "library.json"  # the standard library by default
    assert summary["completed"], summary["failure"]
    assert sum(s["in_range"] for s in summary["steps"]) == 30
    assert summary["qp"]["failures"] == 0
    assert summary["max_abs_torque"] <= par.TORQUE_LIMIT


def test_libraries_are_tied_to_the_models_numbers_not_to_a_files_text(tmp_path, monkeypatch):
    """A library built for another model is refused with the command that fixes it; the hash
    keys on the model's numbers (`contract.model_record`), so rewriting the code that derives
    the model leaves the libraries valid, and changing a mass or a friction does not."""
    import dataclasses
    import json

    from rabbit_cbf.errors import GaitLibraryError
    from rabbit_cbf.gaits.library import LIBRARY_FILE
    from rabbit_cbf.gaits.crouch import CROUCH_FILE, CrouchLibrary
    from rabbit_model import contract
    from rabbit_model import parameters as par

    this_model = contract.model_hash()
    assert len(this_model) == 64 and contract.model_hash() == this_model
    heavier = dict(par.LINKS, torso=dataclasses.replace(par.TORSO, mass=12.5))
    monkeypatch.setattr(par, "LINKS", heavier)
    assert contract.model_hash() != this_model
    monkeypatch.undo()
    monkeypatch.setattr(par, "HIP_COULOMB", par.HIP_COULOMB * 1.3)
    assert contract.model_hash() != this_model
    monkeypatch.undo()
    assert contract.model_hash() == this_model
    for source, load, command in ((LIBRARY_FILE, GaitLibrary.load,
                                   "gaitopt.library --grid 0.20:0.65 --out"),
                                  (CROUCH_FILE, lambda p: CrouchLibrary.load(
                                      GaitLibrary.load(), p), "make crouch-library")):
        record = json.loads(source.read_text())
        record["made_by"]["model_hash"] = "0" * 64
        path = tmp_path / source.name
        path.write_text(json.dumps(record))
        with pytest.raises(GaitLibraryError, match=f"built for another model.*{command}"):
            load(path)


def test_a_walk_chooses_its_gait_library_by_name_or_path(tmp_path, capsys):
    """--library: "standard" (the default), "wide", or a file's path; refused for the nominal
    gait and for an unknown name; a missing file names the command that builds it, before
    anything runs (exit 2); the choice is recorded and its grid is the one planned on."""
    import argparse

    from gaitopt.library import STEP_GRID, WIDE_GRID, step_grid_arg
    from rabbit_cbf.cli import EXIT_BAD_ARGS, main
    from rabbit_cbf.errors import GaitLibraryError
    from rabbit_cbf.gaits.gait import GAITS_DIR
    from rabbit_cbf.gaits.library import LIBRARY_FILE, library_file
    from rabbit_cbf.runs import ControllerSpec, TerrainSpec, WalkSpec, run

    assert library_file(None) == library_file("standard") == (LIBRARY_FILE, "make gait-library")
    assert library_file("wide") == (GAITS_DIR / "library-wide.json", "make gait-library-wide")
    assert library_file(tmp_path / "mine.json")[0] == tmp_path / "mine.json"
    with pytest.raises(GaitLibraryError, match="does not exist.*--grid A:B --out"):
        GaitLibrary.load(tmp_path / "mine.json")
    with pytest.raises(GaitLibraryError, match="unknown gait library 'wdie'"):
        GaitLibrary.load("wdie")
    with pytest.raises(ValueError, match="give --gaits library"):
        ControllerSpec("clf-cbf-qp", "nominal", library="wide")
    with pytest.raises(ValueError, match="give --gaits library"):
        ControllerSpec(library="wide").resolve("nominal")  # the nominal scenario: nominal gaits
    for command in (["walk", "--scenario", "footholds"], ["campaign", "--seeds", "0"],
                    ["library-check"], ["step-lengths"]):
        out = tmp_path / command[0]
        assert main([*command, "--library", str(tmp_path / "nope.json"), "--out",
                     str(out)]) == EXIT_BAD_ARGS
        assert "nope.json does not exist" in capsys.readouterr().err and not out.exists()
    assert main(["library-check", "--min-step", "0.15", "--out", str(tmp_path / "lc")]) == \
        EXIT_BAD_ARGS
    assert "beyond the library's grid" in capsys.readouterr().err
    assert step_grid_arg("0.15:0.75") == WIDE_GRID and step_grid_arg("0.2:0.65") == STEP_GRID
    for bad in ("0.15-0.75", "0.75:0.15", "0.15:0.77", "0:0.5", "0.125:0.725", "0.15:inf"):
        with pytest.raises(argparse.ArgumentTypeError, match="--grid"):
            step_grid_arg(bad)
    # Both outside the standard grid, inside the wide one. The CLF-QP (no barriers) shows
    # what the plan alone does: planned on the wide grid, each step lands on its centre.
    spacings = (0.72, 0.16)
    summary = run(WalkSpec(TerrainSpec("footholds", spacings=spacings),
                           ControllerSpec("clf-qp", "library", library="wide")),
                  figures=False).summary
    described = summary["library"]
    assert (described["file"], described["name"], described["step_grid_m"]) == (
        "library-wide.json", "library 0.15-0.75 m", [0.15, 0.75])
    assert described["sha256"] == GaitLibrary.load("wide").sha256
    assert summary["completed"], summary["failure"]
    assert not any({"L_prev", "L_next"} & set(p["clamped"]) for p in summary["planner"])
    assert [s["step_length"] for s in summary["steps"]] == pytest.approx(spacings, abs=3e-3)
