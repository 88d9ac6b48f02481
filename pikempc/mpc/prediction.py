r"""The prediction model of the MPC: a fitted embedding, or a deterministic DiscreteModel.

With a :class:`~pikempc.KernelEmbedding` (physics-informed or data-driven) the horizon is
predicted as follows.

* **First step, embedded.** The expected stage cost of the next state is the embedding's
  :class:`~pikempc.EmbeddedCost` in its form: in the paper form
  :math:`a^\top K(x_0, u_0) + c(\tilde f(x_0, u_0))` (PAPER.md section 3) with sample weights
  :math:`a = W(\mathbf c - \tilde{\mathbf c})` computed numerically at each step and passed to the
  NLP as a parameter; in the residual form (section 6, the default) the expression takes no
  weights (exact for a stage cost quadratic in the state, a second-order expansion otherwise).
* **Later steps, approximate.** The state is propagated by the embedding's mean prediction
  :math:`\hat x_{k+1} = \tilde f(\hat x_k, u_k) + \mathrm{coef}^\top K(\hat x_k, u_k)` and the
  stage cost is evaluated at the mean, :math:`c(\hat x_{k+1})`. This is a certainty-equivalence
  approximation: it ignores the spread of the distribution after the first step
  (:math:`\mathbb E[c(y)] \ne c(\mathbb E[y])` for nonlinear ``c``) and does not propagate
  uncertainty.

With a :class:`~pikempc.DiscreteModel` (the prior alone, or the true model at given parameters)
every step, the first included, is deterministic: :math:`x_{k+1} = f(x_k, u_k)`.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import casadi as ca
import numpy as np

from ..base.casadi_bridge import to_dm, to_numpy
from ..base.errors import ShapeError, ValidationError
from ..embedding import EmbeddedCost, KernelEmbedding
from ..embedding.data_parameters import DataParameters
from ..tools.costs import Cost
from ..tools.discrete_model import DiscreteModel

__all__ = ["PredictionModel"]


class PredictionModel:
    """Symbolic and numeric one-step predictions of an embedding or a model.

    Parameters
    ----------
    source : KernelEmbedding or DiscreteModel
        A fitted embedding whose outputs are next states (with inputs, and a prior that is a
        DiscreteModel or a casadi.Function, if any), or a deterministic discrete model.

    Attributes
    ----------
    n_states, n_inputs : int
    n_features : int
        Length of the embedding's feature vector (0 for a DiscreteModel).
    mean : casadi.Function
        ``(x, u) -> x_next``: the mean prediction (the model's step for a DiscreteModel).
    is_embedding : bool
    """

    def __init__(self, source: KernelEmbedding | DiscreteModel) -> None:
        self.source = source
        if isinstance(source, KernelEmbedding):
            source.check_fitted()
            if source.n_inputs_ == 0:
                raise ValidationError("model: expected an embedding fitted with inputs U, got an autonomous one")
            if source.n_outputs_ != source.n_states_:
                raise ShapeError(
                    f"model: expected an embedding whose outputs are next states ({source.n_states_} columns), "
                    f"got {source.n_outputs_} outputs"
                )
            if not source.has_symbolic_form:
                raise TypeError("model: the embedding's prior has no symbolic form; fit it with a DiscreteModel or casadi.Function prior")
            self.is_embedding = True
            self.n_states, self.n_inputs = source.n_states_, source.n_inputs_
        elif isinstance(source, DiscreteModel):
            if source.n_inputs == 0:
                raise ValidationError("model: expected a controlled model (n_inputs >= 1), got an autonomous one")
            self.is_embedding = False
            self.n_states, self.n_inputs = source.n_states, source.n_inputs
        else:
            raise TypeError(f"model: expected a fitted KernelEmbedding or a DiscreteModel, got {type(source).__name__}")
        self._mean: tuple[Any, ca.Function] | None = None
        self._mean_mx: tuple[Any, ca.Function] | None = None
        _ = self.mean  # built here, once per data version

    @property
    def n_features(self) -> int:
        """The embedding's ``n_features_`` (0 for a DiscreteModel)."""
        return self.source.n_features_ if self.is_embedding else 0

    @property
    def mean(self) -> ca.Function:
        """``(x, u) -> x_next``, the mean step as a casadi.Function of the data as constants (rebuilt after an embedding update)."""
        version = self.source.data_version_ if self.is_embedding else None
        if self._mean is None or self._mean[0] != version:
            x, u = ca.SX.sym("x", self.n_states), ca.SX.sym("u", self.n_inputs)
            self._mean = (version, ca.Function("mean_step", [x, u], [self.mean_expression(x, u)], ["x", "u"], ["x_next"]))
        return self._mean[1]

    @property
    def mean_mx(self) -> ca.Function:
        """:attr:`mean` on MX symbols: the embedding's data stay dense matrices (one matrix-vector
        product per kernel evaluation instead of scalar operations per sample), so that the
        generated C code of an NLP calling it stays small (:mod:`pikempc.mpc.codegen`)."""
        version = self.source.data_version_ if self.is_embedding else None
        if self._mean_mx is None or self._mean_mx[0] != version:
            x, u = ca.MX.sym("x", self.n_states), ca.MX.sym("u", self.n_inputs)
            self._mean_mx = (version, ca.Function("mean_step", [x, u], [self.mean_expression(x, u)], ["x", "u"], ["x_next"]))
        return self._mean_mx[1]

    def embed(self, cost: Cost) -> EmbeddedCost | None:
        """The embedding's :class:`~pikempc.EmbeddedCost` of ``cost`` (None for a DiscreteModel)."""
        return self.source.embed(cost) if self.is_embedding else None

    def mean_step(self, symbolic: str, data: DataParameters | None = None) -> Callable[[Any, Any], Any]:
        """``(x, u) -> x_next`` on ``symbolic`` ("SX" or "MX") columns: calls of :attr:`mean` or
        :attr:`mean_mx`, or with ``data`` the mean's expression on the data's symbols, inline.

        Inline rather than one Function called per stage: the NLP's derivatives are then taken on one
        graph, where the stages share their derivative directions, and never with respect to the data
        (parameters). Measured at M = 500, H = 10 on the unicycle: the compiled real-time iteration's
        two QPs took 0.79 ms against 1.11 ms through a per-stage Function, IPOPT's step 4.8-5.5 ms
        against 5.7-6.2 ms.
        """
        if data is None:
            return self.mean if symbolic == "SX" else self.mean_mx
        return lambda x, u: self.mean_expression(x, u, None, data.symbols)

    def terms(self, x: Any, u: Any, arrays: Any = None) -> tuple[Any, Any] | None:
        """The embedding's symbolic terms ``(K(x, u), f~(x, u))`` (None for a DiscreteModel), built once by the
        caller; ``arrays``: CasADi forms of the embedding's symbolic arrays instead of its data as constants."""
        return self.source.symbolic_terms(x, u, arrays) if self.is_embedding else None

    def mean_expression(self, x: Any, u: Any, terms: tuple[Any, Any] | None = None, arrays: Any = None) -> Any:
        """The mean next state on CasADi columns; ``terms`` reuses already built :meth:`terms` (of the same ``arrays``)."""
        if not self.is_embedding:
            return self.source.symbolic(x, u)
        return self.source.symbolic_mean(x, u, terms, arrays)

    def next_state(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        """Numeric mean next state for ``x`` (n_states,) and ``u`` (n_inputs,): shape (n_states,)
        (an embedding's :meth:`~KernelEmbedding.predict`, which follows its updates without a rebuild)."""
        x = np.asarray(x, dtype=np.float64).reshape(1, self.n_states)
        u = np.asarray(u, dtype=np.float64).reshape(1, self.n_inputs)
        if self.is_embedding:
            return self.source.predict(x, u)[0]
        return to_numpy(self.mean(to_dm(x), to_dm(u)))[0]

    def rollout(self, x0: np.ndarray, inputs: np.ndarray) -> np.ndarray:
        """Mean trajectory from ``x0`` (n_states,) under ``inputs`` (H, n_inputs): shape (H + 1, n_states)."""
        traj = [np.asarray(x0, dtype=np.float64)]
        for u in inputs:
            traj.append(self.next_state(traj[-1], u))
        return np.vstack(traj)
