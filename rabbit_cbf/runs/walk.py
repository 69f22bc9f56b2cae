"""Run a walk: `run(spec, out=None, progress=None, figures=Figures.ALL, notes=None) ->
WalkRecord`, and write what `rabbit-cbf walk` writes (docs/formats.md): summary.json (the spec
whole, so the walk reruns itself: `WalkSpec.from_summary`), trajectory.npz and the scenario's
figures (`Figures`: all, all but the GIF, or none).

`Walk(spec)` builds the walk once: the terrain (`scenario`), handed to the controller (its
barriers), the planner (the head room per step) and the simulator's foothold judge; then
`Walk.run` simulates it. `run` is the two in one call.
"""

from __future__ import annotations

import contextlib
import enum
import os
import signal
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from rabbit_cbf.control.tick_log import NO_QP
from rabbit_cbf.gaits.gait import Gait, file_sha256
from rabbit_cbf.files.outputs import SUMMARY_NAME, RunDirectory
from rabbit_cbf.gaits.planner import LIBRARY_GAITS, make_planner
from rabbit_cbf.model.robot import Rabbit
from rabbit_cbf.runs.spec import MAX_STEPS, WalkSpec, check_steps
from rabbit_cbf.runs.summary import (constraint_violations, contact_summary, head_clearance,
                                     pad_rows, summarize)
from rabbit_cbf.sim.loop import Resume, WalkResult
from rabbit_cbf.runs.streaming import STREAM_STEPS, SummaryMerger, TrajectoryStream
from rabbit_cbf.terrain import Scenario

_SHARED_MODELS: dict = {}


class Figures(enum.Enum):
    """Which figures a walk written to a directory draws there, besides summary.json and
    trajectory.npz (`run(..., figures=...)`, `walk --no-figures` / `--no-gif`):

        Figures.ALL     the PNGs and, with footholds, walk.gif (the default)
        Figures.NO_GIF  the PNGs only (the GIF is the slowest figure)
        Figures.NONE    no figures (a campaign's walks)

    `Figures.of` also takes True (ALL) and False (NONE)."""

    ALL = "all"
    NO_GIF = "no-gif"
    NONE = "none"

    @classmethod
    def of(cls, value) -> Figures:
        """`value` as a `Figures`: one already, True (ALL), False (NONE) or its value
        ("all", "no-gif", "none"); anything else is a ValueError."""
        if isinstance(value, cls):
            return value
        if value is True or value is False:
            return cls.ALL if value else cls.NONE
        try:
            return cls(value)
        except ValueError:
            raise ValueError(f"figures must be one of {[f.name for f in cls]} (Figures.ALL, "
                             f"...) or True / False, got {value!r}") from None


def _model_files_now(gait_file: Path | str | None = None) -> tuple | None:
    """What the shared models were loaded from, as it is now: the generated directory, the
    gait file (`gait_file`, default the shipped nominal gait), the (inode, size, mtime) of
    the manifest and of the gait file, and the model hash (a gait checked against one model
    is checked again under another: your own robot's parameters edited in a live session);
    None if one is missing (loading then raises the error that says so)."""
    from rabbit_cbf.model import generated
    from rabbit_cbf.gaits.gait import GAITS_DIR, NOMINAL_FILE
    from rabbit_model import contract

    directory = Path(os.environ.get(generated.GENERATED_DIR_ENV,
                                    generated.DEFAULT_GENERATED_DIR)).resolve()
    gait_path = Path(gait_file) if gait_file is not None else GAITS_DIR / NOMINAL_FILE
    try:
        stats = [os.stat(path) for path in (directory / generated.MANIFEST_NAME, gait_path)]
        model = contract.model_hash()
    except OSError:
        return None
    return (str(directory), str(gait_path.absolute()), model,
            *((s.st_ino, s.st_size, s.st_mtime_ns) for s in stats))


def shared_models(gait_file: Path | str | None = None) -> tuple[Rabbit, Gait]:
    """This process's robot model and nominal gait (of `gait_file`, default the shipped one),
    loaded once and reused by every walk (loading the compiled model and the gait file each
    walk would cost more than a short walk), and loaded again (with its checks) when the
    generated code, the gait file or the model has changed or gone since."""
    key = _model_files_now(gait_file)
    if key is None or key not in _SHARED_MODELS:
        _SHARED_MODELS.clear()
        models = (Rabbit(), Gait.load(gait_file))
        if key is not None:
            _SHARED_MODELS[key] = models
        return models
    return _SHARED_MODELS[key]


