"""The reference runs that hold refactors to bit-identical behaviour.

`CASES` names each walk by what it exercises; `record()` runs them and writes
tests/reference/walks.json: per walk, the sha256 of every per-tick array (t, q, dq, u,
stance_x: equal digests are `np.array_equal` arrays of the same dtype and shape), the impact
arrays in full (JSON floats round-trip exactly), how the walk ended and its step lengths; and
the per-seed results of a 10-seed campaign, timing fields aside. The recorder follows the
public API as it changes, the recorded numbers do not:

    .venv/bin/python -m tests.reference.record           # rewrite walks.json (only on purpose)

Two records:
- walks.json: this code's walks, bit for bit (recorded when the inertial parameters became
  runtime inputs of the generated code, with no estimator).
- walks_c6c8c33.json: the same cases at c6c8c33, the last commit that compiled the inertial
  parameters into the C, with the touchdown located to `hybrid.GUARD_TIME_TOL` = 1e-12 s (the
  bisection's 1e-9 s bracket alone moved impact times by 2e-9 s under a last-bit change). The
  arithmetic changed between the two; `NEAR_CASES` says how close each walk stays.
"""

from __future__ import annotations

import hashlib
import json
import sys
import tempfile
from pathlib import Path

import numpy as np

from rabbit_cbf.runs import ControllerSpec, SimulatorSpec, TerrainSpec, WalkSpec
from rabbit_cbf.runs.walk import Walk
from rabbit_cbf.sim.model_error import ModelError

HERE = Path(__file__).resolve().parent
RECORD = HERE / "walks.json"
TICK_ARRAYS = ("t", "q", "dq", "u", "stance_x")
IMPACT_ARRAYS = ("impact_t", "impact_q", "impact_dq")

# name -> (terrain: TerrainSpec fields, controller: ControllerSpec fields, steps, simulator,
#          model_error: ModelError fields or None)
LIBRARY = {"name": "clf-cbf-qp", "gaits": "library", "estimator": "none"}
"""The clf-cbf-qp with library gaits and no estimator (the cases recorded before estimators)."""
CASES = {
    "io-pd-nominal": ({"scenario": "nominal"}, {"name": "io-pd", "gaits": "nominal"}, 10,
                      "hybrid", None),
    "clf-qp-nominal": ({"scenario": "nominal"}, {"name": "clf-qp", "gaits": "nominal"}, 10,
                       "hybrid", None),
    "footholds-seed0-clarabel": ({"scenario": "footholds", "seed": 0}, LIBRARY, 30, "hybrid",
                                 None),
    "footholds-seed3-clarabel": ({"scenario": "footholds", "seed": 3}, LIBRARY, 30, "hybrid",
                                 None),
    "footholds-seed0-daqp": ({"scenario": "footholds", "seed": 0},
                             {**LIBRARY, "qp_backend": "daqp"}, 30, "hybrid", None),
    "footholds-seed3-daqp": ({"scenario": "footholds", "seed": 3},
                             {**LIBRARY, "qp_backend": "daqp"}, 30, "hybrid", None),
    "footholds-nominal-gait-seed0": ({"scenario": "footholds", "seed": 0},
                                     {**LIBRARY, "gaits": "nominal"}, 10, "hybrid", None),
    "wide-library-seed25": ({"scenario": "footholds", "seed": 25},
                            {**LIBRARY, "library": "wide"}, 30, "hybrid", None),
    "ceiling": ({"scenario": "ceiling"}, LIBRARY, 10, "hybrid", None),
    "obstacle": ({"scenario": "obstacle"}, LIBRARY, 10, "hybrid", None),
    "mass-1.1-noise-delay-seed1": ({"scenario": "footholds", "seed": 1}, LIBRARY, 10, "hybrid",
                                   {"mass_scale": 1.1, "noise_q": 0.001, "noise_dq": 0.01,
                                    "delay_ticks": 1, "noise_seed": 1}),
    "mujoco-footholds-seed2": ({"scenario": "footholds", "seed": 2}, LIBRARY, 10, "mujoco",
                               None),
    "footholds-seed0-default-estimator": ({"scenario": "footholds", "seed": 0},
                                 {"name": "clf-cbf-qp", "gaits": "library"}, 30, "hybrid", None),
    "friction-1.3-payload-delay-2-momentum-seed1": (
        {"scenario": "footholds", "seed": 1},
        {"name": "clf-cbf-qp", "gaits": "library", "estimator": "momentum-params",
         "predict_delay": True}, 10, "hybrid",
        {"friction_scale": 1.3, "torso_payload": 2.0, "delay_ticks": 2}),
}
BEFORE_RUNTIME_PARAMS = HERE / "walks_c6c8c33.json"
EQUAL_TO = 1e-9
"""Largest |difference| at any impact (impact_t s, impact_q rad, impact_dq rad/s) and in any
step length (m) between this code's walk and its walks_c6c8c33.json record."""
NEAR_CASES = {
    "footholds-seed0-clarabel": 1e-7, "footholds-seed0-daqp": 1e-7,
    "wide-library-seed25": 1e-7,
    "footholds-nominal-gait-seed0": None, "mujoco-footholds-seed2": None,
    "mass-1.1-noise-delay-seed1": None,
}
"""The cases held to less than `EQUAL_TO`, as measured when the change was made: a number is
the difference they stay within (the largest measured: 3.7e-8, 1.9e-8 and 1.6e-8 rad/s, where
a QP's active set or a far row flips at one tick of a 30-step walk); None: only the outcome is
held (completed, steps landed, the failure's kind and step), for a walk that ends on a slip
at |t/n| = 0.6 exactly, for MuJoCo (whose touchdown is a tick event, and whose ticks now
take their substeps in one call) and for the delayed walk (whose torques in flight now swap
with the legs at each impact)."""
CAMPAIGN = {"seeds": tuple(range(10)), "steps": 10}
CAMPAIGN_TIMING = ("wall_time_s", "qp_solve_ms", "tick_ms", "wall_s")
"""Fields of a campaign run that are measured times, not results."""


