"""Your own gait: design a periodic walking gait with IPOPT (gaitopt, the `[codegen]` extra),
then walk it with the CLF-QP in the hybrid simulator.

The design here runs on a coarse grid (`n_grid=GRID` points in theta) so that it takes seconds;
`make gait` and `python -m gaitopt.design` use 60 (`gaitopt.design.N_GRID`) and
`design_gait(step_length)` gives the whole gait-file record.

    python examples/own_gait.py [OUT_DIR]      (default: out/examples/)
"""

import sys
from pathlib import Path

import numpy as np

from gaitopt.design import StepBounds, StepNlp
from rabbit_cbf import Rabbit
from rabbit_cbf.control.clf_qp import ClfQp
from rabbit_cbf.gaits.gait import Gait
from rabbit_cbf.sim.hybrid import HybridSimulator

out = Path(sys.argv[1] if len(sys.argv) > 1 else "out/examples")   # the output directory
GRID = 10

# The step NLP (gaitopt.design.StepNlp): degree-5 Bezier virtual constraints, hybrid
# invariance through the impact, torque, contact and clearance bounds (StepBounds).
step = StepNlp(StepBounds(), "periodic", n_grid=GRID).solve(0.40)   # a 0.40 m step
assert step["ipopt_status"] == "Solve_Succeeded", step["ipopt_status"]
print(f"designed: {step['step_length']:.3f} m in {step['period']:.3f} s "
      f"({step['speed']:.3f} m/s), peak torques {np.round(step['peak_torque'], 1)} N m")

gait = Gait(**{k: np.asarray(step[k]) for k in ("alpha", "theta_bounds", "q_minus", "dq_minus",
                                                "q_plus", "dq_plus")},
            step_length=step["step_length"], period=step["period"], speed=step["speed"],
            record=step)

robot = Rabbit()
ctrl = ClfQp(robot, gait)                  # the CLF-QP with |u| <= 150 N m
u = ctrl(gait.q_plus, gait.dq_plus)        # (4,) N m: one tick
result = HybridSimulator(robot).run(ctrl, gait.q_plus, gait.dq_plus, n_steps=5)
lengths = [s.step_length for s in result.steps]
print("walked:", result.completed, "step lengths (m):", np.round(lengths, 3))
assert result.completed and abs(lengths[-1] - 0.40) < 0.01, (result.failure, lengths)
(out / "own_gait").mkdir(parents=True, exist_ok=True)
np.savez(out / "own_gait" / "walk.npz", t=result.t, q=result.q, u=result.u)
