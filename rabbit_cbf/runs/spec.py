"""One spec per walk: `WalkSpec(terrain, controller, simulator, steps, start)`, frozen, checked
on construction, serialised whole into summary.json (`record`) and back (`from_record`,
`from_summary`), so a recorded walk reruns itself bit for bit.

    from rabbit_cbf.runs import ControllerSpec, TerrainSpec, WalkSpec, run
    record = run(WalkSpec(TerrainSpec("footholds", seed=0), ControllerSpec("clf-cbf-qp"),
                          steps=30), out="out/footholds")
"""

from __future__ import annotations

import dataclasses
import json
import math
import numbers
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from rabbit_model import parameters as par
from rabbit_model import state as st
from rabbit_cbf.control import CONTROLLERS
from rabbit_cbf.control.estimators import ESTIMATORS, Estimation
from rabbit_cbf.gaits.gait import Gait, file_sha256
from rabbit_cbf.gaits.planner import GAIT_CHOICES, LIBRARY_GAITS
from rabbit_cbf.control.qp import BACKENDS as QP_BACKENDS
from rabbit_cbf.control.qp import DEFAULT_BACKEND as QP_DEFAULT_BACKEND
from rabbit_cbf.model.robot import Rabbit
from rabbit_cbf.options import FIELD_DEFAULT, gain, option
from rabbit_cbf.runs.terrain_spec import SCENARIOS, TerrainSpec
from rabbit_cbf.sim.hybrid import HybridSimulator
from rabbit_cbf.sim.loop import SimConfig
from rabbit_cbf.sim.model_error import ModelError
from rabbit_cbf.terrain import Scenario

DEFAULT_CONTROLLER = {"nominal": "io-pd", "footholds": "clf-cbf-qp", "ceiling": "clf-cbf-qp",
                      "obstacle": "clf-cbf-qp"}
"""The controller of each scenario when none is given: the nominal gait needs no barriers."""
DEFAULT_GAITS = {"nominal": "nominal", "footholds": "library", "ceiling": "library",
                 "obstacle": "library"}
"""The step planner of each scenario when none is given (`rabbit_cbf.gaits.planner`): footholds ask
for a different step length every step, and a ceiling or an obstacle for crouched steps under
it, which the gait library (and its crouched families) plan for; the nominal scenario walks
the nominal gait's 0.45 m steps."""
DEFAULT_ESTIMATOR = {"nominal": "none", "footholds": "momentum-friction-torso",
                     "ceiling": "none", "obstacle": "none"}
"""The estimator of each scenario's QP controllers when none is given (io-pd has none): the
momentum observer, the friction's identification and the torso's inertia for the planner
over footholds, where it was measured to help without hurting (docs/results.md, the
robustness table); none elsewhere."""

def _checked_gains(gains) -> tuple:
    """barrier_gains as ((name, float), ...), or a ValueError naming the gain that is not a
    (name, finite number) pair."""
    try:
        pairs = list(dict(gains).items())
    except (TypeError, ValueError):
        raise ValueError(f"barrier_gains must be (name, value) pairs or a dict, got "
                         f"{gains!r}") from None
    checked = []
    for name, value in pairs:
        if not isinstance(name, str):
            raise ValueError(f"a barrier gain's name must be a string, got {name!r}")
        if isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Real) \
                or not math.isfinite(value):
            raise ValueError(f"barrier gain {name} must be a finite number, got {value!r}")
        checked.append((name, float(value)))
    return tuple(checked)


