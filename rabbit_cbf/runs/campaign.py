"""Campaigns: one foothold walk per seed, in worker processes or on a Dask cluster
(`rabbit-cbf campaign`; where the walks run: `executors`).

Each run is exactly `rabbit-cbf walk --scenario footholds --seed S` with the campaign's terrain
and controller options: the same `run_walk` call with the same specs, figures off. A run is a
pure function of its spec, so a campaign's record does not depend on how many workers ran it or
in which order they finished.

What a campaign writes into its output directory, and what a new campaign clears there first:
`campaign_output`. Its record campaign.json (rewritten after every finished run, so an
interrupted campaign keeps its finished runs) and how it is read back: `campaign_record`.

Worker processes die with the campaign (`campaign_workers`): each asks the kernel for SIGKILL
when its parent dies (Linux `prctl(PR_SET_PDEATHSIG)`), and checks before every walk that its
parent is alive.
"""

from __future__ import annotations

import contextlib
import dataclasses
import math
import numbers
import re
import sys
import time
from dataclasses import dataclass
from datetime import datetime, timezone
from pathlib import Path

from rabbit_cbf.console import say
from rabbit_cbf.gaits.gait import file_sha256
from rabbit_cbf.gaits.crouch import CROUCH_FILE
from rabbit_cbf.files.outputs import (CAMPAIGN_FORMAT, OutputError, publish_file,
                                      write_json_atomically)
from rabbit_cbf.gaits.planner import LIBRARY_GAITS
from rabbit_cbf.runs import ControllerSpec, WalkSpec
from rabbit_cbf.runs.spec import MAX_STEPS
from rabbit_cbf.runs.campaign_output import (CAMPAIGN_NAME, EXISTING, FIGURE_NAME, RUNS_NAME,
                                             campaign_directory, clear_previous_runs,
                                             previous_seeds, refuse_existing)
from rabbit_cbf.runs.campaign_record import RunProgress, resumed_record, run_record, totals
from rabbit_cbf.runs.campaign_workers import exit_if_orphaned
from rabbit_cbf.runs.executors import ProcessExecutor
from rabbit_cbf.runs.walk import Walk, check_walk, shared_models

CAMPAIGN_SCENARIOS = ("footholds",)
"""A campaign counts the steps that land on their footholds, so it needs footholds."""
CAMPAIGN_STEPS = 30
"""Steps of a campaign's walks when none are given (the paper's 30 footholds)."""
MAX_SEEDS = 10_000
"""Seeds of one campaign at most: its record holds every run and is rewritten after each one
(10^4 runs of 30 steps take about 8 h on two cores). Split a bigger study into campaigns."""
CROUCH_LIBRARY_FILE = CROUCH_FILE
"""The crouch library the library planners read under a ceiling or an obstacle."""
_SEED_ITEM = re.compile(r"^(\d+)(?:-(\d+))?$")


def _too_many_seeds(count: int | None = None) -> ValueError:
    given = f"{count} seeds" if count else f"more than {MAX_SEEDS} seeds"
    return ValueError(f"{given}; a campaign runs at most {MAX_SEEDS}: split a bigger "
                      f"study into campaigns of at most {MAX_SEEDS} seeds, each into its own "
                      f"--out (e.g. --seeds 0-{MAX_SEEDS - 1}, then {MAX_SEEDS}-"
                      f"{2 * MAX_SEEDS - 1})")


