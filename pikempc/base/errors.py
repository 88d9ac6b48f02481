"""Exception hierarchy: every pikempc error is a :class:`PikempcError` and a built-in."""

from __future__ import annotations

__all__ = [
    "PikempcError",
    "ValidationError",
    "ShapeError",
    "NonFiniteError",
    "NotFittedError",
    "SingularGramError",
    "SolverError",
]


class PikempcError(Exception):
    """Root of all errors raised by pikempc."""


class ValidationError(PikempcError, ValueError):
    """An argument has an invalid value."""


class ShapeError(ValidationError):
    """An array argument has the wrong shape."""


class NonFiniteError(ValidationError):
    """An array argument (or a model's output) contains NaN or inf."""


class NotFittedError(PikempcError, RuntimeError):
    """An estimator was used before ``fit``."""


class SingularGramError(PikempcError, RuntimeError):
    """The regularised Gram matrix is not numerically positive definite."""


class SolverError(PikempcError, RuntimeError):
    """A numerical solver could not be built or called."""
