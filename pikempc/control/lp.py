r"""The action-set LP over the simplex, built once and called with new data each step.

.. math:: \min_\gamma J^\top \gamma \quad \text{s.t.}\ \mathbf 1^\top\gamma = 1,\ \gamma \ge 0,\ G\gamma \le g_{\max}

``J`` (P,) are the embedded expected costs of the actions and each row of ``G`` (n_constraints, P)
the embedded expectations of a constraint function (e.g. an indicator: a chance constraint).
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from ..base.errors import SolverError, ValidationError
from .protocol import INFEASIBLE, OPTIMAL, SOLVER_FAILED

__all__ = ["ActionLP", "LPSolution", "LP_BACKENDS"]

LP_BACKENDS = ("highs", "scipy")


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
        CasADi's ``highs`` conic plugin (built once here, the default), or
        ``scipy.optimize.linprog`` with its HiGHS method (set up anew at each call).
    """

    def __init__(self, n_actions: int, n_constraints: int = 0, backend: str = "highs") -> None:
        if backend not in LP_BACKENDS:
            raise ValidationError(f"backend: expected one of {list(LP_BACKENDS)}, got {backend!r}")
        self.n_actions, self.n_constraints, self.backend = int(n_actions), int(n_constraints), backend
        self._solver = None
        if backend != "scipy":
            if not ca.has_conic(backend):
                raise SolverError(f"backend: CasADi has no {backend!r} conic plugin here; use backend='scipy'")
            opts: dict = {"error_on_fail": False, "highs": {"output_flag": False}}
            structure = {"h": ca.Sparsity(self.n_actions, self.n_actions), "a": ca.Sparsity.dense(1 + self.n_constraints, self.n_actions)}
            self._solver = ca.conic("action_lp", backend, structure, opts)
            self._lba = np.concatenate([[1.0], np.full(self.n_constraints, -np.inf)])

    def solve(self, costs: np.ndarray, constraint_values: np.ndarray, upper: np.ndarray, allowed: np.ndarray | None = None) -> LPSolution:
        """Solve for ``costs`` (P,), ``constraint_values`` (n_constraints, P) and bounds ``upper`` (n_constraints,).

        ``allowed`` (bool, shape (P,)), when given, fixes the weight of every other action to 0.
        """
        ubx = np.inf if allowed is None else np.where(allowed, np.inf, 0.0)
        if self.backend == "scipy":
            return self._solve_scipy(costs, constraint_values, upper, allowed)
        A = np.vstack([np.ones((1, self.n_actions)), constraint_values])
        uba = np.concatenate([[1.0], upper])
        try:
            sol = self._solver(g=costs, a=A, lba=self._lba, uba=uba, lbx=0.0, ubx=ubx)
        except RuntimeError as exc:  # the plugin itself raised
            return LPSolution(None, SOLVER_FAILED, str(exc))
        stats = self._solver.stats()
        message = str(stats.get("return_status", ""))
        if not stats.get("success", False):
            infeasible = "infeasible" in message.lower()
            return LPSolution(None, INFEASIBLE if infeasible else SOLVER_FAILED, message)
        return LPSolution(_on_simplex(np.asarray(sol["x"]).ravel()), OPTIMAL, message)

    def _solve_scipy(self, costs: np.ndarray, G: np.ndarray, upper: np.ndarray, allowed: np.ndarray | None) -> LPSolution:
        from scipy.optimize import linprog

        bounds = (0.0, None) if allowed is None else [(0.0, None if ok else 0.0) for ok in allowed]
        res = linprog(
            costs,
            A_ub=G if self.n_constraints else None,
            b_ub=upper if self.n_constraints else None,
            A_eq=np.ones((1, self.n_actions)),
            b_eq=[1.0],
            bounds=bounds,
            method="highs",
        )
        if res.status == 0:
            return LPSolution(_on_simplex(res.x), OPTIMAL, str(res.message))
        return LPSolution(None, INFEASIBLE if res.status == 2 else SOLVER_FAILED, str(res.message))


def _on_simplex(gamma: np.ndarray) -> np.ndarray:
    """Remove the solver's rounding (tiny negatives, sum off by 1e-12) from a simplex point."""
    g = np.maximum(gamma, 0.0)
    return g / g.sum()
