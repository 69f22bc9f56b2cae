"""Runs: one spec, one run, one record.

    spec.py          WalkSpec (terrain, controller, simulator, steps, start), ControllerSpec,
                     SimulatorSpec, StartState; recorded whole in summary.json
    terrain_spec.py  TerrainSpec: every terrain option, checked once; builds the Scenario
    walk.py          Walk (built once from a spec), run(spec, out, progress, figures, notes)
                     -> WalkRecord; Figures (ALL, NO_GIF, NONE: what a walk draws)
    summary.py       summary.json's fields from a WalkResult
"""

from rabbit_cbf.runs.spec import (ControllerSpec, SimulatorSpec, StartState, WalkSpec)
from rabbit_cbf.runs.terrain_spec import TerrainSpec
from rabbit_cbf.runs.walk import Figures, Walk, WalkRecord, run

__all__ = ["ControllerSpec", "Figures", "SimulatorSpec", "StartState", "TerrainSpec", "Walk",
           "WalkRecord", "WalkSpec", "run"]