@dataclass
class WalkRecord:
    """What a walk gave: its spec, its summary.json record and, for a walk held in memory,
    its `WalkResult` (trajectory and steps; None for a walk streamed to disk, whose
    trajectory is out/trajectory.npz)."""

    spec: WalkSpec
    summary: dict
    result: WalkResult | None

    @property
    def completed(self) -> bool:
        return bool(self.summary["completed"])

    @property
    def failure(self) -> str | None:
        return self.summary["failure"]


def check_walk(spec: WalkSpec) -> Scenario:
    """Everything a walk of `spec` would refuse, checked without building a controller or
    simulating: the terrain for its steps, the spec's own gait file if it names one, and, for
    the library planners, that every ceiling and obstacle leaves a head room the crouched
    gaits pass (ValueError, a `GaitFileError` for the gait file; `GaitLibraryError` for a
    missing library file). Returns the scenario."""
    scenario = spec.terrain.build(spec.steps)
    if spec.controller.gait is not None:  # a missing or malformed gait file: GaitFileError
        spec.controller.load_gait()
    if spec.controller.gaits in LIBRARY_GAITS:
        make_planner(spec.controller.gaits, None, spec.controller.reanchor,
                     head_room=scenario.head_room(spec.steps), library=spec.controller.library)
    return scenario