def parse_seeds(text: str) -> tuple[int, ...]:
    """Seeds from text: ranges "A-B" (A to B inclusive) and single seeds "S", separated by
    commas or spaces: "0-49", "0 1 2", "0,3,7", "0-9,20". Seeds are integers >= 0, each listed
    once, at most `MAX_SEEDS` of them (counted before a range is expanded); the order is kept.
    A ValueError says what is wrong."""
    items = [item for item in re.split(r"[,\s]+", text.strip()) if item]
    if not items:
        raise ValueError(f"no seeds in {text!r}; give e.g. 0-49, '0 1 2' or 0,3,7")
    ranges: list[tuple[int, int]] = []
    count = 0
    for item in items:
        match = _SEED_ITEM.match(item)
        if match is None:
            raise ValueError(f"{item!r} is not a seed (an integer >= 0) or a range A-B of "
                             f"them; give e.g. 0-49, '0 1 2' or 0,3,7")
        first = int(match.group(1))
        last = first if match.group(2) is None else int(match.group(2))
        if last < first:
            raise ValueError(f"the seed range {item!r} runs backwards; write {last}-{first}")
        count += last - first + 1
        ranges.append((first, last))
    if count > MAX_SEEDS:  # counted, never expanded
        raise _too_many_seeds(count)
    return check_unique(seed for first, last in ranges for seed in range(first, last + 1))


def check_unique(seeds) -> tuple[int, ...]:
    """The seeds (any iterable) as a tuple, or a ValueError naming a seed listed twice (it
    would run the same walk twice and count it twice in the totals), or saying there are more
    than `MAX_SEEDS` (refused at the first seed too many: a huge range is never expanded)."""
    seen: set = set()
    ordered: list = []
    for seed in seeds:
        if seed in seen:
            raise ValueError(f"seed {seed} is listed twice; list each seed once")
        if len(ordered) == MAX_SEEDS:
            raise _too_many_seeds(len(seeds) if isinstance(seeds, (list, tuple)) else None)
        seen.add(seed)
        ordered.append(seed)
    return tuple(ordered)


def check_campaign_steps(steps) -> int:
    """`steps` if it is a whole number in [1, `walk.MAX_STEPS`], else a ValueError: a
    campaign's walks are held in memory (each run is summarized from its whole trajectory)."""
    if isinstance(steps, bool) or not isinstance(steps, numbers.Integral):
        raise ValueError(f"steps must be a whole number >= 1, got {steps!r}")
    if not 1 <= steps <= MAX_STEPS:
        raise ValueError(f"steps must be in [1, {MAX_STEPS}] for a campaign, got {steps}: a "
                         f"campaign's walks are held in memory (about 2 MB a step), at most "
                         f"walk.MAX_STEPS = {MAX_STEPS} steps each; a longer walk: rabbit-cbf "
                         f"walk --out DIR, which streams its records to disk")
    return int(steps)


def _overhead_run(head_room) -> tuple:
    """The head room (m per step, inf: nothing overhead) from its first to its last step
    under something; () for open sky."""
    under = [k for k, room in enumerate(head_room) if room < math.inf]
    return tuple(head_room[under[0]:under[-1] + 1]) if under else ()


