r"""The action-set LP over the simplex, built once and called with new data each step.

.. math:: \min_\gamma J^\top \gamma \quad \text{s.t.}\ \mathbf 1^\top\gamma = 1,\ \gamma \ge 0,\ G\gamma \le g_{\max}

``J`` (P,) are the embedded expected costs of the actions and each row of ``G`` (n_constraints, P)
the embedded expectations of a constraint function (e.g. an indicator: a chance constraint).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .solvers import LP_BACKENDS, lp_backend

__all__ = ["ActionLP", "LPSolution", "LP_BACKENDS"]


@dataclass(frozen=True)
class LPSolution:
    """Outcome of one LP solve.

    Attributes
    ----------
    gamma : ndarray of shape (P,) or None
        Weights on the simplex (None unless ``status == "optimal"``).
    status : str
        ``"optimal"``, ``"infeasible"`` or ``"solver_failed"``.
    message : str
        The solver's own status text.
    """

    gamma: np.ndarray | None
    status: str
    message: str


class ActionLP:
    """The LP of the action-set controller for P actions and ``n_constraints`` expectation constraints.

    Parameters
    ----------
    n_actions : int
    n_constraints : int
    backend : {"highs", "scipy"}
        An LP backend of :mod:`pikempc.control.solvers`: CasADi's ``highs`` conic plugin (built
        once here, the default), or ``scipy.optimize.linprog`` with its HiGHS method (set up anew
        at each call).
    """

    def __init__(self, n_actions: int, n_constraints: int = 0, backend: str = "highs") -> None:
        program = lp_backend(backend)
        self.n_actions, self.n_constraints, self.backend = int(n_actions), int(n_constraints), backend
        self._program = program(self.n_actions, 1, self.n_constraints, label="action_lp")
        self._ones = np.ones((1, self.n_actions))

    def solve(self, costs: np.ndarray, constraint_values: np.ndarray, upper: np.ndarray, allowed: np.ndarray | None = None) -> LPSolution:
        """Solve for ``costs`` (P,), ``constraint_values`` (n_constraints, P) and bounds ``upper`` (n_constraints,).

        ``allowed`` (bool, shape (P,)), when given, fixes the weight of every other action to 0.
        """
        ub = None if allowed is None else np.where(allowed, np.inf, 0.0)
        out = self._program.solve(costs, self._ones, np.ones(1), constraint_values, upper, ub)
        return LPSolution(None if out.x is None else _on_simplex(out.x), out.status, out.message)


def _on_simplex(gamma: np.ndarray) -> np.ndarray:
    """Remove the solver's rounding (tiny negatives, sum off by 1e-12) from a simplex point."""
    g = np.maximum(gamma, 0.0)
    return g / g.sum()
