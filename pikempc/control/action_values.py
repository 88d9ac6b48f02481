r"""Expected values of a cost over a finite action set, with everything step-invariant precomputed.

For state ``x``, reference ``z`` and the P actions :math:`\tilde u_j` these objects return the
vector :math:`J_j = \mathbb E[c(y; z) \mid x, \tilde u_j]`, shape (P,):

* :class:`EmbeddedActionValues`: any cost, through the embedding,
  :math:`J = R(x)^\top a(z) + C(x, z)` with :math:`R(x)_{ij} = k(x_i, x)\, l(u_i, \tilde u_j)`,
  sample weights :math:`a(z) = W(\mathbf c(z) - \tilde{\mathbf c}(z))` (one O(M^2) solve per
  step) and the prior term :math:`C_j = c(\tilde f(x, \tilde u_j); z)`.
* :class:`QuadraticActionValues`: the same for a :class:`~pikempc.control.TrackingCost`, whose
  weights are affine in the reference, ``a(z) = B [1, -2 w*z, z^T diag(w) z]`` with ``B`` solved once:
  the per-step work is O(M P).
* :class:`ModelActionValues`: no embedding, the cost along a model, :math:`J_j = c(f(x, \tilde u_j); z)`
  (the prior-only and the oracle greedy controllers).

The input-kernel matrix :math:`L(U, \mathcal A)` of shape (M, P) is computed once.
"""

from __future__ import annotations

import weakref
from collections.abc import Callable
from typing import Any

import casadi as ca
import numpy as np

from ..base.casadi_bridge import to_numpy
from ..base.errors import ShapeError, ValidationError
from ..base.validation import as_samples
from ..blocks.kernels import ProductKernel
from ..blocks.spaces import ActionSet, InputBox
from ..embedding.estimator import KernelEmbedding
from ..tools.discrete_model import DiscreteModel
from .costs import TrackingCost, evaluate_cost

__all__ = ["ActionValues", "EmbeddedActionValues", "QuadraticActionValues", "ModelActionValues", "make_action_values", "as_actions"]


def as_actions(actions: Any, n_inputs: int, box: InputBox | None = None) -> np.ndarray:
    """Validated actions, array of shape (P, n_inputs), P >= 1, inside ``box`` (or the ActionSet's own box)."""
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


#: Batched functions per model object: weakly keyed (a discarded model takes its functions
#: with it), then keyed by (action bytes, cost, jit).
_BATCHED_CACHE: weakref.WeakKeyDictionary[Any, dict[tuple, ca.Function]] = weakref.WeakKeyDictionary()
_JIT_OPTIONS = {"jit": True, "compiler": "shell", "jit_options": {"flags": ["-O2"], "verbose": False}}


def _batched_model(
    step: Callable[[Any, Any], Any],
    n_states: int,
    actions: np.ndarray,
    owner: Any = None,
    jit: bool = False,
    cost: TrackingCost | None = None,
) -> ca.Function:
    """SX function applying ``step(x, a_j)`` to every action, built once.

    Without ``cost``: ``x (n_states,) -> Y (n_outputs, P)``. With a :class:`TrackingCost`:
    ``(x, z) -> C (1, P)``, the cost of every predicted next state (fewer numbers to bring
    back to numpy, which is most of the per-step cost of a CasADi call here).

    The function depends only on the model, the actions and the cost, not on the data: it is
    cached with the ``owner`` model object (``step`` must be that model's step), so refitting
    an embedding does not rebuild it. ``jit=True`` compiles it with CasADi's JIT (seconds
    once; needs a C compiler).
    """
    cost_key = None if cost is None else (cost.indices.tobytes(), cost.weights.tobytes())
    key = (actions.shape, np.ascontiguousarray(actions).tobytes(), bool(jit), cost_key)
    cache = None
    if owner is not None:
        cache = _BATCHED_CACHE.setdefault(owner, {})
        if key in cache:
            return cache[key]
    x = ca.SX.sym("x", n_states)
    u = ca.SX.sym("u", actions.shape[1])
    one = ca.Function("one_step", [x, u], [step(x, u)])
    P = actions.shape[0]
    Y = one.map(P)(ca.repmat(x, 1, P), ca.DM(np.ascontiguousarray(actions.T)))
    opts = _JIT_OPTIONS if jit else {}
    if cost is None:
        fn = ca.Function("at_actions", [x], [Y], ["x"], ["Y"], opts)
    else:
        y, z = ca.SX.sym("y", Y.shape[0]), ca.SX.sym("z", cost.n_reference)
        one_cost = ca.Function("cost", [y, z], [cost.symbolic(y, z)])
        C = one_cost.map(P)(Y, ca.repmat(z, 1, P))
        fn = ca.Function("cost_at_actions", [x, z], [C], ["x", "z"], ["C"], opts)
    if cache is not None:
        cache[key] = fn
    return fn


