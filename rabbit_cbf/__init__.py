"""rabbit_cbf: safety-critical CLF-CBF-QP walking for the RABBIT biped.

Pipeline: codegen/ (CasADi, build time) -> generated/ (C, shared library, manifest) ->
rabbit_cbf/ (this package: loads the compiled functions, simulates, controls, plots).
"""

from rabbit_cbf.errors import (
    GeneratedCallFailed,
    GeneratedCodeError,
    MissingGeneratedCode,
    StaleGeneratedCode,
)
from rabbit_cbf.model.robot import ImpactResult, Rabbit

__all__ = [
    "GeneratedCallFailed",
    "GeneratedCodeError",
    "ImpactResult",
    "MissingGeneratedCode",
    "Rabbit",
    "StaleGeneratedCode",
]
__version__ = "0.1.0"
