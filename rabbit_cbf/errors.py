"""Exceptions raised by rabbit_cbf. Each subclasses the builtin a caller would expect."""

from __future__ import annotations


class GeneratedCodeError(RuntimeError):
    """The compiled model cannot be used; the message names the file and the fix."""


class MissingGeneratedCode(GeneratedCodeError, FileNotFoundError):
    """generated/ (or a file in it) does not exist: run `make codegen`."""


class StaleGeneratedCode(GeneratedCodeError):
    """generated/ was built from other codegen inputs or another CasADi version."""


class GaitLibraryError(GeneratedCodeError):
    """The shipped gait library is missing, malformed or built for another model: the message
    names the file and `make gait-library`."""


class GaitFileError(ValueError):
    """A gait file (the nominal gait, `make gait`) is malformed or is not a gait: the message
    names the file, the field (e.g. `alpha`), what is wrong and the command that rebuilds it."""


class MissingGaitFile(GaitFileError, FileNotFoundError):
    """A gait file does not exist (or is not a file): the message names `make gait`."""


class GeneratedCallFailed(RuntimeError):
    """A generated C function returned a non-zero status."""


class GeneratedCodeMismatch(GeneratedCodeError):
    """A campaign's worker (a Dask worker, possibly on another machine) runs other generated
    code than the campaign's client: its results would not be this campaign's. The message
    names the worker and both hashes."""
