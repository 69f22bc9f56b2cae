"""The Python API in one page: the robot's dynamics at a state of the shipped gait, a short
walk, and what its record holds.

    python examples/api_tour.py [OUT_DIR]      (default: out/examples/)
"""

import sys
from pathlib import Path

import numpy as np

import rabbit_cbf as rc
from rabbit_cbf.gaits.gait import Gait
from rabbit_cbf.runs import ControllerSpec, TerrainSpec, WalkSpec, run

out = Path(sys.argv[1] if len(sys.argv) > 1 else "out/examples")   # the output directory

# The robot: dynamics and kinematics from the compiled model.
robot = rc.Rabbit()                      # rotor inertia and friction on
gait = Gait.load()                       # the shipped 0.45 m nominal gait
q, dq = gait.q_minus, gait.dq_minus      # (5,) rad, (5,) rad/s: just before touchdown
M = robot.mass_matrix(q)                 # (5, 5) kg m^2, includes 0.83 rotor inertia on q1..q4
h = robot.bias(q, dq)                    # (5,) C(q, dq) dq + G(q), N m
F = robot.friction(dq)                   # (5,) joint friction, N m
ddq = robot.stance_dynamics(q, dq, np.zeros(4))   # (5,) rad/s^2: M^-1 (B u - h - F)
pts = robot.points(q)                    # {'stance_foot', ..., 'swing_foot'}: (2,) (x, z) m
post = robot.impact(q, dq)               # the swing foot is on the ground: it lands
print(f"swing foot at x = {pts['swing_foot'][0]:.3f} m, z = {pts['swing_foot'][1]:.1e} m; "
      f"impact impulse (t, n) = {np.round(post.impulse, 2)} N s")
print("post-impact state matches the gait's:", np.allclose(post.q, gait.q_plus, atol=1e-6))

# A walk: one spec in, one record out. Three nominal steps with the io-pd controller.
record = run(WalkSpec(TerrainSpec("nominal"), ControllerSpec("io-pd"), steps=3),
             out=out / "walk", figures=False)
summary = record.summary                 # what summary.json holds (docs/formats.md)
print("completed:", summary["completed"],
      "step lengths (m):", [round(s["step_length"], 4) for s in summary["steps"]])
trajectory = np.load(out / "walk" / "trajectory.npz")   # every 1 ms tick
print("ticks:", trajectory["t"].shape[0], "arrays:", sorted(trajectory.files)[:6], "...")

# A recorded walk reruns itself from its summary.json, bit for bit.
again = run(WalkSpec.from_summary(out / "walk" / "summary.json"), figures=False)
assert again.summary["steps"] == summary["steps"]
print("rerun from summary.json: the same steps")
