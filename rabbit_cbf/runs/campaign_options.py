"""The options of a recorded campaign (campaign.json's `spec`) against the defaults, for the
titles and tables that must say what a campaign changed (`changed_options`: "mass x1.1",
"gaits nominal", ...) and for plotting a result against an option that varies across
campaigns (`option_value`).

Every option is read from the spec classes' own fields and their command-line metadata
(`rabbit_cbf.options.option`): its name is its flag without the dashes ("mass-scale"), its
default the field's (or, for a field whose None means "the default", the default its help
states), so no default is written twice. The campaign's steps default to
`campaign.CAMPAIGN_STEPS`, its controller and gaits to the footholds scenario's.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

from rabbit_cbf.options import cli_fields
from rabbit_cbf.runs import ControllerSpec, SimulatorSpec, TerrainSpec
from rabbit_cbf.runs.campaign import CAMPAIGN_SCENARIOS, CAMPAIGN_STEPS
from rabbit_cbf.sim.model_error import ModelError
from rabbit_model import state as st

FLAG_ACTIONS = ("store_true", "store_false")
"""Options that are a bare flag (--no-reanchor): named without a value."""
NOT_OPTIONS = ("scenario", "seed")
"""TerrainSpec fields a campaign sets itself (footholds, one seed per run)."""
RECORD_KEYS = {(ControllerSpec, "name"): "controller", (SimulatorSpec, "name"): "simulator"}
"""Spec fields recorded in campaign.json's `spec` under another name."""
PER_NAME_ERRORS = {"link_mass_scale": (st.BODY_LINKS, "mass"),
                   "joint_friction_scale": (st.JOINTS, "friction")}
"""`ModelError` fields recorded as {name: scale}: one option each name ("femur-mass-scale",
labelled "femur mass x1.2")."""


@dataclass(frozen=True)
class CampaignOption:
    """One option of a recorded campaign. name: its flag without the dashes ("mass-scale").
    value: as recorded (lists for tuples; None: not given). default: what a campaign that
    does not give it records. shown: the value None stands for (the help's default, e.g. the
    torque limit's 150 N m), or None. action: argparse's (store_true / store_false: a flag)."""

    name: str
    value: object
    default: object
    shown: object = None
    action: str | None = None

    @property
    def differs(self) -> bool:
        return self.value is not None and self.value != self.default

    @property
    def effective(self):
        """The value the campaign ran with: the recorded one, else the one None stands for."""
        return self.shown if self.value is None else self.value

    @property
    def label(self) -> str:
        """How a title or a table names the option: "mass x1.1" (a scale), "no reanchor"
        (a flag), "gaits nominal", "noise 0.001 0.01"."""
        words = self.name.replace("-", " ")
        if self.action in FLAG_ACTIONS:
            return words
        if self.name.endswith("-scale"):
            return f"{words[:-len(' scale')]} x{_text(self.value)}"
        return f"{words} {_text(self.value)}"


SHOWN_VALUES = 6
"""A list option (--spacings) longer than this is named by its first values and its count."""


def _text(value) -> str:
    if isinstance(value, (list, tuple)):
        if len(value) > SHOWN_VALUES:
            return " ".join(_text(v) for v in value[:3]) + f" ... ({len(value)} values)"
        return " ".join(_text(v) for v in value)
    return f"{value:g}" if isinstance(value, float) else str(value)


def _plain(value):
    """Tuples as the record's lists (JSON has no tuples)."""
    return [_plain(v) for v in value] if isinstance(value, (list, tuple)) else value


def _shown(cli: dict, field: dataclasses.Field):
    """The default a field's help states (its `shown`), as a value; None if it states none."""
    from rabbit_cbf.options import FIELD_DEFAULT, NOT_SHOWN

    shown = cli["shown"]
    if shown is NOT_SHOWN:
        return None
    if shown is FIELD_DEFAULT:
        return _plain(field.default)
    return _plain(shown() if callable(shown) else shown)


