"""Campaigns: one foothold walk per seed, in worker processes (`rabbit-cbf campaign`).

Each run is exactly `rabbit-cbf walk --scenario footholds --seed S` with the campaign's terrain
and controller options: the same `run_walk` call with the same specs, figures off. A run is a
pure function of its spec, so a campaign's record does not depend on how many workers ran it or
in which order they finished.

Writes into the output directory:
  campaign.json  the spec, one record per seed (sorted by seed) and the totals; rewritten
                 atomically after every finished run, so an interrupted campaign keeps its
                 finished runs (`status`: "running", "done", "interrupted", or "error" if a run
                 raised)
  campaign.png   landed steps per seed, and for every failure the length of the step before
                 it against the target spacing of the failing step
  runs/seed_<S>/ each walk's summary.json and trajectory.npz, only with keep_runs
"""

from __future__ import annotations

import json
import multiprocessing
import os
import re
import signal
import time
import dataclasses
from dataclasses import dataclass
from pathlib import Path

from rabbit_cbf.outputs import RunDirectory, write_json_atomically
from rabbit_cbf.planner import LIBRARY_GAITS
from rabbit_cbf.walk import ControllerSpec, TerrainSpec, run_walk

CAMPAIGN_SCENARIOS = ("footholds",)
"""A campaign counts the steps that land on their footholds, so it needs footholds."""
TIMING_FIELDS = ("wall_time_s", "real_time_factor")
"""The fields of campaign.json (top level and per run) that are not a function of the spec."""
_SEED_ITEM = re.compile(r"^(\d+)(?:-(\d+))?$")


def parse_seeds(text: str) -> tuple[int, ...]:
    """Seeds from text: ranges "A-B" (A to B inclusive) and single seeds "S", separated by
    commas or spaces: "0-49", "0 1 2", "0,3,7", "0-9,20". Seeds are integers >= 0, each listed
    once; the order is kept. A ValueError says what is wrong."""
    items = [item for item in re.split(r"[,\s]+", text.strip()) if item]
    if not items:
        raise ValueError(f"no seeds in {text!r}; give e.g. 0-49, '0 1 2' or 0,3,7")
    seeds: list[int] = []
    for item in items:
        match = _SEED_ITEM.match(item)
        if match is None:
            raise ValueError(f"{item!r} is not a seed (an integer >= 0) or a range A-B of "
                             f"them; give e.g. 0-49, '0 1 2' or 0,3,7")
        first = int(match.group(1))
        last = first if match.group(2) is None else int(match.group(2))
        if last < first:
            raise ValueError(f"the seed range {item!r} runs backwards; write {last}-{first}")
        seeds.extend(range(first, last + 1))
    return check_unique(seeds)


def check_unique(seeds) -> tuple[int, ...]:
    """The seeds as a tuple, or a ValueError naming a seed listed twice (it would run the
    same walk twice and count it twice in the totals)."""
    seen = set()
    for seed in seeds:
        if seed in seen:
            raise ValueError(f"seed {seed} is listed twice; list each seed once")
        seen.add(seed)
    return tuple(seeds)


