r"""Constraints of the MPC problem: state constraints (hard or soft) and embedded chance constraints.

State constraints ``h(x) <= 0`` apply to the predicted states :math:`x_1, \dots, x_H`.

A chance constraint :math:`P(y \in A \mid x, u) \le \delta` is given through a **signed distance**
``d(y)`` of the set ``A`` (positive inside ``A``, negative outside, e.g. :func:`disk`). The NLP
cannot use the indicator :math:`1\{d(y) > 0\}` (it is not differentiable), so it uses the
**shifted smoothed indicator**

.. math:: s(y) = \sigma\bigl(\kappa\, d(y) + \operatorname{logit}(1 - \varepsilon)\bigr),
          \qquad \sigma(z) = \frac{1}{1 + e^{-z}},

with sharpness :math:`\kappa` (units 1/distance) and a level :math:`\varepsilon` (default
:data:`DEFAULT_EPS` = 0.05): :math:`s = 1 - \varepsilon` on the boundary of ``A`` and
:math:`s \ge 1 - \varepsilon` inside, so :math:`(1 - \varepsilon)\,1\{A\} \le s` everywhere and,
for a true probability distribution,

.. math:: \mathbb E[s(y)] \le \delta \;\Rightarrow\; P(y \in A) \le \delta / (1 - \varepsilon).

(An unshifted sigmoid is 1/2 on the boundary and below 1 inside, so ``E[s] <= delta`` would say
nothing about ``P(A)``.) The price is conservatism outside ``A``: ``s`` falls to ``eps`` only at
distance :math:`2\operatorname{logit}(1-\varepsilon)/\kappa` (0.29 for the defaults) outside.

At the first step the constraint is the embedded expectation
:math:`\mathbb E[s(y) \mid x_0, u_0] \le \delta` (PAPER.md section 3). **With an embedding this
is an estimate, not a guarantee**: the embedded expectation is a signed combination of the
samples (the weights ``W`` can be negative and need not sum to one), so it is not monotone and the
bound above holds for the embedded probabilities only approximately. With a deterministic model
(the prior alone, or the true model) it is exact: ``s(x_1) <= delta < 1 - eps`` keeps ``x_1``
outside ``A``. ``delta`` must be > 0 (``s > 0`` everywhere, so ``delta = 0`` can never be met);
``delta >= 1 - eps`` leaves the constraint vacuous.

At later steps only the mean prediction is available, so ``steps="all"`` imposes
:math:`s(\hat x_{k+1}) \le \delta` on the mean, i.e. a margin of
:math:`(\operatorname{logit}(1-\varepsilon) - \operatorname{logit}(\delta))/\kappa` between the
predicted mean and ``A``: a deterministic tightening, not a probability. Every step reports the
embedded probability of the **exact** indicator at the applied input (an estimate: it can leave
[0, 1] slightly).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import casadi as ca
import numpy as np

from ..base.casadi_bridge import BatchFunction
from ..base.errors import ShapeError, ValidationError
from ..base.validation import as_number, as_point, as_probability
from ..tools.costs import Cost, NumericCost

__all__ = ["StateConstraint", "ChanceConstraint", "state_box", "disk", "CHANCE_STEPS", "DEFAULT_EPS"]

CHANCE_STEPS = ("first", "all")

#: Default level of the smoothed indicator: ``s >= 1 - eps`` inside the set (module notes).
DEFAULT_EPS = 0.05


def _check_penalty(penalty: Any) -> float:
    return as_number(penalty, "penalty", "a positive finite number", lambda v: bool(np.isfinite(v)) and v > 0)


def _expression(fn: Callable[[Any], Any], n: int, name: str) -> ca.Function:
    """``fn`` called once on an SX column of ``n`` entries, as a Function (y) -> column."""
    y = ca.SX.sym("y", n)
    try:
        value = fn(y)
    except (TypeError, IndexError, RuntimeError) as exc:
        raise TypeError(f"{name}: expected a callable on a CasADi column of {n} entries, calling it failed: {exc}") from None
    value = value if isinstance(value, ca.SX) else ca.SX(value)
    if value.numel() == 0 or value.size2() != 1:
        raise ShapeError(f"{name}: expected a non-empty column expression, got shape {value.shape}")
    return ca.Function(name, [y], [value], ["y"], ["value"])


@dataclass(frozen=True)
class StateConstraint:
    """``h(x) <= 0`` on every predicted state ``x_1 .. x_H``.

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
    soft: bool = False
    penalty: float = 1e3
    name: str = "state"

    def __post_init__(self) -> None:
        if not callable(self.function):
            raise TypeError(f"function: expected a callable h(x) -> CasADi column, got {type(self.function).__name__}")
        object.__setattr__(self, "penalty", _check_penalty(self.penalty))

    def casadi_function(self, n_states: int) -> ca.Function:
        """``h`` as a Function (y) -> value of shape (m, 1)."""
        return _expression(self.function, n_states, f"{self.name}_constraint")


