r"""Expected values of a cost over a finite action set: the controllers' view, built once per controller.

For state ``x``, reference ``z`` and the P actions :math:`\tilde u_j` these objects return the
vector :math:`J_j = \mathbb E[c(y; z) \mid x, \tilde u_j]`, shape (P,):

* :class:`EmbeddedActionValues`: any cost, through the embedding: the embedding's own
  :class:`~pikempc.EmbeddedCost` over the action set (``embedding.embed(cost).over_actions``),
  which holds the formula, the input Gram and the batched prior. A quadratic cost (a
  :class:`~pikempc.TrackingCost`) gets sample weights affine in the reference (O(M P) per step).
* :class:`ModelActionValues`: no embedding, the cost along a model, :math:`J_j = c(f(x, \tilde u_j); z)`
  (the prior-only and the oracle greedy controllers).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ..base.casadi_bridge import BufferedFunction
from ..base.errors import ShapeError, ValidationError
from ..base.validation import as_samples
from ..blocks.spaces import ActionSet, InputBox
from ..embedding.estimator import KernelEmbedding
from ..tools.batched import step_at_actions
from ..tools.costs import Cost, TrackingCost, as_cost
from ..tools.discrete_model import DiscreteModel

__all__ = ["ActionValues", "EmbeddedActionValues", "QuadraticActionValues", "ModelActionValues", "make_action_values", "as_actions"]

def as_actions(actions: Any, n_inputs: int, box: InputBox | None = None) -> np.ndarray:
    """Validated actions, array of shape (P, n_inputs), P >= 1, inside ``box`` (or the ActionSet's own box)."""
    if isinstance(actions, InputBox):
        raise TypeError(
            f"actions: expected an ActionSet or an array of shape (P, {n_inputs}), got the continuous {actions!r}; "
            "make a finite set of actions with box.grid(counts), e.g. box.grid([11] * box.n_inputs)"
        )
    if isinstance(actions, ActionSet):
        box = actions.box if box is None else box
        actions = actions.actions
    arr = np.asarray(actions, dtype=np.float64) if not isinstance(actions, np.ndarray) else actions
    if arr.ndim != 2:
        raise ShapeError(f"actions: expected an array of shape (P, {n_inputs}), got shape {np.shape(actions)}")
    if arr.shape[0] == 0:
        raise ShapeError(f"actions: expected at least one action, got an empty set of shape {arr.shape}")
    if arr.shape[1] != n_inputs:
        raise ShapeError(f"actions: expected {n_inputs} columns (one per input), got shape {arr.shape}")
    arr = as_samples(arr, "actions", n_dim=n_inputs)
    if box is not None:
        if box.n_inputs != n_inputs:
            raise ShapeError(f"box: expected a box of {n_inputs} inputs, got {box!r}")
        inside = box.contains(arr)
        if not np.all(inside):
            j = int(np.argmin(inside))
            raise ValidationError(f"actions: expected every action inside {box!r}, got action {j} = {arr[j].tolist()}")
    return arr


class ActionValues:
    """Base class: ``values(x, reference) -> (P,)`` for a validated state and reference.

    Attributes
    ----------
    actions : ndarray of shape (P, n_inputs)
    n_states, n_inputs, n_reference : int
    """

    actions: np.ndarray
    n_states: int
    n_outputs: int
    n_inputs: int
    n_reference: int

    @property
    def n_actions(self) -> int:
        return int(self.actions.shape[0])

    def values(self, x: np.ndarray, reference: np.ndarray, weights: np.ndarray | None = None) -> np.ndarray:  # pragma: no cover
        """Expected value of the cost for every action, array of shape (P,).

        ``weights`` reuses the step's feature weights of an embedding (ignored by a model).

        Entries may be NaN or inf where the model (or prior) is undefined at ``x``: the
        controllers check them (see :class:`~pikempc.control.ActionSetController`).
        """
        raise NotImplementedError

    cost: Cost

    def sample_weights(self, reference: np.ndarray) -> np.ndarray | None:
        """The embedding's feature weights ``a(z)`` (n_features,), or None without an embedding."""
        return None

    def for_cost(self, cost: Any, n_reference: int | None = None) -> "ActionValues":  # pragma: no cover
        """Values of another cost on the same source and actions, sharing the precomputed parts."""
        raise NotImplementedError


class ModelActionValues(ActionValues):
    """``J_j = c(f(x, a_j); z)``: the cost along a (deterministic) model, no embedding.

    Parameters
    ----------
    model : DiscreteModel
        E.g. the prior (prior-only greedy) or the true model at its mean disturbance (oracle).
    actions : ActionSet or array_like of shape (P, n_inputs)
    cost : Cost or callable
        A :class:`~pikempc.Cost` (e.g. a TrackingCost) or ``cost(Y, reference) -> (n,)``
        vectorised over the rows of Y (n, n_states).
    n_reference : int, optional
        Width of the reference; taken from a Cost, else default 0.
    box : InputBox, optional
    """

    def __init__(
        self, model: DiscreteModel, actions: Any, cost: Any, n_reference: int | None = None, box: InputBox | None = None, jit: bool = False
    ):
        if not isinstance(model, DiscreteModel):
            raise TypeError(f"model: expected a pikempc DiscreteModel, got {type(model).__name__}")
        self.model = model
        self.n_states, self.n_inputs, self.n_outputs = model.n_states, model.n_inputs, model.n_states
        self.actions = as_actions(actions, self.n_inputs, box)
        self.cost = as_cost(cost, n_reference, numeric=True)
        self.n_reference = self.cost.n_reference
        self.cost.check_outputs(model.n_states)
        self._at_actions = BufferedFunction(step_at_actions(model.symbolic, self.n_states, self.actions, owner=model, jit=jit))
        self._cost_at_actions = None
        if self.cost.quadratic is not None:
            self._cost_at_actions = BufferedFunction(
                step_at_actions(model.symbolic, self.n_states, self.actions, owner=model, jit=jit, cost=self.cost)
            )
        self._jit = jit

    def for_cost(self, cost: Any, n_reference: int | None = None) -> "ModelActionValues":
        """The same model and actions with another cost (e.g. a constraint function); the batched model is reused."""
        return ModelActionValues(self.model, self.actions, cost, n_reference, None, self._jit)

    def next_states(self, x: np.ndarray) -> np.ndarray:
        """``f(x, a_j)`` for every action, array of shape (P, n_states)."""
        return self._at_actions(x).reshape(self.n_actions, self.n_states)

    def values(self, x: np.ndarray, reference: np.ndarray, weights: np.ndarray | None = None) -> np.ndarray:
        if self._cost_at_actions is not None:
            return self._cost_at_actions(x, reference)
        return self.cost.values(self.next_states(x), reference, finite=False)


class EmbeddedActionValues(ActionValues):
    """The expected cost of every action through a fitted embedding, in its form (``R(x)^T a(z) + C(x, z)`` in the paper form).

    Parameters
    ----------
    embedding : KernelEmbedding
        Fitted, with inputs (its joint kernel a product of a state and an input kernel).
    actions : ActionSet or array_like of shape (P, n_inputs)
    cost : Cost or callable
        A :class:`~pikempc.Cost` (a TrackingCost takes the quadratic fast path) or a numeric
        ``cost(Y, reference) -> (n,)`` vectorised over the rows of Y (n, n_outputs);
        indicators (probabilities of sets) are fine.
    n_reference : int, optional
        Width of the reference; taken from a Cost, else default 0.
    box : InputBox, optional
    jit : bool
        Compile the prior's batched step with CasADi's JIT.
    """

    def __init__(
        self,
        embedding: KernelEmbedding,
        actions: Any,
        cost: Any,
        n_reference: int | None = None,
        box: InputBox | None = None,
        jit: bool = False,
        *,
        share: "EmbeddedActionValues | None" = None,
    ):
        if not isinstance(embedding, KernelEmbedding):
            raise TypeError(f"embedding: expected a fitted KernelEmbedding, got {type(embedding).__name__}")
        embedding.check_fitted()
        if embedding.n_inputs_ == 0:
            raise ValidationError("embedding: expected an embedding fitted with inputs U, got an autonomous one")
        self.embedding = embedding
        self.n_states, self.n_inputs, self.n_outputs = embedding.n_states_, embedding.n_inputs_, embedding.n_outputs_
        self.actions = as_actions(actions, self.n_inputs, box) if share is None else share.actions
        self.cost = as_cost(cost, n_reference, numeric=True)
        self.n_reference = self.cost.n_reference
        #: The embedded cost (the embedding's own formula) and its evaluator over the actions.
        self.embedded = embedding.embed(self.cost)
        self._jit = jit
        self._costs = self.embedded.over_actions(self.actions, jit, share=None if share is None else share._costs)
        if self.n_reference == 0:  # solved once, here: the cost is checked on the samples up front
            self.embedded.weights_at(np.zeros(0))

    def for_cost(self, cost: Any, n_reference: int | None = None) -> "EmbeddedActionValues":
        """Values of another cost (e.g. a constraint function) on the same embedding and actions.

        The input Gram ``L(U, A)``, the state kernel's centres and the prior's batched step
        are shared with ``self``, not rebuilt; a quadratic cost keeps its fast path.
        """
        return EmbeddedActionValues(self.embedding, self.actions, cost, n_reference, jit=self._jit, share=self)

    @property
    def input_gram(self) -> np.ndarray:
        """``L(U, A)``, shape (n_features, P): the input factor shared by every cost on these actions."""
        return self._costs.basis.features.input_gram

    def prior_next_states(self, x: np.ndarray) -> np.ndarray | None:
        """``f~(x, a_j)`` for every action, shape (P, n_outputs), or None without a prior."""
        return self._costs.basis.prior_next_states(x)

    def sample_weights(self, reference: np.ndarray) -> np.ndarray:
        """``a(z)``, shape (n_features,): solved once without a reference, affine in it for a quadratic cost."""
        return self._costs.weights(reference)

    def embedded_part(self, x: np.ndarray, weights: np.ndarray) -> np.ndarray:
        """``R(x)^T weights``, shape (P,): O(n_features P)."""
        return self._costs.embedded_part(x, weights)

    def prior_part(self, x: np.ndarray, reference: np.ndarray) -> np.ndarray | float:
        """``c(f~(x, a_j); z)`` for every action, shape (P,), or 0.0 without a prior."""
        return self._costs.prior_part(x, reference)

    def values(self, x: np.ndarray, reference: np.ndarray, weights: np.ndarray | None = None) -> np.ndarray:
        return self._costs.values(x, reference, weights)


class QuadraticActionValues(EmbeddedActionValues):
    """:class:`EmbeddedActionValues` of a :class:`~pikempc.TrackingCost` (the quadratic fast path, checked)."""

    def __init__(
        self, embedding: KernelEmbedding, actions: Any, cost: TrackingCost, n_reference: int | None = None,
        box: InputBox | None = None, jit: bool = False,
    ):
        if not isinstance(cost, TrackingCost):
            raise TypeError(f"cost: expected a TrackingCost for the quadratic fast path, got {type(cost).__name__}")
        super().__init__(embedding, actions, cost, n_reference, box, jit)


def make_action_values(
    source: Any, *, actions: Any, cost: Any, n_reference: int | None = None, box: InputBox | None = None, jit: bool = False
) -> ActionValues:
    """The right :class:`ActionValues` for ``source``: an embedding or a DiscreteModel (model-only)."""
    if isinstance(source, KernelEmbedding):
        kind = QuadraticActionValues if isinstance(cost, TrackingCost) else EmbeddedActionValues
        return kind(source, actions, cost, n_reference, box, jit)
    if isinstance(source, DiscreteModel):
        return ModelActionValues(source, actions, cost, n_reference, box, jit)
    raise TypeError(f"source: expected a fitted KernelEmbedding or a DiscreteModel, got {type(source).__name__}")