@dataclass(frozen=True)
class CampaignSpec:
    """What a campaign runs: a foothold walk of `steps` steps for every seed in `seeds`, over
    terrain drawn with min_step, max_step, width (m; None: `DEFAULT_TERRAIN`), with_obstacle
    and the ceiling / obstacle options of `TerrainSpec` (ceiling_steps "random:N": drawn per
    seed), under `controller` (resolved for the footholds scenario on construction).
    Checked on construction, with the same checks as `walk`."""

    seeds: tuple
    steps: int = 30
    min_step: float | None = None
    max_step: float | None = None
    width: float | None = None
    with_obstacle: bool = False
    controller: ControllerSpec = ControllerSpec()
    scenario: str = "footholds"
    ceiling_height: float | None = None
    ceiling_steps: tuple | str | None = None
    obstacle_center: tuple | None = None
    obstacle_radius: float | None = None
    simulator: str = "hybrid"
    model_error: object = None
    """A `simulator.ModelError` (or None): the plant of every run; its noise is drawn from
    the run's seed."""

    def __post_init__(self):
        if self.scenario not in CAMPAIGN_SCENARIOS:
            raise ValueError(f"a campaign counts landed footholds: scenario must be one of "
                             f"{list(CAMPAIGN_SCENARIOS)}, got {self.scenario!r}")
        from rabbit_cbf.walk import SIMULATORS

        if self.simulator not in SIMULATORS:
            raise ValueError(f"unknown simulator {self.simulator!r}; choose one of "
                             f"{list(SIMULATORS)}")
        from rabbit_cbf.simulator import ModelError

        error = self.model_error or ModelError()
        if not isinstance(error, ModelError):
            raise ValueError(f"model_error must be a ModelError, got {error!r}")
        if self.simulator == "hybrid" and error.torso_com_shift:
            raise ValueError("a torso COM shift changes the geometry compiled into the hybrid "
                             "model; use simulator='mujoco'")
        object.__setattr__(self, "model_error", dataclasses.replace(error, noise_seed=0))
        seeds = check_unique(self.seeds)
        if not seeds:
            raise ValueError("a campaign needs at least one seed")
        object.__setattr__(self, "seeds", seeds)
        if not isinstance(self.controller, ControllerSpec):
            raise ValueError(f"controller must be a ControllerSpec, got {self.controller!r}")
        object.__setattr__(self, "controller", self.controller.resolve(self.scenario))
        # Every seed's terrain is checked now, not in a worker halfway through the campaign.
        from rabbit_cbf.walk import check_walk

        template = self.terrain(seeds[0])
        for name in ("min_step", "max_step", "width", "ceiling_height", "ceiling_steps",
                     "obstacle_center", "obstacle_radius"):
            object.__setattr__(self, name, getattr(template, name))
        for seed in seeds:  # a random ceiling differs per seed
            check_walk(self.terrain(seed), self.controller, self.steps, streamed=False)

    def terrain(self, seed: int) -> TerrainSpec:
        """The terrain of seed `seed`: the one `walk --seed <seed>` with these options walks."""
        return TerrainSpec(self.scenario, seed=seed, min_step=self.min_step,
                           max_step=self.max_step, width=self.width,
                           with_obstacle=self.with_obstacle, ceiling_height=self.ceiling_height,
                           ceiling_steps=self.ceiling_steps,
                           obstacle_center=self.obstacle_center,
                           obstacle_radius=self.obstacle_radius)

    def library_record(self) -> dict | None:
        """The spec's gait library (`GaitLibrary.describe`: file, name, grid, sha256), or None
        for the nominal gait."""
        if self.controller.gaits not in LIBRARY_GAITS:
            return None
        from rabbit_cbf.gait_library import GaitLibrary

        return GaitLibrary.load(self.controller.library).describe()

    def record(self) -> dict:
        """campaign.json's `spec`: every terrain and controller option, defaults filled in."""
        return {"scenario": self.scenario, "seeds": list(self.seeds), "steps": self.steps,
                "min_step": self.min_step, "max_step": self.max_step, "width": self.width,
                "with_obstacle": self.with_obstacle, "ceiling_height": self.ceiling_height,
                "ceiling_steps": (list(self.ceiling_steps)
                                  if isinstance(self.ceiling_steps, tuple)
                                  else self.ceiling_steps),
                "obstacle_center": (None if self.obstacle_center is None
                                    else list(self.obstacle_center)),
                "obstacle_radius": self.obstacle_radius, "controller": self.controller.name,
                "gaits": self.controller.gaits, "torque_limit": self.controller.torque_limit,
                "library": self.library_record(),
                "reanchor": self.controller.reanchor,
                "barrier_gains": (dataclasses.asdict(self.controller.gains())
                                  if self.controller.name == "clf-cbf-qp" else None),
                "foothold_barriers": self.controller.foothold_barriers,
                "qp_backend": self.controller.qp_backend or "clarabel",
                "simulator": self.simulator,
                "model_error": (None if self.model_error.is_nominal else
                                {k: v for k, v in self.model_error.record().items()
                                 if k != "noise_seed"})}


# --- one run ---------------------------------------------------------------------------------
_MODELS: dict = {}
"""Per process: the Rabbit model and the nominal gait, built once and reused by every run."""


def _models():
    if not _MODELS:
        from rabbit_cbf.gait import Gait
        from rabbit_cbf.robot import Rabbit

        _MODELS["robot"], _MODELS["gait"] = Rabbit(), Gait.load()
    return _MODELS["robot"], _MODELS["gait"]


