"""Landmarks among the samples: greedy and randomly pivoted Cholesky, and the random pool they run on for large M."""

from __future__ import annotations

import numpy as np
import scipy.linalg

from ..blocks.kernels import Kernel

__all__ = ["pivoted_cholesky", "randomly_pivoted_cholesky", "pivoted_cholesky_of", "sample_pool", "CHUNK_ROWS"]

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


def randomly_pivoted_cholesky(kernel: Kernel, centres: np.ndarray, tolerance: float, max_rank: int, block: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Block randomly pivoted Cholesky ``G ~ F F^T`` of the Gram of ``centres``: ``(F^T, pivots)``.

    Each round draws ``block`` candidates with probability proportional to their residual
    diagonal (among those above ``tolerance`` times the largest ``k(z, z)``) and keeps those that a
    greedy pivoted Cholesky of their residual Gram accepts at that tolerance (Chen, Epperly, Tropp
    and Webber, 2023, with in-block rejection). Unlike the greedy rule it does not chase outliers:
    the pivots follow the data's density where the kernel needs them. BLAS-3 work: O(M r^2) time,
    O(M r) memory (``F^T`` is returned, rows contiguous); ``F[pivots]`` is lower triangular.
    """
    residual = np.array(kernel.evaluate_diag(centres), dtype=np.float64)
    floor = tolerance * float(np.max(residual, initial=0.0))
    rows = np.zeros((max(1, min(max_rank, centres.shape[0])), centres.shape[0]))
    pivots: list[int] = []
    while len(pivots) < rows.shape[0]:
        open_ = np.flatnonzero(residual > floor)
        if not open_.size:
            break
        k = len(pivots)
        draw = rng.choice(open_, size=min(block, rows.shape[0] - k), p=residual[open_] / residual[open_].sum())
        candidates = np.unique(draw)
        G = kernel.evaluate(centres[candidates], centres)
        G -= rows[:k, candidates].T @ rows[:k]  # the candidates' residual rows (c, M)
        inner, accepted = pivoted_cholesky_of(G[:, candidates], floor)
        gather = np.zeros((accepted.size, candidates.size))
        gather[:, accepted] = scipy.linalg.solve_triangular(inner, np.eye(accepted.size), lower=True, check_finite=False)
        new = np.matmul(gather, G, out=rows[k : k + accepted.size])  # L^{-1} G[accepted] as one GEMM (no copy of the rows)
        residual -= np.einsum("ij,ij->j", new, new)
        np.maximum(residual, 0.0, out=residual)
        residual[candidates[accepted]] = 0.0
        pivots.extend(candidates[accepted].tolist())
    return rows[: len(pivots)], np.array(pivots, dtype=np.intp)


def pivoted_cholesky_of(H: np.ndarray, floor: float) -> tuple[np.ndarray, np.ndarray]:
    """Greedy pivoted Cholesky of a small dense PSD ``H`` (c, c), stopped at a residual diagonal ``<= floor`` (LAPACK ``dpstrf``).

    Returns ``(L, order)`` with ``L L^T = H[order][:, order]``, ``L`` lower triangular.
    """
    factor, pivots, rank, info = scipy.linalg.lapack.dpstrf(np.asarray(H, dtype=np.float64), tol=floor, lower=1)
    if info < 0:  # pragma: no cover - an argument error of ours
        raise ValueError(f"dpstrf: illegal argument {-info}")
    return np.tril(factor[:rank, :rank]), pivots[:rank].astype(np.intp) - 1
