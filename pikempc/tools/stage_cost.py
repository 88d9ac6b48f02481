r"""The MPC stage cost ``l(x, u, reference)`` and its first-step split.

With an embedding as prediction model the first step's expected cost is split as

.. math:: \ell(y, u, r) = \ell(y, 0, r) + \bigl[\ell(0, u, r) - \ell(0, 0, r)\bigr]

(exact for an additively separable ``l``): the state part :attr:`StageCost.state_part` is a
:class:`~pikempc.Cost` that the embedding embeds, the input part :attr:`StageCost.input_part`
is added exactly. One object holds both, so every consumer (the NLP, the action-set seeder)
uses the same split.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import casadi as ca

from ..base.errors import ShapeError
from ..base.validation import as_int
from .costs import Cost, TrackingCost

__all__ = ["StageCost", "scalar_expression"]


def scalar_expression(value: Any, name: str) -> Any:
    """``value`` as a scalar SX/MX expression, or a ShapeError naming ``name``."""
    value = value if isinstance(value, (ca.SX, ca.MX)) else ca.SX(value)
    if value.numel() != 1:
        raise ShapeError(f"{name}: expected a scalar CasADi expression, got shape {value.shape}")
    return value


class StageCost:
    """``l(x, u, reference)`` on CasADi columns, with its state part and input part.

    Parameters
    ----------
    cost : callable or TrackingCost
        ``l(x, u, reference) -> CasADi scalar``, or a :class:`~pikempc.TrackingCost` (``l = c(x; reference)``).
    n_states, n_inputs : int
    n_reference : int, optional
        Width of a reference row; taken from a TrackingCost, default 0 otherwise.

    Attributes
    ----------
    function : casadi.Function
        ``(x, u, reference) -> l``.
    state_part : Cost
        ``l(y, 0, reference)`` (the TrackingCost itself for a tracking stage cost).
    input_part : casadi.Function
        ``(u, reference) -> l(0, u, reference) - l(0, 0, reference)``.
    separable : bool
        Whether the x-gradient of ``l`` is structurally independent of ``u``.
    """

    def __init__(self, cost: Callable[..., Any] | TrackingCost, *, n_states: int, n_inputs: int, n_reference: int | None = None) -> None:
        self.n_reference = _n_reference(cost, n_reference)
        x, u, r = ca.SX.sym("x", n_states), ca.SX.sym("u", n_inputs), ca.SX.sym("reference", self.n_reference)
        if isinstance(cost, TrackingCost):
            cost.check_outputs(n_states)
            value = cost.symbolic(x, r)
        elif callable(cost):
            try:
                value = cost(x, u, r)
            except (TypeError, IndexError, RuntimeError) as exc:
                raise TypeError(f"stage_cost: expected a callable l(x, u, r) on CasADi columns, calling it failed: {exc}") from None
        else:
            raise TypeError(f"stage_cost: expected a callable l(x, u, r) or a TrackingCost, got {type(cost).__name__}")
        l_value = scalar_expression(value, "stage_cost")
        self.function = ca.Function("stage_cost", [x, u, r], [l_value], ["x", "u", "reference"], ["l"])
        zero_x, zero_u = ca.DM.zeros(n_states), ca.DM.zeros(n_inputs)
        if isinstance(cost, TrackingCost):
            self.state_part: Cost = cost
        else:
            self.state_part = Cost(_StatePart(self.function, zero_u), n_reference=self.n_reference, name="stage_cost")
        self.input_part = ca.Function(
            "stage_input_part", [u, r], [self.function(zero_x, u, r) - self.function(zero_x, zero_u, r)], ["u", "reference"], ["l_u"]
        )
        mixed = ca.jacobian(ca.gradient(l_value, x), u)
        self.separable = mixed.nnz() == 0 or bool(ca.is_equal(ca.simplify(mixed), ca.SX.zeros(mixed.shape), 2))

    def __call__(self, x: Any, u: Any, reference: Any) -> Any:
        """``l(x, u, reference)`` on CasADi columns or numbers."""
        return self.function(x, u, reference)


def _n_reference(cost: Any, n_reference: int | None) -> int:
    if isinstance(cost, TrackingCost):
        if n_reference is not None and as_int(n_reference, "n_reference") != cost.n_reference:
            raise ShapeError(f"n_reference: expected {cost.n_reference} (the TrackingCost's), got {n_reference}")
        return cost.n_reference
    if n_reference is None:
        return 0
    return as_int(n_reference, "n_reference")


class _StatePart:
    """``l(y, 0, reference)`` of a stage cost Function (a class, so that it pickles)."""

    def __init__(self, stage: ca.Function, zero_u: Any) -> None:
        self.stage, self.zero_u = stage, zero_u

    def __call__(self, y: Any, reference: Any) -> Any:
        return self.stage(y, self.zero_u, reference)