class ActionValues:
    """Base class: ``values(x, reference) -> (P,)`` for a validated state and reference.

    Attributes
    ----------
    actions : ndarray of shape (P, n_inputs)
    n_states, n_inputs, n_reference : int
    """

    actions: np.ndarray
    n_states: int
    n_inputs: int
    n_reference: int

    @property
    def n_actions(self) -> int:
        return int(self.actions.shape[0])

    def values(self, x: np.ndarray, reference: np.ndarray) -> np.ndarray:  # pragma: no cover
        """Expected value of the cost for every action, array of shape (P,).

        Entries may be NaN or inf where the model (or prior) is undefined at ``x``: the
        controllers check them (see :class:`~pikempc.control.ActionSetController`).
        """
        raise NotImplementedError

    def sample_weights(self, reference: np.ndarray) -> np.ndarray | None:
        """The embedding's sample weights ``a(z)`` (M,), or None without an embedding."""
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
    cost : TrackingCost or callable
        ``cost(Y, reference) -> (n,)`` vectorised over the rows of Y (n, n_states).
    n_reference : int, optional
        Width of the reference; taken from a TrackingCost, else default 0.
    box : InputBox, optional
    """

    def __init__(
        self, model: DiscreteModel, actions: Any, cost: Any, n_reference: int | None = None, box: InputBox | None = None, jit: bool = False
    ):
        if not isinstance(model, DiscreteModel):
            raise TypeError(f"model: expected a pikempc DiscreteModel, got {type(model).__name__}")
        self.model = model
        self.n_states, self.n_inputs = model.n_states, model.n_inputs
        self.actions = as_actions(actions, self.n_inputs, box)
        self.cost, self.n_reference = _check_cost(cost, n_reference, model.n_states)
        self._at_actions = _batched_model(model.symbolic, self.n_states, self.actions, owner=model, jit=jit)
        self._cost_at_actions = None
        if isinstance(self.cost, TrackingCost):
            self._cost_at_actions = _batched_model(model.symbolic, self.n_states, self.actions, owner=model, jit=jit, cost=self.cost)
        self._jit = jit
        _ = evaluate_cost(self.cost, np.zeros((2, model.n_states)), np.zeros(self.n_reference))

    def for_cost(self, cost: Any, n_reference: int | None = None) -> "ModelActionValues":
        """The same model and actions with another cost (e.g. a constraint function); the batched model is reused."""
        return ModelActionValues(self.model, self.actions, cost, n_reference, None, self._jit)

    def next_states(self, x: np.ndarray) -> np.ndarray:
        """``f(x, a_j)`` for every action, array of shape (P, n_states)."""
        return to_numpy(self._at_actions(x))

    def values(self, x: np.ndarray, reference: np.ndarray) -> np.ndarray:
        if self._cost_at_actions is not None:
            return to_numpy(self._cost_at_actions(x, reference)).ravel()
        return evaluate_cost(self.cost, self.next_states(x), reference, finite=False)


class EmbeddedActionValues(ActionValues):
    """``J = R(x)^T a(z) + C(x, z)`` for any numeric cost, through a fitted embedding.

    Parameters
    ----------
    embedding : KernelEmbedding
        Fitted, with inputs (its joint kernel a product of a state and an input kernel).
    actions : ActionSet or array_like of shape (P, n_inputs)
    cost : TrackingCost or callable
        ``cost(Y, reference) -> (n,)`` vectorised over the rows of Y (n, n_outputs);
        indicators (probabilities of sets) are fine.
    n_reference : int, optional
        Width of the reference; taken from a TrackingCost, else default 0.
    box : InputBox, optional
    """

    def __init__(
        self,
        embedding: KernelEmbedding,
        actions: Any,
        cost: Any,
        n_reference: int | None = None,
        box: InputBox | None = None,
        jit: bool = False,
    ):
        if not isinstance(embedding, KernelEmbedding):
            raise TypeError(f"embedding: expected a fitted KernelEmbedding, got {type(embedding).__name__}")
        embedding.check_fitted()
        if embedding.n_inputs_ == 0:
            raise ValidationError("embedding: expected an embedding fitted with inputs U, got an autonomous one")
        self.embedding = emb = embedding
        self.n_states, self.n_inputs = emb.n_states_, emb.n_inputs_
        self.actions = as_actions(actions, self.n_inputs, box)
        scale = emb.feature_scale_
        kernel = emb.kernel_
        if not isinstance(kernel, ProductKernel):  # pragma: no cover - the estimator always builds one
            raise TypeError(f"embedding.kernel_: expected a ProductKernel of state and input kernels, got {kernel!r}")
        # ---- everything below up to _set_cost depends on the embedding and the actions only, and is
        # shared with the values of other costs on the same actions (see for_cost)
        #: The state kernel k (the embedding's own), the scaled sample states and the state scaling.
        self._state_kernel = kernel.first
        self._state_centres = np.ascontiguousarray(emb.Z_[:, : self.n_states])
        self._state_scale = scale[: self.n_states]
        #: L(U, A), shape (M, P): input kernel between the sample inputs and the actions.
        self.input_gram = kernel.second(emb.Z_[:, self.n_states :], self.actions / scale[self.n_states :]) if emb.n_samples_ else np.zeros((0, self.n_actions))
        self._jit = jit
        prior = emb.prior_
        self._prior_owner = emb.prior if isinstance(emb.prior, (DiscreteModel, ca.Function)) else None
        self._prior_at_actions: Callable[[np.ndarray], np.ndarray] | None = None
        if prior is not None:
            if prior.has_symbolic:
                fn = _batched_model(prior.symbolic, self.n_states, self.actions, owner=self._prior_owner, jit=jit)
                self._prior_at_actions = lambda x: to_numpy(fn(x))
            else:
                self._prior_at_actions = lambda x: prior(np.repeat(x[None, :], self.n_actions, axis=0), self.actions, emb.n_outputs_)
        #: The last state and its prior next states, shared by every cost on these actions
        #: (the cost and each constraint of one control step need them once).
        self._prior_memo: list[Any] = [None, None]
        self._set_cost(cost, n_reference)

    def _set_cost(self, cost: Any, n_reference: int | None) -> None:
        """Attach a cost: checked on the samples; its sample weights precomputed when it takes no reference."""
        emb = self.embedding
        self.cost, self.n_reference = _check_cost(cost, n_reference, emb.n_outputs_)
        self._prior_cost: ca.Function | None = None
        if isinstance(self.cost, TrackingCost) and emb.prior_ is not None and emb.prior_.has_symbolic:
            self._prior_cost = _batched_model(
                emb.prior_.symbolic, self.n_states, self.actions, owner=self._prior_owner, jit=self._jit, cost=self.cost
            )
        self._check_on_samples()
        #: a(z) of a cost without a reference (n_reference = 0): solved once here, not every step.
        self._fixed_weights: np.ndarray | None = None
        if self.n_reference == 0:
            self._fixed_weights = self._solve_weights(np.zeros(0))
            self._fixed_weights.setflags(write=False)

    def for_cost(self, cost: Any, n_reference: int | None = None) -> "EmbeddedActionValues":
        """Values of another cost (e.g. a constraint function) on the same embedding and actions.

        The input Gram ``L(U, A)``, the state kernel's centres and the prior's batched step
        are shared with ``self``, not rebuilt.
        """
        other = object.__new__(EmbeddedActionValues)
        other.__dict__.update({k: v for k, v in self.__dict__.items() if k in _SHARED})
        other._set_cost(cost, n_reference)
        return other

    def _check_on_samples(self) -> None:
        _ = evaluate_cost(self.cost, self.embedding.Y_, np.zeros(self.n_reference))

    def prior_next_states(self, x: np.ndarray) -> np.ndarray | None:
        """``f~(x, a_j)`` for every action, shape (P, n_outputs), or None without a prior."""
        if self._prior_at_actions is None:
            return None
        memo = self._prior_memo
        if memo[0] is not None and np.array_equal(memo[0], x):
            return memo[1]
        y = self._prior_at_actions(x)
        y.setflags(write=False)
        memo[0], memo[1] = np.array(x, dtype=np.float64), y
        return y

    def sample_weights(self, reference: np.ndarray) -> np.ndarray:
        """``a(z)``, shape (M,): precomputed when the cost takes no reference, else one O(M^2) solve."""
        if self._fixed_weights is not None:
            return self._fixed_weights
        return self._solve_weights(reference)

    def _solve_weights(self, reference: np.ndarray) -> np.ndarray:
        emb = self.embedding
        c = evaluate_cost(self.cost, emb.Y_, reference)
        if emb.prior_Y_ is not None:
            c = c - evaluate_cost(self.cost, emb.prior_Y_, reference)
        return emb.solve(c)

    def embedded_part(self, x: np.ndarray, weights: np.ndarray) -> np.ndarray:
        """``R(x)^T weights``, shape (P,): O(M P)."""
        if not self._state_centres.shape[0]:
            return np.zeros(self.n_actions)
        k = self._state_kernel.evaluate((x / self._state_scale)[None, :], self._state_centres)[0]
        return (weights * k) @ self.input_gram

    def prior_part(self, x: np.ndarray, reference: np.ndarray) -> np.ndarray | float:
        """``c(f~(x, a_j); z)`` for every action, shape (P,), or 0.0 without a prior."""
        if self._prior_cost is not None:
            return to_numpy(self._prior_cost(x, reference)).ravel()
        prior_y = self.prior_next_states(x)
        return 0.0 if prior_y is None else evaluate_cost(self.cost, prior_y, reference, finite=False)

    def values(self, x: np.ndarray, reference: np.ndarray) -> np.ndarray:
        return self.embedded_part(x, self.sample_weights(reference)) + self.prior_part(x, reference)


class QuadraticActionValues(EmbeddedActionValues):
    r"""The fast path of :class:`EmbeddedActionValues` for a :class:`TrackingCost`.

    With :math:`s(y)` the selected outputs and :math:`D = \mathrm{diag}(w)`,
    :math:`c(y; z) = s^\top D s - 2 z^\top D s + z^\top D z`, so
    :math:`a(z) = W q - 2 W S D z + (z^\top D z)\, W\mathbf 1\,[\text{no prior}]` with
    :math:`q_i = s(y_i)^\top D s(y_i) - s(\tilde f_i)^\top D s(\tilde f_i)` and
    :math:`S_{ik} = s_k(y_i) - s_k(\tilde f_i)`. ``B = W [q, S, 1]`` (M, n_reference + 2) is
    solved once in the constructor; each step costs O(M n_reference + M P).
    """

    def __init__(
        self, embedding: KernelEmbedding, actions: Any, cost: TrackingCost, n_reference: int | None = None,
        box: InputBox | None = None, jit: bool = False,
    ):
        if not isinstance(cost, TrackingCost):
            raise TypeError(f"cost: expected a TrackingCost for the quadratic fast path, got {type(cost).__name__}")
        super().__init__(embedding, actions, cost, n_reference, box, jit)
        emb = self.embedding
        idx, w = cost.indices, cost.weights
        s = emb.Y_[:, idx]
        q = (s * s) @ w
        if emb.prior_Y_ is not None:
            s_prior = emb.prior_Y_[:, idx]
            q = q - (s_prior * s_prior) @ w
            s = s - s_prior
        ones = np.ones((emb.n_samples_, 1)) if emb.prior_Y_ is None else np.zeros((emb.n_samples_, 1))
        #: W [q, S, 1], shape (M, n_reference + 2).
        self.weight_basis = emb.solve(np.hstack([q[:, None], s, ones]))

    def _check_on_samples(self) -> None:
        self.cost.check_outputs(self.embedding.n_outputs_)

    def sample_weights(self, reference: np.ndarray) -> np.ndarray:
        cost = self.cost
        wz = cost.weights * reference
        coeff = np.concatenate([[1.0], -2.0 * wz, [float(wz @ reference)]])
        return self.weight_basis @ coeff


#: Attributes of EmbeddedActionValues that depend on the embedding and the actions only.
_SHARED = frozenset(
    {
        "embedding", "n_states", "n_inputs", "actions", "_state_kernel", "_state_centres", "_state_scale",
        "input_gram", "_jit", "_prior_owner", "_prior_at_actions", "_prior_memo",
    }
)


def _check_cost(cost: Any, n_reference: int | None, n_outputs: int) -> tuple[Any, int]:
    if isinstance(cost, TrackingCost):
        cost.check_outputs(n_outputs)
        if n_reference is not None and n_reference != cost.n_reference:
            raise ShapeError(f"n_reference: expected {cost.n_reference} (the TrackingCost's), got {n_reference}")
        return cost, cost.n_reference
    if not callable(cost):
        raise TypeError(f"cost: expected a TrackingCost or a callable cost(Y, reference) -> (n,), got {type(cost).__name__}")
    n_ref = 0 if n_reference is None else int(n_reference)
    if n_ref < 0:
        raise ValidationError(f"n_reference: expected a non-negative integer, got {n_reference!r}")
    return cost, n_ref


def make_action_values(
    source: Any, actions: Any, cost: Any, n_reference: int | None = None, box: InputBox | None = None, jit: bool = False
) -> ActionValues:
    """The right :class:`ActionValues` for ``source``: an embedding (quadratic fast path for a
    TrackingCost, generic otherwise) or a DiscreteModel (model-only)."""
    if isinstance(source, KernelEmbedding):
        if isinstance(cost, TrackingCost):
            return QuadraticActionValues(source, actions, cost, n_reference, box, jit)
        return EmbeddedActionValues(source, actions, cost, n_reference, box, jit)
    if isinstance(source, DiscreteModel):
        return ModelActionValues(source, actions, cost, n_reference, box, jit)
    raise TypeError(f"source: expected a fitted KernelEmbedding or a DiscreteModel, got {type(source).__name__}")

