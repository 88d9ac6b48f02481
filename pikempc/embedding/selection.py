"""Closed-form leave-one-out selection of the regularisation (and length scale) of kernel ridge regression."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
import scipy.linalg

from ..base.errors import SingularGramError
from ..base.validation import as_samples, check_positive

__all__ = ["LeaveOneOutResult", "loo_errors", "select_by_loo"]


@dataclass(frozen=True)
class LeaveOneOutResult:
    """Outcome of a leave-one-out search.

    Attributes
    ----------
    length_scale : float or None
        Selected length scale (None when only lambda was searched).
    regularization : float
        Selected lambda.
    scores : ndarray of shape (n_length_scales, n_regularizations)
        Mean squared leave-one-out error of every pair of the grid.
    length_scales, regularizations : ndarray
        The grid.
    """

    length_scale: float | None
    regularization: float
    scores: np.ndarray
    length_scales: np.ndarray
    regularizations: np.ndarray


def loo_errors(gram: np.ndarray, targets: np.ndarray, regularizations: Sequence[float]) -> np.ndarray:
    """Mean squared leave-one-out error of ridge regression for every lambda.

    One eigendecomposition ``G = Q diag(s) Q^T`` serves the whole grid: with
    ``H = G (G + lambda I)^{-1}``, the leave-one-out residual of sample i is
    ``(t_i - (H T)_i) / (1 - H_ii)``.

    Parameters
    ----------
    gram : ndarray of shape (M, M)
    targets : ndarray of shape (M, n_outputs)
    regularizations : sequence of float (each > 0)

    Returns
    -------
    ndarray of shape (n_regularizations,)
    """
    lams = check_positive(regularizations, "regularizations").ravel()
    targets = as_samples(targets, "targets", n_samples=gram.shape[0])
    s, q = scipy.linalg.eigh(gram, check_finite=False)
    s = np.maximum(s, 0.0)
    qt = q.T @ targets
    q2 = q * q
    # Many outputs (e.g. whole trajectories): work with the (M, M) Gram of the rotated targets
    # instead of the (M, n_outputs) residuals, so that each lambda costs O(M^3), not O(M^2 n_outputs).
    target_gram = qt @ qt.T if targets.shape[1] > targets.shape[0] else None
    out = np.empty(len(lams))
    for k, lam in enumerate(lams):
        shrink = lam / (s + lam)  # eigenvalues of I - H
        leverage = q2 @ shrink  # diagonal of I - H
        if target_gram is None:
            squared = np.sum((q @ (shrink[:, None] * qt)) ** 2, axis=1)
        else:
            rotated = q * shrink  # Q diag(shrink): the residuals are rotated @ qt
            squared = np.einsum("ij,ij->i", rotated @ target_gram, rotated)
        out[k] = np.sum(squared / leverage**2) / targets.size
    return out


def select_by_loo(
    gram_for: Callable[[float], np.ndarray],
    targets: np.ndarray,
    length_scales: Sequence[float],
    regularizations: Sequence[float],
) -> LeaveOneOutResult:
    """Pick the (length scale, lambda) pair of lowest leave-one-out error.

    Parameters
    ----------
    gram_for : callable
        ``gram_for(length_scale) -> Gram matrix (M, M)``.
    targets : ndarray of shape (M, n_outputs)
        Regression targets (Y for the data-driven embedding, Y - F~ for PIKE).
    """
    ells = list(length_scales)
    lams = check_positive(regularizations, "regularizations").ravel()
    scores = np.vstack([loo_errors(gram_for(ell), targets, lams) for ell in ells])
    if not np.any(np.isfinite(scores)):
        raise SingularGramError("leave-one-out: every score is non-finite; the Gram matrix is degenerate for this grid")
    i, j = np.unravel_index(np.nanargmin(scores), scores.shape)
    best = None if ells[i] is None else float(ells[i])
    return LeaveOneOutResult(best, float(lams[j]), scores, np.array(ells, dtype=float), lams)
