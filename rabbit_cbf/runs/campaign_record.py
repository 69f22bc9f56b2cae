"""campaign.json, a campaign's record (`campaign.run_campaign` writes it): one record per run
(`run_record`, from the walk's summary.json), the totals over them (`totals`), the line said
per finished run (`RunProgress`), the record's check (`check_campaign_record`), reading it
back (`read_campaign` for `campaign-table`, `resumed_record` and `added_seeds` for
`--resume`) and the campaign table of `campaign-table` and docs/results.md (`TABLE_HEADER`,
`table_row`, `landing_error_cell`).

A campaign.json read back (`--resume`, `campaign-table`) is checked whole
(`check_campaign_record`): a record that was edited or damaged is refused, naming the file,
the run and the field.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from rabbit_cbf.files.outputs import CAMPAIGN_FORMAT, OutputError, read_record
from rabbit_cbf.files.records import RecordCheck, field_name, json_type
from rabbit_cbf.runs.campaign_output import CAMPAIGN_NAME, directory_in_use

if TYPE_CHECKING:
    from rabbit_cbf.runs.campaign import CampaignSpec

STATUSES = ("running", "done", "interrupted", "error")
"""campaign.json's `status`."""
TIMING_FIELDS = ("wall_time_s", "real_time_factor", "sessions")
"""The fields of campaign.json (top level and per run) that are not a function of the spec."""
INPUT_NAMES = {"nominal_gait": "nominal gait", "library": "gait library",
               "crouch_library": "crouch library"}
"""The spec's `inputs`: the gait files a campaign's runs read, as messages name them."""


def failure_reason(summary: dict) -> str | None:
    """The short category of a walk's failure (`monitors.REASONS`: "missed foothold",
    "fall", "stance foot slips", "interrupted", ...) from its summary's `failure_record`;
    None for a completed run."""
    record = summary.get("failure_record")
    return None if record is None else record["reason"]