@dataclass(frozen=True)
class CampaignSpec:
    """What a campaign runs: `walk` (a `WalkSpec` over random footholds) once per seed in
    `seeds`, the terrain drawn from the seed (`walk_of`; its ceiling_steps "random:N" too) and
    the model error's noise drawn from it; over explicit spacings (`TerrainSpec.spacings`)
    every seed walks the same terrain and draws only the noise. Checked on construction,
    with the same checks as `walk`: every seed's terrain, and the planner once per distinct
    head room (`_overhead_run`). At most `MAX_SEEDS` seeds, each once, and at most `MAX_STEPS` steps
    (`check_campaign_steps`: a campaign's walks are held in memory)."""

    walk: WalkSpec
    seeds: tuple

    def __post_init__(self):
        if not isinstance(self.walk, WalkSpec):
            raise ValueError(f"walk must be a WalkSpec, got {self.walk!r}")
        terrain = self.walk.terrain
        if terrain.scenario not in CAMPAIGN_SCENARIOS:
            raise ValueError(f"a campaign counts landed footholds: scenario must be one of "
                             f"{list(CAMPAIGN_SCENARIOS)}, got {terrain.scenario!r}")
        if self.walk.start is not None:
            raise ValueError("a campaign's walks start from the planner's start state; drop "
                             "the walk spec's start")
        # The template's own seed and noise seed are not the runs': record them as 0.
        object.__setattr__(self, "walk", self._seeded(0))
        seeds = check_unique(self.seeds)
        if not seeds:
            raise ValueError("a campaign needs at least one seed")
        object.__setattr__(self, "seeds", seeds)
        steps = check_campaign_steps(self.walk.steps)
        # Every seed's terrain is built now, not in a worker halfway through the campaign.
        # The planner's check (the crouched gaits pass under everything overhead; about
        # 0.5 s) depends on the head room's run of steps under something, not on where in
        # the walk that run lies (the planner pads both ends with open sky), so it runs once
        # per distinct run: once for a random ceiling drawn per seed, a few times for an
        # obstacle over each seed's footholds.
        checked: set = set()
        for seed in seeds:
            walk = self.walk_of(seed)
            room = _overhead_run(walk.terrain.build(steps).head_room(steps))
            if room not in checked:
                check_walk(walk)
                checked.add(room)

    def walk_of(self, seed: int) -> WalkSpec:
        """The walk of seed `seed`: the one `walk --seed <seed>` with these options walks
        (its terrain and its measurement noise drawn from the seed). Over explicit spacings
        every seed walks the same footholds (and ceiling): the seed draws only the noise."""
        return self._seeded(seed)

    def _seeded(self, seed: int) -> WalkSpec:
        walk = self.walk
        error = dataclasses.replace(walk.simulator.model_error, noise_seed=seed)
        terrain = (walk.terrain if walk.terrain.spacings is not None
                   else dataclasses.replace(walk.terrain, seed=seed))
        return dataclasses.replace(
            walk, terrain=terrain,
            simulator=dataclasses.replace(walk.simulator, model_error=error))

    @property
    def steps(self) -> int:
        return self.walk.steps

    @property
    def controller(self) -> ControllerSpec:
        return self.walk.controller

    def library_record(self) -> dict | None:
        """The spec's gait library (`GaitLibrary.describe`: file, name, grid, sha256), or None
        for the nominal gait."""
        if self.controller.gaits not in LIBRARY_GAITS:
            return None
        from rabbit_cbf.gaits.library import GaitLibrary

        return GaitLibrary.load(self.controller.library).describe()

    @property
    def reads_crouch_library(self) -> bool:
        """Whether the runs read the crouch library: library gaits under a ceiling or near an
        obstacle."""
        terrain = self.walk.terrain
        return self.controller.gaits in LIBRARY_GAITS and (
            terrain.ceiling_height is not None or terrain.ceiling_steps is not None
            or terrain.with_obstacle or terrain.obstacle_center is not None)

    def input_files(self) -> dict:
        """{input name: the file's path or None} of every gait file the runs read
        (`campaign_record.INPUT_NAMES`): the nominal gait, the gait library (library gaits) and
        the crouch library (`reads_crouch_library`)."""
        library = None
        if self.controller.gaits in LIBRARY_GAITS:
            from rabbit_cbf.gaits.library import library_file

            library = library_file(self.controller.library)[0]
        return {"nominal_gait": self.nominal_gait_file(), "library": library,
                "crouch_library": CROUCH_LIBRARY_FILE if self.reads_crouch_library else None}

    def nominal_gait_file(self) -> Path:
        """The nominal gait's file every run loads, its sha256 in the spec's `inputs`: the
        controller's own (`ControllerSpec.gait`, --gait) or the shipped one
        (`ControllerSpec.gait_file`, read when called)."""
        return self.controller.gait_file()

    def input_hashes(self) -> dict:
        """{input name: the sha256 of that file now, or None for a file the runs do not
        read} (`input_files`)."""
        return {name: None if path is None else file_sha256(path)
                for name, path in self.input_files().items()}

    def changed_inputs(self, expected: dict, now: dict | None = None) -> dict:
        """{input name: "<path>: sha256 <expected>... recorded, <now>... now"} for every gait
        file whose sha256 `now` (default: `input_hashes`) differs from `expected` (a spec
        record's `inputs`)."""
        now = self.input_hashes() if now is None else now
        files = self.input_files()
        return {name: f"{files.get(name) or name}: sha256 {_short(expected.get(name))} "
                      f"recorded, {_short(sha)} now"
                for name, sha in now.items() if expected.get(name) != sha}

    def record(self) -> dict:
        """campaign.json's `spec`: every terrain and controller option, defaults filled in,
        and `inputs`: the sha256 of each gait file the runs read (`input_hashes`; None for a
        file they do not read), so that `--resume` cannot mix gait versions."""
        library = self.library_record()
        inputs = self.input_hashes()
        t, error = self.walk.terrain, self.walk.simulator.model_error
        return {"scenario": t.scenario, "seeds": list(self.seeds), "steps": self.steps,
                "min_step": t.min_step, "max_step": t.max_step, "width": t.width,
                "spacings": None if t.spacings is None else list(t.spacings),
                "with_obstacle": t.with_obstacle, "ceiling_height": t.ceiling_height,
                "ceiling_steps": (list(t.ceiling_steps) if isinstance(t.ceiling_steps, tuple)
                                  else t.ceiling_steps),
                "obstacle_center": (None if t.obstacle_center is None
                                    else list(t.obstacle_center)),
                "obstacle_radius": t.obstacle_radius, "controller": self.controller.name,
                "gaits": self.controller.gaits, "torque_limit": self.controller.torque_limit,
                "library": library, "gait": self.controller.gait,
                "reanchor": self.controller.reanchor,
                "barrier_gains": (dataclasses.asdict(self.controller.gains())
                                  if self.controller.name == "clf-cbf-qp" else None),
                "foothold_barriers": self.controller.foothold_barriers,
                "qp_backend": self.controller.qp_backend or "clarabel",
                "estimator": self.controller.estimator or "none",
                "predict_delay": self.controller.predict_delay,
                "simulator": self.walk.simulator.name,
                "model_error": (None if error.is_nominal else
                                {k: v for k, v in error.record().items()
                                 if k != "noise_seed"}),
                "inputs": inputs}