class Walk:
    """A walk of `spec`, built and ready to `run`. Public parts (read them, or wrap one to
    instrument a walk): robot, gait (the nominal gait), scenario (the terrain, built once),
    controller, planner, simulator. robot, gait: reuse loaded ones (default `shared_models`);
    a spec that names its own gait file (`ControllerSpec.gait`) walks that file's gait,
    `gait` only if it was loaded from it (the same sha256).
    """

    def __init__(self, spec: WalkSpec, robot: Rabbit | None = None, gait: Gait | None = None):
        if not isinstance(spec, WalkSpec):
            raise ValueError(f"a walk is run from a WalkSpec, got {spec!r}")
        gait_file = spec.controller.gait
        if gait_file is not None and gait is not None and (
                gait.sha256 is None or not Path(gait_file).is_file()
                or gait.sha256 != file_sha256(gait_file)):
            gait = None  # not the spec's gait: the spec's file is loaded (and checked)
        shared = shared_models(gait_file) if robot is None or gait is None else None
        self.spec = spec
        self.robot = robot or shared[0]
        self.gait = gait or shared[1]
        self.scenario = spec.terrain.build(spec.steps)
        self.controller = spec.controller.build(
            self.robot, self.gait, self.scenario, spec.simulator.config.control_dt,
            spec.simulator.model_error.delay_ticks)
        self._spec_controller = self.controller  # (a replaced one is not the spec's)
        self.planner = make_planner(spec.controller.gaits, self.gait, spec.controller.reanchor,
                                    head_room=self.scenario.head_room(spec.steps),
                                    library=spec.controller.library)
        self.simulator = spec.simulator.build(self.robot, float(self.controller.torque_limit))

    @property
    def footholds(self):
        """Step k's foothold relative to its stance foot, the simulator's foothold judge
        (`terrain.Footholds.limits`), or None without footholds."""
        return None if self.scenario.footholds is None else self.scenario.footholds.limits

    def run(self, out: Path | str | None = None, progress=None,
            figures: Figures | bool = Figures.ALL, *, stop_on_interrupt: bool = True,
            notes=None) -> WalkRecord:
        """Simulate the walk; write its files into `out` (if given). progress:
        callable(StepRecord) after each impact. figures: which figures to draw into `out`
        (`Figures`, or True / False). notes: callable(str), given one line of text for each
        step the planner clamped to its gait library's grid (a warning: see
        `planner.clamp_warning`) and for each figure as it is drawn ("drawing 8 figures
        ...", then "  1/8 stick_figure.png", ...); None: silent.
        stop_on_interrupt: Ctrl-C / SIGTERM end the walk at its next tick and the partial run
        is returned and written (`stop_on_signals`); False leaves the signals alone (a
        campaign handles them itself). A walk written to `out` in the hybrid simulator
        streams its records to disk in parts (`MAX_STEPS` bounds the others)."""
        figures = Figures.of(figures)
        with self._clamp_notes(notes):
            return self._run(out, progress, figures, stop_on_interrupt, notes)

    @contextlib.contextmanager
    def _clamp_notes(self, notes):
        """While inside: the planner's clamp warnings go to `notes` (a planner without
        `on_clamp`, e.g. one replaced in Python, stays silent)."""
        if notes is None or not hasattr(self.planner, "on_clamp"):
            yield
            return
        before, self.planner.on_clamp = self.planner.on_clamp, notes
        try:
            yield
        finally:
            self.planner.on_clamp = before

    def _run(self, out, progress, figures: Figures, stop_on_interrupt: bool,
             notes) -> WalkRecord:
        spec, sim = self.spec, self.simulator
        # Only the hybrid simulator streams: a part starts from the last one's post-impact
        # state, which is the whole state of the hybrid model but not of MuJoCo's contact.
        check_steps(spec.steps, streamed=out is not None and spec.simulator.name == "hybrid",
                    simulator=spec.simulator.name)
        start_q, start_dq = self.planner.start_state()  # the planned gaits' periodic start
        q0, dq0 = ((start_q, start_dq) if spec.start is None
                   else (np.array(spec.start.q), np.array(spec.start.dq)))
        # The output directory is taken before anything runs: a bad --out fails now, and no
        # other run can write into it until this one has written its files.
        run_dir = walk_directory(out) if out is not None else None
        stopped = (lambda: sim.stop_reason is not None) if stop_on_interrupt else None
        try:
            with stop_on_signals(sim) if stop_on_interrupt else contextlib.nullcontext():
                if (run_dir is not None and spec.steps > STREAM_STEPS
                        and spec.simulator.name == "hybrid"):
                    return WalkRecord(spec, self._run_streamed(run_dir, q0, dq0, progress,
                                                               (figures, notes), stopped),
                                      None)
                start = time.perf_counter()
                result = sim.run(self.controller, q0, dq0, spec.steps, footholds=self.footholds,
                                 progress=progress, planner=self.planner)
                summary = self.summary(result, time.perf_counter() - start)
                if run_dir is not None:  # an interrupt now waits until the files are whole
                    draw = ((lambda staging: self.draw_figures(result, staging, stopped,
                                                               figures, notes))
                            if figures is not Figures.NONE else None)
                    write_outputs(result, summary, run_dir, draw, stopped)
        finally:
            if run_dir is not None:
                run_dir.release()
        return WalkRecord(spec, summary, result)

    def draw_figures(self, result: WalkResult, directory: Path, stop=None,
                     figures: Figures | bool = Figures.ALL, notes=None) -> list[Path]:
        """The walk's figures (`figures.walk.walk_figures`, all or all but the GIF: `figures`)
        drawn into `directory`; stop: callable() -> bool, asked between figures; notes:
        callable(str), a line as the drawing starts and one per figure."""
        figures = Figures.of(figures)
        if figures is Figures.NONE:
            return []
        from rabbit_cbf.figures.walk import walk_figure_set, walk_figures

        def progress(name: str, number: int, total: int) -> None:
            if number == 1:
                notes(f"drawing {total} figure{'s' if total > 1 else ''} ...")
            notes(f"  {number}/{total} {name}")

        drawn = walk_figure_set(self.robot, self.gait, result, self.scenario,
                                u_max=float(self.controller.torque_limit),
                                gif=figures is Figures.ALL, stop=stop)
        return walk_figures(drawn, directory, stop, None if notes is None else progress)

    def summary(self, result: WalkResult, wall: float, planner_record=None) -> dict:
        """summary.json of a finished (or stopped) walk, or of one part of a streamed one."""
        spec, ctrl = self.spec, self.controller
        summary = summarize(result, scenario=spec.terrain.scenario, controller=ctrl.name,
                            seed=spec.terrain.seed, wall_time=wall,
                            scenario_params=self.scenario.params(),
                            u_max=float(ctrl.torque_limit))
        summary["interrupted"] = self.simulator.stop_reason is not None
        # Both plants' torque limit is the controller's (`SimulatorSpec.build`).
        summary["actuator_limit_N_m"] = float(ctrl.torque_limit)
        summary["simulator"] = spec.simulator.name
        error = spec.simulator.model_error
        summary["model_error"] = None if error.is_nominal else error.record()
        summary["gaits"] = spec.controller.gaits
        # The gait file walked (the library's sha256 is in `library`): a rerun checks both.
        summary["nominal_gait"] = {"file": str(spec.controller.gait_file()),
                                   "sha256": self.gait.sha256}
        library = self.planner.library
        summary["library"] = None if library is None else library.describe()
        summary["planner"] = self.planner.record() if planner_record is None else planner_record
        summary["contact"] = contact_summary(self.robot, result)
        summary["clearance"] = head_clearance(self.robot, result, self.scenario)
        summary["constraint_violated"] = constraint_violations(summary["clearance"])
        summary["spec"] = spec.record()
        if self.controller is not self._spec_controller:
            # Replaced in Python (`Walk.controller`): the spec does not describe it.
            summary["spec"]["controller_replaced"] = True
        return summary

    def _run_streamed(self, run_dir: RunDirectory, q, dq, progress, drawing, stopped) -> dict:
        """A walk of more than `STREAM_STEPS` steps in parts of that many
        (`rabbit_cbf.runs.streaming`): every part's records go to disk as soon as it ends; the
        figures show the first part. drawing: (`Figures`, notes) of `run`. Returns the
        summary; its `steps` and `planner` lists only for at most `MAX_STEPS` steps (longer
        ones are in summary.json only)."""
        sim, ctrl, steps = self.simulator, self.controller, self.spec.steps
        figures, notes = drawing
        scratch = run_dir.scratch("stream")
        stream, merger = TrajectoryStream(scratch / "arrays"), SummaryMerger(scratch)
        figure_files: list[Path] = []
        k, t, x, previous = 0, 0.0, 0.0, None
        while True:
            n = min(STREAM_STEPS, steps - k)
            ctrl.reset_records()  # each part's controller records start afresh
            start = time.perf_counter()
            part = sim.run(ctrl, q, dq, n, footholds=self.footholds, progress=progress,
                           planner=self.planner, resume=Resume(t, x, k, previous))
            summary = self.summary(part, time.perf_counter() - start,
                                   planner_record=self.planner.drain_record())
            stream.append({"t": part.t, "q": part.q, "dq": part.dq, "u": part.u,
                           "stance_x": part.stance_x,
                           **{name: pad_rows(values, len(part.t)) for name, values
                              in part.extra.get("per_tick", {}).items()}})
            stream.append({"impact_t": part.impact_t, "impact_q": part.impact_q,
                           "impact_dq": part.impact_dq})
            if k == 0 and figures is not Figures.NONE and part.t.size:
                figure_files = self.draw_figures(part, scratch, stopped, figures, notes)
            qp_ticks = ctrl.log.outcome != NO_QP  # (io-pd's ticks solve no QP: no QP timing)
            merger.add(summary, ctrl.log.tick_s[qp_ticks], ctrl.log.solve_s[qp_ticks],
                       t_first=float(part.t[0]) if part.t.size else None,
                       t_last=float(part.t[-1]) if part.t.size else None)
            if not part.completed or k + n >= steps:
                break
            # The next part starts where this one's last impact left the robot.
            post = sim.reset(part.impact_q[-1], part.impact_dq[-1])
            q, dq = post.q, post.dq
            previous = part.steps[-1].step_length
            x = part.stance_x[-1] + previous
            t = float(part.impact_t[-1])
            k += n
            del part
        summary = merger.summary
        if stopped is not None and stopped():
            summary["interrupted"] = True  # (also when it came while the figures were drawn)
        summary["streamed"] = {"parts_of_steps": STREAM_STEPS,
                               "steps_recorded": merger.steps.count,
                               "figures_show_steps": min(STREAM_STEPS, steps)}

        def write_files(staging: Path) -> list[Path]:
            written = [stream.write_npz(staging / "trajectory.npz")]
            for path in figure_files:
                written.append(Path(path).replace(staging / Path(path).name))
            return written

        if merger.steps.count <= MAX_STEPS:  # small enough to hand back whole
            summary["steps"], summary["planner"] = merger.steps.read(), merger.planner.read()
        # (summary.json's lists are spliced from disk either way: `SummaryMerger.write_summary`)
        run_dir.publish(summary, write_files, write_summary=merger.write_summary)
        return summary