def run_record(summary: dict, steps: int, start_step_length: float,
               wall_time: float, seed: int | None = None) -> dict:
    """One run's record in campaign.json, from its summary.json record. seed: the run's
    campaign seed (default the summary's terrain seed; a walk over explicit spacings has
    none).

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
    return {"seed": summary["seed"] if seed is None else seed, "steps_landed": landed,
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


@dataclass(frozen=True)
class RunProgress:
    """What a campaign says as a run finishes (`run_campaign`'s progress callback gets one):
    `run` its record (`run_record`), the `done`-th of the `total` runs this session walks,
    `elapsed` s after the session started, of walks of `steps` steps; `so_far` the campaign's
    `totals` until now. str() is the console's line ('[ 3/50] seed 7: 12/13 steps landed (of
    30), ended: missed foothold; 4.1 s; so far 70/90 steps landed, 1 failure, 2.5 runs/min;
    ETA 3 min 10 s'); a progress bar (`console.progress_bar`) shows `outcome` and `tally`
    instead, and draws its own count, rate and ETA."""

    run: dict
    done: int
    total: int
    elapsed: float
    steps: int
    so_far: dict

    @property
    def failed(self) -> bool:
        return not self.run["completed"]

    @property
    def outcome(self) -> str:
        """'seed 7: 12/13 steps landed (of 30), ended: missed foothold; 4.1 s'."""
        run = self.run
        status = "completed" if run["completed"] else f"ended: {run['failure_reason']}"
        return (f"seed {run['seed']}: {run['steps_landed']}/{run['steps_tried']} steps landed "
                f"(of {self.steps}), {status}; {run['wall_time_s']:.1f} s")

    @property
    def tally(self) -> str:
        """'so far 70/90 steps landed, 1 failure'."""
        so_far = self.so_far
        failures = so_far["runs"] - so_far["runs_completed"]
        return (f"so far {so_far['steps_landed']}/{so_far['runs'] * self.steps} steps landed, "
                f"{failures} {'failure' if failures == 1 else 'failures'}")

    def __str__(self) -> str:
        rate = 60 * self.done / self.elapsed if self.elapsed > 0 else 0.0
        eta = self.elapsed / self.done * (self.total - self.done)
        return (f"[{self.done:{len(str(self.total))}d}/{self.total}] {self.outcome}; "
                f"{self.tally}, {rate:.1f} runs/min; ETA "
                f"{_eta(eta) if self.done < self.total else 'done'}")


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


def _without_sha(name: str, value):
    """A spec entry as compared on resume: the library without its sha256 (compared as an
    input, `CampaignSpec.changed_inputs`, whose message names the file)."""
    if name == "library" and isinstance(value, dict):
        return {k: v for k, v in value.items() if k != "sha256"}
    return value


def resumed_record(spec: CampaignSpec, out: Path, now: dict | None = None) -> dict:
    """The earlier campaign.json in `out` that `--resume` continues: it must exist, be whole
    (`check_campaign_record`) and hold this very spec (`now`: `spec.record()`, computed if not
    given) but for seeds added (`added_seeds`: every earlier seed still planned), its gait
    files unchanged (the spec's `inputs`); else a ValueError naming what differs and what to
    do."""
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
    differ = sorted(k for k in (set(now) | set(earlier_spec)) - {"inputs", "seeds"}
                    if _without_sha(k, now.get(k)) != _without_sha(k, earlier_spec.get(k)))
    dropped = [seed for seed in earlier_spec["seeds"] if seed not in set(now["seeds"])]
    if dropped:
        raise ValueError(f"--resume: {path} was run with seeds this campaign lacks "
                         f"({_listed(dropped)}); --resume keeps every earlier seed and can "
                         f"only add seeds: list them all, or use another --out")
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


def _listed(seeds: list) -> str:
    """'seed 3' or 'seeds 3, 4, 7, ...' (at most five shown)."""
    shown = ", ".join(map(str, seeds[:5])) + (", ..." if len(seeds) > 5 else "")
    return f"seed{'s' if len(seeds) > 1 else ''} {shown}"


def added_seeds(spec: CampaignSpec, earlier: dict) -> list[int]:
    """The seeds of `spec` that the `earlier` campaign record did not plan (what `--resume`
    adds to it), in `spec`'s order."""
    planned = set(earlier["spec"]["seeds"])
    return [seed for seed in spec.seeds if seed not in planned]


TABLE_COLUMNS = ("campaign", "options", "steps landed", "runs completed",
                 "landing error median / max (mm)", "max \\|u\\| (N m)", "min F_n (N)",
                 "max \\|t/n\\|", "failed QP ticks", "ended by", "wall (s)")
"""The campaign table's columns (`table_row` writes its rows); the last, the wall time, is
left out where the table is a shipped result (docs/results.md): it measures the machine's
load as much as the campaign."""


def table_header(wall: bool = True, first: str = "campaign") -> str:
    """The campaign table's markdown header: `TABLE_COLUMNS` (without the wall time unless
    `wall`), the first column named `first`."""
    columns = [first, *TABLE_COLUMNS[1:len(TABLE_COLUMNS) - (0 if wall else 1)]]
    return "| " + " | ".join(columns) + " |\n" + "|" + "---|" * len(columns)


TABLE_HEADER = table_header()
"""The header of `campaign-table`'s table."""


def landing_errors(record: dict) -> list[float]:
    """|landing - centre| (m) of every landed step of every run: landing = step_lengths[i],
    centre = the midpoint of targets[i] = [l_min, l_max] (both relative to the stance foot);
    a run's landed steps are its first steps_landed (it ends at the first that is not)."""
    return [abs(length - 0.5 * (target[0] + target[1]))
            for run in record["runs"]
            for length, target in zip(run["step_lengths"][:run["steps_landed"]],
                                      run["targets"][:run["steps_landed"]])
            if target[0] is not None and target[1] is not None]


def landing_error_cell(record: dict) -> str:
    """"median / max" of `landing_errors` in mm at 0.1 mm ("1.2 / 9.8"); "-" with no step
    landed."""
    errors = sorted(landing_errors(record))
    if not errors:
        return "-"
    n = len(errors)
    median = errors[n // 2] if n % 2 else 0.5 * (errors[n // 2 - 1] + errors[n // 2])
    return f"{1000 * median:.1f} / {1000 * errors[-1]:.1f}"


def steps_landed(record: dict) -> tuple[int, int, float]:
    """(steps landed, steps planned: runs x the spec's steps, their ratio in %) of a campaign
    record: what every table and plot of campaigns counts."""
    landed = record["totals"]["steps_landed"]
    planned = len(record["runs"]) * record["spec"]["steps"]
    return landed, planned, 100.0 * landed / planned


def steps_landed_cell(record: dict) -> str:
    """"landed/planned (x.x%)" (`steps_landed`)."""
    landed, planned, percent = steps_landed(record)
    return f"{landed}/{planned} ({percent:.1f}%)"


def table_row(record: dict, label: str, wall: bool = True) -> str:
    """One markdown row of `TABLE_HEADER` from a campaign record: the options that differ from
    the defaults (`campaign_options.changed_options`), steps landed of runs x steps, runs
    completed, the landing error (`landing_error_cell`), the worst |u|, F_n and |t/n| over
    every tick of every run (including the tick a failing run ended on), the failed QP
    ticks, the failures by reason (most frequent first) and (`wall`) the campaign's wall
    time."""
    from rabbit_cbf.runs.campaign_options import changed_options

    runs, t = record["runs"], record["totals"]
    ended = sorted(t["failures_by_reason"].items(), key=lambda kv: (-kv[1], kv[0]))
    cells = [label, ", ".join(changed_options(record["spec"])) or "defaults",
             steps_landed_cell(record),
             f"{t['runs_completed']}/{len(runs)}",
             landing_error_cell(record),
             f"{max(r['max_abs_torque'] for r in runs):.1f}",
             _extreme(min, runs, "min_normal_force_N", "{:.0f}"),
             _extreme(max, runs, "max_friction_ratio", "{:.2f}"),
             f"{sum(r['failed_qp_ticks'] for r in runs)}",
             ", ".join(f"{reason} {n}" for reason, n in ended) or "-",
             *([f"{record['wall_time_s']:.0f}"] if wall else [])]
    return "| " + " | ".join(cell.replace("|", "\\|") for cell in cells) + " |"


def _extreme(pick, runs: list[dict], name: str, form: str) -> str:
    """`pick` (min or max) of the runs' `name` that are not null, formatted; "-" if none."""
    values = [r[name] for r in runs if r[name] is not None]
    return form.format(pick(values)) if values else "-"