def _short(sha) -> str:
    return f"{sha[:12]}..." if isinstance(sha, str) else "none"


# --- one run ---------------------------------------------------------------------------------
class InputChanged(ValueError):
    """A gait file a campaign reads changed while the campaign ran."""


def run_seed(spec: CampaignSpec, seed: int, keep_dir: Path | None = None,
             inputs: dict | None = None) -> dict:
    """Walk seed `seed` of the campaign (in this process, with its reused model) and return
    its `run_record`. keep_dir: also write the walk's summary.json and trajectory.npz into
    keep_dir/seed_<seed>/. inputs: the spec record's `inputs` (the gait files' sha256 when
    the campaign started): a file that has changed since (`make gait` rewrote it) raises
    `InputChanged` before the walk, so one campaign never mixes two gait versions."""
    changed = spec.changed_inputs(inputs) if inputs is not None else []
    if changed:
        raise InputChanged(f"a gait file changed while the campaign ran "
                           f"({'; '.join(changed.values())}); "
                           f"the finished runs are kept: restore the file and --resume, or "
                           f"start afresh in another --out")
    # This process's robot and gait, loaded once and again when the gait file, the generated
    # code or the model changed (a gait redesigned between two campaigns in one session).
    robot, gait = shared_models(spec.nominal_gait_file())
    if inputs is not None and gait.sha256 != inputs["nominal_gait"]:
        # (this worker loaded the nominal gait before the campaign started, from another file)
        raise InputChanged(f"{spec.nominal_gait_file()}: this process's nominal gait (sha256 "
                           f"{_short(gait.sha256)}) is not the campaign's "
                           f"({_short(inputs['nominal_gait'])}); start the campaign afresh")
    start = time.perf_counter()
    run_out = None if keep_dir is None else Path(keep_dir) / f"seed_{seed}"
    summary = Walk(spec.walk_of(seed), robot, gait).run(run_out, figures=False,
                                                        stop_on_interrupt=False).summary
    wall = time.perf_counter() - start
    # Before step 0 the trailing foot is on the ground behind the stance foot (the start is a
    # post-impact state): that distance is the length of the step before step 0.
    previous = -float(robot.points(gait.q_plus)["swing_foot"][0])
    return run_record(summary, spec.steps, previous, wall, seed=seed)


