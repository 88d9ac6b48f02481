"""The embedded expected cost as a CasADi function, for optimisation over continuous inputs."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import casadi as ca
import numpy as np

from ..base.casadi_bridge import to_dm, to_numpy
from ..base.errors import NonFiniteError, ShapeError, ValidationError
from ..base.validation import as_point
from .estimator import KernelEmbedding

__all__ = ["EmbeddedCost", "symbolic_features", "symbolic_mean"]


def symbolic_features(embedding: KernelEmbedding, x: Any, u: Any = None) -> Any:
    """``K(x, u)`` as a CasADi column of shape (n_samples, 1) for CasADi columns ``x``, ``u``."""
    embedding.check_fitted()
    z = x if embedding.n_inputs_ == 0 else ca.vertcat(x, u)
    if embedding.n_samples_ == 0:
        return ca.DM(0, 1)
    return embedding.kernel_.symbolic(embedding.Z_, z / ca.DM(embedding.feature_scale_))


def symbolic_mean(embedding: KernelEmbedding, x: Any, u: Any = None) -> Any:
    """Mean prediction ``f~(x, u) + coef_^T K(x, u)`` as a CasADi column of shape (n_outputs, 1)."""
    mean = ca.mtimes(ca.DM(embedding.coef_).T, symbolic_features(embedding, x, u)) if embedding.n_samples_ else ca.DM.zeros(embedding.n_outputs_, 1)
    if embedding.prior_ is not None:
        mean = mean + embedding.prior_.symbolic(x, u)
    return mean


class EmbeddedCost:
    r"""``J(x, u; theta) = a(theta)^T K(x, u) + c(f~(x, u); theta)`` for a CasADi cost ``c(y; theta)``.

    The sample weights :math:`a(\theta) = W (\mathbf c(\theta) - \tilde{\mathbf c}(\theta))`
    need one Cholesky solve, O(M^2); they are computed numerically by :meth:`weights` and
    enter :attr:`function` as a parameter, so that each evaluation of ``J`` and of its
    derivatives in ``(x, u)`` costs O(M d). ``J`` is exact (no approximation) for given
    weights; derivatives in ``theta`` through ``function`` hold the weights fixed.

    Parameters
    ----------
    embedding : KernelEmbedding
        A fitted embedding; a prior, if any, must be a DiscreteModel or a casadi.Function.
    cost : callable or casadi.Function
        ``cost(y, theta) -> scalar`` on CasADi symbols (y a column of n_outputs entries,
        theta a column of ``n_params`` entries).
    n_params : int, default 0
        Number of cost parameters (e.g. 2 for a planar target).

    Attributes
    ----------
    function : casadi.Function
        ``(x, u, theta, weights) -> J`` with those input names and output ``J``.
    cost_function : casadi.Function
        ``(y, theta) -> c``.
    """

    def __init__(self, embedding: KernelEmbedding, cost: Callable[..., Any] | ca.Function, n_params: int = 0) -> None:
        embedding.check_fitted()
        if int(n_params) != n_params or n_params < 0:
            raise ValidationError(f"n_params: expected a non-negative integer, got {n_params!r}")
        self.embedding = embedding
        self.n_params = int(n_params)
        self.cost_function = _cost_function(cost, embedding.n_outputs_, self.n_params)
        self._sample_costs = self.cost_function.map(max(embedding.n_samples_, 1))
        self._mapped: dict[int, ca.Function] = {}
        x = ca.SX.sym("x", embedding.n_states_)
        u = ca.SX.sym("u", embedding.n_inputs_)
        theta = ca.SX.sym("theta", self.n_params)
        a = ca.SX.sym("weights", embedding.n_samples_)
        self.function = ca.Function(
            "embedded_cost", [x, u, theta, a], [self.expression(x, u, theta, a)], ["x", "u", "theta", "weights"], ["J"]
        )

    def expression(self, x: Any, u: Any, theta: Any, weights: Any) -> Any:
        """``J`` on CasADi symbols or values (for building an NLP)."""
        emb = self.embedding
        value = ca.dot(weights, symbolic_features(emb, x, u)) if emb.n_samples_ else 0
        if emb.prior_ is not None:
            value = value + self.cost_function(emb.prior_.symbolic(x, u), theta)
        return value

    def _theta(self, theta: Any) -> np.ndarray:
        if self.n_params == 0 and theta is None:
            return np.zeros(0)
        return as_point(theta, "theta", self.n_params)

    def weights(self, theta: Any = None) -> np.ndarray:
        """``a(theta) = W (c(Y; theta) - c(F~; theta))``, array of shape (n_samples,)."""
        emb = self.embedding
        if emb.n_samples_ == 0:
            return np.zeros(0)
        th = ca.DM(self._theta(theta))
        costs = to_numpy(self._sample_costs(to_dm(emb.Y_), th)).ravel()
        if emb.prior_Y_ is not None:
            costs = costs - to_numpy(self._sample_costs(to_dm(emb.prior_Y_), th)).ravel()
        if not np.all(np.isfinite(costs)):
            raise NonFiniteError("cost: non-finite values on the samples")
        return emb.solve(costs)

    def __call__(self, X: Any, U: Any = None, theta: Any = None) -> np.ndarray:
        """Numeric ``J`` for every row of X (and U), array of shape (n,)."""
        X, U = self.embedding._inputs(X, U)
        a = ca.DM(self.weights(theta))
        th = ca.DM(self._theta(theta))
        n = X.shape[0]
        if n not in self._mapped:
            self._mapped[n] = self.function.map(n)
        f = self._mapped[n]
        return to_numpy(f(to_dm(X), to_dm(U), th, a)).ravel()


def _cost_function(cost: Any, n_outputs: int, n_params: int) -> ca.Function:
    y = ca.SX.sym("y", n_outputs)
    theta = ca.SX.sym("theta", n_params)
    if isinstance(cost, ca.Function):
        value = cost(y, theta) if cost.n_in() == 2 else cost(y)
    elif callable(cost):
        try:
            value = cost(y, theta)
        except (TypeError, ValueError, IndexError, RuntimeError, NotImplementedError) as exc:
            raise TypeError(
                f"cost: expected a callable cost(y, theta) written with CasADi operations (it is called on "
                f"symbols y of shape ({n_outputs}, 1) and theta of shape ({n_params}, 1)); calling it failed: {exc}"
            ) from None
    else:
        raise TypeError(f"cost: expected a callable cost(y, theta) or a casadi.Function, got {type(cost).__name__}")
    value = ca.SX(value) if not isinstance(value, (ca.SX, ca.MX)) else value
    if value.numel() != 1:
        raise ShapeError(f"cost: expected a scalar expression, got shape {value.shape}")
    return ca.Function("cost", [y, theta], [value], ["y", "theta"], ["c"])
