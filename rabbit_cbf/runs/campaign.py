"""Campaigns: one foothold walk per seed, in worker processes (`rabbit-cbf campaign`).

Each run is exactly `rabbit-cbf walk --scenario footholds --seed S` with the campaign's terrain
and controller options: the same `run_walk` call with the same specs, figures off. A run is a
pure function of its spec, so a campaign's record does not depend on how many workers ran it or
in which order they finished.

The output directory is a `outputs.RunDirectory` (`campaign_directory`): locked for the
campaign, its record campaign.json (`"format": CAMPAIGN_FORMAT`; a campaign.json without it is
refused, never overwritten), its one other output campaign.png. Writes into it:
  campaign.json  the spec (with `inputs`: the sha256 of every gait file the runs read), one
                 record per seed (sorted by seed), the totals, the sessions that ran it and
                 `files` (the campaign's files there); rewritten atomically after every
                 finished run, so an interrupted campaign keeps its finished runs (`status`:
                 "running", "done", "interrupted", or "error" if a run raised)
  campaign.png   landed steps per seed, and for every failure the length of the step before
                 it against the target spacing of the failing step
  runs/seed_<S>/ each walk's summary.json and trajectory.npz, only with keep_runs

A new campaign (not --resume) first clears the previous campaign's outputs that rabbit-cbf
provably wrote: campaign.json, the campaign.png it lists, and every runs/seed_<S>/ whose
summary.json carries the walk format (`clear_previous_runs`); anything else is kept and said
so. A campaign.json read back (`--resume`, `campaign-table`) is checked whole
(`check_campaign_record`): a record that was edited or damaged is refused, naming the file,
the run and the field.

Worker processes die with the campaign: each asks the kernel for SIGKILL when its parent
dies (Linux `prctl(PR_SET_PDEATHSIG)`), and checks before every walk that its parent is alive.
"""

from __future__ import annotations

import contextlib
import dataclasses
import fcntl
import math
import multiprocessing
import numbers
import os
import re
import signal
import sys
import time
from dataclasses import dataclass
from pathlib import Path

from rabbit_cbf.console import say
from rabbit_cbf.gaits.gait import GAITS_DIR, file_sha256
from rabbit_cbf.gaits.library import CROUCH_FILE
from rabbit_cbf.files.outputs import (CAMPAIGN_FORMAT, LOCK_NAME, OutputError, RunDirectory,
                                publish_file, read_record, write_json_atomically)
from rabbit_cbf.gaits.planner import LIBRARY_GAITS
from rabbit_cbf.files.records import RecordCheck, field_name, json_type
from rabbit_cbf.runs import ControllerSpec, WalkSpec
from rabbit_cbf.runs.spec import MAX_STEPS
from rabbit_cbf.runs.walk import Walk, check_walk, walk_directory

