r"""State constraints of the MPC problem (exact-penalty by default, or hard), and signed distances of sets for chance constraints.

State constraints ``h(x) <= 0`` apply to the predicted states :math:`x_1, \dots, x_H`. Chance
constraints are :class:`~pikempc.ChanceConstraint` (:mod:`pikempc.control.constraints`).

**Exact penalty.** By default a state constraint is ``h(x_k) <= s_k`` with slacks ``s_k >= 0``
and the cost ``penalty * sum(s + s**2)``, so the NLP always has a feasible point. The L1 part
makes the penalty *exact*: at a local solution of the hard problem with multipliers
:math:`\mu \ge 0` of the constraint rows, every ``penalty > max(mu)`` makes that solution
(with ``s = 0``) a local solution of the penalised problem, so nothing is lost where the hard
problem is feasible and the violation is reported where it is not. The L2 part only adds
curvature on the slacks (a positive definite QP block for the real-time iteration); its slope at
``s = 0`` is zero, so it does not change the exactness rule. The multiplier scales with the
cost: ``mu`` is the marginal cost of tightening the bound, so choose ``penalty`` well above the
cost's change per unit of constraint. With :data:`DEFAULT_STATE_PENALTY` = 1e3: on
``examples/cartpole_mpc.py`` (stage weights 10 on position and angle) the largest multiplier of the
hard cart limit over 5 seeds was 295 (true model) and 274 (PIKE), and the exact-penalty closed
loops equalled the hard ones.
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

__all__ = ["StateConstraint", "ChanceConstraint", "state_box", "disk", "CHANCE_STEPS", "DEFAULT_EPS", "DEFAULT_STATE_PENALTY"]

#: The default exact-penalty weight of a state constraint (see the module docstring for the rule).
DEFAULT_STATE_PENALTY = 1e3


@dataclass(frozen=True)
class StateConstraint:
    """``h(x) <= 0`` on every predicted state, ``x_1`` to ``x_H``.

    Parameters
    ----------
    function : callable
        ``h(x) -> CasADi column`` (m entries) on a CasADi column of n_states entries.
    hard : bool, default False
        False: the exact penalty (module docstring): ``h(x_k) <= s_k``, ``s_k >= 0``, cost
        ``penalty * sum(s + s**2)``; the NLP is always feasible and the step reports the
        violation (``details["state_violation"]``). True: a strict NLP constraint; where no
        plan meets it the step fails with status ``"infeasible"`` (or ``"solver_failed"``)
        and the controller's fallback.
    penalty : float, default DEFAULT_STATE_PENALTY (1e3)
        The slack weight (not with ``hard=True``). Exact when larger than the largest multiplier
        of the hard constraint's rows.
    name : str
    soft : bool, optional
        The former spelling: ``soft=True`` is the default, ``soft=False`` is ``hard=True``.
        After construction ``soft`` is always ``not hard``.
    """

    function: Callable[[Any], Any]
    _: KW_ONLY
    hard: bool = False
    penalty: float = DEFAULT_STATE_PENALTY
    name: str = "state"
    soft: bool | None = None

    def __post_init__(self) -> None:
        if not callable(self.function):
            raise TypeError(f"function: expected a callable h(x) -> CasADi column, got {type(self.function).__name__}")
        for flag in ("hard", "soft"):
            value = getattr(self, flag)
            if not isinstance(value, (bool, np.bool_)) and not (flag == "soft" and value is None):
                raise TypeError(f"{flag}: expected True or False, got {value!r}")
        hard = bool(self.hard)
        if self.soft is not None:
            if hard and self.soft:
                raise ValidationError("hard, soft: contradictory, got hard=True and soft=True (soft is the former spelling of hard=False)")
            hard = not self.soft
        object.__setattr__(self, "hard", hard)
        object.__setattr__(self, "soft", not hard)
        object.__setattr__(self, "penalty", check_penalty(self.penalty))

    def casadi_function(self, n_states: int) -> ca.Function:
        """``h`` as a CasADi Function.

        Parameters
        ----------
        n_states : int
            The length of the state column it takes.

        Returns
        -------
        casadi.Function
            ``(x) -> h(x)``, a column of shape (m, 1) (feasible where every entry is ``<= 0``).
        """
        return column_function(self.function, n_states, f"{self.name}_constraint")


def state_box(
    low: Sequence[float] | None,
    high: Sequence[float] | None,
    *,
    hard: bool = False,
    penalty: float = DEFAULT_STATE_PENALTY,
    name: str = "state_box",
    soft: bool | None = None,
) -> StateConstraint:
    """Bounds ``low <= x <= high`` (use ``-inf``/``inf`` to leave a state free) as a StateConstraint.

    Parameters
    ----------
    low, high : array_like of shape (n_states,) or None
    hard, penalty, name, soft
        See :class:`StateConstraint` (exact-penalty slacks by default, ``hard=True`` strict).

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

    return StateConstraint(_Box(lo, hi), hard=hard, penalty=penalty, name=name, soft=soft)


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
