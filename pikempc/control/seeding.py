"""Best starting inputs over a finite action set: the one seeder of every continuous-input solver.

The continuous-u controller and the MPC's first input both start their (nonconvex) NLP from
the actions of lowest first-step expected cost; this module ranks them, excluding actions whose
cost is not finite (e.g. a prior undefined at the state).
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from ..base.casadi_bridge import BatchFunction
from .action_values import ActionValues

__all__ = ["ActionSeeder"]


class ActionSeeder:
    """Rank the actions of ``values`` by ``J_j = E[c(y; reference) | x, a_j] + input_part(a_j, reference)``.

    Parameters
    ----------
    values : ActionValues
        The expected cost over the actions (an embedding's or a model's).
    input_part : casadi.Function, optional
        ``(u, reference) -> scalar`` added exactly (the input part of an MPC stage cost).
    """

    def __init__(self, values: ActionValues, input_part: ca.Function | None = None) -> None:
        self.values, self.actions = values, values.actions
        self._input_part = None if input_part is None else BatchFunction(input_part)

    def costs(self, x: np.ndarray, reference: np.ndarray, weights: np.ndarray | None = None) -> np.ndarray:
        """First-step expected cost of every action, shape (P,); ``weights`` reuses the step's feature weights."""
        J = self.values.values(x, reference, weights)
        if self._input_part is not None:
            J = J + self._input_part(self.actions, reference[None, :]).ravel()
        return J

    def best(self, x: np.ndarray, reference: np.ndarray, weights: np.ndarray | None = None, n: int = 1) -> tuple[np.ndarray, np.ndarray]:
        """The indices of the (at most) ``n`` best actions of finite cost, best first, and all the costs (P,).

        The index array is empty when no action has a finite cost.
        """
        J = self.costs(x, reference, weights)
        usable = np.flatnonzero(np.isfinite(J))
        return usable[np.argsort(J[usable], kind="stable")[:n]], J
