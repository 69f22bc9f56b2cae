"""Every default and range written once: the command line's options, their help and the
defaults it states come from the spec fields' metadata (`rabbit_cbf.options`), and the
defaults it states are the ones the specs really fill in."""

from __future__ import annotations

import contextlib
import dataclasses
import io
import re

import pytest

from rabbit_cbf.cli import build_parser
from rabbit_cbf.options import cli_fields, dest, help_text, shown_default
from rabbit_cbf.runs import ControllerSpec, SimulatorSpec, TerrainSpec, Walk, WalkSpec
from rabbit_cbf.sim.model_error import ModelError

SPECS = (TerrainSpec, ControllerSpec, SimulatorSpec, ModelError)
NOT_ON_THE_COMMAND_LINE = {
    (SimulatorSpec, "config"): "SimConfig: the 1 ms tick and RK4 substeps (Python API)",
    (SimulatorSpec, "model_error"): "its own fields are options",
    (ModelError, "noise_dq"): "--noise Q_STD DQ_STD sets it with noise_q",
    (ModelError, "noise_seed"): "the walk's --seed (a campaign: each run's seed)",
}


def option_strings(command: str) -> set[str]:
    """Every option string of `rabbit-cbf <command>`."""
    sub = next(a for a in build_parser()._actions if a.choices and command in a.choices)
    return {o for action in sub.choices[command]._actions for o in action.option_strings}


def command_help(command: str) -> str:
    """`rabbit-cbf <command> --help`, whitespace folded (`fold`)."""
    out = io.StringIO()
    with contextlib.redirect_stdout(out), pytest.raises(SystemExit):
        build_parser().parse_args([command, "--help"])
    return fold(out.getvalue())


def fold(text: str) -> str:
    """Whitespace as single spaces, none after a hyphen (argparse may wrap a line there,
    inside a name such as momentum-friction)."""
    return re.sub(r"-\s+", "-", re.sub(r"\s+", " ", text))


def test_every_spec_field_is_an_option_or_says_why_not():
    for spec in SPECS:
        on_cli = {f.name for f in cli_fields(spec)}
        for f in dataclasses.fields(spec):
            assert f.name in on_cli or (spec, f.name) in NOT_ON_THE_COMMAND_LINE, \
                f"{spec.__name__}.{f.name} has no command-line option"


@pytest.mark.parametrize("command", ["walk", "campaign"])
def test_the_help_is_the_spec_fields_own(command):
    text = command_help(command)
    skipped = {"campaign": {"seed"}}.get(command, set())
    for spec in SPECS:
        for f in cli_fields(spec):
            if f.name in skipped:  # (its flag may still be named in another's help)
                assert f.metadata["cli"]["flag"] not in option_strings(command)
                continue
            cli = f.metadata["cli"]
            assert cli["flag"] in text, cli["flag"]
            if command == "walk" or f.name != "scenario":
                assert fold(help_text(f)).replace("%%", "%") in text, cli["flag"]


def test_the_defaults_the_help_states_are_the_ones_the_specs_fill_in():
    shown = {(spec, f.name): shown_default(f) for spec in SPECS for f in cli_fields(spec)}
    footholds = TerrainSpec("footholds")
    for name in ("min_step", "max_step", "width"):
        assert shown[TerrainSpec, name] == f"{getattr(footholds, name):g}"
    assert shown[TerrainSpec, "seed"] == str(footholds.seed)
    assert shown[TerrainSpec, "scenario"] == TerrainSpec().scenario
    ceiling = TerrainSpec("ceiling").ceiling(10)
    assert shown[TerrainSpec, "ceiling_height"] == f"{ceiling.height:g}"
    assert shown[TerrainSpec, "ceiling_steps"] == " ".join(map(str, ceiling.steps))
    obstacle = TerrainSpec("obstacle").obstacle()
    assert shown[TerrainSpec, "obstacle_center"] == \
        f"{obstacle.x:g} {obstacle.z + obstacle.radius:g}"
    assert shown[TerrainSpec, "obstacle_radius"] == f"{obstacle.radius:g}"
    walk = Walk(WalkSpec(controller=ControllerSpec("clf-qp"), steps=1))
    assert shown[ControllerSpec, "torque_limit"] == f"{walk.controller.torque_limit:g}"
    assert shown[ControllerSpec, "qp_backend"] == walk.controller.report()["backend"]
    assert shown[SimulatorSpec, "name"] == SimulatorSpec().name
    error = ModelError()
    assert shown[ModelError, "noise_q"] == f"{error.noise_q:g} {error.noise_dq:g}"
    for name in ("mass_scale", "friction_scale", "delay_ticks", "torso_com_shift"):
        assert shown[ModelError, name] == f"{getattr(error, name):g}"


def test_options_not_given_leave_the_specs_defaults():
    args = build_parser().parse_args(["walk", "--out", "x"])
    from rabbit_cbf.cli.specs import controller_spec, model_error, terrain_spec

    assert terrain_spec(args) == TerrainSpec()
    assert controller_spec(args) == ControllerSpec()
    assert model_error(args) == ModelError()
    args = build_parser().parse_args(["walk", "--noise", "0.001", "0.02", "--controller",
                                      "clf-qp", "--simulator", "mujoco", "--out", "x"])
    assert (args.controller, args.simulator) == ("clf-qp", "mujoco")
    assert model_error(args) == ModelError(noise_q=0.001, noise_dq=0.02)
    assert {dest(f) for spec in (ControllerSpec, SimulatorSpec) for f in cli_fields(spec)
            } >= {"controller", "simulator"}
