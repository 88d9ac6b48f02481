"""Exception hierarchy: every pikempc error is a :class:`PikempcError` and a built-in; and pikempc's warnings."""

from __future__ import annotations

__all__ = [
    "PikempcError",
    "ValidationError",
    "ShapeError",
    "NonFiniteError",
    "NotFittedError",
    "SingularGramError",
    "SolverError",
    "FileFormatError",
    "SelectionAtGridEdgeWarning",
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


class FileFormatError(PikempcError, ValueError):
    """A file given to :func:`pikempc.load` is not a pikempc file, is corrupted or truncated, or is of a newer format."""


class SelectionAtGridEdgeWarning(UserWarning):
    """A hyperparameter selected by ``regularization="loo"`` sits on an edge of its widest grid.

    The automatic grids widen when the optimum sits on an edge (a few times, see
    :mod:`pikempc.embedding.search`); this warning names each hyperparameter still on an edge and
    its value. The selection is then a bound, not an optimum: e.g. a length scale at the top edge
    means the leave-one-out error still falls as the kernel widens (targets almost constant over
    the data), a lambda at the top edge that the data barely correct the prior.
    """
