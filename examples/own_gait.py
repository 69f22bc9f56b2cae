"""Your own gait: design a periodic walking gait with IPOPT (gaitopt, the `[codegen]` extra),
write it as a gait file, and walk it: first through the low-level API (the CLF-QP in the
hybrid simulator), then as a recorded walk (`ControllerSpec(gait=PATH)`, `walk --gait PATH`).

The design here runs on a coarse grid (`n_grid=GRID` points in theta) so that it takes seconds;
`make gait` and `python -m gaitopt.design` use 60 (`gaitopt.design.N_GRID`).

    python examples/own_gait.py [OUT_DIR]      (default: out/examples/)
"""

import sys
from pathlib import Path

import numpy as np

from gaitopt.design import design_gait
from rabbit_cbf import Rabbit
from rabbit_cbf.control.clf_qp import ClfQp
from rabbit_cbf.files.outputs import write_json_atomically
from rabbit_cbf.gaits.gait import Gait
from rabbit_cbf.runs import ControllerSpec, WalkSpec, run
from rabbit_cbf.sim.hybrid import HybridSimulator

out = Path(sys.argv[1] if len(sys.argv) > 1 else "out/examples") / "own_gait"
out.mkdir(parents=True, exist_ok=True)
GRID = 10

# The step NLP (gaitopt.design.StepNlp): degree-5 Bezier virtual constraints, hybrid
# invariance through the impact, torque, contact and clearance bounds (StepBounds). The record
# is a whole gait file, with the model hash it was designed for.
record = design_gait(0.40, verbose=False, n_grid=GRID)            # a 0.40 m step
print(f"designed: {record['step_length']:.3f} m in {record['period']:.3f} s "
      f"({record['speed']:.3f} m/s), peak torques {np.round(record['peak_torque'], 1)} N m")
write_json_atomically(out / "gait.json", record)
gait = Gait.load(out / "gait.json")                      # checked: shapes, bounds, model hash

robot = Rabbit()
ctrl = ClfQp(robot, gait)                  # the CLF-QP with |u| <= 150 N m
u = ctrl(gait.q_plus, gait.dq_plus)        # (4,) N m: one tick
result = HybridSimulator(robot).run(ctrl, gait.q_plus, gait.dq_plus, n_steps=5)
lengths = [s.step_length for s in result.steps]
print("walked:", result.completed, "step lengths (m):", np.round(lengths, 3))
assert result.completed and abs(lengths[-1] - 0.40) < 0.01, (result.failure, lengths)

# The same gait as a recorded walk: its spec (and summary.json) names the gait file, so
# `rabbit-cbf rerun out/.../walk/summary.json` walks it again.
mine = ControllerSpec("clf-qp", gaits="nominal", gait=str(out / "gait.json"))
walk = run(WalkSpec(controller=mine, steps=3), out=out / "walk", figures=False)
print("recorded walk:", walk.summary["completed"], walk.summary["spec"]["controller"]["gait"])
assert walk.summary["completed"], walk.summary["failure"]
