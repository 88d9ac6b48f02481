"""The solvers' result records and the solver-free LP backend (re-exported by :mod:`pikempc.control.solvers`).

Kept apart from the registry so that it stays small; no solver name is compared here.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..base.casadi_bridge import to_numpy
from .protocol import INFEASIBLE, OPTIMAL, SOLVER_FAILED

_Array = np.ndarray

__all__ = ["SolverOutcome", "LPOutcome", "LinearProgram", "ScipyLP", "flat", "return_status"]


@dataclass(frozen=True, eq=False)
class SolverOutcome:
    """What one NLP solve returned.

    Attributes
    ----------
    success : bool
        The solver's own verdict (``stats()["success"]``); False when it raised.
    status : str
        The solver's return status, or ``"exception: <text>"`` when it raised.
    iterations : int
        The solver's iteration count (0 when it raised).
    x, lam_x, lam_g : ndarray of shape (n_x,), (n_x,), (n_g,) or None
        Primal solution and multipliers of the bounds and constraints (None when it raised).
    f : ndarray of shape (1,) or None
        The objective at ``x`` (None when it raised, or not computed).
    fallback : bool
        A scheme's own fallback produced this outcome (e.g. the RTI's full solve after a failed QP).
    """

    success: bool
    status: str
    iterations: int
    x: np.ndarray | None = None
    lam_x: np.ndarray | None = None
    lam_g: np.ndarray | None = None
    f: np.ndarray | None = None
    fallback: bool = False


def return_status(stats: Mapping[str, Any]) -> str:
    """The return status text (fatrop reports a number there and the text as ``unified_return_status``)."""
    status = stats.get("return_status", "")
    return str(status if isinstance(status, str) else stats.get("unified_return_status", status))


def flat(value: Any) -> np.ndarray | None:
    return None if value is None else to_numpy(value).ravel()


@dataclass(frozen=True, eq=False)
class LPOutcome:
    """What one LP solve returned.

    Attributes
    ----------
    status : str
        ``"optimal"``, ``"infeasible"`` or ``"solver_failed"``.
    x : ndarray of shape (n_x,) or None
        The solution (None unless ``status == "optimal"``).
    message : str
        The solver's own status text.
    """

    status: str
    x: np.ndarray | None
    message: str


class LinearProgram:
    r"""An LP of a fixed size, built once: :math:`\min c^\top x` s.t. :math:`A_{eq} x = b_{eq}`,
    :math:`A_{ub} x \le b_{ub}`, :math:`0 \le x \le ub`.

    Parameters
    ----------
    n_x, n_eq, n_ub : int
        Numbers of variables, equality rows and inequality rows.
    label : str
        Name of the underlying solver object (where the backend has one).

    Attributes
    ----------
    name : str
        The registry name of the backend.
    """

    name = ""

    def __init__(self, n_x: int, n_eq: int, n_ub: int, label: str = "lp") -> None:
        self.n_x, self.n_eq, self.n_ub = int(n_x), int(n_eq), int(n_ub)

    def solve(self, c: _Array, A_eq: _Array, b_eq: _Array, A_ub: _Array, b_ub: _Array, ub: _Array | None = None) -> LPOutcome:
        """Solve for costs ``c`` (n_x,), rows ``A_eq`` (n_eq, n_x), ``A_ub`` (n_ub, n_x) and their
        right-hand sides; ``ub`` (n_x,) upper bounds (entries ``inf`` or 0), None: unbounded."""
        raise NotImplementedError


class ScipyLP(LinearProgram):
    """``scipy.optimize.linprog`` with its HiGHS method (set up anew at each call)."""

    name = "scipy"

    def solve(self, c: _Array, A_eq: _Array, b_eq: _Array, A_ub: _Array, b_ub: _Array, ub: _Array | None = None) -> LPOutcome:
        from scipy.optimize import linprog

        bounds = (0.0, None) if ub is None else [(0.0, None if np.isposinf(u) else u) for u in ub]
        res = linprog(
            c,
            A_ub=A_ub if self.n_ub else None,
            b_ub=b_ub if self.n_ub else None,
            A_eq=A_eq if self.n_eq else None,
            b_eq=b_eq if self.n_eq else None,
            bounds=bounds,
            method="highs",
        )
        if res.status == 0:
            return LPOutcome(OPTIMAL, res.x, str(res.message))
        return LPOutcome(INFEASIBLE if res.status == 2 else SOLVER_FAILED, None, str(res.message))