def run(spec: WalkSpec, out: Path | str | None = None, progress=None,
        figures: Figures | bool = Figures.ALL, notes=None) -> WalkRecord:
    """Build the walk of `spec` and run it (`Walk(spec).run(out, progress, figures,
    notes=notes)`): simulate it and, with `out`, write its files there (figures: `Figures`:
    ALL, NO_GIF or NONE; True / False for ALL / NONE). Returns its `WalkRecord`."""
    return Walk(spec).run(out, progress, figures, notes=notes)


@contextlib.contextmanager
def stop_on_signals(sim):
    """While inside: SIGINT (Ctrl-C) and SIGTERM ask `sim` to stop at its next tick
    (`request_stop`), so the walk ends as "interrupted at step k, t = ..." and its partial
    run is written whole. A second Ctrl-C interrupts at once (KeyboardInterrupt). Only in the
    main thread, and not where SIGINT is ignored (a campaign's worker processes: the
    campaign handles the interrupt)."""
    if (threading.current_thread() is not threading.main_thread()
            or signal.getsignal(signal.SIGINT) is signal.SIG_IGN):
        yield
        return

    def handler(signum, frame):
        if sim.stop_reason is not None and signum == signal.SIGINT:
            raise KeyboardInterrupt
        sim.request_stop(signal.Signals(signum).name)

    previous = {s: signal.signal(s, handler) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield
    finally:
        for s, h in previous.items():
            signal.signal(s, h)


WALK_FILES = ("trajectory.npz", "stick_figure.png", "joints_torques.png", "phase_portrait.png",
              "head_constraint.png", "barriers.png", "step_lengths.png", "footholds_5_steps.png",
              "walk.gif")
"""Every file besides summary.json a walk can write (`figures.walk.walk_figures` names the
figures): an older run's are cleared from a reused directory."""


OPEN_FIRST = (("head_constraint.png", "the head under the ceiling / around the obstacle"),
              ("step_lengths.png", "each step's length against its foothold"),
              ("stick_figure.png", "the walk as stick figures, step by step"))
"""The figure a walk's reader opens first, in order of preference (the first one written),
with what it shows."""


def first_figure(files) -> tuple[str, str] | None:
    """(file name, what it shows) of the figure among `files` (summary.json's `files`) to
    open first (`OPEN_FIRST`), or None (no figures)."""
    names = {Path(f).name for f in files}
    return next(((name, what) for name, what in OPEN_FIRST if name in names), None)


def write_outputs(result: WalkResult, summary: dict, out, draw=None, stop=None) -> list[Path]:
    """Write summary.json, trajectory.npz and the figures into `out`: a path (locked for the
    writing) or a `RunDirectory` already held (`rabbit_cbf.files.outputs`: the previous run's
    files cleared, every file renamed into place whole, summary.json last, listing them in
    `files`). draw: callable(directory) -> [paths] drawing the figures there (None: none;
    `Walk.draw_figures`). stop: callable() -> bool (an interrupt arrived): summary
    ["interrupted"] true (the figures stop at once, and the run is written with those drawn
    so far)."""
    per_tick = {name: pad_rows(values, len(result.t))  # qp_outcome, qp_slack, clf_V, ...
                for name, values in result.extra.get("per_tick", {}).items()}

    def write_files(staging: Path) -> list[Path]:
        path = staging / "trajectory.npz"
        np.savez_compressed(path, t=result.t, q=result.q, dq=result.dq, u=result.u,
                            stance_x=result.stance_x, impact_t=result.impact_t,
                            impact_q=result.impact_q, impact_dq=result.impact_dq, **per_tick)
        written = [path]
        if draw is not None and result.t.size:
            written += draw(staging)
        if stop is not None and stop():
            summary["interrupted"] = True  # (the walk itself may have completed)
        return written

    if isinstance(out, RunDirectory):
        return out.publish(summary, write_files)
    with walk_directory(out) as run:
        return run.publish(summary, write_files)


def walk_directory(out) -> RunDirectory:
    """`out` taken for a walk (`outputs.RunDirectory`: its record summary.json, its outputs
    `WALK_FILES`)."""
    return RunDirectory(out, record=SUMMARY_NAME, outputs=WALK_FILES)

