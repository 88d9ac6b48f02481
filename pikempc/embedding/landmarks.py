"""Landmarks among the samples: greedy pivoted Cholesky, and the random pool it runs on for large M."""

from __future__ import annotations

import numpy as np

from ..blocks.kernels import Kernel

__all__ = ["pivoted_cholesky", "sample_pool", "CHUNK_ROWS"]

#: Rows per block when a kernel matrix against all samples is accumulated block by block.
CHUNK_ROWS = 4096


def pivoted_cholesky(kernel: Kernel, centres: np.ndarray, tolerance: float, max_rank: int) -> tuple[np.ndarray, np.ndarray]:
    """Greedy pivoted Cholesky ``G ~ F F^T`` of the Gram of ``centres`` without forming it: ``(F, pivots)``.

    Stops when every residual diagonal is at most ``tolerance`` times the largest ``k(z, z)``, or
    after ``max_rank`` pivots (at least one). O(M r (r + d)) time, O(M r) memory; ``F[pivots]``
    is the lower-triangular Cholesky factor of the pivots' Gram.
    """
    residual = np.array(kernel.evaluate_diag(centres), dtype=np.float64)
    floor = tolerance * float(np.max(residual, initial=0.0))
    rows = np.zeros((max(1, min(max_rank, centres.shape[0])), centres.shape[0]))  # F^T: each new column is a contiguous row
    pivots: list[int] = []
    for k in range(rows.shape[0]):
        i = int(np.argmax(residual))
        if k and residual[i] <= floor:
            break
        row = kernel.evaluate(centres[i : i + 1], centres)[0] - rows[:k, i] @ rows[:k]
        rows[k] = row / np.sqrt(residual[i])
        residual -= rows[k] ** 2
        residual[i] = 0.0
        pivots.append(i)
    return rows[: len(pivots)].T, np.array(pivots, dtype=np.intp)


def sample_pool(n_samples: int, size: int) -> np.ndarray:
    """Row indices of at most ``size`` samples: all of them, or a sorted random subset (``default_rng(0)``: deterministic)."""
    if n_samples <= size:
        return np.arange(n_samples)
    return np.sort(np.random.default_rng(0).choice(n_samples, size=size, replace=False))