def _field_options(spec_class, default_spec, recorded: dict, skip=()) -> list[CampaignOption]:
    """The options of `spec_class`'s fields: recorded values from `recorded` (a dict: the
    spec record, or its model_error), defaults from `default_spec` (an instance)."""
    found = []
    for f in cli_fields(spec_class):
        if f.name in skip:
            continue
        cli = f.metadata["cli"]
        key = RECORD_KEYS.get((spec_class, f.name), f.name)
        names = cli["pair"] or (f.name,)
        value = [recorded.get(n) for n in names] if cli["pair"] else recorded.get(key)
        default = [getattr(default_spec, n) for n in names] if cli["pair"] else getattr(
            default_spec, f.name)
        shown = _shown(cli, f)
        if cli["pair"]:
            value = None if all(v is None for v in value) else value
            shown = default  # (the help shows the pair's defaults)
        found.append(CampaignOption(cli["flag"].lstrip("-"), _plain(value), _plain(default),
                                    _plain(shown), cli.get("action")))
    return found


def campaign_options(spec: dict) -> list[CampaignOption]:
    """Every option of the campaign whose campaign.json `spec` is `spec`, in the command
    line's order (terrain, steps, controller, simulator, model error), defaults included.
    The library is named by its file (a shipped library by its name: "wide"); the barrier
    gains are the overrides of the recorded gaits' defaults, one option each."""
    from rabbit_cbf.control.barriers import default_gains
    from rabbit_cbf.gaits.library import LIBRARY_FILES, library_file
    from rabbit_cbf.gaits.planner import LIBRARY_GAITS

    terrain = TerrainSpec(CAMPAIGN_SCENARIOS[0])
    controller = ControllerSpec().resolve(CAMPAIGN_SCENARIOS[0])
    found = _field_options(TerrainSpec, terrain, spec, skip=NOT_OPTIONS)
    spacings = spec.get("spacings")  # (--spacings: the steps default to one per spacing)
    found.append(CampaignOption("steps", spec.get("steps"),
                                CAMPAIGN_STEPS if not spacings else len(spacings)))
    for option in _field_options(ControllerSpec, controller, spec,
                                 skip=("library", "barrier_gains")):
        if option.name == "qp-backend":  # the record fills the default backend in
            option = dataclasses.replace(option, default=option.shown)
        if option.name == "estimator" and option.value is None:
            option = dataclasses.replace(option, value="none")  # recorded before estimators
        found.append(option)
    library = spec.get("library")
    if isinstance(library, dict) and spec.get("gaits") in LIBRARY_GAITS:
        names = {path.name: name for name, (path, _) in LIBRARY_FILES.items()}
        default_file = library_file(None)[0].name
        found.append(CampaignOption("library", names.get(library.get("file"),
                                                         library.get("file")),
                                    names[default_file]))
    gains = spec.get("barrier_gains")
    if isinstance(gains, dict) and spec.get("gaits") is not None:
        base = dataclasses.asdict(default_gains(spec["gaits"]))
        found.extend(CampaignOption("barrier-gain", f"{name}={value:g}", f"{name}={base[name]:g}")
                     for name, value in gains.items()
                     if name in base and value != base[name])
    found.extend(_field_options(SimulatorSpec, SimulatorSpec(), spec))
    error = spec.get("model_error")
    error = error if isinstance(error, dict) else {}
    found.extend(_field_options(ModelError, ModelError(), error, skip=PER_NAME_ERRORS))
    for field, (names, what) in PER_NAME_ERRORS.items():  # one option per link or joint
        scales = error.get(field) or {}
        found.extend(CampaignOption(f"{name}-{what}-scale", scales.get(name), 1.0, 1.0)
                     for name in names)
    return found


def changed_options(spec: dict) -> list[str]:
    """The labels of the options that differ from the defaults (`CampaignOption.label`),
    e.g. ["gaits nominal", "width 0.02"]; [] for a campaign with every default."""
    return [option.label for option in campaign_options(spec) if option.differs]


def option_names(spec: dict) -> list[str]:
    """The names `option_value` knows (each option once)."""
    return list(dict.fromkeys(option.name for option in campaign_options(spec)
                              if option.name != "barrier-gain"))


def option_value(spec: dict, name: str):
    """The value the campaign ran option `name` with (`CampaignOption.effective`: the
    default filled in), e.g. option_value(spec, "mass-scale") == 1.1. ValueError naming the
    options if `name` is none of them."""
    for option in campaign_options(spec):
        if option.name == name and name != "barrier-gain":
            return option.effective
    raise ValueError(f"{name!r} is not a campaign option; choose one of "
                     f"{', '.join(option_names(spec))}")