CAMPAIGN_SCENARIOS = ("footholds",)
"""A campaign counts the steps that land on their footholds, so it needs footholds."""
CAMPAIGN_NAME = "campaign.json"
FIGURE_NAME = "campaign.png"
RUNS_NAME = "runs"
"""OUT/runs/seed_<S>/: the kept walks (keep_runs)."""
STATUSES = ("running", "done", "interrupted", "error")
"""campaign.json's `status`."""
TIMING_FIELDS = ("wall_time_s", "real_time_factor", "sessions")
"""The fields of campaign.json (top level and per run) that are not a function of the spec."""
MAX_SEEDS = 10_000
"""Seeds of one campaign at most: its record holds every run and is rewritten after each one
(10^4 runs of 30 steps take about 8 h on two cores). Split a bigger study into campaigns."""
NOMINAL_GAIT_FILE = GAITS_DIR / "nominal.json"
"""The nominal gait every run loads (`gait.Gait.load`); its sha256 is in the spec's `inputs`."""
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
    the model error's noise drawn from it. Checked on construction, with the same checks as
    `walk`: every seed's terrain, and the planner once per distinct head room
    (`_overhead_run`). At most `MAX_SEEDS` seeds, each once, and at most `MAX_STEPS` steps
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
        if terrain.spacings is not None:
            raise ValueError("a campaign draws each seed's footholds at random; explicit "
                             "spacings give one terrain: walk it with rabbit-cbf walk "
                             "--spacings")
        if self.walk.start is not None:
            raise ValueError("a campaign's walks start from the planner's start state; drop "
                             "the walk spec's start")
        # The template's own seed and noise seed are not the runs': record them as 0.
        error = dataclasses.replace(self.walk.simulator.model_error, noise_seed=0)
        object.__setattr__(self, "walk", dataclasses.replace(
            self.walk, terrain=dataclasses.replace(terrain, seed=0),
            simulator=dataclasses.replace(self.walk.simulator, model_error=error)))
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
        (its terrain and its measurement noise drawn from the seed)."""
        walk = self.walk
        error = dataclasses.replace(walk.simulator.model_error, noise_seed=seed)
        return dataclasses.replace(
            walk, terrain=dataclasses.replace(walk.terrain, seed=seed),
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
        (`INPUT_NAMES`): the nominal gait, the gait library (library gaits) and the crouch
        library (`reads_crouch_library`)."""
        library = None
        if self.controller.gaits in LIBRARY_GAITS:
            from rabbit_cbf.gaits.library import library_file

            library = library_file(self.controller.library)[0]
        return {"nominal_gait": NOMINAL_GAIT_FILE, "library": library,
                "crouch_library": CROUCH_LIBRARY_FILE if self.reads_crouch_library else None}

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
                "with_obstacle": t.with_obstacle, "ceiling_height": t.ceiling_height,
                "ceiling_steps": (list(t.ceiling_steps) if isinstance(t.ceiling_steps, tuple)
                                  else t.ceiling_steps),
                "obstacle_center": (None if t.obstacle_center is None
                                    else list(t.obstacle_center)),
                "obstacle_radius": t.obstacle_radius, "controller": self.controller.name,
                "gaits": self.controller.gaits, "torque_limit": self.controller.torque_limit,
                "library": library,
                "reanchor": self.controller.reanchor,
                "barrier_gains": (dataclasses.asdict(self.controller.gains())
                                  if self.controller.name == "clf-cbf-qp" else None),
                "foothold_barriers": self.controller.foothold_barriers,
                "qp_backend": self.controller.qp_backend or "clarabel",
                "simulator": self.walk.simulator.name,
                "model_error": (None if error.is_nominal else
                                {k: v for k, v in error.record().items()
                                 if k != "noise_seed"}),
                "inputs": inputs}


INPUT_NAMES = {"nominal_gait": "nominal gait", "library": "gait library",
               "crouch_library": "crouch library"}
"""The spec's `inputs`: the gait files a campaign's runs read, as messages name them."""


# --- one run ---------------------------------------------------------------------------------
_MODELS: dict = {}
"""Per process: the Rabbit model and the nominal gait, built once and reused by every run."""


def _models():
    if not _MODELS:
        from rabbit_cbf.gaits.gait import Gait
        from rabbit_cbf.model.robot import Rabbit

        _MODELS["robot"], _MODELS["gait"] = Rabbit(), Gait.load(NOMINAL_GAIT_FILE)
    return _MODELS["robot"], _MODELS["gait"]


def failure_reason(summary: dict) -> str | None:
    """The short category of a walk's failure (`monitors.REASONS`: "missed foothold",
    "fall", "stance foot slips", "interrupted", ...) from its summary's `failure_record`;
    None for a completed run."""
    record = summary.get("failure_record")
    return None if record is None else record["reason"]


