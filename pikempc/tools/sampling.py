"""Sampling of states, inputs and transition data, with explicit randomness."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..base.errors import ShapeError, ValidationError
from ..base.validation import Rng, as_int, as_samples
from .discrete_model import DiscreteModel

__all__ = ["TransitionData", "uniform_box", "sample_transitions"]


@dataclass(frozen=True)
class TransitionData:
    """Transition samples ``(x_i, u_i, y_i)``, each an array with samples as rows.

    Attributes
    ----------
    X : ndarray of shape (M, n_states)
    U : ndarray of shape (M, n_inputs)
    Y : ndarray of shape (M, n_states)
    """

    X: np.ndarray
    U: np.ndarray
    Y: np.ndarray

    def __len__(self) -> int:
        return self.X.shape[0]


def uniform_box(low: Sequence[float], high: Sequence[float], n: int, rng: Rng = None) -> np.ndarray:
    """``n`` points uniform in the box ``[low, high]``, array of shape (n, len(low)).

    Parameters
    ----------
    low, high : array_like of shape (d,)
        The corners of the box (``low <= high``).
    n : int
        Number of points.
    rng : int, Generator or None

    Returns
    -------
    ndarray of shape (n, d)
    """
    lo = as_samples(low, "low", allow_1d="point")[0]
    hi = as_samples(high, "high", n_dim=lo.shape[0], allow_1d="point")[0]
    if np.any(lo > hi):
        raise ValidationError(f"low, high: expected low <= high, got low={lo.tolist()}, high={hi.tolist()}")
    return np.random.default_rng(rng).uniform(lo, hi, size=(as_int(n, "n"), lo.shape[0]))


def sample_transitions(
    model: DiscreteModel,
    X: Any,
    U: Any = None,
    noise_std: float | Sequence[float] = 0.0,
    parameters: Callable[[np.random.Generator, int], np.ndarray] | None = None,
    rng: Rng = None,
) -> TransitionData:
    """One step of ``model`` from every row of X (and U), with optional noise.

    Parameters
    ----------
    model : DiscreteModel
    X : array_like of shape (M, n_states)
    U : array_like of shape (M, n_inputs), optional
    noise_std : float or sequence of float
        Standard deviation of additive Gaussian observation noise on y (per state).
    parameters : callable, optional
        ``parameters(rng, M) -> array (M, n_parameters)``: per-sample parameters, e.g. a
        random disturbance entering the model as a parameter.
    rng : int, Generator or None

    Returns
    -------
    TransitionData
        ``X``, ``U`` and the next states ``Y`` (with the noise).
    """
    gen = np.random.default_rng(rng)
    X = as_samples(X, "X", n_dim=model.n_states, allow_1d="point")
    M = X.shape[0]
    U = np.zeros((M, 0)) if U is None else as_samples(U, "U", n_dim=model.n_inputs, n_samples=M, allow_1d="point")
    p = None if parameters is None else parameters(gen, M)
    Y = model(X, U, p)
    std = np.asarray(noise_std, dtype=float)
    if std.ndim > 1 or (std.ndim == 1 and std.shape[0] != model.n_states):
        raise ShapeError(f"noise_std: expected a scalar or {model.n_states} values (one per state), got shape {std.shape}")
    if not np.all(np.isfinite(std)) or np.any(std < 0):
        raise ValidationError(f"noise_std: expected non-negative values, got {noise_std!r}")
    if np.any(std > 0):
        Y = Y + gen.normal(size=Y.shape) * np.broadcast_to(std, (model.n_states,))
    return TransitionData(X, U, Y)
