"""A sweep over one model-error option: tiny campaigns (2 seeds x 3 steps) with the simulated
robot's masses and inertias scaled by 0.9, 1.0 and 1.1 while the controller keeps the nominal
model, then one table, as `rabbit-cbf campaign-table` prints it. A study uses 20 seeds x 30
steps (`make robustness-campaigns`).

    python examples/model_error_sweep.py [OUT_DIR]      (default: out/examples/)
"""

import sys
from pathlib import Path

from rabbit_cbf.runs import ControllerSpec, SimulatorSpec, TerrainSpec, WalkSpec
from rabbit_cbf.runs.campaign import CampaignSpec, run_campaign
from rabbit_cbf.runs.campaign_record import TABLE_HEADER, read_campaign, table_row
from rabbit_cbf.sim.model_error import ModelError

out = Path(sys.argv[1] if len(sys.argv) > 1 else "out/examples")   # the output directory
rows = []
for mass_scale in (0.9, 1.0, 1.1):
    walk = WalkSpec(TerrainSpec("footholds"), ControllerSpec("clf-cbf-qp"),
                    SimulatorSpec(model_error=ModelError(mass_scale=mass_scale)), steps=3)
    campaign_dir = out / f"mass-{mass_scale}"
    # Run again into the same directory, the example resumes its finished campaigns: the
    # seeds they hold are not walked again (a new campaign would refuse to replace them).
    again = (campaign_dir / "campaign.json").exists()
    record = run_campaign(CampaignSpec(walk, seeds=(0, 1)), campaign_dir, jobs=1,
                          progress=None, figure=False, existing="resume" if again else "refuse")
    print(f"mass x{mass_scale}: {record['totals']['steps_landed']}/"
          f"{record['totals']['steps_tried']} steps landed")
    rows.append(table_row(read_campaign(campaign_dir), f"mass x{mass_scale}"))
print(TABLE_HEADER)
print("\n".join(rows))
