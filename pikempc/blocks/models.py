"""Continuous-time models: named states, inputs and parameters around a CasADi right-hand side."""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from typing import Any

import casadi as ca
import numpy as np

from ..base.casadi_bridge import as_casadi_column, call_on_symbols
from ..base.errors import ValidationError

__all__ = ["ContinuousModel", "NamedDimensions", "Signature", "parameter_defaults", "symbols"]


def _names(value: int | Sequence[str], prefix: str, what: str) -> tuple[str, ...]:
    if isinstance(value, int):
        if value < 0:
            raise ValidationError(f"{what}: expected a non-negative count or a list of names, got {value}")
        return tuple(f"{prefix}{i}" for i in range(value))
    names = tuple(str(n) for n in value)
    if len(set(names)) != len(names):
        raise ValidationError(f"{what}: expected unique names, got {list(names)}")
    return names


def parameter_defaults(parameters: Mapping[str, float] | None) -> dict[str, float]:
    """Validate a mapping ``name -> default value`` of scalar parameters."""
    out: dict[str, float] = {}
    for name, value in (parameters or {}).items():
        try:
            out[str(name)] = float(value)
        except (TypeError, ValueError):
            raise ValidationError(f"parameters[{name!r}]: expected a number, got {value!r}") from None
    return out


class Signature:
    """Names of the states, inputs and parameters of a model, with parameter defaults.

    Parameters
    ----------
    states : int or sequence of str
        State names, or their number (named ``x0``, ``x1``, ...); at least one.
    inputs : int or sequence of str, default ()
        Input names, or their number (``u0``, ...); empty for an autonomous model.
    parameters : mapping of str to float, optional
        Parameter names and their default values, in declaration order.
    """

    def __init__(
        self,
        states: int | Sequence[str],
        *,
        inputs: int | Sequence[str] = (),
        parameters: Mapping[str, float] | None = None,
    ) -> None:
        self.state_names = _names(states, "x", "states")
        self.input_names = _names(inputs, "u", "inputs")
        self.parameters = parameter_defaults(parameters)
        if not self.state_names:
            raise ValidationError("states: expected at least one state, got none")

    @property
    def n_states(self) -> int:
        return len(self.state_names)

    @property
    def n_inputs(self) -> int:
        return len(self.input_names)

    @property
    def parameter_names(self) -> tuple[str, ...]:
        return tuple(self.parameters)

    @property
    def n_parameters(self) -> int:
        return len(self.parameters)

    def parameter_vector(self, overrides: Mapping[str, float] | None = None) -> np.ndarray:
        """Parameter values in declaration order, with ``overrides`` applied.

        Parameters
        ----------
        overrides : mapping of str to float, optional
            Values replacing the defaults of the named parameters (an unknown name is a ValidationError).

        Returns
        -------
        ndarray of shape (n_parameters,)
        """
        values = dict(self.parameters)
        for name, value in (overrides or {}).items():
            if name not in values:
                raise ValidationError(f"p: unknown parameter {name!r}; the model has parameters {list(values)}")
            try:
                values[name] = float(value)
            except (TypeError, ValueError):
                raise ValidationError(f"p[{name!r}]: expected a number, got {value!r}") from None
        return np.array(list(values.values()), dtype=np.float64)

    def with_parameters(self, overrides: Mapping[str, float]) -> "Signature":
        """A copy whose parameter defaults are replaced by ``overrides``.

        Parameters
        ----------
        overrides : mapping of str to float
            New defaults of some parameters (an unknown name is a TypeError).

        Returns
        -------
        Signature
        """
        unknown = sorted(set(overrides) - set(self.parameters))
        if unknown:
            raise TypeError(
                f"with_parameters() got unexpected keyword argument(s): {', '.join(unknown)}; "
                f"the model has parameters {list(self.parameters)}"
            )
        values = self.parameter_vector(overrides)
        return Signature(self.state_names, inputs=self.input_names, parameters=dict(zip(self.parameter_names, values)))


def symbols(signature: Signature, kind: type = ca.SX) -> tuple[Any, Any, Any, dict[str, Any]]:
    """Symbols ``(x, u, p, named)`` for a signature; ``named`` maps parameter names to entries of p."""
    x = kind.sym("x", signature.n_states)
    u = kind.sym("u", signature.n_inputs)
    p = kind.sym("p", signature.n_parameters)
    named = {name: p[i] for i, name in enumerate(signature.parameter_names)}
    return x, u, p, named


class NamedDimensions:
    """Read-only names and sizes of a model's states, inputs and parameters, from ``self.signature``."""

    signature: Signature

    state_names = property(lambda self: self.signature.state_names)
    input_names = property(lambda self: self.signature.input_names)
    parameter_names = property(lambda self: self.signature.parameter_names)
    parameters = property(lambda self: dict(self.signature.parameters), doc="Parameter defaults by name.")
    n_states = property(lambda self: self.signature.n_states)
    n_inputs = property(lambda self: self.signature.n_inputs)
    n_parameters = property(lambda self: self.signature.n_parameters)