@dataclass(frozen=True)
class ControllerSpec:
    """The controller of a walk and the gaits it tracks; checked on construction.

    name: one of `CONTROLLERS`, or None: the scenario's `DEFAULT_CONTROLLER`.
    gaits: the step planner, one of `rabbit_cbf.gaits.planner.GAIT_CHOICES` ("library": the gait
        library with one-step preview; "nominal": the paper's single gait for every step), or
        None: the scenario's `DEFAULT_GAITS`.
    torque_limit: N m, the controller's symmetric torque limit, or None: the controller's own
        default. summary.json's u_max is read back from the built controller.
    gait: nominal gaits: a gait file's path (`gait_file`, `load_gait`), or None: the shipped
        nominal gait.
    `resolve(scenario)` fills the scenario's defaults in.
    """

    name: str | None = field(default=None, metadata=option(
        "--controller", "the controller; default: io-pd for nominal, clf-cbf-qp for the other "
        "scenarios", choices=sorted(CONTROLLERS), dest="controller"))
    gaits: str | None = field(default=None, metadata=option(
        "--gaits", "the gait of each step: 'library' (the gait library, one-step preview of "
        "the next foothold, crouched under a ceiling or an obstacle) or 'nominal' (the "
        "paper's one gait for every step); default: nominal for the nominal scenario, else "
        "library; 'library-periodic' (an ablation): the library's periodic gait of the next "
        "step alone", choices=GAIT_CHOICES))
    torque_limit: float | None = field(default=None, metadata=option(
        "--torque-limit", "N m, the symmetric actuator limit of the controller and of both "
        "plants", shown=lambda: par.TORQUE_LIMIT, type=float, metavar="N_M"))
    reanchor: bool = field(default=True, metadata=option(
        "--no-reanchor", "ablation: do not re-anchor each step's outputs on its actual "
        "post-impact state", action="store_false"))
    """Re-anchor each step's outputs on its actual post-impact state (the library planner's
    and the clf-cbf-qp's); False is the "no re-anchoring" ablation."""
    barrier_gains: tuple = field(default=(), metadata=option(
        "--barrier-gain", "clf-cbf-qp: override one BarrierGains field (repeatable), e.g. "
        "far_gamma_b=100", type=gain, action="append", metavar="NAME=VALUE"))
    """clf-cbf-qp: ((name, value), ...) overriding `rabbit_cbf.control.barriers.BarrierGains` fields
    (and the gaits' defaults, `barriers.LIBRARY_GAINS` for library gaits)."""
    foothold_barriers: bool = field(default=True, metadata=option(
        "--no-foothold-barriers", "clf-cbf-qp: leave the foothold barrier rows out (an "
        "ablation)", action="store_false"))
    """clf-cbf-qp: False leaves the foothold barrier rows out (the contact, clearance and
    torque rows stay; the simulator still checks every landing)."""
    qp_backend: str | None = field(default=None, metadata=option(
        "--qp-backend", "clf-qp, clf-cbf-qp: the QP solver (daqp: the dual active-set "
        "solver)", shown=QP_DEFAULT_BACKEND, choices=QP_BACKENDS))
    """clf-qp, clf-cbf-qp: the QP solver, one of `rabbit_cbf.control.qp.BACKENDS` (None: the default,
    Clarabel)."""
    library: str | None = field(default=None, metadata=option(
        "--library", "library gaits: the gait library, 'standard' (step lengths 0.20-0.65 m) "
        "or 'wide' (0.15-0.75 m, for spacings beyond the paper's), or a library file built "
        "by python -m gaitopt.library --grid A:B --out PATH", shown="standard",
        metavar="NAME|PATH"))
    """Library gaits: the gait library, a name of `rabbit_cbf.gaits.library.LIBRARY_FILES`
    ("standard": 0.20-0.65 m, "wide": 0.15-0.75 m) or a library file's path; None: the
    standard one."""
    estimator: str | None = field(default=None, metadata=option(
        "--estimator", "clf-qp, clf-cbf-qp: what the controller estimates of the robot its "
        "model lacks: none, momentum (a generalized-momentum observer of the unmodelled "
        "joint torques, added to the QP's model), momentum-friction (also the joints' "
        "friction coefficients, identified from the observer's residual into the model), "
        "momentum-friction-torso (also the torso's inertia about the hip, for the library "
        "planner, which scales the torso's swing by it) or momentum-params (experimental: the "
        "friction and the torso's mass, COM and inertia in the QP's model); default: "
        "momentum-friction-torso for footholds, none for the other scenarios",
        choices=ESTIMATORS))
    """clf-qp, clf-cbf-qp: one of `rabbit_cbf.control.estimators.ESTIMATORS`; None: the
    scenario's `DEFAULT_ESTIMATOR` (`resolve`)."""
    predict_delay: bool = field(default=False, metadata=option(
        "--predict-delay", "clf-qp, clf-cbf-qp: compute each torque for the state it will act "
        "on, predicted over the plant's input delay (--delay-ticks) with the torques already "
        "sent", action="store_true"))
    gait: str | None = field(default=None, metadata=option(
        "--gait", "nominal gaits: the gait file of every step, designed by python -m "
        "gaitopt.design --step-length L --out PATH", shown="the shipped "
        "rabbit_cbf/gaits/nominal.json, built by make gait", metavar="PATH"))
    """Nominal gaits: the gait file every step walks (`Gait.load`; written by `python -m
    gaitopt.design --step-length L --out PATH`), kept as an absolute path (a rerun from
    another directory reads the same file); None: the shipped nominal gait (`make gait`). The
    library gaits plan every step from their library (its periodic gaits are the library's
    own), so they refuse a gait file."""

    def __post_init__(self):
        for name, choices in (("name", sorted(CONTROLLERS)), ("gaits", list(GAIT_CHOICES))):
            value = getattr(self, name)
            if value is not None and (not isinstance(value, str) or value not in choices):
                what = "controller" if name == "name" else "gaits"
                raise ValueError(f"unknown {what} {value!r}; choose from {choices}")
        for name in ("reanchor", "foothold_barriers"):
            if not isinstance(getattr(self, name), (bool, np.bool_)):
                raise ValueError(f"{name} must be True or False, got {getattr(self, name)!r}")
            object.__setattr__(self, name, bool(getattr(self, name)))
        if self.estimator is not None and self.estimator not in ESTIMATORS:
            raise ValueError(f"unknown estimator {self.estimator!r}; choose from "
                             f"{list(ESTIMATORS)}")
        if not isinstance(self.predict_delay, (bool, np.bool_)):
            raise ValueError(f"predict_delay must be True or False, got "
                             f"{self.predict_delay!r}")
        object.__setattr__(self, "predict_delay", bool(self.predict_delay))
        if self.name == "io-pd" and (self.estimator not in (None, "none")
                                     or self.predict_delay):
            raise ValueError("io-pd has no model to add an estimate to: --estimator and "
                             "--predict-delay are options of clf-qp and clf-cbf-qp")
        if self.qp_backend is not None and not isinstance(self.qp_backend, str):
            raise ValueError(f"qp_backend must be a backend name, got {self.qp_backend!r}")
        if self.library is not None and not isinstance(self.library, (str, Path)):
            raise ValueError(f"library must be a library name or a file path, got "
                             f"{self.library!r}")
        if self.torque_limit is not None:
            limit = self.torque_limit
            if (isinstance(limit, bool) or not isinstance(limit, (int, float, np.floating))
                    or not (math.isfinite(limit) and limit > 0)):
                raise ValueError(f"torque_limit must be a finite number > 0 N m, got {limit!r}")
            object.__setattr__(self, "torque_limit", float(limit))
        object.__setattr__(self, "barrier_gains", _checked_gains(self.barrier_gains))
        if (self.barrier_gains or not self.foothold_barriers) and self.name not in (
                None, "clf-cbf-qp"):
            raise ValueError(f"barrier gains and foothold_barriers are options of the "
                             f"clf-cbf-qp controller, not of {self.name} (with no controller "
                             f"given, a scenario's default: io-pd for nominal); choose "
                             f"clf-cbf-qp or drop them")
        if self.qp_backend is not None:
            from rabbit_cbf.control.qp import BACKENDS

            if self.qp_backend not in BACKENDS:
                raise ValueError(f"unknown QP backend {self.qp_backend!r}; choose from "
                                 f"{list(BACKENDS)}")
            if self.name == "io-pd":
                raise ValueError("io-pd solves no QP: a QP backend (--qp-backend) is an option "
                                 "of clf-qp and clf-cbf-qp")
        if self.gait is not None:
            if not isinstance(self.gait, (str, Path)) or not str(self.gait):
                raise ValueError(f"gait must be a gait file's path, got {self.gait!r}")
            object.__setattr__(self, "gait", str(Path(self.gait).expanduser().absolute()))
            if self.gaits in LIBRARY_GAITS:
                # (resolve() comes here too, with a scenario's default gaits filled in.)
                raise ValueError(f"a gait file (--gait {self.gait}) is the gait of every step "
                                 f"of the nominal gaits; the {self.gaits} gaits (every "
                                 f"scenario's default but nominal's) plan each step from the "
                                 f"gait library (--library); give --gaits nominal, or drop "
                                 f"--gait")
        if self.library is not None:
            object.__setattr__(self, "library", str(self.library))
            if self.gaits is not None and self.gaits not in LIBRARY_GAITS:
                # (resolve() comes here too, with a scenario's default gaits filled in.)
                raise ValueError(f"a gait library (--library {self.library}) is an option of "
                                 f"the library gaits {list(LIBRARY_GAITS)}, not of "
                                 f"{self.gaits} gaits (nominal is the nominal scenario's "
                                 f"default); give --gaits library, or drop --library")
        self.gains()  # unknown names or bad values are refused now

    def gait_file(self) -> Path:
        """The nominal gait's file: `gait`, or the shipped one (`gait.GAITS_DIR /
        gait.NOMINAL_FILE`)."""
        if self.gait is not None:
            return Path(self.gait)
        from rabbit_cbf.gaits import gait as shipped  # (read now: tests move the gaits' folder)

        return shipped.GAITS_DIR / shipped.NOMINAL_FILE

    def load_gait(self) -> Gait:
        """The nominal gait (`Gait.load(gait_file())`): a missing file raises
        `MissingGaitFile`, a malformed one or one built for another model `GaitFileError`
        (both ValueErrors, naming the file and the command that rebuilds it)."""
        return Gait.load(self.gait_file())

    def gains(self):
        """The clf-cbf-qp's `BarrierGains`: the gaits' defaults with `barrier_gains` on top."""
        from rabbit_cbf.control.barriers import BarrierGains, default_gains

        base = dataclasses.asdict(default_gains(self.gaits))
        unknown = [k for k, _ in self.barrier_gains if k not in base]
        if unknown:
            raise ValueError(f"unknown barrier gain(s) {unknown}; choose from {sorted(base)}")
        return BarrierGains(**{**base, **dict(self.barrier_gains)})

    def resolve(self, scenario: str) -> ControllerSpec:
        """This spec with `scenario`'s default controller and gaits filled in."""
        if scenario not in SCENARIOS:
            raise ValueError(f"unknown scenario {scenario!r}; choose from {list(SCENARIOS)}")
        name = self.name or DEFAULT_CONTROLLER[scenario]
        estimator = self.estimator or ("none" if name == "io-pd"
                                       else DEFAULT_ESTIMATOR[scenario])
        spec = dataclasses.replace(self, name=name, gaits=self.gaits or DEFAULT_GAITS[scenario],
                                   estimator=estimator)
        # (replace() has re-run __post_init__'s checks on the resolved controller name.)
        if not spec.reanchor and not (spec.gaits in LIBRARY_GAITS or spec.name == "clf-cbf-qp"):
            raise ValueError(f"reanchor=False (--no-reanchor) changes nothing for {spec.name} "
                             f"with {spec.gaits} gaits (only the library planners and the "
                             f"clf-cbf-qp re-anchor); drop it")
        if not spec.foothold_barriers and scenario != "footholds":
            raise ValueError(f"foothold_barriers=False (--no-foothold-barriers) is for the "
                             f"footholds scenario; {scenario} has no footholds")
        return spec

    def build(self, robot: Rabbit, gait: Gait, scenario: Scenario | None = None,
              control_dt: float = 1e-3, delay_ticks: int = 0):
        """The controller (name must be resolved), with the scenario's barriers. control_dt
        (s) and delay_ticks: the simulator's tick and the plant's input delay, which the
        estimator integrates over and the delay predictor (`predict_delay`) predicts over."""
        if self.name is None:
            raise ValueError("ControllerSpec.build needs a controller name; call "
                             "resolve(scenario) first")
        options = {} if self.torque_limit is None else {"torque_limit": self.torque_limit}
        if self.qp_backend is not None and self.name != "io-pd":
            options["qp_backend"] = self.qp_backend
        if self.name != "io-pd":
            options["estimation"] = Estimation(self.estimator or "none",
                                               delay_ticks if self.predict_delay else 0,
                                               control_dt)
        if self.name == "clf-cbf-qp":  # the barriers of the scenario (and the gains)
            if scenario is not None and not self.foothold_barriers:
                scenario = dataclasses.replace(scenario, footholds=None)
            options.update(scenario=scenario, reanchor=self.reanchor, gains=self.gains())
        return CONTROLLERS[self.name](robot, gait, **options)