def _run_task(task) -> dict:
    """Worker entry point (picklable): task = (spec, seed, keep_dir, inputs)."""
    exit_if_orphaned()
    return run_seed(*task)


# --- the campaign ----------------------------------------------------------------------------
def run_campaign(spec: CampaignSpec, out: Path | str, *, jobs=None, keep_runs: bool = False,
                 command: str = "", progress=print, figure: bool = True,
                 existing: str = "refuse") -> dict:
    """Run every seed of `spec` and write out/campaign.json (after every finished run, in
    the order they finish) and out/campaign.png. Returns the final campaign.json record.

    jobs: where the walks run: a number of worker processes on this machine
    (`executors.ProcessExecutor(jobs)`; default `os.cpu_count()`; 1 runs the seeds in this
    process), or an executor (`executors`: a `ProcessExecutor`, a `DaskExecutor`), opened
    here if it is not yet (a Dask scheduler is reached before `out` is touched). Each seed's
    run is recorded once, however often the executor ran it (Dask runs again the walks of a
    worker it lost). command: the command line, recorded.
    progress: callable(`RunProgress`) per finished run (str() of it is the console's line;
    None: silent). On KeyboardInterrupt (or
    SIGTERM, which the CLI turns into one) the record is written with status "interrupted"
    (its finished runs kept) and the interrupt re-raised.

    `out` is taken for the campaign (`campaign_directory`): a second campaign into it is
    refused, and so is a campaign.json rabbit-cbf did not write. existing: what to do with a
    campaign already in `out` (`EXISTING`): "refuse" (`CampaignExists`, before anything
    runs), "replace" (`--force`: clear the previous one's outputs first: campaign.json, the
    campaign.png it lists, `clear_previous_runs`; what it keeps is said on stderr) or
    "resume" (keep its finished runs, `resumed_record`: whole, the same spec but for more
    seeds, the same gait files; run only the other seeds).

    Timing: each session (one call) is recorded in `sessions` ({"command", "started_utc":
    ISO 8601, "wall_time_s", "runs": the runs it finished}); `wall_time_s` is their sum, the wall
    time of the whole campaign over every session (a killed session's up to its last record), and
    `real_time_factor` the simulated seconds of every run over it.
    """
    executor = jobs if hasattr(jobs, "results") else ProcessExecutor(jobs)
    if existing not in EXISTING:
        raise ValueError(f"existing must be one of {list(EXISTING)}, got {existing!r}")
    with executor, campaign_directory(out) as run_dir:
        if existing == "refuse":
            refuse_existing(run_dir.path)
        return _run_campaign(spec, run_dir, executor, keep_runs, command, progress, figure,
                             existing == "resume")


