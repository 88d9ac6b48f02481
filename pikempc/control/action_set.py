r"""The action-set controller of PAPER.md section 4 (the default controller).

At state ``x`` with reference ``z`` it minimises the embedded expected cost over the simplex of
action weights :math:`\gamma`. Unconstrained the LP is solved exactly by the argmin over the
actions (the fast path). With expectation constraints :math:`\mathbb E[g_k(y)] \le g_{k,\max}`
(linear in :math:`\gamma`) the real LP is solved by :class:`~pikempc.control.lp.ActionLP`.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from typing import Any

import numpy as np

from ..base.errors import ValidationError
from ..base.validation import check_kwargs_empty
from ..blocks.spaces import ActionSet, InputBox
from ..embedding.estimator import KernelEmbedding
from ..tools.discrete_model import DiscreteModel
from .action_values import ActionValues, make_action_values
from .constraints import ChanceConstraint, ExpectationConstraint
from .lp import ActionLP
from .protocol import NONFINITE, OPTIMAL, ControllerBase, ControlStep, StepInfo

__all__ = ["ActionSetController", "greedy_controller"]

MIXED_RULES = ("sample", "argmax", "feasible")
_NO_REFERENCE = np.zeros(0)


class ActionSetController(ControllerBase):
    """Pick the action of lowest expected cost (argmin), or solve the LP when constrained.

    Parameters
    ----------
    source : KernelEmbedding or DiscreteModel
        A fitted embedding (PIKE with a prior, data-driven without), or a model whose cost
        along ``f(x, a_j)`` is used directly (prior-only / oracle greedy; see :func:`greedy_controller`).
    actions : ActionSet or array_like of shape (P, n_inputs)
        A finite set; an :class:`InputBox` is rejected (make its actions with ``box.grid(counts)``).
    cost : TrackingCost or callable
        ``TrackingCost`` (quadratic fast path: O(M P) per step) or ``cost(Y, reference) -> (n,)``.
    constraints : sequence of ExpectationConstraint or ChanceConstraint, optional
        Embedded expected-value (or probability) constraints; their presence switches to the LP.
    n_reference : int, optional
        Width of the reference for a callable cost (a TrackingCost knows its own).
    box : InputBox or (low, high), optional
        Every action must lie inside it.
    lp_backend : {"highs", "scipy"}
    always_lp : bool, default False
        Solve the LP even without constraints (it gives the argmin's answer, slower).
    mixed : {"sample", "argmax", "feasible"}
        How a non-one-hot LP solution becomes an input: draw an action with probabilities
        gamma (the randomised policy that honours the constraints in expectation; ``rng``),
        take the action of largest weight, or draw among the weighted actions that each satisfy
        every constraint on their own (gamma renormalised over them; the one of least violation
        when none does): every applied action then meets the constraints, at a higher cost.
    rng : int, Generator or None
        Used only by ``mixed="sample"`` and ``"feasible"``; :meth:`reset` does not rewind it (build a new
        controller with the same seed to repeat a randomised run).
    jit : bool, default False
        Compile the prior's (or model's) batched step over the actions with CasADi's JIT
        (seconds, once per prior and action set; needs a C compiler).

    Notes
    -----
    Fallback when the constrained LP is infeasible (status ``"infeasible"``) or the LP solver
    fails (``"solver_failed"``): the action of least worst-case constraint violation
    ``max_k (G_kj - upper_k)^+``, ties broken by the lowest cost. ``details`` of every step
    hold ``action_index``, ``n_nonfinite`` and, for LP steps, ``gamma`` (P,) and
    ``constraint_values``.

    Non-finite values (e.g. a prior undefined at the state gives a NaN predicted cost): actions
    whose expected cost or constraint values are not finite are excluded, the argmin / LP runs
    over the others and ``details["n_nonfinite"]`` counts the excluded ones. When no action is
    left the step returns the action nearest the centroid of the action set
    (:attr:`fallback_index`) with status ``"nonfinite"``, ``fallback=True`` and cost NaN.
    """

    def __init__(
        self,
        source: KernelEmbedding | DiscreteModel,
        *,
        actions: Any,
        cost: Any,
        constraints: Sequence[ExpectationConstraint | ChanceConstraint] = (),
        n_reference: int | None = None,
        box: InputBox | None = None,
        lp_backend: str = "highs",
        always_lp: bool = False,
        mixed: str = "sample",
        rng: int | np.random.Generator | None = None,
        jit: bool = False,
        **kwargs: Any,
    ) -> None:
        check_kwargs_empty(kwargs, "ActionSetController()")
        if mixed not in MIXED_RULES:
            raise ValidationError(f"mixed: expected one of {list(MIXED_RULES)}, got {mixed!r}")
        box = InputBox.coerce(box, "box")
        self.values: ActionValues = make_action_values(source, actions=actions, cost=cost, n_reference=n_reference, box=box, jit=jit)
        self.source = source
        #: The input box the actions were checked against (given, or the ActionSet's own), or None.
        self.source_box = box if box is not None else (actions.box if isinstance(actions, ActionSet) else None)
        self.actions = self.values.actions
        self.n_states, self.n_inputs, self.n_reference = self.values.n_states, self.values.n_inputs, self.values.n_reference
        self.constraints = tuple(constraints)
        for c in self.constraints:
            if not isinstance(c, (ExpectationConstraint, ChanceConstraint)):
                raise TypeError(f"constraints: expected ExpectationConstraint or ChanceConstraint entries, got {type(c).__name__}")
        # every constraint shares the cost's input Gram and batched prior; one that ignores the
        # reference gets n_reference = 0, so that its sample weights are solved once, here
        self._constraint_values = [
            self.values.for_cost(c.expectation_cost(self.values.n_outputs, self.n_reference)) for c in self.constraints
        ]
        self._constraint_uses_reference = tuple(bool(c.uses_reference) for c in self.constraints)
        self._upper = np.array([float(c.upper) for c in self.constraints])
        self.use_lp = bool(always_lp or self.constraints)
        self.lp = ActionLP(self.n_actions, len(self.constraints), lp_backend) if self.use_lp else None
        self.mixed = mixed
        self._rng = np.random.default_rng(rng)
        #: Index of the fallback action when no action has a finite cost: the action nearest the
        #: centroid of the action set (a mid-range input).
        self.fallback_index = int(np.argmin(np.sum((self.actions - self.actions.mean(axis=0)) ** 2, axis=1)))

    @property
    def n_actions(self) -> int:
        return self.values.n_actions

    @property
    def embedding(self) -> KernelEmbedding | None:
        """The embedding the action costs come from (``source``), or None for a model (prior-only / oracle)."""
        return self.source if isinstance(self.source, KernelEmbedding) else None

    def __repr__(self) -> str:
        mode = "LP" if self.use_lp else "argmin"
        return f"ActionSetController({type(self.values).__name__}, n_actions={self.n_actions}, {mode}, constraints={len(self.constraints)})"

    def action_costs(self, x: np.ndarray, reference: np.ndarray) -> np.ndarray:
        """Expected cost of every action, from the controller's action values.

        Parameters
        ----------
        x : ndarray of shape (n_states,)
            The current state, already validated.
        reference : ndarray of shape (n_reference,)
            The cost's reference at this step, already validated.

        Returns
        -------
        ndarray of shape (P,)
            One cost per action; NaN or inf where the model (or prior) is undefined at ``x``.
        """
        return self.values.values(x, reference)

    def _step(self, x: np.ndarray, t: int, reference: np.ndarray) -> ControlStep:
        start = time.perf_counter()
        J = self.values.values(x, reference)
        G = self._constraint_matrix(x, reference) if self.use_lp else None
        usable = np.isfinite(J)
        if G is not None and G.shape[0]:
            usable &= np.all(np.isfinite(G), axis=0)
        n_usable = int(np.count_nonzero(usable))
        if n_usable == 0:
            return self._nonfinite_step(start)
        all_usable = n_usable == self.n_actions
        n_nonfinite = self.n_actions - n_usable
        if not self.use_lp:
            j = int(np.argmin(J)) if all_usable else int(np.argmin(np.where(usable, J, np.inf)))
            info = StepInfo(OPTIMAL, float(J[j]), time.perf_counter() - start, False, {"action_index": j, "n_nonfinite": n_nonfinite})
            return ControlStep(self.actions[j].copy(), info)
        if not all_usable:  # the LP sees only the usable actions (the others get weight 0)
            J, G = np.where(usable, J, 0.0), np.where(usable, G, 0.0)
        sol = self.lp.solve(J, G, self._upper, allowed=None if all_usable else usable)
        if sol.status == OPTIMAL:
            gamma = sol.gamma
            j = self._pick(gamma, G)
            details = {"action_index": j, "gamma": gamma, "constraint_values": G @ gamma, "lp_message": sol.message, "n_nonfinite": n_nonfinite}
            info = StepInfo(OPTIMAL, float(J @ gamma), time.perf_counter() - start, False, details)
            return ControlStep(self.actions[j].copy(), info)
        violation = np.max(np.maximum(G - self._upper[:, None], 0.0), axis=0) if self.constraints else np.zeros(self.n_actions)
        if not all_usable:
            violation = np.where(usable, violation, np.inf)
        j = int(np.lexsort((J, violation))[0])
        details = {"action_index": j, "constraint_values": G[:, j], "lp_message": sol.message, "n_nonfinite": n_nonfinite}
        info = StepInfo(sol.status, float(J[j]), time.perf_counter() - start, True, details)
        return ControlStep(self.actions[j].copy(), info)

    def _pick(self, gamma: np.ndarray, G: np.ndarray) -> int:
        """The applied action of an optimal LP solution ``gamma`` by the ``mixed`` rule."""
        if self.mixed == "argmax":
            return int(np.argmax(gamma))
        if self.mixed == "feasible":
            violation = np.max(np.maximum(G - self._upper[:, None], 0.0), axis=0, initial=0.0)
            weighted = gamma > 0
            safe = weighted & (violation <= 1e-12)
            if not np.any(safe):
                return int(np.argmin(np.where(weighted, violation, np.inf)))
            gamma = np.where(safe, gamma, 0.0) / np.sum(gamma[safe])
        return int(self._rng.choice(self.n_actions, p=gamma))

    def _constraint_matrix(self, x: np.ndarray, reference: np.ndarray) -> np.ndarray:
        """``G`` of shape (n_constraints, P): the embedded expectation of every constraint for every action."""
        if not self.constraints:
            return np.zeros((0, self.n_actions))
        return np.vstack(
            [cv.values(x, reference if uses else _NO_REFERENCE) for cv, uses in zip(self._constraint_values, self._constraint_uses_reference)]
        )

    def _nonfinite_step(self, start: float) -> ControlStep:
        """The documented fallback when no action has a finite cost (and finite constraint values)."""
        j = self.fallback_index
        details = {"action_index": j, "n_nonfinite": self.n_actions}
        info = StepInfo(NONFINITE, float("nan"), time.perf_counter() - start, True, details)
        return ControlStep(self.actions[j].copy(), info)


def greedy_controller(
    model: DiscreteModel, *, actions: Any, cost: Any, n_reference: int | None = None, box: InputBox | None = None, **kwargs: Any
) -> ActionSetController:
    """The one-step greedy controller on a model alone: ``argmin_j c(f(x, a_j); z)``.

    Pass the prior for the prior-only baseline, or the true model at its mean disturbance
    for the oracle. The same :class:`ActionSetController`, fed a model-only cost.

    Parameters
    ----------
    model : DiscreteModel
        The prior or the true model.
    actions, cost, n_reference, box
        As for :class:`ActionSetController`.
    **kwargs
        Further :class:`ActionSetController` arguments (e.g. ``constraints``, ``jit``).

    Returns
    -------
    ActionSetController
    """
    if not isinstance(model, DiscreteModel):
        raise TypeError(f"model: expected a pikempc DiscreteModel, got {type(model).__name__}")
    return ActionSetController(model, actions=actions, cost=cost, n_reference=n_reference, box=box, **kwargs)
