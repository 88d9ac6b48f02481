"""Base layer: errors, validation, numpy <-> CasADi conversion."""

from . import casadi_bridge as _casadi_bridge  # noqa: F401  (sets the NumPy interop mode)
from .errors import (
    NonFiniteError,
    NotFittedError,
    PikempcError,
    ShapeError,
    SingularGramError,
    SolverError,
    ValidationError,
)

__all__ = [
    "PikempcError",
    "ValidationError",
    "ShapeError",
    "NonFiniteError",
    "NotFittedError",
    "SingularGramError",
    "SolverError",
]