def failure_reason(failure: str | None) -> str | None:
    """The short category of a failure message: the text before its first ':' ("missed
    foothold", "fall", "stance foot slips", ...), without the "(step k, t = ...)" every
    failure ends with; "interrupted" for a stopped run; None for a completed run."""
    if failure is None:
        return None
    if failure.startswith("interrupted"):
        return "interrupted"
    return failure.split(":", 1)[0].split(" (step ", 1)[0].strip()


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
            "failure_reason": failure_reason(summary["failure"]),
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


def run_seed(spec: CampaignSpec, seed: int, keep_dir: Path | None = None) -> dict:
    """Walk seed `seed` of the campaign (in this process, with its reused model) and return
    its `run_record`. keep_dir: also write the walk's summary.json and trajectory.npz into
    keep_dir/seed_<seed>/."""
    robot, gait = _models()
    start = time.perf_counter()
    _, summary = run_walk(spec.terrain(seed), spec.controller, spec.steps,
                          out=None if keep_dir is None else Path(keep_dir) / f"seed_{seed}",
                          robot=robot, gait=gait, figures=False, stop_on_interrupt=False,
                          simulator=spec.simulator,
                          model_error=dataclasses.replace(spec.model_error, noise_seed=seed))
    wall = time.perf_counter() - start
    # Before step 0 the trailing foot is on the ground behind the stance foot (the start is a
    # post-impact state): that distance is the length of the step before step 0.
    previous = -float(robot.points(gait.q_plus)["swing_foot"][0])
    return run_record(summary, spec.steps, previous, wall)


def _ignore_interrupts() -> None:
    """Worker initializer: Ctrl-C reaches the whole process group; only the parent handles it
    (it writes the partial record and terminates the workers), so workers ignore it."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def _run_task(task) -> dict:
    """Worker entry point (picklable): task = (spec, seed, keep_dir)."""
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


def _campaign_record(path: Path) -> dict:
    """campaign.json at `path` as written by `run_campaign` (any status). ValueError "<path>
    is not a campaign record (...)" if it is not JSON or lacks the spec, runs, totals or
    status."""
    try:
        record = json.loads(path.read_text())
        record["spec"]["steps"], record["runs"], record["totals"], record["status"]
    except (ValueError, KeyError, TypeError) as exc:  # JSONDecodeError is a ValueError
        raise ValueError(f"{path} is not a campaign record ({exc})") from None
    return record


def resumed_runs(spec: CampaignSpec, out: Path) -> list[dict]:
    """The finished runs of an earlier campaign in `out` to keep (`--resume`): its
    campaign.json must exist and hold this very spec (else ValueError naming what
    differs); only runs of this spec's seeds are kept."""
    path = out / "campaign.json"
    if not path.is_file():
        raise ValueError(f"--resume: {path} does not exist; start the campaign without "
                         f"--resume")
    try:
        earlier = _campaign_record(path)
    except ValueError as exc:
        raise ValueError(f"--resume: {exc}; start afresh in another directory") from None
    earlier_spec, earlier_runs = earlier["spec"], earlier["runs"]
    now = spec.record()
    if "library" not in earlier_spec and now["library"] is not None:
        # Recorded before a walk could choose its library: there was only the standard one.
        from rabbit_cbf.gait_library import GaitLibrary

        standard = GaitLibrary.load().describe()
        earlier_spec["library"] = (now["library"] if now["library"]["file"] == standard["file"]
                                   else standard)
    differ = sorted(k for k in set(now) | set(earlier_spec) if now.get(k) != earlier_spec.get(k))
    if differ:
        raise ValueError(f"--resume: {path} was run with other options ({', '.join(differ)} "
                         f"differ); resume with the same options, or use another --out")
    seeds = set(spec.seeds)
    return [r for r in earlier_runs if r.get("seed") in seeds]


