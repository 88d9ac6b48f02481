"""Base layer: errors, validation, numpy <-> CasADi conversion."""

from . import casadi_bridge as _casadi_bridge  # noqa: F401  (sets the NumPy interop mode)
from . import errors as _errors
from .errors import *  # noqa: F403  (the exception hierarchy is this layer's public API)

__all__ = list(_errors.__all__)
