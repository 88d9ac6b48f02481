r"""The prediction model of the MPC: a fitted embedding, or a deterministic DiscreteModel.

With a :class:`~pikempc.KernelEmbedding` (physics-informed or data-driven) the horizon is
predicted as follows.

* **First step, exact.** The expected stage cost of the next state is the embedded expectation
  :math:`\mathbb E[c(y) \mid x_0, u_0] \approx a^\top K(x_0, u_0) + c(\tilde f(x_0, u_0))`
  (PAPER.md section 3) with sample weights :math:`a = W(\mathbf c - \tilde{\mathbf c})` computed
  numerically at each step (they depend on the reference) and passed to the NLP as a parameter.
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

from typing import Any

import casadi as ca
import numpy as np

from ..base.casadi_bridge import to_dm, to_numpy
from ..base.errors import ShapeError, ValidationError
from ..blocks.kernels import GaussianKernel, ProductKernel
from ..embedding.estimator import KernelEmbedding
from ..embedding.symbolic import symbolic_features
from ..tools.discrete_model import DiscreteModel

__all__ = ["PredictionModel"]

_BUILD = object()  # mean_expression: build the prior expression here


class PredictionModel:
    """Symbolic and numeric one-step predictions of an embedding or a model.

    Parameters
    ----------
    source : KernelEmbedding or DiscreteModel
        A fitted embedding whose outputs are next states (with inputs, and a prior that is a
        DiscreteModel or a casadi.Function, if any), or a deterministic discrete model.

    Attributes
    ----------
    n_states, n_inputs, n_samples : int
        ``n_samples`` is 0 for a DiscreteModel.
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
            if source.prior_ is not None and not source.prior_.has_symbolic:
                raise TypeError("model: the embedding's prior has no symbolic form; fit it with a DiscreteModel or casadi.Function prior")
            self.is_embedding = True
            self.n_states, self.n_inputs, self.n_samples = source.n_states_, source.n_inputs_, source.n_samples_
            self._coef_t = to_dm(source.coef_)  # coef^T, (n_states, M)
            self._fused = self._fused_gaussian()
        elif isinstance(source, DiscreteModel):
            if source.n_inputs == 0:
                raise ValidationError("model: expected a controlled model (n_inputs >= 1), got an autonomous one")
            self.is_embedding = False
            self._fused = None
            self.n_states, self.n_inputs, self.n_samples = source.n_states, source.n_inputs, 0
        else:
            raise TypeError(f"model: expected a fitted KernelEmbedding or a DiscreteModel, got {type(source).__name__}")
        x, u = ca.SX.sym("x", self.n_states), ca.SX.sym("u", self.n_inputs)
        self.mean = ca.Function("mean_step", [x, u], [self.mean_expression(x, u)], ["x", "u"], ["x_next"])
        self._mapped: dict[int, ca.Function] = {}

    def features(self, x: Any, u: Any) -> Any:
        """``K(x, u)``, CasADi column of shape (n_samples, 1) (embedding only).

        For the usual product of Gaussian state and input kernels the product is fused into a
        single exponential, ``exp(c_i . v - |c_i|^2 / 2 - |v|^2 / 2)`` with the centres
        ``c_i`` and their norms precomputed: about half the operations of
        :func:`pikempc.symbolic_features` (to which it is equal to rounding; tested).
        """
        if self._fused is None:
            return symbolic_features(self.source, x, u)
        centres_t, bias, inv_scale = self._fused
        v = ca.vertcat(x, u) * inv_scale
        return ca.exp(ca.mtimes(centres_t.T, v) + bias - 0.5 * ca.sumsqr(v))

    def _fused_gaussian(self) -> tuple[ca.DM, ca.DM, ca.DM] | None:
        emb = self.source
        kernel = emb.kernel_
        if self.n_samples == 0 or not isinstance(kernel, ProductKernel):
            return None
        if not (isinstance(kernel.first, GaussianKernel) and isinstance(kernel.second, GaussianKernel)):
            return None
        n_x, n_u = self.n_states, self.n_inputs
        ell = np.concatenate([np.broadcast_to(kernel.first.length_scale, (n_x,)), np.broadcast_to(kernel.second.length_scale, (n_u,))])
        C = emb.Z_ / ell  # (M, d): centres in kernel units
        inv_scale = 1.0 / (emb.feature_scale_ * ell)
        # to_dm turns rows into columns: centres^T (d, M), bias and scale as columns
        return to_dm(C), to_dm(-0.5 * np.einsum("ij,ij->i", C, C)[None, :]), to_dm(inv_scale[None, :])

    def prior_expression(self, x: Any, u: Any) -> Any | None:
        """``f~(x, u)`` on CasADi columns, or None (data-driven embedding)."""
        if not self.is_embedding:
            return self.source.symbolic(x, u)
        prior = self.source.prior_
        return None if prior is None else prior.symbolic(x, u)

    def mean_expression(self, x: Any, u: Any, features: Any = None, prior: Any = _BUILD) -> Any:
        """The mean next state on CasADi columns.

        ``features`` reuses an already built ``K(x, u)`` and ``prior`` an already built
        :meth:`prior_expression` (None for a data-driven embedding), so that a caller needing
        them too builds each once.
        """
        if not self.is_embedding:
            return self.source.symbolic(x, u)
        if prior is _BUILD:
            prior = self.prior_expression(x, u)
        if self.n_samples == 0:
            return prior if prior is not None else ca.SX.zeros(self.n_states, 1)
        K = self.features(x, u) if features is None else features
        correction = ca.mtimes(self._coef_t, K)
        return correction if prior is None else prior + correction

    def next_state(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        """Numeric mean next state for ``x`` (n_states,) and ``u`` (n_inputs,): shape (n_states,)."""
        x = np.asarray(x, dtype=np.float64).reshape(1, self.n_states)
        u = np.asarray(u, dtype=np.float64).reshape(1, self.n_inputs)
        return to_numpy(self.mean(to_dm(x), to_dm(u)))[0]

    def rollout(self, x0: np.ndarray, inputs: np.ndarray) -> np.ndarray:
        """Mean trajectory from ``x0`` (n_states,) under ``inputs`` (H, n_inputs): shape (H + 1, n_states)."""
        traj = [np.asarray(x0, dtype=np.float64)]
        for u in inputs:
            traj.append(self.next_state(traj[-1], u))
        return np.vstack(traj)
