"""The queries of a fitted embedding: features, weights, support, predictions, expectations, rollouts.

A base class of :class:`~pikempc.KernelEmbedding` (as :class:`~pikempc.embedding.symbolic.SymbolicForms`
holds its CasADi forms): every method reads the fitted state (``representation_``, ``coef_``,
``prior_`` ...) that :meth:`~pikempc.KernelEmbedding.fit` sets.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from ..base.errors import NotFittedError, ShapeError
from ..base.validation import as_samples, input_sequence
from ..tools.costs import Cost, NumericCost, as_cost
from .embedded_cost import EmbeddedCost

__all__ = ["EmbeddingQueries"]


class EmbeddingQueries:
    """The numeric queries of a fitted :class:`~pikempc.KernelEmbedding` (a base class of it)."""

    def check_fitted(self) -> None:
        """Raise :class:`NotFittedError` unless ``fit`` has been called."""
        if not hasattr(self, "coef_"):
            raise NotFittedError("this KernelEmbedding is not fitted yet: call fit(X, U, Y) first")

    def _inputs(self, X: Any, U: Any) -> tuple[np.ndarray, np.ndarray]:
        self.check_fitted()
        X = as_samples(X, "X", n_dim=self.n_states_, allow_1d="point")
        if U is None:
            if self.n_inputs_:
                raise ShapeError(f"U: expected inputs of shape ({X.shape[0]}, {self.n_inputs_}), got None")
            return X, np.zeros((X.shape[0], 0))
        U = as_samples(U, "U", n_dim=self.n_inputs_, allow_1d="point")
        if U.shape[0] == 1 and X.shape[0] > 1:
            U = np.repeat(U, X.shape[0], axis=0)
        if U.shape[0] != X.shape[0]:
            raise ShapeError(f"U: expected {X.shape[0]} rows (one per row of X), got shape {U.shape}")
        return X, U

    def features(self, X: Any, U: Any = None) -> np.ndarray:
        """Feature vectors ``K(x, u)``.

        Parameters
        ----------
        X : array_like of shape (n, n_states) or (n_states,)
        U : array_like of shape (n, n_inputs) or (n_inputs,), optional
            None for an autonomous system; one row is repeated for every row of ``X``.

        Returns
        -------
        ndarray of shape (n, n_features)
        """
        X, U = self._inputs(X, U)
        return self._features(X, U)

    def _features(self, X: np.ndarray, U: np.ndarray) -> np.ndarray:
        return self.representation_.features(np.hstack([X, U]))

    @property
    def n_features_(self) -> int:
        """Length of the feature vector ``K(x, u)`` (the number of samples for the exact embedding)."""
        self.check_fitted()
        return self.representation_.n_features

    def weights(self, X: Any, U: Any = None) -> np.ndarray:
        """The weights ``beta(x, u) = W K(x, u)`` over the samples.

        Parameters
        ----------
        X : array_like of shape (n, n_states) or (n_states,)
        U : array_like of shape (n, n_inputs) or (n_inputs,), optional
            None for an autonomous system; one row is repeated for every row of ``X``.

        Returns
        -------
        ndarray of shape (n, n_samples)
        """
        X, U = self._inputs(X, U)
        return self.representation_.sample_weights(self._features(X, U))

    def support(self, X: Any, U: Any = None) -> np.ndarray:
        r"""Data support in [0, 1], array of shape (n,): one minus the kernel ridge posterior variance over the prior's.

        ``s = K^T (G + lambda I)^{-1} K / k(q, q)`` at ``q = (x, u)``: 1 at a sample as lambda -> 0,
        -> 0 far from the data (where the embedding is its prior), 0 without samples. O(n M^2).

        Parameters
        ----------
        X : array_like of shape (n, n_states) or (n_states,)
        U : array_like of shape (n, n_inputs) or (n_inputs,), optional
            None for an autonomous system; one row is repeated for every row of ``X``.

        Returns
        -------
        ndarray of shape (n,)
        """
        X, U = self._inputs(X, U)
        return self.representation_.support(np.hstack([X, U]))

    def _prior(self, X: np.ndarray, U: np.ndarray) -> np.ndarray | None:
        return None if self.prior_ is None else self.prior_(X, U, self.n_outputs_)

    def predict(self, X: Any, U: Any = None) -> np.ndarray:
        """Mean prediction ``E[y | x, u]``; also ``embedding(X, U)``.

        Parameters
        ----------
        X : array_like of shape (n, n_states) or (n_states,)
        U : array_like of shape (n, n_inputs) or (n_inputs,), optional
            None for an autonomous system; one row is repeated for every row of ``X``.

        Returns
        -------
        ndarray of shape (n, n_outputs)
        """
        X, U = self._inputs(X, U)
        mean = self._features(X, U) @ self.coef_
        prior = self._prior(X, U)
        return mean if prior is None else mean + prior

    __call__ = predict  # embedding(X, U) is the mean prediction, as model(X, U) is a model's step

    def score(self, X: Any, U: Any = None, Y: Any = None) -> float:
        """Negative mean squared error of :meth:`predict` against ``Y`` over every entry (larger is better, as in scikit-learn).

        Parameters
        ----------
        X, U : array_like
            Queries, as for :meth:`predict`.
        Y : array_like of shape (n, n_outputs)
            The observed outputs.

        Returns
        -------
        float
            ``-mean((predict(X, U) - Y) ** 2)``.
        """
        if Y is None:
            raise TypeError("score() missing the targets Y: call score(X, U, Y)")
        return -float(np.mean((self.predict(X, U) - as_samples(Y, "Y", n_dim=self.n_outputs_)) ** 2))

    def embed(self, cost: Cost) -> EmbeddedCost:
        """The embedded expectation of ``cost``: weights, numeric values, CasADi form, action-set evaluator.

        Parameters
        ----------
        cost : Cost
            E.g. a :class:`~pikempc.TrackingCost` or ``pikempc.Cost(lambda y, reference: ...)``.

        Returns
        -------
        EmbeddedCost
        """
        self.check_fitted()
        if not isinstance(cost, Cost):
            raise TypeError(f"cost: expected a pikempc Cost (e.g. Cost(lambda y, reference: ...)), got {type(cost).__name__}")
        return EmbeddedCost(self, cost=cost)

    def expectation(self, cost: Callable[[np.ndarray], Any], X: Any, U: Any = None) -> np.ndarray:
        """Embedded expectation ``E[c(y) | x, u]`` of a vectorised cost, array of shape (n,).

        Any cost works: indicators give probabilities, squared distances give tracking costs.

        Parameters
        ----------
        cost : callable or Cost
            ``cost(Y)`` maps an array of shape (n, n_outputs) to one value per row (shape (n,)),
            or a :class:`~pikempc.Cost` without reference.
        X : array_like of shape (n, n_states) or (n_states,)
        U : array_like of shape (n, n_inputs) or (n_inputs,), optional
            None for an autonomous system; one row is repeated for every row of ``X``.

        Returns
        -------
        ndarray of shape (n,)
        """
        if not isinstance(cost, Cost):
            if not callable(cost):
                raise TypeError(f"cost: expected a callable cost(Y) -> (n,), got {type(cost).__name__}")
            numeric = cost
            cost = NumericCost(lambda Y, reference: numeric(Y))
        return self.embed(cost)(X, U)

    def rollout(self, x0: Any, n_steps: int | None = None, inputs: Any = None) -> np.ndarray:
        """Roll the mean prediction forward (needs outputs that are next states).

        Parameters
        ----------
        x0 : array_like of shape (n, n_states) or (n_states,)
        n_steps : int, optional
            The number of steps: needed without inputs (autonomous), else checked against ``inputs``.
        inputs : array_like of shape (n_steps, n_inputs) or (n, n_steps, n_inputs), optional

        Returns
        -------
        ndarray of shape (n, n_steps + 1, n_states)
        """
        self.check_fitted()
        if self.n_outputs_ != self.n_states_:
            raise ShapeError(
                f"rollout needs outputs that are next states ({self.n_states_} columns), got {self.n_outputs_} outputs"
            )
        x = as_samples(x0, "x0", n_dim=self.n_states_, allow_1d="point")
        traj = [x]
        for u in input_sequence(inputs, x.shape[0], self.n_inputs_, n_steps):
            traj.append(self.predict(traj[-1], u))
        return np.stack(traj, axis=1)

    def embedded_cost(self, cost: Any, n_params: int = 0) -> EmbeddedCost:
        """The embedded cost of a CasADi cost ``cost(y, reference)`` with ``n_params`` reference entries.

        Shorthand for ``embed(Cost(cost, n_reference=n_params))`` that also builds its CasADi
        :attr:`~pikempc.EmbeddedCost.function` (so that a cost or prior without a symbolic
        form is reported here).

        Parameters
        ----------
        cost : callable, casadi.Function or Cost
            ``cost(y, reference) -> CasADi scalar`` on CasADi columns.
        n_params : int, default 0
            The number of reference entries.

        Returns
        -------
        EmbeddedCost
        """
        self.check_fitted()
        embedded = self.embed(as_cost(cost, n_params, what="n_params"))
        _ = embedded.function
        return embedded

