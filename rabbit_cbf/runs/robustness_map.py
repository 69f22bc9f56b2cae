"""Robustness maps: one campaign per point of a grid of two walk options (`rabbit-cbf
robustness-map`), optionally twice, the second time with one option changed (`--compare
estimator=none`), drawn as heatmaps of the steps landed side by side.

Layout of a map's --out:

    map.json                       the map: its axes, variants, seeds, steps and every finished
                                   point's result (rewritten, atomically, after each point)
    map.png                        the heatmaps (drawn when the map is done)
    <variant>/<x>=<v>,<y>=<w>/     each point's campaign (campaign.json; no figure)

A map resumes: run it again with the same command, and the points whose campaign is done are
read, not run again; an interrupted point's campaign resumes (`run_campaign(existing=
"resume")`). A map.json of another map (other axes, variants or campaign options) in --out is
refused.
"""

from __future__ import annotations

import contextlib
import json
import os
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

MAP_FORMAT = "rabbit_cbf.robustness_map/1"
MAP_NAME = "map.json"
FIGURE_NAME = "map.png"
MAX_AXIS_POINTS = 25
"""The most values one axis may take (a 25 x 25 map is 625 campaigns)."""


@dataclass(frozen=True)
class Axis:
    """One axis of a map: the walk option (its flag without the dashes, e.g. "mass-scale")
    and its values, in order."""

    option: str
    values: tuple

    @property
    def labels(self) -> list[str]:
        return [f"{v:g}" for v in self.values]


def parse_axis(text: str) -> tuple[str, tuple]:
    """OPTION=START:STOP:N (e.g. mass-scale=0.7:1.3:7) as (option, N evenly spaced values
    from START to STOP); ValueError saying what is wrong."""
    option, sep, grid = text.partition("=")
    parts = grid.split(":")
    if not sep or not option.strip() or len(parts) != 3:
        raise ValueError(f"an axis is OPTION=START:STOP:N, e.g. mass-scale=0.7:1.3:7; got "
                         f"{text!r}")
    try:
        start, stop, n = float(parts[0]), float(parts[1]), int(parts[2])
    except ValueError:
        raise ValueError(f"an axis is OPTION=START:STOP:N with numbers START, STOP and a whole "
                         f"N, e.g. mass-scale=0.7:1.3:7; got {text!r}") from None
    if not (np.isfinite(start) and np.isfinite(stop)) or not 2 <= n <= MAX_AXIS_POINTS:
        raise ValueError(f"axis {text!r}: START and STOP must be finite and N from 2 to "
                         f"{MAX_AXIS_POINTS}")
    values = tuple(float(f"{v:.12g}") for v in np.linspace(start, stop, n))
    return option.strip().lstrip("-"), values


@dataclass(frozen=True)
class Variant:
    """One map of the grid: its label (e.g. "estimator momentum") and the folder its points'
    campaigns go to."""

    label: str
    folder: str


def point_folder(x: Axis, xv: float, y: Axis, yv: float) -> str:
    return f"{x.option}={xv:g},{y.option}={yv:g}"


def _write_atomically(path: Path, record: dict) -> None:
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(record, indent=1) + "\n")
    os.replace(tmp, path)


class RobustnessMap:
    """A map's plan and record. x, y: its `Axis`es. variants: its `Variant`s. campaign_of:
    callable(variant index, x value, y value) -> the point's `CampaignSpec`. command: the
    command line, recorded. identity: what makes two maps the same map (compared on resume:
    the axes, the variants and each variant's first point's campaign record)."""

    def __init__(self, x: Axis, y: Axis, variants: list, campaign_of, command: str = ""):
        self.x, self.y, self.variants = x, y, list(variants)
        self.campaign_of = campaign_of
        self.command = command

    def identity(self) -> dict:
        corner = [json.loads(json.dumps(self.campaign_of(i, self.x.values[0],
                                                         self.y.values[0]).record()))
                  for i in range(len(self.variants))]
        return {"x": {"option": self.x.option, "values": list(self.x.values)},
                "y": {"option": self.y.option, "values": list(self.y.values)},
                "variants": [{"label": v.label, "folder": v.folder} for v in self.variants],
                "corner_campaigns": corner}

    def points(self):
        """(variant index, x value, y value) of every point, variant by variant, row by row."""
        for i in range(len(self.variants)):
            for yv in self.y.values:
                for xv in self.x.values:
                    yield i, xv, yv


