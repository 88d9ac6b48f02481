r"""Costs of the next state: written once as a CasADi expression of ``(y, reference)``.

A :class:`Cost` is CasADi-first: its symbolic form is the expression the user wrote, and its
numeric batch form (one value per row of an array of next states) is that expression's mapped
:class:`casadi.Function`, so the two agree by construction. :class:`TrackingCost` adds a
quadratic form (the embedding's fast path); :class:`NumericCost` wraps a plain numpy callable
where one is accepted (it has no symbolic form); :class:`StageCost` is the MPC's
``l(x, u, reference)`` with its split into an embedded state part and an exact input part.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import casadi as ca
import numpy as np

from ..base.casadi_bridge import BatchFunction
from ..base.errors import NonFiniteError, ShapeError, ValidationError
from ..base.validation import as_int, check_positive, cost_values

__all__ = ["Cost", "NumericCost", "TrackingCost", "QuadraticForm", "as_cost", "evaluate_cost"]


@dataclass(frozen=True)
class QuadraticForm:
    """``c(y; reference) = sum_k w_k (y[i_k] - reference_k)^2``: what the quadratic fast paths need."""

    indices: np.ndarray
    weights: np.ndarray


class Cost:
    """A scalar cost ``c(y, reference)`` of the next state ``y``.

    Parameters
    ----------
    expression : callable or casadi.Function
        ``expression(y, reference) -> CasADi scalar``, called on CasADi columns ``y``
        (n_outputs entries) and ``reference`` (n_reference entries); or a Function of
        ``(y)`` or ``(y, reference)``.
    n_reference : int, default 0
        Width of the reference (0: the cost takes none).
    name : str, default "cost"
        Used in error messages.

    Notes
    -----
    :meth:`function` builds the CasADi Function for a given output width once;
    :meth:`values` evaluates it on a batch of rows through its mapped form (one CasADi call).
    """

    #: The quadratic form of a tracking cost (None for a general cost).
    quadratic: QuadraticForm | None = None

    def __init__(self, expression: Callable[..., Any] | ca.Function, *, n_reference: int = 0, name: str = "cost") -> None:
        if not (callable(expression) or isinstance(expression, ca.Function)):
            raise TypeError(f"{name}: expected a callable cost(y, reference) or a casadi.Function, got {type(expression).__name__}")
        self.expression = expression
        self.n_reference = as_int(n_reference, "n_reference")
        self.name = str(name)
        self._functions: dict[int, ca.Function] = {}
        self._batch: dict[int, BatchFunction] = {}
        self._gradient_batch: dict[int, BatchFunction] = {}
        self._derivatives: dict[int, tuple[ca.Function, np.ndarray | None, ca.Function]] = {}

    def __repr__(self) -> str:
        return f"{type(self).__name__}({self.name!r}, n_reference={self.n_reference})"

    def __getstate__(self) -> dict[str, Any]:
        """Pickle state: the caches dropped (rebuilt lazily); an expression that does not pickle (a lambda or a nested
        function) replaced by its CasADi Function when exactly one output width was built (the unpickled cost has that width)."""
        state = {**vars(self), "_batch": {}, "_gradient_batch": {}, "_derivatives": {}}
        local = "<" in getattr(self.expression, "__qualname__", "")  # a lambda or a nested function
        if local and not isinstance(self.expression, ca.Function) and len(self._functions) == 1:
            state["expression"] = next(iter(self._functions.values()))
        return state

    @property
    def has_symbolic(self) -> bool:
        """True when the cost has a CasADi form (every cost but a :class:`NumericCost`)."""
        return True

    def function(self, n_outputs: int) -> ca.Function:
        """The cost as a CasADi Function, built once per output width (a :class:`NumericCost` raises TypeError).

        Parameters
        ----------
        n_outputs : int
            The number of entries of ``y``.

        Returns
        -------
        casadi.Function
            ``(y, reference) -> c`` on columns of ``n_outputs`` and ``n_reference`` entries.
        """
        if n_outputs not in self._functions:
            y, reference = ca.SX.sym("y", n_outputs), ca.SX.sym("reference", self.n_reference)
            value = self._call(y, reference, n_outputs)
            value = value if isinstance(value, (ca.SX, ca.MX)) else ca.SX(value)
            if value.numel() != 1:
                raise ShapeError(f"{self.name}: expected a scalar expression, got shape {value.shape}")
            self._functions[n_outputs] = ca.Function(self.name, [y, reference], [value], ["y", "reference"], ["c"])
        return self._functions[n_outputs]

    def _call(self, y: Any, reference: Any, n_outputs: int) -> Any:
        fn = self.expression
        if isinstance(fn, ca.Function):
            return fn(y, reference) if fn.n_in() == 2 else fn(y)
        try:
            return fn(y, reference)
        except (TypeError, ValueError, IndexError, RuntimeError, NotImplementedError) as exc:
            raise TypeError(
                f"{self.name}: expected a callable cost(y, reference) written with CasADi operations (it is called on "
                f"symbols y of shape ({n_outputs}, 1) and reference of shape ({self.n_reference}, 1)); calling it failed: {exc}"
            ) from None

    def symbolic(self, y: Any, reference: Any) -> Any:
        """The cost on CasADi columns (or numeric vectors) ``y`` and ``reference``.

        Parameters
        ----------
        y, reference : casadi.SX, casadi.MX or array_like, columns of n_outputs and n_reference entries

        Returns
        -------
        casadi.SX, casadi.MX or casadi.DM
            A scalar.
        """
        return self.function(int(y.shape[0]))(y, reference)

    def values(self, Y: np.ndarray, reference: np.ndarray, finite: bool = True) -> np.ndarray:
        """The cost of every row of ``Y`` against one reference.

        Parameters
        ----------
        Y : ndarray of shape (n, n_outputs)
        reference : ndarray of shape (n_reference,)
        finite : bool, default True
            True (costs on samples): NaN or inf raise :class:`~pikempc.NonFiniteError`. False
            (costs of predicted next states in a control step): they are returned.

        Returns
        -------
        ndarray of shape (n,)
        """
        n_outputs = Y.shape[1]
        if n_outputs not in self._batch:
            self._batch[n_outputs] = BatchFunction(self.function(n_outputs))
        values = self._batch[n_outputs](Y, np.asarray(reference, dtype=np.float64).reshape(1, -1)).reshape(-1)
        if finite and not np.all(np.isfinite(values)):
            raise NonFiniteError(f"{self.name}: expected finite values, got non-finite values (NaN or inf)")
        return values

    def _derivative(self, n_outputs: int) -> tuple[ca.Function, np.ndarray | None, ca.Function]:
        """The gradient Function ``(y, reference) -> dc/dy``, the Hessian in y if constant, the Hessian Function."""
        if n_outputs not in self._derivatives:
            f = self.function(n_outputs)
            y, reference = ca.SX.sym("y", n_outputs), ca.SX.sym("reference", self.n_reference)
            value = f(y, reference)
            gradient = ca.gradient(value, y)
            hessian = ca.jacobian(gradient, y)
            constant = not ca.depends_on(hessian, ca.vertcat(y, reference))
            H = np.asarray(ca.DM(ca.evalf(hessian)).full()) if constant else None
            grad_fn = ca.Function(f"{self.name}_gradient", [y, reference], [gradient], ["y", "reference"], ["dc_dy"])
            hess_fn = ca.Function(f"{self.name}_hessian", [y, reference], [hessian], ["y", "reference"], ["d2c_dy2"])
            self._derivatives[n_outputs] = (grad_fn, H, hess_fn)
        return self._derivatives[n_outputs]

    def hessian(self, n_outputs: int) -> np.ndarray | None:
        """The Hessian ``d^2 c / dy^2`` when it is constant (c quadratic in y), detected symbolically.

        Parameters
        ----------
        n_outputs : int
            The number of entries of ``y``.

        Returns
        -------
        ndarray of shape (n_outputs, n_outputs) or None
            None when the Hessian depends on ``y`` or the reference (always for a :class:`NumericCost`).
        """
        return self._derivative(n_outputs)[1]

    def active_outputs(self, n_outputs: int) -> np.ndarray:
        """The outputs the cost depends on (structurally).

        Parameters
        ----------
        n_outputs : int
            The number of entries of ``y``.

        Returns
        -------
        ndarray of int
            Sorted indices into ``y`` (all of them for a :class:`NumericCost`).
        """
        f = self.function(n_outputs)
        y, reference = ca.SX.sym("y", n_outputs), ca.SX.sym("reference", self.n_reference)
        return np.flatnonzero(ca.which_depends(f(y, reference), y, 1, False))

    def gradient(self, y: Any, reference: Any) -> Any:
        """The gradient ``dc/dy`` on CasADi columns (or numeric vectors) ``y`` and ``reference``.

        Parameters
        ----------
        y, reference : casadi.SX, casadi.MX or array_like, columns of n_outputs and n_reference entries

        Returns
        -------
        casadi.SX, casadi.MX or casadi.DM of shape (n_outputs, 1)
        """
        return self._derivative(int(y.shape[0]))[0](y, reference)

    def hessian_expression(self, y: Any, reference: Any) -> Any:
        """The Hessian ``d^2c/dy^2`` on CasADi columns (or numeric vectors) ``y`` and ``reference``.

        Parameters
        ----------
        y, reference : casadi.SX, casadi.MX or array_like, columns of n_outputs and n_reference entries

        Returns
        -------
        casadi.SX, casadi.MX or casadi.DM of shape (n_outputs, n_outputs)
        """
        return self._derivative(int(y.shape[0]))[2](y, reference)

    def gradient_values(self, Y: np.ndarray, reference: np.ndarray) -> np.ndarray:
        """The gradient ``dc/dy`` at every row of ``Y``, for one reference.

        Parameters
        ----------
        Y : ndarray of shape (n, n_outputs)
        reference : ndarray of shape (n_reference,)

        Returns
        -------
        ndarray of shape (n, n_outputs)
        """
        n_outputs = Y.shape[1]
        if n_outputs not in self._gradient_batch:
            self._gradient_batch[n_outputs] = BatchFunction(self._derivative(n_outputs)[0])
        return self._gradient_batch[n_outputs](Y, np.asarray(reference, dtype=np.float64).reshape(1, -1))

    def check_outputs(self, n_outputs: int) -> None:
        """Raise a clear error unless the cost applies to next states of ``n_outputs`` entries.

        Parameters
        ----------
        n_outputs : int
        """
        self.function(n_outputs)

    def check_on(self, Y: np.ndarray) -> None:
        """Raise a clear error unless the cost applies to the rows of ``Y`` (e.g. an embedding's samples).

        Parameters
        ----------
        Y : ndarray of shape (n, n_outputs)
        """
        self.check_outputs(Y.shape[1])


class NumericCost(Cost):
    """A plain vectorised callable ``cost(Y, reference) -> (n,)`` (numpy): numeric values only.

    Accepted where a numeric cost was accepted before (the action-set controller,
    :meth:`~pikempc.KernelEmbedding.expectation`); it has no CasADi form.

    Parameters
    ----------
    function : callable
        ``function(Y, reference) -> (n,)`` on an array Y of shape (n, n_outputs) and a
        reference of shape (n_reference,).
    n_reference : int, default 0
        Width of the reference (0: the cost takes none).
    name : str, default "cost"
        Used in error messages.
    """

    def __init__(self, function: Callable[[np.ndarray, np.ndarray], Any], *, n_reference: int = 0, name: str = "cost") -> None:
        if not callable(function):
            raise TypeError(f"{name}: expected a TrackingCost or a callable cost(Y, reference) -> (n,), got {type(function).__name__}")
        super().__init__(function, n_reference=n_reference, name=name)

    @property
    def has_symbolic(self) -> bool:
        return False

    def function(self, n_outputs: int) -> ca.Function:
        raise TypeError(
            f"{self.name}: a numeric callable cost(Y, reference) has no CasADi form; write it with CasADi operations "
            "as pikempc.Cost(lambda y, reference: ..., n_reference=...)"
        )

    def values(self, Y: np.ndarray, reference: np.ndarray, finite: bool = True) -> np.ndarray:
        return evaluate_cost(self.expression, Y, reference, self.name, finite)

    def hessian(self, n_outputs: int) -> np.ndarray | None:
        return None

    def active_outputs(self, n_outputs: int) -> np.ndarray:
        return np.arange(n_outputs)

    def check_outputs(self, n_outputs: int) -> None:
        self.values(np.zeros((2, n_outputs)), np.zeros(self.n_reference))

    def check_on(self, Y: np.ndarray) -> None:
        self.values(Y, np.zeros(self.n_reference))


class TrackingCost(Cost):
    r"""``c(y; reference) = sum_k w_k (y[i_k] - reference_k)^2``: weighted squared distance of selected outputs.

    The paper's tracking cost :math:`\lVert (y_1, y_2) - z_t\rVert^2` is ``TrackingCost([0, 1])``.
    Being quadratic in ``y`` and in the reference, its embedded sample weights are affine in the
    reference, which the embedding exploits (:attr:`quadratic`).

    Parameters
    ----------
    indices : sequence of int
        Output coordinates compared with the reference (n_reference of them).
    weights : sequence of float, optional
        Positive weights ``w_k``, one per index; default all ones.
    """

    def __init__(self, indices: Sequence[int], *, weights: Sequence[float] | None = None) -> None:
        idx = [int(i) for i in np.atleast_1d(indices)]
        if not idx or any(i < 0 for i in idx) or len(set(idx)) != len(idx):
            raise ValidationError(f"indices: expected distinct non-negative output indices, got {indices!r}")
        self.indices = np.array(idx, dtype=int)
        w = np.ones(len(idx)) if weights is None else check_positive(weights, "weights").ravel()
        if w.shape != (len(idx),):
            raise ShapeError(f"weights: expected {len(idx)} entries (one per index), got {w.shape[0]}")
        self.weights = w
        self.quadratic = QuadraticForm(self.indices, self.weights)
        super().__init__(self._expression, n_reference=len(idx), name="TrackingCost")

    def __repr__(self) -> str:
        return f"TrackingCost(indices={self.indices.tolist()}, weights={self.weights.tolist()})"

    def _expression(self, y: Any, reference: Any) -> Any:
        value = 0
        for k, i in enumerate(self.indices):
            value = value + float(self.weights[k]) * (y[int(i)] - reference[k]) ** 2
        return value

    def check_outputs(self, n_outputs: int) -> None:
        if int(self.indices.max()) >= n_outputs:
            raise ShapeError(f"TrackingCost indices {self.indices.tolist()}: expected indices below n_outputs={n_outputs}")

    def symbolic(self, y: Any, reference: Any) -> Any:
        return self._expression(y, reference)

    def values(self, Y: np.ndarray, reference: np.ndarray, finite: bool = True) -> np.ndarray:
        diff = Y[:, self.indices] - np.asarray(reference, dtype=np.float64)
        return (diff * diff) @ self.weights

    def active_outputs(self, n_outputs: int) -> np.ndarray:
        return np.sort(self.indices)

    def hessian(self, n_outputs: int) -> np.ndarray:
        H = np.zeros((n_outputs, n_outputs))
        H[self.indices, self.indices] = 2.0 * self.weights
        return H

    def gradient_values(self, Y: np.ndarray, reference: np.ndarray) -> np.ndarray:
        out = np.zeros_like(Y)
        out[:, self.indices] = 2.0 * self.weights * (Y[:, self.indices] - np.asarray(reference, dtype=np.float64))
        return out

    def __call__(self, Y: np.ndarray, reference: np.ndarray) -> np.ndarray:
        """Numeric cost of every row of ``Y`` (n, n_outputs) against ``reference`` (n_reference,): shape (n,)."""
        return self.values(Y, reference)


def as_cost(cost: Any, n_reference: int | None = None, *, numeric: bool = False, what: str = "n_reference") -> Cost:
    """``cost`` as a :class:`Cost`, converted once.

    A Cost is returned as it is (``n_reference``, when given, must match it). A
    ``casadi.Function`` becomes a Cost. Another callable is read as a numeric vectorised
    ``cost(Y, reference)`` when ``numeric`` (a :class:`NumericCost`), else as a CasADi
    expression ``cost(y, reference)``. ``what`` names the width argument in error messages.
    """
    if isinstance(cost, Cost):
        if n_reference is not None and as_int(n_reference, what) != cost.n_reference:
            owner = "the TrackingCost's" if isinstance(cost, TrackingCost) else "the cost's"
            raise ShapeError(f"{what}: expected {cost.n_reference} ({owner}), got {n_reference}")
        return cost
    width = 0 if n_reference is None else as_int(n_reference, what)
    if numeric and callable(cost) and not isinstance(cost, ca.Function):
        return NumericCost(cost, n_reference=width)
    if numeric and not isinstance(cost, ca.Function):
        raise TypeError(f"cost: expected a TrackingCost or a callable cost(Y, reference) -> (n,), got {type(cost).__name__}")
    return Cost(cost, n_reference=width)


def evaluate_cost(
    cost: Callable[[np.ndarray, np.ndarray], Any], Y: np.ndarray, reference: np.ndarray, name: str = "cost", finite: bool = True
) -> np.ndarray:
    """A numeric ``cost(Y, reference)`` checked to have one value per row: shape (n,).

    With ``finite=True`` (sample costs) non-finite values raise :class:`~pikempc.NonFiniteError`; with
    ``finite=False`` (predicted next states in a control step) they are returned, for the controller to handle.
    """
    n = Y.shape[0]
    try:
        values = cost(Y, reference)
    except (TypeError, ValueError, IndexError) as exc:
        raise TypeError(
            f"{name}: expected a vectorised callable cost(Y, reference) -> (n,) for Y of shape {Y.shape} "
            f"and reference of shape {np.shape(reference)}; calling it failed: {exc}"
        ) from None
    if not finite:
        arr = np.asarray(values, dtype=np.float64)
        if arr.shape in ((n,), (n, 1)):
            return arr.reshape(n)
    return cost_values(values, n, name)
