"""Your own terrain: footholds given as centre spacings (m, one per step), walked by the
CLF-CBF-QP with the gait library; a spacing beyond the standard library's grid with the wide
library.

    python examples/own_spacings.py [OUT_DIR]      (default: out/examples/)
"""

import sys
from pathlib import Path

from rabbit_cbf.runs import ControllerSpec, TerrainSpec, WalkSpec, run

out = Path(sys.argv[1] if len(sys.argv) > 1 else "out/examples")   # the output directory
record = run(WalkSpec(TerrainSpec("footholds", spacings=(0.30, 0.58, 0.45)),
                      ControllerSpec("clf-cbf-qp", gaits="library")),
             out=out / "python-walk", figures=False)
print(record.summary["completed"], [s["in_range"] for s in record.summary["steps"]])

# 0.72 m is beyond the standard library's 0.20-0.65 m grid: the wide one covers 0.15-0.75 m.
wide = run(WalkSpec(TerrainSpec("footholds", spacings=(0.30, 0.72, 0.45)),
                    ControllerSpec("clf-cbf-qp", library="wide")),
           out=out / "wide-walk", figures=False)
for step in wide.summary["steps"]:
    print(f"step {step['index'] + 1}: {step['step_length']:.3f} m into "
          f"[{step['l_min']:.3f}, {step['l_max']:.3f}] m, landed: {step['in_range']}")
assert wide.summary["completed"], wide.summary["failure"]