class ContinuousModel(NamedDimensions):
    """A continuous-time model ``xdot = f(t, x, u, p)`` with named states, inputs and parameters.

    Parameters
    ----------
    rhs : callable
        ``rhs(t, x, u, p) -> xdot``, called once with CasADi SX symbols: ``x`` and ``u`` are
        column vectors, ``p`` is a dict mapping parameter names to scalar symbols. It must
        return an expression of shape (n_states, 1) (a list of expressions is accepted).
    states : int or sequence of str
        State names (or their number).
    inputs : int or sequence of str, default ()
        Input names; empty for an autonomous model.
    parameters : mapping of str to float, optional
        Parameter names and their default values.
    name : str
        Name of the model and of its CasADi functions.

    Examples
    --------
    >>> import casadi as ca
    >>> oscillator = ContinuousModel(
    ...     lambda t, x, u, p: ca.vertcat(x[1], -p["k"] * x[0]),
    ...     states=["q", "v"], parameters={"k": 1.0})
    >>> float(oscillator.function(0, [1, 0], [], [4.0])[1])
    -4.0
    """

    def __init__(
        self,
        rhs: Callable[..., Any],
        *,
        states: int | Sequence[str],
        inputs: int | Sequence[str] = (),
        parameters: Mapping[str, float] | None = None,
        name: str = "model",
    ) -> None:
        if not callable(rhs):
            raise TypeError(f"rhs: expected a callable (t, x, u, p) -> xdot, got {type(rhs).__name__}")
        self.signature = Signature(states, inputs=inputs, parameters=parameters)
        self.name = str(name)
        t = ca.SX.sym("t")
        x, u, p, named = symbols(self.signature)
        xdot = as_casadi_column(call_on_symbols(rhs, t, x, u, named, what="rhs"), self.signature.n_states, "rhs")
        self.function = ca.Function(
            f"{self.name}_rhs", [t, x, u, p], [xdot], ["t", "x", "u", "p"], ["xdot"]
        )

    @classmethod
    def from_expression(
        cls,
        xdot: Any,
        x: Any,
        u: Any = None,
        p: Any = None,
        t: Any = None,
        states: Sequence[str] | None = None,
        inputs: Sequence[str] | None = None,
        parameters: Mapping[str, float] | None = None,
        name: str = "model",
    ) -> "ContinuousModel":
        """Build a model from a CasADi expression ``xdot`` of the symbols ``t, x, u, p``.

        Parameters
        ----------
        xdot : casadi.SX or casadi.MX
            The right-hand side, a column of the same length as ``x``.
        x : casadi.SX or casadi.MX
            The state symbol (a column).
        u, p : casadi.SX or casadi.MX, optional
            The input and parameter symbols (columns); None: no inputs, no parameters.
        t : casadi.SX or casadi.MX, optional
            The time symbol; None for a time-invariant ``xdot``.
        states, inputs : sequence of str, optional
            Names of the entries of ``x`` and ``u``; default ``x0, x1, ...`` and ``u0, ...``.
        parameters : mapping of str to float, optional
            Names and defaults of the entries of ``p``, in order (one per entry).
        name : str, default "model"
            Name of the model and of its CasADi functions.

        Returns
        -------
        ContinuousModel
        """
        u = ca.SX(0, 1) if u is None else u
        p = ca.SX(0, 1) if p is None else p
        t = ca.SX.sym("t_unused") if t is None else t
        defaults = parameter_defaults(parameters)
        if len(defaults) != p.numel():
            raise ValidationError(f"parameters: expected {p.numel()} defaults (one per entry of p), got {len(defaults)}")
        f = ca.Function("rhs", [t, x, u, p], [xdot])
        return cls(
            lambda tt, xx, uu, pp: f(tt, xx, uu, ca.vertcat(*pp.values()) if pp else ca.SX(0, 1)),
            states=states if states is not None else x.numel(),
            inputs=inputs if inputs is not None else u.numel(),
            parameters=defaults,
            name=name,
        )

    def __repr__(self) -> str:
        return (
            f"ContinuousModel({self.name!r}, states={list(self.state_names)}, "
            f"inputs={list(self.input_names)}, parameters={self.parameters})"
        )

    def with_parameters(self, **overrides: float) -> "ContinuousModel":
        """The same right-hand side with other parameter defaults (e.g. a wrong prior).

        Parameters
        ----------
        **overrides : float
            ``name=value`` for parameters of the model (an unknown name is a TypeError).

        Returns
        -------
        ContinuousModel
            A new model; this one is unchanged.
        """
        return self._from_function(self.function, self.signature.with_parameters(overrides), self.name)

    @classmethod
    def _from_function(cls, function: ca.Function, signature: Signature, name: str) -> "ContinuousModel":
        """A model around an already built right-hand side (no re-tracing of user code)."""
        model = cls.__new__(cls)
        model.function, model.signature, model.name = function, signature, name
        return model
