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


class GeneratedCallFailed(RuntimeError):
    """A generated C function returned a non-zero status."""
