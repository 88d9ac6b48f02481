"""Discrete-time models ``x_next = F(x, u, p)``: a named CasADi step plus a batched numeric step."""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from typing import Any

import casadi as ca
import numpy as np

from ..base.casadi_bridge import BufferedFunction, as_casadi_column, call_on_symbols, to_dm, to_numpy
from ..base.errors import NonFiniteError, ShapeError, ValidationError
from ..base.validation import as_samples, input_sequence
from ..blocks.models import NamedDimensions, Signature, symbols

__all__ = ["DiscreteModel"]


class DiscreteModel(NamedDimensions):
    """A discrete-time model with named states, inputs and parameters.

    Parameters
    ----------
    step : casadi.Function
        ``step(x, u, p) -> x_next`` with inputs named ``x, u, p`` and output ``x_next``.
    signature : Signature
        Names of states, inputs and parameters, with parameter defaults.
    dt : float, optional
        The sampling time the step represents (informative).
    name : str

    Notes
    -----
    ``model.function`` is the symbolic step; calling the model evaluates it on a batch of
    samples (rows) in one mapped CasADi call, without a Python loop.
    """

    def __init__(self, step: ca.Function, *, signature: Signature, dt: float | None = None, name: str = "model") -> None:
        expected = (signature.n_states, signature.n_inputs, signature.n_parameters)
        got = tuple(step.size1_in(i) * step.size2_in(i) for i in range(step.n_in()))
        if step.n_in() != 3 or got != expected:
            raise ShapeError(f"step: expected inputs (x, u, p) of sizes {expected}, got {got}")
        if step.name_in() != ["x", "u", "p"] or step.name_out() != ["x_next"]:
            step = _named_step(step, name)
        self.function = step
        self.signature = signature
        self.dt = None if dt is None else float(dt)
        self.name = str(name)
        self._mapped: dict[int, ca.Function] = {}
        self._single: BufferedFunction | None = None

    @classmethod
    def from_function(
        cls,
        step: Callable[..., Any],
        states: int | Sequence[str],
        inputs: int | Sequence[str] = (),
        parameters: Mapping[str, float] | None = None,
        dt: float | None = None,
        name: str = "model",
    ) -> "DiscreteModel":
        """A discrete model from ``step(x, u, p) -> x_next`` called once on CasADi symbols.

        Parameters
        ----------
        step : callable
            ``step(x, u, p) -> x_next``: ``x`` and ``u`` are SX columns, ``p`` a dict of named
            scalar symbols; it returns a column of n_states entries (a list is accepted).
        states : int or sequence of str
            State names (or their number).
        inputs : int or sequence of str, default ()
            Input names; empty for an autonomous model.
        parameters : mapping of str to float, optional
            Parameter names and their default values.
        dt : float, optional
            The sampling time the step represents (informative).
        name : str, default "model"
            Name of the model and of its CasADi step.

        Returns
        -------
        DiscreteModel
        """
        if not callable(step):
            raise TypeError(f"step: expected a callable (x, u, p) -> x_next, got {type(step).__name__}")
        signature = Signature(states, inputs=inputs, parameters=parameters)
        x, u, p, named = symbols(signature)
        x_next = as_casadi_column(call_on_symbols(step, x, u, named, what="step"), signature.n_states, "step")
        function = ca.Function(f"{name}_step", [x, u, p], [x_next], ["x", "u", "p"], ["x_next"])
        return cls(function, signature=signature, dt=dt, name=name)

    def __repr__(self) -> str:
        return (
            f"DiscreteModel({self.name!r}, states={list(self.state_names)}, inputs={list(self.input_names)}, "
            f"parameters={self.parameters}, dt={self.dt})"
        )

    def to_arrays(self) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
        """The model as JSON metadata and its step serialised by CasADi, for :func:`pikempc.save`.

        Returns
        -------
        meta : dict
            Name, dt, state and input names, parameter defaults (JSON-friendly).
        arrays : dict of str to ndarray
            ``{"function": ...}``: the ``casadi.Function.serialize`` text as bytes (uint8).

        Raises
        ------
        ValidationError
            When CasADi cannot serialise the step (e.g. it calls a Python callback).
        """
        try:
            text = self.function.serialize()
        except Exception as exc:  # noqa: BLE001 - CasADi's own error, reported with what to do
            raise ValidationError(f"{self.name}: CasADi cannot serialise the step function {self.function.name()!r}: {exc}") from exc
        signature = self.signature
        meta = {"name": self.name, "dt": self.dt, "states": list(signature.state_names), "inputs": list(signature.input_names),
                "parameters": dict(signature.parameters)}
        return meta, {"function": np.frombuffer(text.encode("utf-8"), dtype=np.uint8)}

    @classmethod
    def from_arrays(cls, meta: dict[str, Any], arrays: dict[str, np.ndarray]) -> "DiscreteModel":
        """The model :meth:`to_arrays` gave (its step deserialised: ``casadi.Function.deserialize``).

        Parameters
        ----------
        meta, arrays : dict
            The two parts :meth:`to_arrays` returns.

        Returns
        -------
        DiscreteModel
        """
        step = ca.Function.deserialize(arrays["function"].tobytes().decode("utf-8"))
        signature = Signature(meta["states"], inputs=meta["inputs"], parameters=meta["parameters"])
        return cls(step, signature=signature, dt=meta["dt"], name=meta["name"])

    def with_parameters(self, **overrides: float) -> "DiscreteModel":
        """The same step with other parameter defaults (e.g. a wrong prior).

        Parameters
        ----------
        **overrides : float
            ``name=value`` for parameters of the model (an unknown name is a TypeError).

        Returns
        -------
        DiscreteModel
            A new model; this one is unchanged.
        """
        return DiscreteModel(self.function, signature=self.signature.with_parameters(overrides), dt=self.dt, name=self.name)

    def symbolic(self, x: Any, u: Any = None, p: Any = None) -> Any:
        """The step applied to CasADi symbols (or numeric columns).

        Parameters
        ----------
        x : casadi.SX, casadi.MX or array_like
            A column of n_states entries.
        u : casadi.SX, casadi.MX or array_like, optional
            A column of n_inputs entries; None for an autonomous model.
        p : casadi.SX, casadi.MX or array_like, optional
            A column of n_parameters entries; None: the default parameters.

        Returns
        -------
        casadi.SX, casadi.MX or casadi.DM
            ``x_next``, a column of n_states entries.
        """
        u = ca.DM(0, 1) if u is None else u
        p = ca.DM(self.signature.parameter_vector()) if p is None else p
        return self.function(x, u, p)

    def _mapped_step(self, n: int) -> ca.Function:
        if n not in self._mapped:
            self._mapped[n] = self.function.map(n)
        return self._mapped[n]

    def __call__(self, x: Any, u: Any = None, p: Mapping[str, float] | np.ndarray | None = None) -> np.ndarray:
        """One step for every row: ``x`` (n, n_states), ``u`` (n, n_inputs) -> (n, n_states).

        ``p`` is a mapping of parameter overrides applied to all rows, or an array of shape
        (n, n_parameters) giving each row its own parameters. A single state (1-D) is accepted.
        """
        x = as_samples(x, "x", n_dim=self.n_states, allow_1d="point")
        n = x.shape[0]
        u = self._inputs(u, n)
        if p is None or isinstance(p, Mapping):
            params = np.broadcast_to(self.signature.parameter_vector(p), (n, self.n_parameters))
        else:
            params = as_samples(p, "p", n_dim=self.n_parameters, allow_1d="point")
            if params.shape[0] == 1:
                params = np.broadcast_to(params, (n, self.n_parameters))
            elif params.shape[0] != n:
                raise ShapeError(f"p: expected 1 or {n} rows (one per state), got shape {params.shape}")
        if n == 0:
            return np.zeros((0, self.n_states))
        if n == 1:  # one state (the hot path of controllers and simulations): into preallocated buffers
            if self._single is None:
                self._single = BufferedFunction(self.function)
            out = self._single(x[0], u[0], params[0])[None, :]
        else:
            out = to_numpy(self._mapped_step(n)(to_dm(x), to_dm(u), to_dm(params)))
        if not np.all(np.isfinite(out)):
            row = int(np.argwhere(~np.isfinite(out))[0, 0])
            raise NonFiniteError(
                f"{self.name}: the step produced non-finite values from x={x[row].tolist()}, u={u[row].tolist()}"
            )
        return out

    def _inputs(self, u: Any, n: int) -> np.ndarray:
        if u is None:
            if self.n_inputs:
                raise ShapeError(f"u: expected inputs of shape ({n}, {self.n_inputs}), got None")
            return np.zeros((n, 0))
        u = as_samples(u, "u", n_dim=self.n_inputs, allow_1d="point")
        if u.shape[0] == 1 and n != 1:
            u = np.broadcast_to(u, (n, self.n_inputs))
        if u.shape[0] != n:
            raise ShapeError(f"u: expected {n} rows (one per state), got shape {u.shape}")
        return u

    def rollout(self, x0: Any, n_steps: int | None = None, inputs: Any = None) -> np.ndarray:
        """Trajectories from each row of ``x0``.

        Parameters
        ----------
        x0 : array_like of shape (n, n_states) or (n_states,)
        n_steps : int, optional
            The number of steps: needed by an autonomous model, else checked against ``inputs``.
        inputs : array_like of shape (n_steps, n_inputs) or (n, n_steps, n_inputs), optional
            The inputs of every step, shared by all rows or one sequence per row.

        Returns
        -------
        ndarray of shape (n, n_steps + 1, n_states)
            ``[:, 0]`` is ``x0``.
        """
        x = as_samples(x0, "x0", n_dim=self.n_states, allow_1d="point")
        steps = input_sequence(inputs, x.shape[0], self.n_inputs, n_steps)
        traj = [x]
        for u in steps:
            traj.append(self(traj[-1], u))
        return np.stack(traj, axis=1)


def _named_step(step: ca.Function, name: str) -> ca.Function:
    """``step`` wrapped so that its inputs are named ``x, u, p`` and its output ``x_next``."""
    args = [ca.MX.sym(n, step.sparsity_in(i)) for i, n in enumerate(("x", "u", "p"))]
    return ca.Function(f"{name}_step", args, [step(*args)[0] if step.n_out() > 1 else step(*args)], ["x", "u", "p"], ["x_next"])
