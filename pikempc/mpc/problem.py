"""The MPC problem: prediction model, horizon, costs, input limits, constraints and reference."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import casadi as ca
import numpy as np

from ..base.errors import ShapeError, ValidationError
from ..base.validation import as_int, as_point, as_samples, check_kwargs_empty
from ..blocks.spaces import InputBox
from ..tools.costs import TrackingCost
from ..tools.stage_cost import StageCost, scalar_expression
from ..embedding.estimator import KernelEmbedding
from ..tools.discrete_model import DiscreteModel
from .constraints import ChanceConstraint, StateConstraint
from .linearize import lqr_terminal_cost
from .prediction import PredictionModel

__all__ = ["MPCProblem"]


class MPCProblem:
    r"""An H-step MPC problem with an embedding (or a model) as prediction model.

    The objective, for the current state :math:`x_0` and reference rows :math:`r_0..r_{H-1}`
    (row ``k`` is the target of the state reached after input ``u_k``, as in the closed-loop
    simulator), is

    .. math:: \mathbb E[\ell(y, u_0, r_0) \mid x_0, u_0] + \sum_{k=1}^{H-1} \ell(\hat x_{k+1}, u_k, r_k)
              + V(\hat x_H, r_{H-1}) + \text{penalties}

    with the first term the embedded expectation (exact) and :math:`\hat x` the mean prediction
    (an approximation); see :mod:`pikempc.mpc.prediction`.

    **First-step convention for a separable stage cost.** The first term is computed from the split

    .. math:: \ell(y, u, r) = \ell(y, 0, r) + \bigl[\ell(0, u, r) - \ell(0, 0, r)\bigr]

    (exact for an additively separable ``l``): the state part :math:`\ell(y, 0, r)` is embedded
    (:class:`~pikempc.tools.stage_cost.StageCost`; in the paper form
    :math:`a^\top K(x_0, u_0) + \ell(\tilde f(x_0, u_0), 0, r)`), and the input part in brackets
    is added exactly, not embedded. For a true distribution any split gives the same value. An embedding's
    weights need not sum to one (always so for a data-driven embedding, where
    :math:`\sum_i \beta_i \ne 1`), so embedding a constant is not the constant, and the result
    depends on where the split puts the constants: embedding the whole of ``l`` (or moving a
    constant between the two parts) gives a different first-step cost. This is a documented
    convention, not a bug; the core :class:`~pikempc.EmbeddedCost` of ``l(y, 0, r)`` plus the
    exact input part is what the NLP uses (and what the tests compare against).

    Parameters
    ----------
    model : KernelEmbedding or DiscreteModel
        A fitted embedding (PIKE or data-driven), or a deterministic model (the prior alone,
        or the true model for comparison).
    horizon : int
        H >= 1.
    stage_cost : callable or TrackingCost
        ``l(x, u, r) -> CasADi scalar`` on CasADi columns (x: n_states, u: n_inputs,
        r: n_reference), or a :class:`~pikempc.control.TrackingCost` (``l = c(x; r)``). With an
        embedding, ``l`` must be additively separable in ``x`` and ``u`` (e.g. tracking plus
        input penalty) so that its first-step expectation is exact; this is checked.
    terminal_cost : callable or "lqr", optional
        ``V(x, r) -> CasADi scalar`` with ``r`` the last reference row. ``"lqr"``:
        ``(x - x*)^T P (x - x*)`` with ``P`` from ``control.dlqr`` of the prediction linearised
        at the equilibrium ``lqr_target = (x*, u*)`` (:func:`~pikempc.mpc.linearize.lqr_terminal_cost`;
        a ValidationError when ``f(x*, u*) != x*``).
    lqr_target : (array_like, array_like), optional
        ``(x*, u*)`` for ``terminal_cost="lqr"`` (required there).
    lqr_weights : (array_like, array_like), optional
        ``(Q, R)`` for ``terminal_cost="lqr"``; default the stage cost's Hessians in ``x`` and
        ``u`` at ``(x*, u*)`` and reference 0 (exact for a quadratic stage cost).
    input_change_penalty : array_like of shape (n_inputs,), optional
        Weights ``w`` of the cost ``sum_k sum_i w_i (u_k - u_{k-1})_i^2`` over the horizon,
        ``u_{-1}`` the input applied at the previous step (no term for ``u_0`` on the first
        step of a run); a soft companion of the hard ``input_rate``.
    n_reference : int, optional
        Width of a reference row; taken from a TrackingCost, default 0 otherwise.
    input_box : InputBox or (low, high), optional
        Bounds on every input ``u_0..u_{H-1}`` (hard).
    input_rate : array_like of shape (n_inputs,), optional
        ``|u_k - u_{k-1}| <= input_rate`` (hard), ``u_{-1}`` being the input applied at the
        previous step (no rate limit on the first step of a run).
    state_constraints : sequence of StateConstraint
        On the predicted states ``x_1..x_H`` (the mean prediction with an embedding); exact-penalty
        slacks by default (always feasible, the violation in ``details["state_violation"]``),
        strict with ``hard=True``. They hold on the closed loop exactly only when the prediction
        is exact (e.g. the true model without noise); under model error or disturbance a hard
        constraint can become infeasible (status ``"infeasible"``), a default one is violated
        and reports it.
    chance_constraints : sequence of ChanceConstraint
    reference : array_like of shape (n_rows, n_reference) or callable, optional
        A stored reference: ``step(x, t)`` without a reference uses rows ``t..t+H-1`` (the
        last row repeated past the end), or ``reference(t + k)`` for a callable.
    """

    def __init__(
        self,
        model: KernelEmbedding | DiscreteModel,
        *,
        horizon: int,
        stage_cost: Callable[..., Any] | TrackingCost,
        terminal_cost: Callable[..., Any] | str | None = None,
        n_reference: int | None = None,
        input_box: InputBox | tuple[Sequence[float], Sequence[float]] | None = None,
        input_rate: Sequence[float] | None = None,
        state_constraints: Sequence[StateConstraint] = (),
        chance_constraints: Sequence[ChanceConstraint] = (),
        reference: Any = None,
        lqr_target: tuple[Any, Any] | None = None,
        lqr_weights: tuple[Any, Any] | None = None,
        input_change_penalty: Sequence[float] | None = None,
        **kwargs: Any,
    ) -> None:
        check_kwargs_empty(kwargs, "MPCProblem()")
        self.prediction = PredictionModel(model)
        self.model = model
        self.n_states, self.n_inputs = self.prediction.n_states, self.prediction.n_inputs
        self.horizon = as_int(horizon, "horizon", minimum=1, description="an integer H >= 1")
        #: The stage cost with its first-step split (state part embedded, input part exact).
        self.stage_cost = StageCost(stage_cost, n_states=self.n_states, n_inputs=self.n_inputs, n_reference=n_reference)
        self.n_reference = self.stage_cost.n_reference
        self.stage = self.stage_cost.function
        #: The LQR terminal weight ``P`` (None unless ``terminal_cost="lqr"``).
        self.lqr_P: np.ndarray | None = None
        if isinstance(terminal_cost, str):
            terminal_cost = self._lqr_terminal(terminal_cost, lqr_target, lqr_weights)
        elif lqr_target is not None or lqr_weights is not None:
            raise ValidationError("lqr_target, lqr_weights: only with terminal_cost='lqr'")
        self.terminal = None if terminal_cost is None else _terminal_function(terminal_cost, self.n_states, self.n_reference)
        self.separable = self.stage_cost.separable
        if self.prediction.is_embedding and not self.separable:
            raise ValidationError(
                "stage_cost: with an embedding as prediction model the stage cost must be additively separable "
                "in x and u, l(x, u, r) = l_x(x, r) + l_u(u, r) (its first-step expectation is then exact); "
                "got one whose x-gradient depends on u"
            )
        self.input_box = _input_box(input_box, self.n_inputs)
        self.input_rate = None if input_rate is None else _input_rate(input_rate, self.n_inputs)
        self.input_change_penalty = None if input_change_penalty is None else _change_penalty(input_change_penalty, self.n_inputs)
        self.state_constraints = _typed(state_constraints, StateConstraint, "state_constraints")
        self.chance_constraints = _typed(chance_constraints, ChanceConstraint, "chance_constraints")
        for c in self.chance_constraints:
            c.distance_function(self.n_states)  # the NLP needs a signed distance: a clear error now, not at build
        self._reference = self._check_stored_reference(reference)

    def __repr__(self) -> str:
        kind = type(self.model).__name__
        return (
            f"MPCProblem({kind}, horizon={self.horizon}, n_reference={self.n_reference}, "
            f"state_constraints={len(self.state_constraints)}, chance_constraints={len(self.chance_constraints)})"
        )

    def _lqr_terminal(self, name: str, target: Any, weights: Any) -> Callable[..., Any]:
        if name != "lqr":
            raise ValidationError(f"terminal_cost: expected a callable V(x, r) or 'lqr', got {name!r}")
        if target is None or len(target) != 2:
            raise ValidationError("lqr_target: terminal_cost='lqr' needs the equilibrium (x*, u*) as lqr_target=(state, input)")
        x_t = as_point(target[0], "lqr_target state", self.n_states)
        u_t = as_point(target[1], "lqr_target input", self.n_inputs)
        if weights is None:
            x, u = ca.SX.sym("x", self.n_states), ca.SX.sym("u", self.n_inputs)
            l = self.stage(x, u, ca.DM.zeros(self.n_reference))
            hx = ca.Function("hx", [x, u], [ca.hessian(l, x)[0], ca.hessian(l, u)[0]])
            weights = tuple(np.asarray(m.full()) for m in hx(x_t, u_t))
        elif len(weights) != 2:
            raise ValidationError("lqr_weights: expected a pair (Q, R)")
        V, self.lqr_P = lqr_terminal_cost(self.prediction, x_t, u_t, weights[0], weights[1])
        return V

    # ---------------------------------------------------------------- references
    def _check_stored_reference(self, reference: Any) -> Any:
        if reference is None or callable(reference):
            return reference
        if self.n_reference == 0:
            raise ShapeError(f"reference: this problem takes no reference (n_reference = 0), got shape {np.shape(reference)}")
        arr = np.asarray(reference, dtype=np.float64) if not isinstance(reference, np.ndarray) else reference
        if arr.ndim != 2 or arr.shape[1] != self.n_reference or arr.shape[0] < 1:
            raise ShapeError(
                f"reference: expected an array of shape (n_rows, {self.n_reference}) with n_rows >= 1, got shape {np.shape(reference)}"
            )
        return as_samples(arr, "reference", n_dim=self.n_reference)

    def reference_window(self, t: int, reference: Any = None) -> np.ndarray:
        """The H reference rows of step ``t``.

        Parameters
        ----------
        t : int
            The step (the index of the first row taken from a stored reference).
        reference : array_like of shape (H, n_reference), optional
            Given: validated and returned. None: rows ``t..t+H-1`` of the stored reference (the
            last row repeated past its end), or ``reference(t + k)`` of a stored callable.

        Returns
        -------
        ndarray of shape (H, n_reference)
        """
        H, n = self.horizon, self.n_reference
        if reference is not None:
            arr = np.asarray(reference, dtype=np.float64)
            if n == 0 and arr.size == 0:
                return np.zeros((H, 0))
            if arr.ndim == 1 and H == 1 and arr.shape[0] == n:
                arr = arr.reshape(1, n)
            if arr.shape != (H, n):
                raise ShapeError(
                    f"reference: expected the next H={H} reference rows, an array of shape ({H}, {n}), got shape {arr.shape}"
                )
            return as_samples(arr, "reference", n_dim=n, n_samples=H)
        if n == 0:
            return np.zeros((H, 0))
        stored = self._reference
        if stored is None:
            raise ShapeError(f"reference: expected an array of shape ({H}, {n}) (the problem stores no reference), got None")
        if callable(stored):
            return np.vstack([as_point(stored(t + k), f"reference({t + k})", n) for k in range(H)])
        idx = np.minimum(np.arange(t, t + H), stored.shape[0] - 1)
        return stored[idx]

    @property
    def has_stored_reference(self) -> bool:
        return self._reference is not None


def _terminal_function(cost: Any, n_x: int, n_r: int) -> ca.Function:
    if not callable(cost):
        raise TypeError(f"terminal_cost: expected a callable V(x, r) on CasADi columns, got {type(cost).__name__}")
    x, r = ca.SX.sym("x", n_x), ca.SX.sym("reference", n_r)
    try:
        value = cost(x, r)
    except (TypeError, IndexError, RuntimeError) as exc:
        raise TypeError(f"terminal_cost: expected a callable V(x, r) on CasADi columns, calling it failed: {exc}") from None
    return ca.Function("terminal_cost", [x, r], [scalar_expression(value, "terminal_cost")], ["x", "reference"], ["V"])


def _input_box(box: Any, n_u: int) -> InputBox | None:
    return InputBox.coerce(box, "input_box", n_u)


def _input_rate(rate: Any, n_u: int) -> np.ndarray:
    arr = np.asarray(rate, dtype=np.float64).ravel()
    if arr.shape == (1,) and n_u > 1:
        arr = np.repeat(arr, n_u)
    if arr.shape != (n_u,):
        raise ShapeError(f"input_rate: expected {n_u} entries (one per input), got {arr.shape[0]}")
    if np.any(np.isnan(arr)) or np.any(arr <= 0):
        raise ValidationError(f"input_rate: expected positive limits (inf for none), got {arr.tolist()}")
    return arr


def _change_penalty(weights: Any, n_u: int) -> np.ndarray:
    arr = np.asarray(weights, dtype=np.float64).ravel()
    if arr.shape == (1,) and n_u > 1:
        arr = np.repeat(arr, n_u)
    if arr.shape != (n_u,):
        raise ShapeError(f"input_change_penalty: expected {n_u} weights (one per input), got {arr.shape[0]}")
    if not np.all(np.isfinite(arr)) or np.any(arr < 0):
        raise ValidationError(f"input_change_penalty: expected finite weights >= 0, got {arr.tolist()}")
    return arr


def _typed(items: Sequence[Any], cls: type, name: str) -> tuple[Any, ...]:
    out = tuple(items)
    for item in out:
        if not isinstance(item, cls):
            raise TypeError(f"{name}: expected {cls.__name__} entries, got {type(item).__name__}")
    return out