SIMULATORS = ("hybrid", "mujoco")
"""The simulators a walk can run in (`SimulatorSpec.build`)."""


@dataclass(frozen=True)
class SimulatorSpec:
    """The plant a walk runs in; checked on construction.

    name: one of `SIMULATORS`: "hybrid" (ours, rigid impacts) or "mujoco" (`mujoco_sim`,
        compliant contact).
    config: the simulator's options (`simulator.SimConfig`: 1 ms ticks, RK4 x 4).
    model_error: how the simulated robot differs from the controller's model
        (`sim.model_error.ModelError`: mass, payload and friction errors, measurement noise
        and its seed, input delay).
    """

    name: str = field(default="hybrid", metadata=option(
        "--simulator", "the simulator: hybrid (ours: rigid impacts, pinned stance foot) or "
        "mujoco (MuJoCo's compliant contact and friction cone, generated/rabbit.xml)",
        shown=FIELD_DEFAULT, choices=SIMULATORS, dest="simulator"))
    config: SimConfig = field(default_factory=SimConfig)
    model_error: ModelError = field(default_factory=ModelError)

    def __post_init__(self):
        if self.name not in SIMULATORS:
            raise ValueError(f"unknown simulator {self.name!r}; choose one of "
                             f"{list(SIMULATORS)}")
        if not isinstance(self.config, SimConfig):
            raise ValueError(f"config must be a SimConfig, got {self.config!r}")
        if not isinstance(self.model_error, ModelError):
            raise ValueError(f"model_error must be a ModelError, got {self.model_error!r}")

    def build(self, robot: Rabbit, actuator_limit: float):
        """The simulator: `HybridSimulator` or `mujoco_sim.MujocoSimulator` (same `run`
        interface, same `WalkResult`). actuator_limit: N m, the walk's torque limit (its
        controller's): MuJoCo's motors clip there (their ctrlrange); the hybrid plant applies
        the controller's torque, which the controller clips at the same limit."""
        if self.name == "hybrid":
            return HybridSimulator(robot, self.config, self.model_error)
        from rabbit_cbf.sim.mujoco_plant import MujocoSimulator

        return MujocoSimulator(robot, self.config, model_error=self.model_error,
                               actuator_limit=actuator_limit)

    def record(self) -> dict:
        return {"name": self.name, "config": dataclasses.asdict(self.config),
                "model_error": self.model_error.record()}

    @classmethod
    def from_record(cls, record: dict) -> SimulatorSpec:
        return cls(record["name"], SimConfig(**record["config"]),
                   ModelError(**record["model_error"]))


