r"""An embedded cost over a finite action set, with everything step-invariant computed once.

For a state ``x``, a reference and P actions :math:`\tilde u_j`,
:math:`J = R(x)^\top a(\mathrm{ref}) + C(x, \mathrm{ref})` with
:math:`R(x)_{ij} = k(x_i, x)\, l(u_i, \tilde u_j)` contracted in O(n_features P) (the input
factor ``L(U, A)`` is computed once) and the prior term :math:`C_j = c(\tilde f(x, \tilde u_j))`
from the prior batched over the actions (built once per prior object and action set).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import casadi as ca
import numpy as np

from ..base.casadi_bridge import BufferedFunction
from ..base.memo import LastState
from ..tools.batched import step_at_actions
from ..tools.discrete_model import DiscreteModel

if TYPE_CHECKING:  # pragma: no cover
    from .embedded_cost import EmbeddedCost
    from .estimator import KernelEmbedding

__all__ = ["ActionBasis", "ActionCosts"]


class ActionBasis:
    """The parts of an embedding over an action set that no cost changes: shared by every cost on it.

    Parameters
    ----------
    embedding : KernelEmbedding
        Fitted, with inputs.
    actions : ndarray of shape (P, n_inputs)
        Validated actions.
    jit : bool
        Compile the prior's batched step with CasADi's JIT.
    """

    def __init__(self, embedding: "KernelEmbedding", actions: np.ndarray, jit: bool = False) -> None:
        self.embedding, self.actions, self.jit = embedding, actions, bool(jit)
        self._features, self._version = embedding.representation_.action_features(embedding.n_states_, actions), embedding.data_version_
        #: The user's prior object, the key of the batched-function cache (None for a numeric callable).
        self.prior_owner = embedding.prior if isinstance(embedding.prior, (DiscreteModel, ca.Function)) else None
        self._build()

    def _build(self) -> None:
        """The prior batched over the actions and an empty memo (rebuilt on unpickling, not pickled)."""
        embedding, actions, prior = self.embedding, self.actions, self.embedding.prior_
        self._at_actions: Callable[[np.ndarray], np.ndarray] | None = None
        if prior is not None:
            if prior.has_symbolic:
                fn = BufferedFunction(step_at_actions(prior.symbolic, embedding.n_states_, actions, owner=self.prior_owner, jit=self.jit))
                shape = (actions.shape[0], embedding.n_outputs_)  # the (n_outputs, P) output, column-major
                self._at_actions = lambda x: fn(x).reshape(shape)
            else:
                P, n_out = actions.shape[0], embedding.n_outputs_
                self._at_actions = lambda x: prior(np.repeat(x[None, :], P, axis=0), actions, n_out, finite=False)
        #: The last state and its prior next states (a step's cost and constraints need them once).
        self._memo = LastState()

    @property
    def features(self) -> Any:
        """The :class:`~pikempc.embedding.representation.ActionFeatures` of the embedding's current data (rebuilt after an update, O(n_features P))."""
        if self._version != self.embedding.data_version_:
            self._features = self.embedding.representation_.action_features(self.embedding.n_states_, self.actions)
            self._version = self.embedding.data_version_
        return self._features

    def __getstate__(self) -> dict[str, Any]:
        return {k: v for k, v in vars(self).items() if k not in ("_at_actions", "_memo")}

    def __setstate__(self, state: dict[str, Any]) -> None:
        vars(self).update(state)
        self._build()

    @property
    def n_actions(self) -> int:
        return int(self.actions.shape[0])

    def prior_next_states(self, x: np.ndarray) -> np.ndarray | None:
        """``f~(x, a_j)`` for every action, shape (P, n_outputs), or None without a prior."""
        if self._at_actions is None:
            return None
        return self._memo(x, self._prior_at)

    def _prior_at(self, x: np.ndarray) -> np.ndarray:
        y = self._at_actions(x)
        y.setflags(write=False)
        return y


class ActionCosts:
    """One :class:`~pikempc.embedding.embedded_cost.EmbeddedCost` evaluated over an :class:`ActionBasis`."""

    def __init__(self, embedded: "EmbeddedCost", basis: ActionBasis) -> None:
        self.embedded, self.basis = embedded, basis
        cost, emb = embedded.cost, basis.embedding
        self._prior_cost: BufferedFunction | None = None
        if embedded.form == "paper" and cost.quadratic is not None and emb.prior_ is not None and emb.prior_.has_symbolic:
            batched = step_at_actions(emb.prior_.symbolic, emb.n_states_, basis.actions, owner=basis.prior_owner, jit=basis.jit, cost=cost)
            self._prior_cost = BufferedFunction(batched)

    @property
    def cost(self) -> Any:
        return self.embedded.cost

    def weights(self, reference: np.ndarray) -> np.ndarray:
        """The feature weights for a validated reference (n_reference,): shape (n_features,)."""
        return self.embedded.weights_at(reference)

    def embedded_part(self, x: np.ndarray, weights: np.ndarray) -> np.ndarray:
        """``R(x)^T weights``, shape (P,) (the paper form's data term)."""
        return self.basis.features.contract(x, weights)

    def prior_part(self, x: np.ndarray, reference: np.ndarray) -> np.ndarray | float:
        """``c(f~(x, a_j); reference)`` for every action, shape (P,), or 0.0 without a prior."""
        if self._prior_cost is not None:
            return self._prior_cost(x, reference)
        prior_y = self.basis.prior_next_states(x)
        return 0.0 if prior_y is None else self.embedded.cost.values(prior_y, reference, finite=False)

    def values(self, x: np.ndarray, reference: np.ndarray, weights: np.ndarray | None = None) -> np.ndarray:
        """Expected cost of every action, shape (P,) (NaN or inf where the prior is undefined).

        ``weights`` reuses this step's :meth:`weights` (paper form) when the caller has them.
        """
        if self.embedded.form == "residual":
            features = self.basis.features
            prior = self.basis.prior_next_states(x)
            return self.embedded.residual_values(prior, reference, lambda B: features.contract(x, B), lambda: features.matrix(x), finite=False)
        w = self.weights(reference) if weights is None else weights
        return self.embedded_part(x, w) + self.prior_part(x, reference)
