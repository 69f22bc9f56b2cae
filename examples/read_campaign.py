"""Reading a campaign into a table: one row per run of campaign.json (a pandas DataFrame if
pandas is installed, plain dicts otherwise). Give a finished campaign's directory, or this
runs a tiny one (2 seeds x 2 steps) first.

    python examples/read_campaign.py [OUT_DIR [CAMPAIGN_DIR]]      (default: out/examples/)
"""

import sys
from pathlib import Path

from rabbit_cbf.runs import ControllerSpec, TerrainSpec, WalkSpec
from rabbit_cbf.runs.campaign import CampaignSpec, run_campaign
from rabbit_cbf.runs.campaign_record import read_campaign

out = Path(sys.argv[1] if len(sys.argv) > 1 else "out/examples")   # the output directory
if len(sys.argv) > 2:
    campaign_dir = Path(sys.argv[2])
else:
    campaign_dir = out / "tiny-campaign"
    spec = CampaignSpec(WalkSpec(TerrainSpec("footholds"), ControllerSpec(), steps=2), (0, 1))
    again = (campaign_dir / "campaign.json").exists()                # run again: kept
    run_campaign(spec, campaign_dir, jobs=1, progress=None, figure=False,
                 existing="resume" if again else "refuse")

record = read_campaign(campaign_dir)     # checked field by field; refused if not finished
columns = ("seed", "steps_landed", "steps_tried", "completed", "failure_reason",
           "max_abs_torque", "min_normal_force_N", "max_friction_ratio", "wall_time_s")
rows = [{name: run[name] for name in columns} for run in record["runs"]]
try:
    import pandas as pd
except ImportError:
    pd = None
if pd is not None:
    table = pd.DataFrame(rows).set_index("seed")
    print(table.to_string())
    print("steps landed in all:", int(table["steps_landed"].sum()))
else:
    for row in rows:
        print(row)
    print("steps landed in all:", sum(row["steps_landed"] for row in rows))
print("totals:", {k: record["totals"][k] for k in ("runs", "steps_landed", "runs_completed")})