@dataclass(frozen=True)
class StartState:
    """A walk's initial state: q (5,) rad and dq (5,) rad/s (`state` indices), kept as
    tuples of floats (the spec is frozen and serialises exactly)."""

    q: tuple
    dq: tuple

    def __post_init__(self):
        for name in ("q", "dq"):
            values = np.asarray(getattr(self, name), dtype=float)
            if values.shape != (st.N_Q,) or not np.isfinite(values).all():
                raise ValueError(f"the start state's {name} must be {st.N_Q} finite numbers, "
                                 f"got {getattr(self, name)!r}")
            object.__setattr__(self, name, tuple(float(v) for v in values))


MAX_STREAMED_STEPS = 1_000_000
"""Steps of one walk written to an output directory at most (its records stream to disk in
parts, `rabbit_cbf.runs.streaming`; 10^6 steps are about 10 days of walking)."""
MAX_STEPS = 1000
"""Steps of a walk returned in memory (`run` without `out`) at most: the whole trajectory and
the controller's per-tick records are kept in memory. Measured (clf-cbf-qp over footholds,
peak RSS): 1.3 MB a step without figures, 1.8 MB with (20 steps 171 MB, 200 steps 498 MB), so
1000 steps peak near 2 GB. Longer studies: a campaign, or walks in parts (`start` from the
last one's end)."""