def digest(values: np.ndarray) -> str:
    """sha256 of an array's dtype, shape and bytes: equal digests, `np.array_equal` arrays."""
    values = np.ascontiguousarray(values)
    h = hashlib.sha256(f"{values.dtype.str}{values.shape}".encode())
    h.update(values.tobytes())
    return h.hexdigest()


def walk_record(result, summary: dict) -> dict:
    """What the reference keeps of one walk (see the module docstring)."""
    return {"ticks": {name: digest(getattr(result, name)) for name in TICK_ARRAYS},
            "impacts": {name: getattr(result, name).tolist() for name in IMPACT_ARRAYS},
            "completed": bool(result.completed), "failure": result.failure,
            "step_lengths": [s.step_length for s in result.steps]}


def run_case(name: str, robot=None, gait=None):
    """(WalkResult, summary) of reference case `name`, run through the public API."""
    record = Walk(case_spec(name), robot, gait).run(figures=False)
    return record.result, record.summary


def case_spec(name: str):
    """The `WalkSpec` of reference case `name`."""
    terrain, controller, steps, simulator, error = CASES[name]
    return WalkSpec(TerrainSpec(**terrain), ControllerSpec(**controller),
                    SimulatorSpec(simulator, model_error=ModelError(**(error or {}))), steps)


def campaign_runs(runs: list[dict]) -> list[dict]:
    """A campaign's per-seed records without their measured times, in seed order."""
    return sorted(({k: v for k, v in run.items() if k not in CAMPAIGN_TIMING} for run in runs),
                  key=lambda run: run["seed"])


def run_reference_campaign(out: Path) -> list[dict]:
    from rabbit_cbf.runs.campaign import CampaignSpec, run_campaign

    spec = CampaignSpec(WalkSpec(TerrainSpec("footholds"), steps=CAMPAIGN["steps"]),
                        CAMPAIGN["seeds"])
    record = run_campaign(spec, out, jobs=2, figure=False)
    return campaign_runs(record["runs"])


def record() -> None:
    from rabbit_cbf.gaits.gait import Gait
    from rabbit_cbf.model.robot import Rabbit

    robot, gait = Rabbit(), Gait.load()
    walks = {}
    for name in CASES:
        print(f"reference walk {name}", file=sys.stderr)
        walks[name] = walk_record(*run_case(name, robot, gait))
    with tempfile.TemporaryDirectory() as tmp:
        runs = run_reference_campaign(Path(tmp) / "campaign")
    RECORD.write_text(json.dumps({"walks": walks, "campaign": runs}, indent=1) + "\n")
    print(f"wrote {RECORD}", file=sys.stderr)


if __name__ == "__main__":
    record()
