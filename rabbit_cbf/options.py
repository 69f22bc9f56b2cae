"""Command-line options from the specs' fields: each field of `TerrainSpec`, `ControllerSpec`,
`SimulatorSpec` and `sim.model_error.ModelError` that the command line sets carries its flag, its
help and the default it shows in its dataclass metadata (`option`), so a default or a range
is written once, where the spec reads it; `add_options` turns them into argparse options and
`from_args` reads them back as a spec's keywords."""

from __future__ import annotations

import argparse
import dataclasses

NOT_SHOWN = object()
"""`option(shown=NOT_SHOWN)`: the help states no default (a flag, or a default that is a
choice of the scenario)."""
FIELD_DEFAULT = object()
"""`option(shown=FIELD_DEFAULT)`: the help states the field's own default."""


def option(flag: str, help: str, *, shown=NOT_SHOWN, pair=None, dest=None,
           **argparse_options) -> dict:
    """A spec field's command-line option, as dataclass metadata (`field(metadata=...)`).
    flag: "--min-step". help: what it is, with its unit. shown: the default the help states
    ("(default X)"): `FIELD_DEFAULT`, a value, or a callable returning it (read from the
    value's owner when the parser is built). pair: two field names one flag of nargs=2 sets
    (--noise Q DQ); the second field then has no option of its own. dest: the name in the
    parsed arguments (default the field's; two specs' `name` fields need their own).
    argparse_options: type, nargs, metavar, choices, action."""
    return {"cli": {"flag": flag, "help": help, "shown": shown, "pair": pair, "dest": dest,
                    **argparse_options}}


def dest(f: dataclasses.Field) -> str:
    """Where a field's option lands in the parsed arguments."""
    return f.metadata["cli"]["dest"] or f.name


def shown_default(f: dataclasses.Field, cli: dict | None = None) -> str | None:
    """The default text a field's help states, or None."""
    cli = cli or f.metadata["cli"]
    shown = cli["shown"]
    if shown is NOT_SHOWN:
        return None
    if shown is FIELD_DEFAULT:
        value = f.default
        if cli["pair"]:
            value = tuple(field_default(f.name if n == f.name else n, f) for n in cli["pair"])
    else:
        value = shown() if callable(shown) else shown
    if isinstance(value, (list, tuple)):
        return " ".join(f"{v:g}" if isinstance(v, float) else str(v) for v in value)
    return f"{value:g}" if isinstance(value, float) else str(value)


def field_default(name: str, f: dataclasses.Field):
    """The default of field `name` of the dataclass that declares `f` (a pair's partner)."""
    owner = f.metadata["cli"]["owner"]
    return {g.name: g.default for g in dataclasses.fields(owner)}[name]


def help_text(f: dataclasses.Field, cli: dict | None = None) -> str:
    cli = cli or f.metadata["cli"]
    default = shown_default(f, cli)
    return cli["help"] + ("" if default is None else f" (default {default})")


def cli_fields(spec_class) -> list[dataclasses.Field]:
    """The fields of `spec_class` with a command-line option, in declaration order."""
    found = [f for f in dataclasses.fields(spec_class) if "cli" in f.metadata]
    for f in found:
        f.metadata["cli"].setdefault("owner", spec_class)  # (a pair's partner is found there)
    return found


def add_options(parser, spec_class, skip=(), **changes) -> None:
    """Add an option per field of `spec_class` with a `cli` metadata (`option`), but those in
    `skip`; its value lands in args.<dest> (None when not given, so the spec fills its
    own default; `dest` names it). changes: {field name: {argparse option: value}} for this parser (e.g. a
    campaign's scenario choices)."""
    for f in cli_fields(spec_class):
        if f.name in skip:
            continue
        cli = {**f.metadata["cli"], **changes.get(f.name, {})}
        kwargs = {k: v for k, v in cli.items()
                  if k not in ("flag", "help", "shown", "pair", "owner", "dest")}
        if kwargs.get("action") in ("store_true", "store_false"):
            kwargs.setdefault("default", kwargs["action"] == "store_false")
        elif kwargs.get("action") == "append":
            kwargs.setdefault("default", [])
        else:
            kwargs.setdefault("default", None)
        parser.add_argument(cli["flag"], dest=dest(f), help=help_text(f, cli), **kwargs)


def from_args(args, spec_class, skip=()) -> dict:
    """The keywords of `spec_class` that `add_options` put into `args`; options not given
    (None) are left out, so the spec fills in its own defaults."""
    values = {}
    for f in cli_fields(spec_class):
        if f.name in skip or not hasattr(args, dest(f)):
            continue
        pair, value = f.metadata["cli"]["pair"], getattr(args, dest(f))
        if value is None:
            continue
        values.update(zip(pair, value) if pair else [(f.name, value)])
    return values


# --- argparse types of spec values (checked again, fully, by the specs) -----------------------
def non_negative_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer >= 0, got {text!r}") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"expected an integer >= 0, got {value}")
    return value


def ceiling_step(text: str) -> int | str:
    """--ceiling-steps: a step index >= 0, or random:N (checked by `TerrainSpec`)."""
    if text.startswith("random:"):
        return text
    try:
        return non_negative_int(text)
    except argparse.ArgumentTypeError:
        raise argparse.ArgumentTypeError(f"expected a step index >= 0 or random:N, got "
                                         f"{text!r}") from None


def gain(text: str) -> tuple[str, float]:
    """--barrier-gain NAME=VALUE."""
    name, sep, value = text.partition("=")
    try:
        if not sep:
            raise ValueError
        return name.strip(), float(value)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected NAME=VALUE (e.g. far_gamma_b=100), got "
                                         f"{text!r}") from None


def name_value(text: str) -> tuple[str, float]:
    """NAME=VALUE of a repeatable per-name option (--link-mass-scale femur=1.2); the name
    and the value are checked by the spec that takes them."""
    name, sep, value = text.partition("=")
    try:
        if not sep or not name.strip():
            raise ValueError
        return name.strip(), float(value)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected NAME=VALUE (e.g. femur=1.2), got "
                                         f"{text!r}") from None


def spacings(text: str) -> tuple[float, ...]:
    """--spacings: comma-separated centre spacings in m ("0.30,0.58,0.45"); the values are
    checked by `TerrainSpec` (finite, each larger than the width)."""
    items = [item.strip() for item in text.split(",")]
    try:
        return tuple(float(item) for item in items)
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"expected comma-separated centre spacings in m, e.g. 0.30,0.58,0.45; got "
            f"{text!r}") from None