def check_steps(steps, streamed: bool = True, simulator: str = "hybrid"):
    """`steps` as given, if it is None or a whole number in [1, `MAX_STREAMED_STEPS`] (a walk
    written to an output directory streams its records, `rabbit_cbf.runs.streaming`) or, for a walk
    returned in memory (streamed=False), [1, `MAX_STEPS`]; else ValueError (a float such as
    2.5 is refused, not rounded)."""
    if steps is None:
        return None
    if isinstance(steps, bool) or not isinstance(steps, numbers.Integral):
        raise ValueError(f"steps must be a whole number >= 1, got {steps!r}")
    if streamed and not 1 <= steps <= MAX_STREAMED_STEPS:
        raise ValueError(f"steps must be in [1, {MAX_STREAMED_STEPS}], got {steps}")
    if not streamed and not 1 <= steps <= MAX_STEPS:
        if simulator != "hybrid":
            raise ValueError(f"steps must be in [1, {MAX_STEPS}] in {simulator}, got {steps}: "
                             f"its walks are held in memory (only the hybrid simulator "
                             f"streams longer walks to disk)")
        raise ValueError(f"steps must be in [1, {MAX_STEPS}] for a walk returned in memory "
                         f"(no out=), got {steps}: its whole trajectory is kept, about 2 MB "
                         f"a step; give out= and the walk streams its records to disk")
    return int(steps)