def run_campaign(spec: CampaignSpec, out: Path | str, *, jobs: int | None = None,
                 keep_runs: bool = False, command: str = "", progress=print,
                 figure: bool = True, resume: bool = False) -> dict:
    """Run every seed of `spec`, `jobs` at a time (default `os.cpu_count()`), and write
    out/campaign.json (after every finished run) and out/campaign.png. Returns the final
    campaign.json record.

    jobs == 1 runs the seeds in this process; more run them in that many worker processes
    ('spawn' context: fresh interpreters, no state inherited from the caller), each building
    the model once. command: the command line, recorded. progress: callable(line) per
    finished run (None: silent). On KeyboardInterrupt (or SIGTERM, which the CLI turns into
    one) the record is written with status "interrupted" (its finished runs kept) and the
    interrupt re-raised. resume: keep the finished runs of the campaign.json already in `out`
    (`resumed_runs`: same spec required) and run only the other seeds. `out` is locked for
    the campaign (`outputs.RunDirectory`): a second campaign into it is refused.
    """
    jobs = (os.cpu_count() or 1) if jobs is None else jobs
    if isinstance(jobs, bool) or not isinstance(jobs, int) or jobs < 1:
        raise ValueError(f"jobs must be an integer >= 1, got {jobs!r}")
    out = Path(out)
    with RunDirectory(out):
        return _run_campaign(spec, out, jobs, keep_runs, command, progress, figure, resume)


def _run_campaign(spec, out, jobs, keep_runs, command, progress, figure, resume) -> dict:
    runs: list[dict] = resumed_runs(spec, out) if resume else []
    done = {r["seed"] for r in runs}
    keep_dir = out / "runs" if keep_runs else None
    tasks = [(spec, seed, keep_dir) for seed in spec.seeds if seed not in done]
    start = time.perf_counter()
    resumed_sim = sum(r["sim_time_s"] for r in runs)

    def record(status: str) -> dict:
        ordered = sorted(runs, key=lambda r: r["seed"])
        wall = time.perf_counter() - start
        simulated = sum(r["sim_time_s"] for r in ordered) - resumed_sim  # this session's
        return {"command": command, "spec": spec.record(), "status": status,
                "runs_planned": len(spec.seeds), "runs_resumed": len(done), "runs": ordered,
                "totals": totals(ordered, spec.steps),
                "wall_time_s": wall,
                # simulated seconds of every run over the campaign's wall time (workers'
                # start-up and model loading included)
                "real_time_factor": simulated / wall if wall > 0 else None}

    def finished(run: dict) -> None:
        runs.append(run)
        write_json_atomically(out / "campaign.json", record("running"))
        if progress is not None:
            progress(progress_line(run, len(runs) - len(done), len(tasks),
                                   time.perf_counter() - start, spec.steps))

    write_json_atomically(out / "campaign.json", record("running"))
    try:
        workers = min(jobs, len(tasks))
        if workers == 0:
            pass  # every seed was resumed
        elif workers == 1:
            for task in tasks:
                finished(_run_task(task))
        else:
            context = multiprocessing.get_context("spawn")
            with context.Pool(workers, initializer=_ignore_interrupts) as pool:
                for run in pool.imap_unordered(_run_task, tasks):
                    finished(run)
    except KeyboardInterrupt:
        write_json_atomically(out / "campaign.json", record("interrupted"))
        raise
    except Exception:
        # A run raised (a bug, not a walk that ended early): keep the finished runs, say so.
        write_json_atomically(out / "campaign.json", record("error"))
        raise
    final = record("done")
    write_json_atomically(out / "campaign.json", final)
    if figure:
        from rabbit_cbf.plotting import plot_campaign

        tmp = out / f".campaign.{os.getpid()}.tmp.png"
        plot_campaign(final, tmp)
        os.replace(tmp, out / "campaign.png")
    return final


TABLE_HEADER = ("| campaign | steps landed | runs completed | max \\|u\\| (N m) | min F_n (N) | "
                "max \\|t/n\\| | failed QP ticks | ended by | wall (s) |\n"
                "|---|---|---|---|---|---|---|---|---|")
"""The README's campaign table header (`table_row` writes its rows)."""


def read_campaign(path: Path | str) -> dict:
    """A finished campaign's record: `path` is its directory or its campaign.json. Refused
    (ValueError, naming the file) if missing, unreadable or not finished ("done")."""
    path = Path(path)
    file = path / "campaign.json" if path.is_dir() else path
    if not file.is_file():
        raise ValueError(f"{file}: no campaign.json there; run rabbit-cbf campaign --out "
                         f"{path} first")
    record = _campaign_record(file)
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
             f"{min(r['min_normal_force_N'] for r in runs):.0f}",
             f"{max(r['max_friction_ratio'] for r in runs):.2f}",
             f"{sum(r['failed_qp_ticks'] for r in runs)}",
             ", ".join(f"{reason} {n}" for reason, n in ended) or "-",
             f"{record['wall_time_s']:.0f}"]
    return "| " + " | ".join(cells) + " |"
