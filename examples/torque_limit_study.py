"""A torque-limit study: the same random footholds (seed 0) walked by the CLF-CBF-QP with the
gait library under three torque limits (the controller's |u| bound; 150 N m is RABBIT's).
The command line: `rabbit-cbf walk --scenario footholds --torque-limit 100 ...`, and
`campaign --torque-limit` for many seeds.

    python examples/torque_limit_study.py [OUT_DIR]      (default: out/examples/)
"""

import sys
from pathlib import Path

from rabbit_cbf.runs import ControllerSpec, TerrainSpec, WalkSpec, run

out = Path(sys.argv[1] if len(sys.argv) > 1 else "out/examples")   # the output directory
steps = 6
print("| torque limit (N m) | steps landed | max |u| (N m) | ended by |")
print("|---|---|---|---|")
for limit in (150.0, 60.0, 40.0):
    spec = WalkSpec(TerrainSpec("footholds", seed=0),
                    ControllerSpec("clf-cbf-qp", torque_limit=limit), steps=steps)
    summary = run(spec, out=out / f"torque-{limit:.0f}", figures=False).summary
    landed = sum(s["in_range"] for s in summary["steps"])
    peak = max(summary["max_abs_torque_per_joint"])
    failure = (summary["failure"] or "-").split(":")[0]
    print(f"| {limit:.0f} | {landed}/{steps} | {peak:.1f} | {failure} |")
    assert peak <= limit + 1e-6, "the controller's limit bounds every applied torque"
