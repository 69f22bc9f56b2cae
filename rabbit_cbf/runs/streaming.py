"""Long walks in bounded memory: a walk of more than `STREAM_STEPS` steps with an output
directory runs in parts of `STREAM_STEPS` steps (`runs.walk.Walk.run`), and nothing grows with
its length:

- `TrajectoryStream` appends each part's per-tick and per-impact arrays to raw files in a
  scratch directory inside the run directory, and at the end streams them into
  trajectory.npz (zip64, deflated: the same file `np.load` reads for a short walk);
- `SummaryMerger` folds each part's summary into the walk's (`runs.summary.fold`: each field
  as `SUMMARY_FIELDS` says), and the tick-time percentiles from a histogram of `HISTOGRAM_BINS`
  log-spaced bins (0.1% wide: the median and p99 of a streamed walk are exact to 0.1%; the
  max is exact); the per-step records (`steps`, `planner`) go to JSON-lines files and are
  spliced into summary.json as it is written (`write_summary`).

A part continues the walk exactly: the simulator starts it at the post-impact state of the
last one's final impact, with the same time, stance position, step index and previous step
length (`HybridSimulator.run(resume=Resume(...))`), so a streamed walk is
the same walk as an unstreamed one (a test compares them bit for bit).
"""

from __future__ import annotations

import json
import shutil
import zipfile
from pathlib import Path

import numpy as np
from numpy.lib import format as npy_format

from rabbit_cbf.files.outputs import publish_file
from rabbit_cbf.runs.summary import fold

STREAM_STEPS = 100
"""Steps per part of a streamed walk (about 150 MB of records: 1.3-1.8 MB a step)."""
HISTOGRAM_BINS = np.logspace(-7, 0, 7 * 2303 + 1)
"""s: bin edges of the tick-time histograms, 1e-7 s to 1 s, 0.1% wide (ln 10 / 2303)."""
_CHUNK = 1 << 22


class TrajectoryStream:
    """Raw per-array files in `directory`, appended part by part."""

    def __init__(self, directory: Path):
        self.directory = Path(directory)
        self.directory.mkdir(parents=True, exist_ok=True)
        self._meta: dict[str, tuple] = {}  # name -> (dtype, trailing shape, rows)

    def append(self, arrays: dict[str, np.ndarray]) -> None:
        for name, value in arrays.items():
            value = np.ascontiguousarray(value)
            dtype, tail, rows = self._meta.get(name, (value.dtype, value.shape[1:], 0))
            if value.dtype != dtype or value.shape[1:] != tail:
                raise ValueError(f"streamed array {name!r} changed from {dtype}{tail} to "
                                 f"{value.dtype}{value.shape[1:]}")
            with open(self.directory / f"{name}.raw", "ab") as f:
                value.tofile(f)
            self._meta[name] = (dtype, tail, rows + len(value))

    def write_npz(self, path: Path) -> Path:
        """trajectory.npz from the raw files, streamed member by member."""
        with zipfile.ZipFile(path, "w", compression=zipfile.ZIP_DEFLATED,
                             allowZip64=True) as zf:
            for name, (dtype, tail, rows) in self._meta.items():
                with zf.open(f"{name}.npy", "w", force_zip64=True) as member:
                    npy_format.write_array_header_2_0(member, {
                        "descr": npy_format.dtype_to_descr(np.dtype(dtype)),
                        "fortran_order": False, "shape": (rows, *tail)})
                    with open(self.directory / f"{name}.raw", "rb") as raw:
                        shutil.copyfileobj(raw, member, _CHUNK)
        return Path(path)


class JsonLines:
    """A list written one JSON item per line, never held in memory."""

    def __init__(self, path: Path):
        self.path = Path(path)
        self.path.write_text("")
        self.count = 0

    def extend(self, items) -> None:
        with open(self.path, "a") as f:
            for item in items:
                f.write(json.dumps(item) + "\n")
                self.count += 1

    def read(self) -> list:
        """The items (for a list small enough to hold)."""
        with open(self.path) as f:
            return [json.loads(line) for line in f]

    def write_into(self, out, indent: str) -> None:
        """Write the items as the body of a JSON list (without the brackets)."""
        with open(self.path) as f:
            for i, line in enumerate(f):
                out.write(("," if i else "") + "\n" + indent + line.rstrip("\n"))


class SummaryMerger:
    """Folds the summaries of a streamed walk's parts into one (module docstring)."""

    def __init__(self, directory: Path):
        self.summary: dict | None = None
        self.steps = JsonLines(Path(directory) / "steps.jsonl")
        self.planner = JsonLines(Path(directory) / "planner.jsonl")
        self._tick = np.zeros(len(HISTOGRAM_BINS) - 1, dtype=np.int64)
        self._solve = np.zeros_like(self._tick)
        self._t_first = None

    def add(self, part: dict, tick_s=(), solve_s=(), t_first: float | None = None,
            t_last: float | None = None) -> None:
        """Fold in one part's summary (its `steps` and `planner` lists go to disk) and its
        controller's per-tick times, s."""
        self.steps.extend(part.pop("steps"))
        self.planner.extend(part.pop("planner", []) or [])
        for samples, histogram in ((tick_s, self._tick), (solve_s, self._solve)):
            if len(samples):
                histogram += np.histogram(np.clip(samples, HISTOGRAM_BINS[0],
                                                  HISTOGRAM_BINS[-1]), HISTOGRAM_BINS)[0]
        if self._t_first is None:
            self._t_first = t_first
        merged = self.summary
        if merged is None:
            self.summary = part
        else:
            fold(merged, part)  # (runs.summary.SUMMARY_FIELDS: how each field folds)
        if t_last is not None and self._t_first is not None:
            simulated = t_last - self._t_first
            self.summary["simulated_time_s"] = simulated
            wall = self.summary["wall_time_s"]
            self.summary["real_time_factor"] = simulated / wall if wall > 0 else None
        self.summary["qp"]["solve_us"] = self._percentiles(self._solve, self.summary, "solve_us")
        self.summary["qp"]["tick_us"] = self._percentiles(self._tick, self.summary, "tick_us")

    @staticmethod
    def _percentiles(histogram, summary, key) -> dict:
        total = int(histogram.sum())
        if total == 0:
            return {"median": None, "p99": None, "max": None}
        cumulative = np.cumsum(histogram)
        centres = np.sqrt(HISTOGRAM_BINS[:-1] * HISTOGRAM_BINS[1:]) * 1e6
        at = lambda p: float(centres[np.searchsorted(cumulative, p * total)])  # noqa: E731
        return {"median": at(0.5), "p99": at(0.99), "max": summary["qp"][key]["max"]}

    def write_summary(self, path: Path, summary: dict) -> None:
        """summary.json: `summary` with the `steps` and `planner` lists streamed in from disk
        (whole or not at all, like every summary: `outputs.publish_file`)."""
        marks = {"steps": "\u0000STEPS\u0000", "planner": "\u0000PLANNER\u0000"}
        text = json.dumps({**summary, **marks}, indent=2)

        def write(tmp: Path) -> None:
            with open(tmp, "w") as out:
                rest = text
                for key, lines in (("steps", self.steps), ("planner", self.planner)):
                    head, rest = rest.split(json.dumps(marks[key]), 1)
                    out.write(head + "[")
                    lines.write_into(out, "    ")
                    out.write("\n  ]" if lines.count else "]")
                out.write(rest + "\n")

        publish_file(path, write)