def state_box(
    low: Sequence[float] | None, high: Sequence[float] | None, soft: bool = False, penalty: float = 1e3, name: str = "state_box"
) -> StateConstraint:
    """Bounds ``low <= x <= high`` (use ``-inf``/``inf`` to leave a state free) as a StateConstraint.

    Parameters
    ----------
    low, high : array_like of shape (n_states,) or None
    soft, penalty, name
        See :class:`StateConstraint`.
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

    def h(x: Any) -> Any:
        n = x.shape[0]
        rows = []
        for arr, sign in ((lo, -1.0), (hi, 1.0)):
            if arr is None:
                continue
            if arr.shape[0] != n:
                raise ShapeError(f"state_box: expected {n} bounds (one per state), got {arr.shape[0]}")
            rows += [sign * (x[i] - arr[i]) for i in range(n) if np.isfinite(arr[i])]
        if not rows:
            raise ValidationError("state_box: every bound is infinite, nothing to constrain")
        return ca.vertcat(*rows)

    return StateConstraint(h, soft, penalty, name)


def disk(center: Sequence[float], radius: float, indices: Sequence[int] = (0, 1)) -> Callable[[Any], Any]:
    """Signed distance to a disk (positive inside): ``radius - ||y[indices] - center||``.

    Parameters
    ----------
    center : array_like of shape (len(indices),)
    radius : float
        > 0.
    indices : sequence of int
        The coordinates of ``y`` the disk lives in.
    """
    idx = [int(i) for i in indices]
    c = as_point(center, "center", len(idx))
    r = float(radius)
    if not np.isfinite(r) or r <= 0:
        raise ValidationError(f"radius: expected a positive number, got {radius!r}")

    def signed_distance(y: Any) -> Any:
        diff = ca.vertcat(*[y[i] - c[k] for k, i in enumerate(idx)])
        return r - ca.sqrt(ca.sumsqr(diff) + 1e-12)

    return signed_distance


@dataclass(frozen=True)
class ChanceConstraint:
    """``P(y in A | x, u) <= delta`` with ``A = {y : d(y) > 0}`` (see the module notes).

    Parameters
    ----------
    signed_distance : callable
        ``d(y) -> CasADi scalar`` on a CasADi column of n_states entries, positive inside A
        (e.g. :func:`disk`).
    delta : float
        The admissible probability, in (0, 1] (0 is rejected: the smoothed indicator is
        positive everywhere, so the NLP could never meet it). The NLP constrains
        ``E[s(y)] <= delta``, which bounds ``P(y in A)`` by ``delta / (1 - eps)`` for a true
        distribution; for an embedding (signed weights) this is an estimate, not a guarantee.
    sharpness : float, default 20.0
        ``kappa`` of the smoothed indicator ``sigmoid(kappa d(y) + logit(1 - eps))`` (1/distance).
    eps : float, default DEFAULT_EPS (0.05)
        Level of the smoothed indicator, in (0, 1): ``s >= 1 - eps`` inside ``A`` (so that
        ``(1 - eps) 1{A} <= s``) and ``s = 1 - eps`` on its boundary.
    steps : {"all", "first"}
        ``"first"``: only the embedded constraint at the first step. ``"all"``: also the
        smoothed indicator on the mean prediction at steps 2..H (a tightening).
    soft : bool, default False
        Add a slack ``s >= 0`` (``<= delta + s``) with penalty ``penalty * (s + s**2)``.
    penalty : float, default 1e4
    name : str
    """

    signed_distance: Callable[[Any], Any]
    delta: float
    sharpness: float = 20.0
    steps: str = "all"
    soft: bool = False
    penalty: float = 1e4
    name: str = "chance"
    eps: float = DEFAULT_EPS

    def __post_init__(self) -> None:
        if not callable(self.signed_distance):
            raise TypeError(f"signed_distance: expected a callable d(y) -> CasADi scalar, got {type(self.signed_distance).__name__}")
        delta = as_probability(self.delta, "delta")
        if delta == 0.0:
            raise ValidationError(
                "delta: expected a probability in (0, 1], got 0; the NLP constrains the smoothed indicator, which is "
                "positive everywhere, so E[s] <= 0 can never be met (use a small positive delta, e.g. 1e-3)"
            )
        eps = as_number(self.eps, "eps", "a number in (0, 1)", lambda v: 0.0 < v < 1.0)
        kappa = as_number(self.sharpness, "sharpness", "a positive number (1/distance)", lambda v: bool(np.isfinite(v)) and v > 0)
        if self.steps not in CHANCE_STEPS:
            raise ValidationError(f"steps: expected one of {list(CHANCE_STEPS)}, got {self.steps!r}")
        object.__setattr__(self, "delta", delta)
        object.__setattr__(self, "sharpness", kappa)
        object.__setattr__(self, "eps", eps)
        object.__setattr__(self, "penalty", _check_penalty(self.penalty))

    def distance_function(self, n_states: int) -> ca.Function:
        """``d`` as a Function (y) -> scalar."""
        fn = _expression(self.signed_distance, n_states, f"{self.name}_distance")
        if fn.numel_out(0) != 1:
            raise ShapeError(f"signed_distance: expected a scalar expression, got {fn.numel_out(0)} entries")
        return fn

    def smoothed(self, y: Any, distance: ca.Function) -> Any:
        """The smoothed indicator ``sigmoid(kappa d(y) + logit(1 - eps))`` on a CasADi column ``y``.

        An upper bound of ``(1 - eps) 1{d(y) > 0}``: ``>= 1 - eps`` inside the set, ``1 - eps``
        on its boundary (module notes).
        """
        return 1.0 / (1.0 + ca.exp(-(self.sharpness * distance(y) + self.offset)))

    @property
    def offset(self) -> float:
        """``logit(1 - eps) = log((1 - eps) / eps)``, the shift of the sigmoid's argument."""
        return float(np.log((1.0 - self.eps) / self.eps))

    @property
    def probability_bound(self) -> float:
        """``delta / (1 - eps)``: the bound on ``P(y in A)`` that ``E[s] <= delta`` implies for a
        true distribution (for an embedding an estimate, module notes)."""
        return self.delta / (1.0 - self.eps)

    def smoothed_cost(self, distance: ca.Function) -> Cost:
        """The smoothed indicator as a :class:`~pikempc.Cost` without reference (what the NLP embeds)."""
        return Cost(lambda y, reference: self.smoothed(y, distance), name=f"{self.name}_smoothed")

    def indicator_cost(self, distance: ca.Function) -> NumericCost:
        """The exact indicator ``1{d(y) > 0}`` as a numeric :class:`~pikempc.Cost` (vectorised over rows)."""
        batch = BatchFunction(distance)
        return NumericCost(lambda Y, reference: (batch(Y).ravel() > 0).astype(np.float64), name=f"{self.name}_indicator")
