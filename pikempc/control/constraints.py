r"""Constraints on the embedded expectation: expected-value constraints and chance constraints.

:class:`ExpectationConstraint` bounds ``E[g(y; reference) | x, u]`` (linear in the action weights of the
action-set LP). :class:`ChanceConstraint` bounds ``P(y in A | x, u)``; the set is given by a numeric
indicator (the action-set controller embeds it exactly) or by a **signed distance**
``d(y)`` of the set ``A`` (positive inside ``A``, negative outside, e.g. :func:`~pikempc.disk`). The MPC's NLP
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

from collections.abc import Callable
from dataclasses import KW_ONLY, dataclass
from typing import Any

import casadi as ca
import numpy as np

from ..base.casadi_bridge import BatchFunction, column_function
from ..base.errors import ShapeError, ValidationError
from ..base.validation import as_number, as_probability
from ..tools.costs import Cost, NumericCost, as_cost

__all__ = ["ExpectationConstraint", "ChanceConstraint", "chance_constraint", "check_penalty", "CHANCE_STEPS", "DEFAULT_EPS"]

CHANCE_STEPS = ("first", "all")

#: Default level of the smoothed indicator: ``s >= 1 - eps`` inside the set (module notes).
DEFAULT_EPS = 0.05


def check_penalty(penalty: Any) -> float:
    """A positive finite slack penalty, or a ValidationError."""
    return as_number(penalty, "penalty", "a positive finite number", lambda v: bool(np.isfinite(v)) and v > 0)


@dataclass(frozen=True)
class ExpectationConstraint:
    r"""``E[g(y; z) | x, u] <= upper``, embedded like the cost (linear in the action weights).

    Parameters
    ----------
    function : callable
        ``g(Y, reference) -> (n,)`` vectorised over the rows of Y (n, n_outputs).
    upper : float
        The bound (e.g. the risk level delta of a chance constraint).
    name : str
    uses_reference : bool, default True
        False when ``g`` ignores the reference (e.g. a chance constraint): its sample weights
        are then solved once when the controller is built instead of at every step.
    """

    function: Callable[[np.ndarray, np.ndarray], Any]
    _: KW_ONLY
    upper: float
    name: str = "constraint"
    uses_reference: bool = True

    def __post_init__(self) -> None:
        if not callable(self.function):
            raise TypeError(f"function: expected a callable g(Y, reference) -> (n,), got {type(self.function).__name__}")
        upper = as_number(self.upper, "upper", "a finite number (the bound)", valid=lambda v: True)
        if not np.isfinite(upper):
            raise ValidationError(f"upper: expected a finite bound, got {self.upper!r}")
        object.__setattr__(self, "upper", upper)

    def expectation_cost(self, n_outputs: int, n_reference: int) -> Cost:
        """``g`` as a numeric Cost, taking the controller's reference when :attr:`uses_reference`.

        Parameters
        ----------
        n_outputs : int
            The embedding's number of outputs (unused here: ``g`` is numeric and vectorised).
        n_reference : int
            The length of the controller's reference vector.

        Returns
        -------
        Cost
            ``g(Y, reference)`` (a :class:`~pikempc.NumericCost` for a numpy callable) with
            ``n_reference`` reference entries (0 when ``uses_reference`` is False).
        """
        return as_cost(self.function, n_reference if self.uses_reference else 0, numeric=True)


def chance_constraint(indicator: Callable[[np.ndarray], Any], delta: float, name: str = "chance") -> ChanceConstraint:
    """``P(y in A | x, u) = E[1{y in A}] <= delta`` from a vectorised ``indicator(Y) -> bool (n,)``.

    The embedded probability is an estimate: it can leave [0, 1] slightly. For the MPC give the
    set by a signed distance instead: ``ChanceConstraint(signed_distance, delta=delta)``.

    Parameters
    ----------
    indicator : callable
        ``indicator(Y) -> bool (n,)``, vectorised over the rows of Y (n, n_outputs).
    delta : float
        The admissible probability, in [0, 1].
    name : str
        Name of the constraint (in step details).

    Returns
    -------
    ChanceConstraint
        In its indicator form, for the :class:`ActionSetController`.
    """
    delta = as_probability(delta, "delta")
    if not callable(indicator):
        raise TypeError(f"indicator: expected a callable indicator(Y) -> (n,) of bools, got {type(indicator).__name__}")
    return ChanceConstraint(indicator=indicator, delta=delta, name=name)


@dataclass(frozen=True)
class ChanceConstraint:
    """``P(y in A | x, u) <= delta``, the set given by a signed distance or an indicator (module notes).

    The one chance-constraint concept of pikempc: the action-set controller embeds its exact
    indicator (an LP row), the MPC its smoothed indicator (an NLP row) and reports the exact one.

    Parameters
    ----------
    signed_distance : callable, optional
        ``d(y) -> CasADi scalar`` on a CasADi column of n_outputs entries, positive inside
        ``A = {y : d(y) > 0}`` (e.g. :func:`~pikempc.disk`). Needed by the MPC (smoothed indicator).
    delta : float
        The admissible probability. With a signed distance it must be in (0, 1] (0 is
        rejected: the smoothed indicator is positive everywhere, so the NLP could never meet it). The NLP constrains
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
    indicator : callable, optional
        Instead of a signed distance: a numeric ``indicator(Y) -> bool (n,)`` vectorised over the
        rows of Y (the exact indicator only: usable by the action-set controller, not the MPC).
        :func:`chance_constraint` builds this form.
    """

    signed_distance: Callable[[Any], Any] | None = None
    _: KW_ONLY
    delta: float
    sharpness: float = 20.0
    steps: str = "all"
    soft: bool = False
    penalty: float = 1e4
    name: str = "chance"
    eps: float = DEFAULT_EPS
    indicator: Callable[[np.ndarray], Any] | None = None

    def __post_init__(self) -> None:
        delta = as_probability(self.delta, "delta")
        if (self.signed_distance is None) == (self.indicator is None):
            raise TypeError("ChanceConstraint: expected exactly one of signed_distance (a CasADi d(y)) and indicator (a numeric indicator(Y))")
        if self.indicator is not None and not callable(self.indicator):
            raise TypeError(f"indicator: expected a callable indicator(Y) -> (n,) of bools, got {type(self.indicator).__name__}")
        if self.signed_distance is not None and not callable(self.signed_distance):
            raise TypeError(f"signed_distance: expected a callable d(y) -> CasADi scalar, got {type(self.signed_distance).__name__}")
        if delta == 0.0 and self.signed_distance is not None:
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
        object.__setattr__(self, "penalty", check_penalty(self.penalty))

    @property
    def upper(self) -> float:
        """The bound of the embedded expectation (``delta``)."""
        return self.delta

    @property
    def uses_reference(self) -> bool:
        """A chance constraint takes no reference."""
        return False

    def expectation_cost(self, n_outputs: int, n_reference: int = 0) -> Cost:
        """The exact indicator of the set as a Cost (what the action-set LP embeds).

        Parameters
        ----------
        n_outputs : int
            The embedding's number of outputs (the length of the column the signed distance takes).
        n_reference : int, default 0
            Ignored: a chance constraint takes no reference.

        Returns
        -------
        NumericCost
            ``1{y in A}``, from the indicator or from ``1{d(y) > 0}``.
        """
        return self.indicator_cost(None if self.indicator is not None else self.distance_function(n_outputs))

    def distance_function(self, n_states: int) -> ca.Function:
        """The signed distance ``d`` as a CasADi Function.

        Parameters
        ----------
        n_states : int
            The length of the column ``y`` it takes (the embedding's outputs).

        Returns
        -------
        casadi.Function
            ``(y) -> d(y)``, a scalar.

        Raises
        ------
        ValidationError
            For a chance constraint given by a numeric indicator (no signed distance).
        """
        if self.signed_distance is None:
            raise ValidationError(
                f"{self.name}: this chance constraint is given by a numeric indicator; the MPC needs a signed distance "
                "d(y) (positive inside the set) for its smoothed indicator: ChanceConstraint(signed_distance, delta=delta)"
            )
        fn = column_function(self.signed_distance, n_states, f"{self.name}_distance")
        if fn.numel_out(0) != 1:
            raise ShapeError(f"signed_distance: expected a scalar expression, got {fn.numel_out(0)} entries")
        return fn

    def smoothed(self, y: Any, distance: ca.Function) -> Any:
        """The smoothed indicator ``sigmoid(kappa d(y) + logit(1 - eps))`` on a CasADi column ``y``.

        An upper bound of ``(1 - eps) 1{d(y) > 0}``: ``>= 1 - eps`` inside the set, ``1 - eps``
        on its boundary (module notes).

        Parameters
        ----------
        y : casadi.SX or casadi.MX
            A column of n_outputs entries.
        distance : casadi.Function
            The signed distance, as from :meth:`distance_function`.

        Returns
        -------
        casadi.SX or casadi.MX
            A scalar expression in (0, 1).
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
        """The smoothed indicator as a :class:`~pikempc.Cost` without reference (what the NLP embeds).

        Parameters
        ----------
        distance : casadi.Function
            The signed distance, as from :meth:`distance_function`.

        Returns
        -------
        Cost
        """
        return Cost(lambda y, reference: self.smoothed(y, distance), name=f"{self.name}_smoothed")

    def indicator_cost(self, distance: ca.Function | None) -> NumericCost:
        """The exact indicator ``1{y in A}`` as a numeric :class:`~pikempc.Cost` (vectorised over rows).

        Parameters
        ----------
        distance : casadi.Function or None
            The signed distance (the cost is then ``1{d(y) > 0}``), or None for the numeric indicator.

        Returns
        -------
        NumericCost
        """
        name = f"{self.name}_indicator"
        return NumericCost(_Indicator(self.indicator) if distance is None else _Inside(distance), name=name)


class _Indicator:
    """A numeric indicator ``indicator(Y)`` as floats, a cost ``(Y, reference) -> (n,)`` (a class, so that it pickles)."""

    def __init__(self, indicator: Callable[[np.ndarray], Any]) -> None:
        self.indicator = indicator

    def __call__(self, Y: np.ndarray, reference: np.ndarray) -> np.ndarray:
        return np.asarray(self.indicator(Y), dtype=np.float64)


class _Inside:
    """``1{d(y) > 0}`` of a signed distance Function over rows, a cost ``(Y, reference) -> (n,)`` (a class, so that it pickles)."""

    def __init__(self, distance: ca.Function) -> None:
        self.batch = BatchFunction(distance)

    def __call__(self, Y: np.ndarray, reference: np.ndarray) -> np.ndarray:
        return (self.batch(Y).ravel() > 0).astype(np.float64)