SPEC_FORMAT = "rabbit-cbf/walk-spec/1"
"""The `format` of a recorded `WalkSpec` (summary.json's `spec`)."""


@dataclass(frozen=True)
class WalkSpec:
    """Everything a walk is a function of; checked on construction.

    terrain: `TerrainSpec` (what the robot walks on). controller: `ControllerSpec`, resolved
    on construction for the terrain's scenario (its `DEFAULT_CONTROLLER` and `DEFAULT_GAITS`
    filled in). simulator: `SimulatorSpec`. steps: the number of steps (None:
    `terrain.default_steps`), in [1, `MAX_STREAMED_STEPS`] (a walk held in memory: at most
    `MAX_STEPS`, checked by `run`). start: `StartState`, or None: the planner's start state
    (the planned gaits' periodic post-impact state, stance foot at x = 0, in the middle of
    the starting foothold). The gaits are the shipped ones or the files the controller names
    (`Gait.load` of `controller.gait_file()`, the library of `controller.library`).
    """

    terrain: TerrainSpec = field(default_factory=TerrainSpec)
    controller: ControllerSpec = field(default_factory=ControllerSpec)
    simulator: SimulatorSpec = field(default_factory=SimulatorSpec)
    steps: int | None = None
    start: StartState | None = None

    def __post_init__(self):
        for name, kind in (("terrain", TerrainSpec), ("controller", ControllerSpec),
                           ("simulator", SimulatorSpec)):
            if not isinstance(getattr(self, name), kind):
                raise ValueError(f"{name} must be a {kind.__name__}, got "
                                 f"{getattr(self, name)!r}")
        if self.start is not None and not isinstance(self.start, StartState):
            raise ValueError(f"start must be a StartState or None, got {self.start!r}")
        object.__setattr__(self, "controller", self.controller.resolve(self.terrain.scenario))
        steps = self.terrain.default_steps if self.steps is None else self.steps
        object.__setattr__(self, "steps", check_steps(steps))

    def record(self) -> dict:
        """The spec as JSON-ready data (summary.json's `spec`); `from_record` reads it back."""
        controller = dataclasses.asdict(self.controller)
        controller["barrier_gains"] = dict(self.controller.barrier_gains)
        return {"format": SPEC_FORMAT, "terrain": dataclasses.asdict(self.terrain),
                "controller": controller, "simulator": self.simulator.record(),
                "steps": self.steps,
                "start": None if self.start is None else dataclasses.asdict(self.start)}

    @classmethod
    def from_record(cls, record: dict) -> WalkSpec:
        """The spec `record` (`WalkSpec.record`) was written from; ValueError if it is not
        one."""
        if not isinstance(record, dict) or record.get("format") != SPEC_FORMAT:
            raise ValueError(f"not a recorded walk spec (format {SPEC_FORMAT!r})")
        if record.get("controller_replaced"):
            raise ValueError("the walk ran a controller set in Python (Walk.controller), "
                             "which its spec does not describe; it cannot be rerun from "
                             "its record")
        try:
            terrain = TerrainSpec(**record["terrain"])
            controller = ControllerSpec(**record["controller"])
            simulator = SimulatorSpec.from_record(record["simulator"])
            start = None if record["start"] is None else StartState(**record["start"])
            return cls(terrain, controller, simulator, record["steps"], start)
        except (KeyError, TypeError) as exc:
            raise ValueError(f"a recorded walk spec that does not read back: {exc}") from None

    @classmethod
    def from_summary(cls, path: Path | str) -> WalkSpec:
        """The spec of the walk that wrote `path` (a summary.json): rerunning it gives the same
        trajectory."""
        path = Path(path)
        try:
            summary = json.loads(path.read_text())
        except (OSError, json.JSONDecodeError) as exc:
            raise ValueError(f"{path}: cannot read a walk's summary.json ({exc})") from None
        if not isinstance(summary, dict) or "spec" not in summary:
            raise ValueError(f"{path} records no walk spec (summary.json of a walk run by "
                             f"rabbit-cbf walk or run(); older runs did not record it): "
                             f"rerun it from its command line instead")
        try:
            spec = cls.from_record(summary["spec"])
        except ValueError as exc:
            raise ValueError(f"{path}: {exc}") from None
        spec.check_inputs_unchanged(summary, path)
        return spec

    def check_inputs_unchanged(self, summary: dict, path: Path) -> None:
        """Refuse (ValueError) to rerun the walk of `summary` (read from `path`) if a gait
        file it walked has changed since (its recorded sha256 against the file's now: the
        nominal gait, `summary["nominal_gait"]`, and the gait library, `summary["library"]`),
        naming the file and both hashes: the rerun would walk other gaits. Summaries written
        before these were recorded are not checked."""
        recorded = []
        if isinstance(summary.get("nominal_gait"), dict):
            recorded.append((self.controller.gait_file(), summary["nominal_gait"].get("sha256")))
        if isinstance(summary.get("library"), dict) and self.controller.gaits in LIBRARY_GAITS:
            from rabbit_cbf.gaits.library import library_file

            recorded.append((library_file(self.controller.library)[0],
                             summary["library"].get("sha256")))
        for file, sha in recorded:
            now = file_sha256(file) if Path(file).is_file() else None
            if sha is not None and now != sha:
                raise ValueError(
                    f"{path}: the walk read {file} with sha256 {sha[:12]}..., the file is "
                    f"{'gone' if now is None else f'now {now[:12]}...'}: a rerun would walk "
                    f"other gaits; restore that file, or walk afresh from the spec's options")