def _run_campaign(spec, run_dir, executor, keep_runs, command, progress, figure,
                  resume) -> dict:
    out = run_dir.path
    spec_record = spec.record()  # the gait files' sha256 as this session starts
    files = [CAMPAIGN_NAME]
    if resume:
        earlier = resumed_record(spec, out, spec_record)
        seeds = set(spec.seeds)
        runs: list[dict] = [r for r in earlier["runs"] if r["seed"] in seeds]
        sessions = list(earlier["sessions"])
        if FIGURE_NAME in earlier["files"] and (out / FIGURE_NAME).is_file():
            files.append(FIGURE_NAME)  # the earlier session's, still there
    else:
        runs, sessions = [], []
        seeds_before = previous_seeds(out)
        run_dir.clear()  # the previous campaign's campaign.json and the campaign.png it lists
        for note in clear_previous_runs(out / RUNS_NAME, seeds_before):
            say(f"campaign: {note}", file=sys.stderr)
    done = {r["seed"] for r in runs}
    recorded = set(done)
    keep_dir = out / RUNS_NAME if keep_runs else None
    tasks = [(spec, seed, keep_dir, spec_record["inputs"]) for seed in spec.seeds
             if seed not in done]
    start = time.perf_counter()
    started = datetime.now(timezone.utc).isoformat(timespec="seconds")  # for results' dates

    def record(status: str) -> dict:
        ordered = sorted(runs, key=lambda r: r["seed"])
        every = [*sessions, {"command": command, "started_utc": started,
                             "wall_time_s": time.perf_counter() - start,
                             "runs": len(runs) - len(done)}]
        wall = sum(session["wall_time_s"] for session in every)
        simulated = sum(r["sim_time_s"] for r in ordered)
        return {"format": CAMPAIGN_FORMAT, "files": list(files), "command": command,
                "spec": spec_record,
                "status": status, "runs_planned": len(spec.seeds), "runs_resumed": len(done),
                "runs": ordered, "totals": totals(ordered, spec.steps),
                "wall_time_s": wall, "sessions": every,
                # simulated seconds of every run over the campaign's wall time (every
                # session's; workers' start-up and model loading included)
                "real_time_factor": simulated / wall if wall > 0 else None}

    def write(status: str, final: dict | None = None) -> None:
        with _naming(out / CAMPAIGN_NAME):
            write_json_atomically(out / CAMPAIGN_NAME, final or record(status))

    def write_if_possible(status: str) -> None:
        try:
            write(status)
        except OSError:
            pass  # (the error being raised says why the campaign stopped)

    def finished(run: dict) -> None:
        if run["seed"] in recorded:
            return  # (a walk an executor ran twice: Dask, after losing a worker)
        recorded.add(run["seed"])
        runs.append(run)
        write("running")
        if progress is not None:
            progress(RunProgress(run, len(runs) - len(done), len(tasks),
                                 time.perf_counter() - start, spec.steps,
                                 so_far=totals(runs, spec.steps)))

    write("running")
    try:
        if tasks:  # (none: every seed was resumed)
            with executor.results(_run_task, tasks) as results:
                for run in results:
                    finished(run)
    except KeyboardInterrupt:
        write_if_possible("interrupted")
        raise
    except Exception:
        # A run raised (a bug, not a walk that ended early), or campaign.json could not be
        # written: keep the finished runs, say so.
        write_if_possible("error")
        raise
    final = record("done")
    if figure:
        from rabbit_cbf.figures.studies import plot_campaign
        from rabbit_cbf.runs.campaign_options import changed_options

        options = changed_options(final["spec"])
        try:
            with _naming(out / FIGURE_NAME):
                publish_file(out / FIGURE_NAME, lambda tmp: plot_campaign(final, tmp, options))
        except BaseException:
            write("done", final)  # every run is in
            raise
        if FIGURE_NAME not in files:
            files.append(FIGURE_NAME)
        final["files"] = list(files)
    write("done", final)
    return final


@contextlib.contextmanager
def _naming(path: Path):
    """An OSError that does not name its file (a failed write: "File too large") names
    `path`."""
    try:
        yield
    except OSError as exc:
        if exc.filename is None and exc.errno is not None and not isinstance(exc, OutputError):
            raise OSError(exc.errno, exc.strerror, str(path)) from exc
        raise
