"""Costs of the next state used by the controllers: a quadratic tracking cost and generic costs."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import casadi as ca
import numpy as np

from ..base.errors import ShapeError, ValidationError
from ..base.validation import check_positive, cost_values

__all__ = ["TrackingCost", "evaluate_cost"]


class TrackingCost:
    r"""``c(y; z) = sum_k w_k (y[i_k] - z_k)^2``: squared weighted distance of selected outputs to a reference.

    The paper's tracking cost :math:`\lVert (y_1, y_2) - z_t\rVert^2` is ``TrackingCost([0, 1])``.
    Being quadratic in ``y`` and in ``z``, its sample weights are affine in the reference,
    which the action-set controller exploits (see :class:`~pikempc.control.QuadraticActionValues`).

    Parameters
    ----------
    indices : sequence of int
        Output coordinates compared with the reference (n_reference of them).
    weights : sequence of float, optional
        Positive weights ``w_k``, one per index; default all ones.
    """

    def __init__(self, indices: Sequence[int], weights: Sequence[float] | None = None) -> None:
        idx = [int(i) for i in np.atleast_1d(indices)]
        if not idx or any(i < 0 for i in idx) or len(set(idx)) != len(idx):
            raise ValidationError(f"indices: expected distinct non-negative output indices, got {indices!r}")
        self.indices = np.array(idx, dtype=int)
        w = np.ones(len(idx)) if weights is None else check_positive(weights, "weights").ravel()
        if w.shape != (len(idx),):
            raise ShapeError(f"weights: expected {len(idx)} entries (one per index), got {w.shape[0]}")
        self.weights = w

    @property
    def n_reference(self) -> int:
        return int(self.indices.shape[0])

    def __repr__(self) -> str:
        return f"TrackingCost(indices={self.indices.tolist()}, weights={self.weights.tolist()})"

    def check_outputs(self, n_outputs: int) -> None:
        if int(self.indices.max()) >= n_outputs:
            raise ShapeError(f"TrackingCost indices {self.indices.tolist()}: expected indices below n_outputs={n_outputs}")

    def __call__(self, Y: np.ndarray, reference: np.ndarray) -> np.ndarray:
        """Numeric cost of every row of ``Y`` (shape (n, n_outputs)) against ``reference`` (n_reference,): shape (n,)."""
        diff = Y[:, self.indices] - np.asarray(reference, dtype=np.float64)
        return (diff * diff) @ self.weights

    def symbolic(self, y: Any, theta: Any) -> Any:
        """The cost on CasADi columns ``y`` (n_outputs) and ``theta`` (n_reference)."""
        value = 0
        for k, i in enumerate(self.indices):
            value = value + float(self.weights[k]) * (y[int(i)] - theta[k]) ** 2
        return value


def evaluate_cost(
    cost: Callable[[np.ndarray, np.ndarray], Any], Y: np.ndarray, reference: np.ndarray, name: str = "cost", finite: bool = True
) -> np.ndarray:
    """``cost(Y, reference)`` checked to have one value per row: shape (n,).

    With ``finite=True`` (sample costs) non-finite values raise :class:`~pikempc.NonFiniteError`;
    with ``finite=False`` (costs of predicted next states inside a control step) they are
    returned, for the controller to report and fall back on.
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


def casadi_cost(cost: Any) -> Callable[[Any, Any], Any]:
    """The CasADi form ``c(y, theta)`` of a cost: ``TrackingCost.symbolic`` or the callable itself."""
    if isinstance(cost, TrackingCost):
        return cost.symbolic
    if isinstance(cost, ca.Function) or callable(cost):
        return cost
    raise TypeError(f"cost: expected a TrackingCost or a callable cost(y, theta) on CasADi symbols, got {type(cost).__name__}")
