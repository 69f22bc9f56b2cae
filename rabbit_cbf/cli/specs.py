"""The run-spec options of walk, campaign and step-lengths: adding the terrain, controller,
simulator and model-error option groups to a parser (`rabbit_cbf.options.add_options`), and
building the `TerrainSpec`, `ControllerSpec`, `SimulatorSpec` and `ModelError` back from the
parsed arguments."""

from __future__ import annotations


def add_terrain_options(parser, skip=(), **changes) -> None:
    """The `TerrainSpec` options (skip: fields the command sets itself; changes: per field,
    argparse settings that replace the defaults)."""
    from rabbit_cbf.options import add_options
    from rabbit_cbf.runs import TerrainSpec

    add_options(parser, TerrainSpec, skip, **changes)


def add_simulator_options(parser) -> None:
    """The `SimulatorSpec` options and, in their own group, the `ModelError` options."""
    from rabbit_cbf.options import add_options
    from rabbit_cbf.runs import SimulatorSpec
    from rabbit_cbf.sim.model_error import ModelError

    add_options(parser, SimulatorSpec)
    add_options(parser.add_argument_group("model error (the simulated robot differs from the "
                                          "controller's model)"), ModelError)


def add_controller_options(parser) -> None:
    """The `ControllerSpec` options."""
    from rabbit_cbf.options import add_options
    from rabbit_cbf.runs import ControllerSpec

    add_options(parser, ControllerSpec)


def controller_spec(args):
    """The ControllerSpec of walk's, campaign's and step-lengths' controller options."""
    from rabbit_cbf.options import from_args
    from rabbit_cbf.runs import ControllerSpec

    return ControllerSpec(**from_args(args, ControllerSpec))


def model_error(args):
    """The `sim.model_error.ModelError` of walk's and campaign's model-error options (its noise
    drawn from the walk's seed)."""
    from rabbit_cbf.options import from_args
    from rabbit_cbf.sim.model_error import ModelError

    return ModelError(**from_args(args, ModelError), noise_seed=getattr(args, "seed", 0) or 0)


def terrain_spec(args, **fixed):
    """The TerrainSpec of walk's and campaign's terrain options (fixed: fields the command
    sets itself)."""
    from rabbit_cbf.options import from_args
    from rabbit_cbf.runs import TerrainSpec

    values = {**from_args(args, TerrainSpec), **fixed}
    steps = values.get("ceiling_steps")
    if steps is not None:  # --ceiling-steps K ... or one random:N
        randoms = [k for k in steps if isinstance(k, str)]
        if randoms and len(steps) > 1:
            raise ValueError(f"--ceiling-steps takes step indices or one random:N, got "
                             f"{' '.join(map(str, steps))}")
        values["ceiling_steps"] = randoms[0] if randoms else tuple(steps)
    return TerrainSpec(**values)


def simulator_spec(args):
    """The SimulatorSpec of walk's and campaign's simulator and model-error options."""
    from rabbit_cbf.options import from_args
    from rabbit_cbf.runs import SimulatorSpec

    return SimulatorSpec(**from_args(args, SimulatorSpec), model_error=model_error(args))

