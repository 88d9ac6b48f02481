r"""State constraints of the MPC problem (hard or soft), and signed distances of sets for chance constraints.

State constraints ``h(x) <= 0`` apply to the predicted states :math:`x_1, \dots, x_H`. Chance
constraints are :class:`~pikempc.ChanceConstraint` (:mod:`pikempc.control.constraints`).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import KW_ONLY, dataclass
from typing import Any

import casadi as ca
import numpy as np

from ..base.casadi_bridge import column_function
from ..base.errors import ShapeError, ValidationError
from ..base.validation import as_point
from ..control.constraints import CHANCE_STEPS, DEFAULT_EPS, ChanceConstraint, check_penalty

__all__ = ["StateConstraint", "ChanceConstraint", "state_box", "disk", "CHANCE_STEPS", "DEFAULT_EPS"]


@dataclass(frozen=True)
class StateConstraint:
    """``h(x) <= 0`` on every predicted state, ``x_1`` to ``x_H``.

    Parameters
    ----------
    function : callable
        ``h(x) -> CasADi column`` (m entries) on a CasADi column of n_states entries.
    soft : bool, default False
        Hard (an NLP constraint) or soft: ``h(x_k) <= s_k`` with slacks ``s_k >= 0`` and the
        exact-penalty cost ``penalty * sum(s + s**2)`` (L1 plus L2: with a large enough
        penalty the soft constraint holds exactly whenever it can).
    penalty : float, default 1e3
        Weight of the slack penalty (soft constraints only).
    name : str
    """

    function: Callable[[Any], Any]
    _: KW_ONLY
    soft: bool = False
    penalty: float = 1e3
    name: str = "state"

    def __post_init__(self) -> None:
        if not callable(self.function):
            raise TypeError(f"function: expected a callable h(x) -> CasADi column, got {type(self.function).__name__}")
        object.__setattr__(self, "penalty", check_penalty(self.penalty))

    def casadi_function(self, n_states: int) -> ca.Function:
        """``h`` as a Function (y) -> value of shape (m, 1)."""
        return column_function(self.function, n_states, f"{self.name}_constraint")


def state_box(
    low: Sequence[float] | None, high: Sequence[float] | None, soft: bool = False, penalty: float = 1e3, name: str = "state_box"
) -> StateConstraint:
    """Bounds ``low <= x <= high`` (use ``-inf``/``inf`` to leave a state free) as a StateConstraint.

    Parameters
    ----------
    low, high : array_like of shape (n_states,) or None
    soft, penalty, name
        See :class:`StateConstraint`.

    Returns
    -------
    StateConstraint
        ``h(x) <= 0`` with one row per finite bound.
    """
    if low is None and high is None:
        raise ValidationError("low, high: expected at least one of the bounds, got None for both")
    lo = None if low is None else np.asarray(low, dtype=np.float64).ravel()
    hi = None if high is None else np.asarray(high, dtype=np.float64).ravel()
    if lo is not None and hi is not None:
        if lo.shape != hi.shape:
            raise ShapeError(f"low, high: expected the same number of entries, got {lo.shape[0]} and {hi.shape[0]}")
        if np.any(lo > hi):
            i = int(np.argmax(lo > hi))
            raise ValidationError(f"low, high: expected low <= high, got low[{i}]={lo[i]} > high[{i}]={hi[i]}")
    for arr, label in ((lo, "low"), (hi, "high")):
        if arr is not None and np.any(np.isnan(arr)):
            raise ValidationError(f"{label}: expected numbers (inf for no bound), got NaN")

    return StateConstraint(_Box(lo, hi), soft=soft, penalty=penalty, name=name)


class _Box:
    """``h(x) <= 0`` of :func:`state_box`: the finite bounds' rows (a class, so that it pickles)."""

    def __init__(self, low: np.ndarray | None, high: np.ndarray | None) -> None:
        self.low, self.high = low, high

    def __call__(self, x: Any) -> Any:
        n = x.shape[0]
        rows = []
        for arr, sign in ((self.low, -1.0), (self.high, 1.0)):
            if arr is None:
                continue
            if arr.shape[0] != n:
                raise ShapeError(f"state_box: expected {n} bounds (one per state), got {arr.shape[0]}")
            rows += [sign * (x[i] - arr[i]) for i in range(n) if np.isfinite(arr[i])]
        if not rows:
            raise ValidationError("state_box: every bound is infinite, nothing to constrain")
        return ca.vertcat(*rows)


def disk(center: Sequence[float], radius: float, indices: Sequence[int] = (0, 1)) -> Callable[[Any], Any]:
    """Signed distance to a disk (positive inside): ``radius - ||y[indices] - center||``.

    Parameters
    ----------
    center : array_like of shape (len(indices),)
    radius : float
        > 0.
    indices : sequence of int
        The coordinates of ``y`` the disk lives in.

    Returns
    -------
    callable
        ``d(y) -> CasADi scalar``, the signed distance (for :class:`~pikempc.ChanceConstraint`).
    """
    idx = [int(i) for i in indices]
    c = as_point(center, "center", len(idx))
    r = float(radius)
    if not np.isfinite(r) or r <= 0:
        raise ValidationError(f"radius: expected a positive number, got {radius!r}")

    return _Disk(c, r, idx)


class _Disk:
    """The signed distance of :func:`disk` (a class, so that it pickles)."""

    def __init__(self, center: np.ndarray, radius: float, indices: list[int]) -> None:
        self.center, self.radius, self.indices = center, radius, indices

    def __call__(self, y: Any) -> Any:
        diff = ca.vertcat(*[y[i] - self.center[k] for k, i in enumerate(self.indices)])
        return self.radius - ca.sqrt(ca.sumsqr(diff) + 1e-12)