def _check_same_map(path: Path, identity: dict) -> dict | None:
    """The map.json at `path` if it is this map's (None if there is none); ValueError naming
    what differs if it is another's."""
    if not path.exists():
        return None
    try:
        record = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise ValueError(f"{path} is not a robustness map's record ({exc}); give another "
                         f"--out") from None
    if not isinstance(record, dict) or record.get("format") != MAP_FORMAT:
        raise ValueError(f"{path} is not a robustness map's record; give another --out")
    for key in ("x", "y", "variants", "corner_campaigns"):
        if record.get(key) != identity[key]:
            raise ValueError(f"{path} is another map ({key} differs); give the same options "
                             f"to resume it, or another --out")
    return record


def point_result(record: dict) -> dict:
    """What a map keeps of a point's campaign.json."""
    totals = record["totals"]
    planned = record["runs_planned"] * record["spec"]["steps"]
    return {"steps_landed": totals["steps_landed"], "steps_planned": planned,
            "runs_completed": totals["runs_completed"], "runs": totals["runs"],
            "failures_by_reason": totals["failures_by_reason"],
            "wall_time_s": record["wall_time_s"]}


def run_map(plan: RobustnessMap, out: Path | str, *, jobs=1, progress=print) -> dict:
    """Run every point's campaign of `plan` into `out` (module docstring) and return the
    final map record; progress: callable(line) per point. jobs: where the walks run, as
    `run_campaign`'s: a number (each point's campaign in `ProcessExecutor(min(jobs, its
    seeds))`), or an executor (`executors`), opened once for the whole map (before `out` is
    touched), the points' campaigns one after the other on it."""
    executor = jobs if hasattr(jobs, "results") else None
    with executor or contextlib.nullcontext():
        return _run_map(plan, Path(out), 1 if executor else jobs, progress, executor)


def _run_map(plan: RobustnessMap, out: Path, jobs: int, progress, executor) -> dict:
    from rabbit_cbf.runs.campaign import run_campaign
    from rabbit_cbf.runs.campaign_record import read_campaign
    from rabbit_cbf.runs.executors import ProcessExecutor

    out.mkdir(parents=True, exist_ok=True)
    identity = plan.identity()
    _check_same_map(out / MAP_NAME, identity)
    record = {"format": MAP_FORMAT, "command": plan.command, **identity,
              "status": "running", "points": []}
    total = len(plan.variants) * len(plan.x.values) * len(plan.y.values)
    started, ran = time.perf_counter(), 0
    for n, (i, xv, yv) in enumerate(plan.points(), start=1):
        variant = plan.variants[i]
        folder = out / variant.folder / point_folder(plan.x, xv, plan.y, yv)
        spec = plan.campaign_of(i, xv, yv)
        campaign_file = folder / "campaign.json"
        done = None
        if campaign_file.exists():
            earlier = read_campaign(campaign_file)
            if earlier.get("status") == "done" and earlier["spec"] == json.loads(
                    json.dumps(spec.record())):
                done = earlier
        if done is None:
            t0 = time.perf_counter()
            done = run_campaign(spec, folder, command=plan.command, progress=None,
                                figure=False,
                                jobs=executor or ProcessExecutor(min(jobs, len(spec.seeds))),
                                existing="resume" if campaign_file.exists() else "refuse")
            ran += 1
            how = f"{time.perf_counter() - t0:.0f} s"
        else:
            how = "done before, kept"
        result = point_result(done)
        record["points"].append({"variant": i, "x": xv, "y": yv,
                                 "campaign": str(campaign_file.relative_to(out)), **result})
        _write_atomically(out / MAP_NAME, record)
        if progress:
            failures = ", ".join(f"{k} {v}" for k, v in result["failures_by_reason"].items())
            elapsed = time.perf_counter() - started
            eta = (f"; ETA {elapsed / ran * (total - n):.0f} s" if ran and n < total
                   else "")
            progress(f"map: [{n}/{total}] {variant.label}: {plan.x.option} {xv:g}, "
                     f"{plan.y.option} {yv:g}: {result['steps_landed']}/"
                     f"{result['steps_planned']} steps landed"
                     + (f" (failures: {failures})" if failures else "") + f"; {how}{eta}")
    record["status"] = "done"
    _write_atomically(out / MAP_NAME, record)
    from rabbit_cbf.figures.studies import plot_robustness_map

    plot_robustness_map(record, out / FIGURE_NAME)
    return record