def run_record(summary: dict, steps: int, start_step_length: float,
               wall_time: float) -> dict:
    """One run's record in campaign.json, from its summary.json record.

    steps_landed: steps with in_range and valid true (a run ends at the first step that is
    not). steps_tried: `steps` for a completed run, else steps_landed + 1 (the step that
    failed). step_lengths (m) and targets ([l_min, l_max] relative to the stance foot, m) of
    every step taken; target_spacings: the centre spacing (m) each foothold asks for.
    failing_step (null for a completed run): its index, the length of the step before it (for
    step 0, `start_step_length`: the start state's distance between the feet) and its target
    spacing.
    """
    taken = summary["steps"]
    landed = sum(1 for s in taken if s["in_range"] and s["valid"])
    completed = bool(summary["completed"])
    footholds = summary["scenario_params"]["footholds"]
    start = summary["scenario_params"]["start_foothold"]
    centres = [0.5 * (start[0] + start[1])] + [0.5 * (a + b) for a, b in footholds]
    spacings = [b - a for a, b in zip(centres[:-1], centres[1:])]
    lengths = [s["step_length"] for s in taken]
    failing = None
    if not completed:
        failing = {"index": landed,
                   "previous_step_length": lengths[landed - 1] if landed else start_step_length,
                   "target_spacing": spacings[landed] if landed < len(spacings) else None}
    contact = summary["contact"]
    return {"seed": summary["seed"], "steps_landed": landed,
            "steps_tried": steps if completed else min(steps, landed + 1),
            "completed": completed, "failure": summary["failure"],
            "failure_reason": failure_reason(summary),
            "u_max": summary["u_max"], "max_abs_torque": summary["max_abs_torque"],
            "min_normal_force_N": contact["min_normal_force_N"],
            "max_friction_ratio": contact["max_friction_ratio"],
            "failed_qp_ticks": summary["qp"]["failures"],
            "sim_time_s": summary["simulated_time_s"], "wall_time_s": wall_time,
            "step_lengths": lengths, "targets": [[s["l_min"], s["l_max"]] for s in taken],
            "target_spacings": spacings, "failing_step": failing,
            "ceiling_steps": summary["scenario_params"].get("ceiling_steps"),
            "ceiling_min_m": summary["clearance"]["ceiling_min_m"],
            "obstacle_min_m": summary["clearance"]["obstacle_min_m"],
            "constraint_violated": summary["constraint_violated"]}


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
    robot, gait = _models()
    if inputs is not None and gait.sha256 != inputs["nominal_gait"]:
        # (this worker loaded the nominal gait before the campaign started, from another file)
        raise InputChanged(f"{NOMINAL_GAIT_FILE}: this process's nominal gait (sha256 "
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
    return run_record(summary, spec.steps, previous, wall)


PR_SET_PDEATHSIG = 1
"""Linux prctl(2) option: the signal the kernel sends a process when its parent dies."""
_PARENT: dict = {}
"""In a worker process: {"pid": the campaign's process id}."""


def _init_worker(parent_pid: int) -> None:
    """Worker initializer. Ctrl-C reaches the whole process group; only the parent handles it
    (it writes the partial record and terminates the workers), so workers ignore it. A worker
    dies with the campaign: the kernel sends it SIGKILL when its parent dies (Linux; elsewhere
    `_run_task` checks before every walk), and it exits now if the parent is already gone."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    _PARENT["pid"] = parent_pid
    _die_with_parent()
    _exit_if_orphaned()


def _die_with_parent() -> bool:
    """Ask the kernel to SIGKILL this process when its parent dies (Linux prctl); False where
    that is not available."""
    if not sys.platform.startswith("linux"):
        return False
    try:
        import ctypes

        libc = ctypes.CDLL(None, use_errno=True)
        ulong = ctypes.c_ulong  # prctl(2) reads its variadic arguments as unsigned long
        return libc.prctl(PR_SET_PDEATHSIG, ulong(signal.SIGKILL), ulong(0), ulong(0),
                          ulong(0)) == 0
    except (OSError, AttributeError):
        return False


def _exit_if_orphaned() -> None:
    """In a worker: exit at once if the campaign that started it is gone (its parent process
    is no longer the campaign's: it was re-parented)."""
    parent = _PARENT.get("pid")
    if parent is not None and os.getppid() != parent:
        os._exit(1)


def _run_task(task) -> dict:
    """Worker entry point (picklable): task = (spec, seed, keep_dir, inputs)."""
    _exit_if_orphaned()
    return run_seed(*task)


# --- the campaign ----------------------------------------------------------------------------
def totals(runs: list[dict], steps: int) -> dict:
    """campaign.json's totals over the finished runs.

    step_success_rate: steps landed / (runs x steps): the steps a run never attempted after
    its failure count as not landed. landed_over_tried: steps landed / steps tried (the
    success rate of the steps actually attempted). ceiling_min_m / obstacle_min_m: the
    smallest head clearance over every run (m; null if no run had one);
    runs_violating_a_constraint: runs whose head went through the ceiling or the obstacle.
    """
    landed = sum(r["steps_landed"] for r in runs)
    tried = sum(r["steps_tried"] for r in runs)
    reasons: dict[str, int] = {}
    for r in runs:
        if r["failure_reason"] is not None:
            reasons[r["failure_reason"]] = reasons.get(r["failure_reason"], 0) + 1
    return {"runs": len(runs), "steps_landed": landed, "steps_tried": tried,
            "step_success_rate": landed / (len(runs) * steps) if runs else None,
            "landed_over_tried": landed / tried if tried else None,
            "runs_completed": sum(1 for r in runs if r["completed"]),
            "failures_by_reason": dict(sorted(reasons.items())),
            **{f"{name}_min_m": min((r[f"{name}_min_m"] for r in runs
                                     if r.get(f"{name}_min_m") is not None), default=None)
               for name in ("ceiling", "obstacle")},
            "runs_violating_a_constraint": sum(1 for r in runs if r.get("constraint_violated"))}


def _eta(seconds: float) -> str:
    seconds = int(round(seconds))
    if seconds >= 3600:
        return f"{seconds // 3600} h {seconds % 3600 // 60:02d} min"
    if seconds >= 60:
        return f"{seconds // 60} min {seconds % 60:02d} s"
    return f"{seconds} s"


def progress_line(record: dict, done: int, total: int, elapsed: float, steps: int) -> str:
    """'[ 3/50] seed 7: 12/13 steps landed (of 30), ended: missed foothold; 4.1 s; ETA ...'."""
    status = ("completed" if record["completed"]
              else f"ended: {record['failure_reason']}")
    eta = elapsed / done * (total - done)
    width = len(str(total))
    return (f"[{done:{width}d}/{total}] seed {record['seed']}: {record['steps_landed']}/"
            f"{record['steps_tried']} steps landed (of {steps}), {status}; "
            f"{record['wall_time_s']:.1f} s; ETA {_eta(eta) if done < total else 'done'}")


DAMAGED = "this record was edited or is damaged: start afresh in another --out"
"""How a campaign.json that fails `check_campaign_record` is refused."""


def _check_run(check: RecordCheck, run: dict, steps: int, where: str, seed: int) -> None:
    """One run of `run_record` (`where`: "runs[i]"): its counts consistent with each other
    and with `steps`, and every number the totals, the table and the figure read present and
    finite."""
    landed = check.count(run, "steps_landed", where)
    tried = check.count(run, "steps_tried", where)
    completed = check.flag(run, "completed", where)
    reason = check.get(run, "failure_reason", where)
    failing = check.get(run, "failing_step", where)
    run_is = f"(seed {seed}):"
    if landed > tried:
        check.fail(where, f"{run_is} steps_landed {landed} > steps_tried {tried}")
    if tried > steps:
        check.fail(where, f"{run_is} steps_tried {tried} > the spec's steps {steps}")
    if completed:
        if landed != steps:
            check.fail(where, f"{run_is} completed, but steps_landed {landed} is not the "
                              f"spec's steps {steps}")
        if reason is not None or failing is not None:
            check.fail(where, f"{run_is} a completed run has a failure_reason or a "
                              f"failing_step")
    else:
        if landed == steps:
            check.fail(where, f"{run_is} not completed, but all {steps} steps landed")
        if tried != landed + 1:
            check.fail(where, f"{run_is} steps_tried {tried} is not steps_landed + 1 = "
                              f"{landed + 1} (the steps landed and the one that failed)")
        if not (isinstance(reason, str) and reason):
            check.fail((where, "failure_reason"), f"is {json_type(reason)}, expected the "
                                                  f"reason the run ended (a non-empty text)")
        step = field_name(where, "failing_step")
        check.as_mapping(failing, step)
        if check.get(failing, "index", step) != landed:
            check.fail((step, "index"), f"is {json_type(failing['index'])}, expected "
                                        f"steps_landed {landed}")
        check.number(failing, "previous_step_length", step)
        check.number(failing, "target_spacing", step, nullable=True)
    check.count(run, "failed_qp_ticks", where)
    for name in ("max_abs_torque", "sim_time_s", "wall_time_s"):
        check.number(run, name, where, non_negative=True)
    # null for a run without ticks (or, |t/n|, without a tick pressing on the ground)
    for name in ("min_normal_force_N", "max_friction_ratio", "ceiling_min_m", "obstacle_min_m"):
        check.number(run, name, where, nullable=True)


def check_campaign_record(record, path) -> dict:
    """`record` (campaign.json at `path`, read back) if it is whole and consistent, as
    `run_campaign` writes it: a known status; spec.steps an integer >= 1 and spec.seeds a
    non-empty list of distinct integers >= 0; runs a list with one run per seed at most, each of
    the spec's seeds, each with 0 <= steps_landed <= steps_tried <= steps, `completed`
    consistent with them (and with failure_reason and failing_step), and the numbers the
    totals, `table_row` and the figure read present and finite (min_normal_force_N,
    max_friction_ratio and the head clearances may be null); a "done" campaign with a run for
    every seed; the totals those of the runs; the sessions' runs and wall times adding up;
    `files` naming campaign.json. Else ONE ValueError (`records.RecordCheck`) naming the file,
    the field (runs[i] with its seed) and what is wrong."""
    check = RecordCheck(path, "", error=ValueError, remedy=DAMAGED)
    check.as_mapping(record, "")
    status = check.get(record, "status")
    if status not in STATUSES:
        check.fail("status", f"is {json_type(status)}, expected one of {', '.join(STATUSES)}")
    spec = check.mapping(record, "spec")
    steps = check.count(spec, "steps", "spec", minimum=1)
    seeds = check.sequence(spec, "seeds", "spec")
    planned = {check.as_count(seed, ("spec.seeds", i)) for i, seed in enumerate(seeds)}
    if not seeds or len(planned) != len(seeds):
        check.fail("spec.seeds", "lists no seed, or a seed twice")
    runs = check.sequence(record, "runs")
    seen: set = set()
    for i, run in enumerate(runs):
        where = field_name("runs", i)
        check.as_mapping(run, where)
        seed = check.count(run, "seed", where)
        if seed in seen:
            check.fail(where, f"(seed {seed}): seed {seed} is listed twice")
        if seed not in planned:
            check.fail(where, f"(seed {seed}): seed {seed} is not one of the spec's seeds")
        seen.add(seed)
        _check_run(check, run, steps, where, seed)
    if status == "done" and seen != planned:
        missing = sorted(planned - seen)
        check.fail("status", f"is done, but {len(missing)} of the spec's {len(planned)} seeds "
                             f"have no run (seed {missing[0]}"
                             f"{', ...' if len(missing) > 1 else ''})")
    if check.get(record, "totals") != totals(runs, steps):
        check.fail("totals", "do not match the runs")
    sessions = check.sequence(record, "sessions")
    if not sessions:
        check.fail("sessions", "is empty, expected one session or more")
    for j, session in enumerate(sessions):
        check.as_mapping(session, field_name("sessions", j))
        check.number(session, "wall_time_s", field_name("sessions", j), non_negative=True)
        check.count(session, "runs", field_name("sessions", j))
    counted = sum(session["runs"] for session in sessions)
    if counted != len(runs):
        check.fail("sessions", f"ran {counted} runs, the record holds {len(runs)}")
    wall = check.number(record, "wall_time_s", non_negative=True)
    total = sum(session["wall_time_s"] for session in sessions)
    if not math.isclose(wall, total, rel_tol=1e-9, abs_tol=1e-9):
        check.fail("wall_time_s", f"is {wall}, not the sum of the sessions' ({total})")
    files = check.sequence(record, "files")
    if CAMPAIGN_NAME not in files or not all(isinstance(f, str) for f in files):
        check.fail("files", f"is {json_type(files)}, expected file names with {CAMPAIGN_NAME}")
    return record


def _campaign_record(path: Path) -> dict:
    """campaign.json at `path` as written by `run_campaign` (any status), checked
    (`check_campaign_record`). ValueError naming the file if it is missing, is not a record
    rabbit-cbf wrote (no `"format": CAMPAIGN_FORMAT`) or fails the check."""
    try:
        record = read_record(path, CAMPAIGN_FORMAT)
    except OutputError as exc:
        raise ValueError(exc.strerror) from None
    if record is None:
        raise ValueError(f"{path}: no such file")
    return check_campaign_record(record, path)


def _without_sha(name: str, value):
    """A spec entry as compared on resume: the library without its sha256 (compared as an
    input, `_changed_inputs`, whose message names the file)."""
    if name == "library" and isinstance(value, dict):
        return {k: v for k, v in value.items() if k != "sha256"}
    return value


def _short(sha) -> str:
    return f"{sha[:12]}..." if isinstance(sha, str) else "none"


def resumed_record(spec: CampaignSpec, out: Path, now: dict | None = None) -> dict:
    """The earlier campaign.json in `out` that `--resume` continues: it must exist, be whole
    (`check_campaign_record`) and hold this very spec (`now`: `spec.record()`, computed if not
    given), its gait files unchanged (the spec's `inputs`); else a ValueError naming what
    differs and what to do."""
    path = Path(out) / CAMPAIGN_NAME
    if not path.is_file():
        raise ValueError(f"--resume: {path} does not exist; start the campaign without "
                         f"--resume")
    try:
        earlier = _campaign_record(path)
    except ValueError as exc:
        raise ValueError(f"--resume: {exc}") from None
    earlier_spec = earlier["spec"]
    now = spec.record() if now is None else now
    differ = sorted(k for k in (set(now) | set(earlier_spec)) - {"inputs"}
                    if _without_sha(k, now.get(k)) != _without_sha(k, earlier_spec.get(k)))
    if differ:
        raise ValueError(f"--resume: {path} was run with other options ({', '.join(differ)} "
                         f"differ); resume with the same options, or use another --out")
    recorded = earlier_spec.get("inputs")
    recorded = recorded if isinstance(recorded, dict) else {}
    changed = spec.changed_inputs(recorded, now["inputs"])
    if changed:
        what = ", ".join(INPUT_NAMES.get(name, name) for name in changed)
        detail = "; ".join(changed.values())
        raise ValueError(f"--resume: {path} was run with another {what} (the file changed "
                         f"since: {detail}); resuming would mix runs of two gait versions: "
                         f"rerun without --resume into a new --out, or restore the file")
    return earlier


def resumed_runs(spec: CampaignSpec, out: Path) -> list[dict]:
    """The finished runs of an earlier campaign in `out` to keep (`--resume`;
    `resumed_record` refuses a missing, damaged or different campaign)."""
    seeds = set(spec.seeds)
    return [r for r in resumed_record(spec, out)["runs"] if r["seed"] in seeds]


def campaign_directory(out) -> RunDirectory:
    """`out` taken for a campaign (`outputs.RunDirectory`: its record campaign.json with
    `CAMPAIGN_FORMAT`, its output campaign.png; their temporary files left by a campaign that
    died are reclaimed)."""
    return RunDirectory(out, record=CAMPAIGN_NAME, record_format=CAMPAIGN_FORMAT,
                        outputs=(FIGURE_NAME,))


def clear_previous_runs(runs_dir: Path, seeds) -> list[str]:
    """Delete the kept walks of the previous campaign in `runs_dir` (OUT/runs): of its
    `seeds`, every seed_<S>/ directory is taken as a walk's (`walk.walk_directory`: refused if
    another run holds it or its summary.json lacks the walk format) and its walk cleared
    (summary.json and the files it lists); a directory left with nothing but its lock file
    loses that too (while it is held) and is removed; then runs_dir itself if empty. Returns
    a note for every directory kept; other entries of runs_dir are not touched."""
    runs_dir = Path(runs_dir)
    if runs_dir.is_symlink() or not runs_dir.is_dir():
        return []
    notes = []
    for entry in (runs_dir / f"seed_{seed}" for seed in seeds):
        if not (entry.exists() or entry.is_symlink()):
            continue
        if entry.is_symlink() or not entry.is_dir():
            notes.append(f"kept {entry}: not a directory a campaign wrote")
            continue
        try:
            with walk_directory(entry) as walk:
                walk.clear()
                others = sorted(p.name for p in entry.iterdir() if p.name != LOCK_NAME)
                if not others:
                    (entry / LOCK_NAME).unlink()  # (held: no waiting run has it yet)
        except OutputError as exc:
            notes.append(f"kept {entry}: {exc.strerror}")
            continue
        if others:
            shown = ", ".join(others[:5]) + (", ..." if len(others) > 5 else "")
            notes.append(f"kept {entry}: it holds files rabbit-cbf did not write ({shown})")
        else:
            entry.rmdir()
    try:
        runs_dir.rmdir()
    except OSError:
        pass  # not empty
    return notes


def _previous_seeds(out: Path) -> list[int]:
    """The seeds of the (marked) campaign.json in `out` that a new campaign replaces; [] if
    there is none or it lists none readable (its runs/ are then left alone)."""
    previous = read_record(out / CAMPAIGN_NAME, CAMPAIGN_FORMAT)
    spec = previous.get("spec") if previous else None
    seeds = spec.get("seeds") if isinstance(spec, dict) else None
    if not isinstance(seeds, list):
        return []
    return [s for s in seeds if isinstance(s, int) and not isinstance(s, bool) and s >= 0]


def directory_in_use(path: Path) -> bool:
    """Whether a live rabbit-cbf run holds the directory `path` (its `outputs.LOCK_NAME`
    lock, tested without waiting). A lock file that cannot be opened counts as held."""
    try:
        fd = os.open(Path(path) / LOCK_NAME, os.O_RDONLY)
    except FileNotFoundError:
        return False
    except OSError:
        return True
    try:
        fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
    except BlockingIOError:
        return True
    else:
        fcntl.flock(fd, fcntl.LOCK_UN)
        return False
    finally:
        os.close(fd)


def run_campaign(spec: CampaignSpec, out: Path | str, *, jobs: int | None = None,
                 keep_runs: bool = False, command: str = "", progress=print,
                 figure: bool = True, resume: bool = False) -> dict:
    """Run every seed of `spec`, `jobs` at a time (default `os.cpu_count()`), and write
    out/campaign.json (after every finished run) and out/campaign.png. Returns the final
    campaign.json record.

    jobs == 1 runs the seeds in this process; more run them in that many worker processes
    ('spawn' context: fresh interpreters, no state inherited from the caller), each building
    the model once and dying with this process. command: the command line, recorded.
    progress: callable(line) per finished run (None: silent). On KeyboardInterrupt (or
    SIGTERM, which the CLI turns into one) the record is written with status "interrupted"
    (its finished runs kept) and the interrupt re-raised.

    `out` is taken for the campaign (`campaign_directory`): a second campaign into it is
    refused, and so is a campaign.json rabbit-cbf did not write. A new campaign clears the
    previous one's outputs first (campaign.json, the campaign.png it lists,
    `clear_previous_runs`; what it keeps is said on stderr). resume: keep the finished runs of
    the campaign.json already in `out` (`resumed_record`: whole, same spec, same gait files)
    and run only the other seeds.

    Timing: each session (one call) is recorded in `sessions` ({"command", "wall_time_s",
    "runs": the runs it finished}); `wall_time_s` is their sum, the wall time of the whole
    campaign over every session (a killed session's up to its last record), and
    `real_time_factor` the simulated seconds of every run over it.
    """
    jobs = (os.cpu_count() or 1) if jobs is None else jobs
    if isinstance(jobs, bool) or not isinstance(jobs, int) or jobs < 1:
        raise ValueError(f"jobs must be an integer >= 1, got {jobs!r}")
    with campaign_directory(out) as run_dir:
        return _run_campaign(spec, run_dir, jobs, keep_runs, command, progress, figure, resume)


def _run_campaign(spec, run_dir, jobs, keep_runs, command, progress, figure, resume) -> dict:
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
        previous_seeds = _previous_seeds(out)
        run_dir.clear()  # the previous campaign's campaign.json and the campaign.png it lists
        for note in clear_previous_runs(out / RUNS_NAME, previous_seeds):
            say(f"campaign: {note}", file=sys.stderr)
    done = {r["seed"] for r in runs}
    keep_dir = out / RUNS_NAME if keep_runs else None
    tasks = [(spec, seed, keep_dir, spec_record["inputs"]) for seed in spec.seeds
             if seed not in done]
    start = time.perf_counter()

    def record(status: str) -> dict:
        ordered = sorted(runs, key=lambda r: r["seed"])
        every = [*sessions, {"command": command, "wall_time_s": time.perf_counter() - start,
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
        runs.append(run)
        write("running")
        if progress is not None:
            progress(progress_line(run, len(runs) - len(done), len(tasks),
                                   time.perf_counter() - start, spec.steps))

    write("running")
    try:
        workers = min(jobs, len(tasks))
        if workers == 0:
            pass  # every seed was resumed
        elif workers == 1:
            for task in tasks:
                finished(_run_task(task))
        else:
            context = multiprocessing.get_context("spawn")
            with context.Pool(workers, initializer=_init_worker,
                              initargs=(os.getpid(),)) as pool:
                for run in pool.imap_unordered(_run_task, tasks):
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
        from rabbit_cbf.figures.plotting import plot_campaign

        try:
            with _naming(out / FIGURE_NAME):
                publish_file(out / FIGURE_NAME, lambda tmp: plot_campaign(final, tmp))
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


TABLE_HEADER = ("| campaign | steps landed | runs completed | max \\|u\\| (N m) | min F_n (N) | "
                "max \\|t/n\\| | failed QP ticks | ended by | wall (s) |\n"
                "|---|---|---|---|---|---|---|---|---|")
"""The README's campaign table header (`table_row` writes its rows)."""


def read_campaign(path: Path | str) -> dict:
    """A finished campaign's record: `path` is its directory or its campaign.json. Refused
    (ValueError, naming the file) if missing, not rabbit-cbf's, damaged
    (`check_campaign_record`) or not finished ("done"; a "running" one that no live process
    holds is said to have been killed)."""
    path = Path(path)
    file = path / "campaign.json" if path.is_dir() else path
    if not file.is_file():
        raise ValueError(f"{file}: no campaign.json there; run rabbit-cbf campaign --out "
                         f"{path} first")
    record = _campaign_record(file)
    if record["status"] == "running" and not directory_in_use(file.parent):
        raise ValueError(f"{file}: the campaign is not done: it says 'running' but no "
                         f"rabbit-cbf process holds {file.parent}: it was killed or failed to "
                         f"write; finish it with rabbit-cbf campaign ... --resume --out "
                         f"{file.parent}")
    if record["status"] != "done":
        raise ValueError(f"{file}: the campaign is '{record['status']}', not done; finish it "
                         f"with rabbit-cbf campaign ... --resume --out {file.parent}")
    return record


def table_row(record: dict, label: str) -> str:
    """One markdown row of `TABLE_HEADER` from a campaign record: steps landed of runs x
    steps, runs completed, the worst |u|, F_n and |t/n| over every tick of every run
    (including the tick a failing run ended on), the failed QP ticks, the failures by reason
    (most frequent first) and the campaign's wall time."""
    runs, t = record["runs"], record["totals"]
    planned = len(runs) * record["spec"]["steps"]
    ended = sorted(t["failures_by_reason"].items(), key=lambda kv: (-kv[1], kv[0]))
    cells = [label,
             f"{t['steps_landed']}/{planned} ({100.0 * t['steps_landed'] / planned:.1f}%)",
             f"{t['runs_completed']}/{len(runs)}",
             f"{max(r['max_abs_torque'] for r in runs):.1f}",
             _extreme(min, runs, "min_normal_force_N", "{:.0f}"),
             _extreme(max, runs, "max_friction_ratio", "{:.2f}"),
             f"{sum(r['failed_qp_ticks'] for r in runs)}",
             ", ".join(f"{reason} {n}" for reason, n in ended) or "-",
             f"{record['wall_time_s']:.0f}"]
    return "| " + " | ".join(cells) + " |"


def _extreme(pick, runs: list[dict], name: str, form: str) -> str:
    """`pick` (min or max) of the runs' `name` that are not null, formatted; "-" if none."""
    values = [r[name] for r in runs if r[name] is not None]
    return form.format(pick(values)) if values else "-"
