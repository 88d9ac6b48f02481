"""Updates of a lower Cholesky factor: append samples, forget the oldest ones (no refactorisation)."""

from __future__ import annotations

import numpy as np
import scipy.linalg

__all__ = ["append_rows", "drop_leading"]


def append_rows(L: np.ndarray, cross: np.ndarray, corner: np.ndarray) -> np.ndarray:
    """The factor of ``[[A, C], [C^T, D]]`` from ``L = chol(A)`` (M, M), ``C`` (M, n) and ``D`` (n, n).

    O(M^2 n + n^3): ``L21 = (L^{-1} C)^T``, ``L22 = chol(D - L21 L21^T)``. Raises
    ``numpy.linalg.LinAlgError`` when the extended matrix is not positive definite.
    """
    M, n = cross.shape
    out = np.zeros((M + n, M + n), order="F")
    out[:M, :M] = L
    if M:
        lower_left = scipy.linalg.solve_triangular(L, cross, lower=True, check_finite=False).T
        out[M:, :M] = lower_left
        corner = corner - lower_left @ lower_left.T
    out[M:, M:] = np.linalg.cholesky(corner)
    return out


def drop_leading(L: np.ndarray, k: int) -> np.ndarray:
    """The factor of ``A[k:, k:]`` from ``L = chol(A)``: ``L22 L22^T + L21 L21^T`` by k rank-one updates, O(k M^2)."""
    factor = np.array(L[k:, k:], order="F")
    for column in np.asarray(L[k:, :k]).T:
        _rank_one_update(factor, column.copy())
    return factor


def _rank_one_update(L: np.ndarray, x: np.ndarray) -> None:
    """In place: ``L`` becomes the factor of ``L L^T + x x^T`` (the standard Givens-like sweep)."""
    for j in range(L.shape[0]):
        r = np.hypot(L[j, j], x[j])
        c, s = r / L[j, j], x[j] / L[j, j]
        L[j, j] = r
        if j + 1 < L.shape[0]:
            L[j + 1 :, j] = (L[j + 1 :, j] + s * x[j + 1 :]) / c
            x[j + 1 :] = c * x[j + 1 :] - s * L[j + 1 :, j]
