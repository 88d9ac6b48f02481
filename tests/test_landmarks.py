"""Landmark selection for the low-rank embedding: the randomly pivoted Cholesky against the Gram matrix it factors."""

from __future__ import annotations

import numpy as np
import pytest

import pikempc as pk
from pikempc.embedding.landmarks import pivoted_cholesky_of, randomly_pivoted_cholesky
from pikempc.embedding.low_rank import LowRankRepresentation, select_landmarks


def _points(n=200, d=3, seed=0):
    return np.random.default_rng(seed).uniform(-1, 1, (n, d))


@pytest.mark.parametrize("block", [1, 7, 50])
def test_randomly_pivoted_cholesky_factors_the_gram(block):
    Z, kernel = _points(), pk.GaussianKernel(1.5)
    G = kernel(Z)
    rows, pivots = randomly_pivoted_cholesky(kernel, Z, 1e-10, Z.shape[0], block, np.random.default_rng(1))
    F = rows.T
    assert len(set(pivots.tolist())) == pivots.size < Z.shape[0]  # stopped by the tolerance: a smooth Gram has low numerical rank
    assert np.max(np.abs(G - F @ F.T)) < 1e-8
    np.testing.assert_allclose(F[pivots] @ F[pivots].T, G[np.ix_(pivots, pivots)], atol=1e-12)
    assert np.max(np.abs(np.triu(F[pivots], 1))) < 1e-8  # the pivots' own Cholesky factor (to rounding amplified by the last pivots, ~1e-5)


def test_randomly_pivoted_cholesky_is_the_nystroem_approximation_of_its_pivots():
    Z, kernel = _points(), pk.GaussianKernel(0.5)
    rows, pivots = randomly_pivoted_cholesky(kernel, Z, 1e-10, 30, 10, np.random.default_rng(2))
    assert pivots.size == 30
    K_Mp, K_pp = kernel(Z, Z[pivots]), kernel(Z[pivots])
    np.testing.assert_allclose(rows.T @ rows, K_Mp @ np.linalg.solve(K_pp, K_Mp.T), atol=1e-9)


def test_randomly_pivoted_cholesky_is_deterministic_for_a_seed_and_skips_explained_points():
    Z = np.vstack([_points(50), _points(50)])  # every point twice: a duplicate is explained once its twin is a pivot
    kernel = pk.GaussianKernel(0.3)
    first = randomly_pivoted_cholesky(kernel, Z, 1e-10, 100, 20, np.random.default_rng(3))
    again = randomly_pivoted_cholesky(kernel, Z, 1e-10, 100, 20, np.random.default_rng(3))
    np.testing.assert_array_equal(first[1], again[1])
    np.testing.assert_array_equal(first[0], again[0])
    assert first[1].size <= 50 and len({int(p) % 50 for p in first[1]}) == first[1].size


def test_small_pivoted_cholesky_matches_an_explicit_greedy_loop():
    Z = _points(40, seed=4)
    Z[7] = Z[3] + 1e-9  # a near duplicate: rejected by the floor
    H = pk.GaussianKernel(0.7)(Z)
    L, order = pivoted_cholesky_of(H, 1e-10)
    residual, chosen = np.diag(H).copy(), []
    for _ in range(40):
        i = int(np.argmax(np.where(np.isin(np.arange(40), chosen), -np.inf, residual)))
        if residual[i] <= 1e-10:
            break
        chosen.append(i)
        C = H[np.ix_(chosen, chosen)]
        residual = np.diag(H) - np.einsum("ij,ji->i", H[:, chosen], np.linalg.solve(C, H[chosen]))
    np.testing.assert_array_equal(order, chosen)
    np.testing.assert_allclose(L @ L.T, H[np.ix_(order, order)], atol=1e-12)
    assert len({3, 7} & set(order.tolist())) == 1  # one of the twins, not both


def test_a_kept_feature_matrix_gives_the_system_of_its_landmarks():
    """With all samples as the pool, the fit keeps B from the factorisation: the same regression as one built from the rows alone."""
    Z, kernel = _points(300, d=4, seed=5), pk.GaussianKernel(1.0)
    scale = np.ones(4)
    choice = select_landmarks(kernel, Z, 40)
    assert choice.features_t is not None and choice.rows.size == 40
    kept = LowRankRepresentation(kernel, Z, scale, 1e-3, choice)
    rebuilt = LowRankRepresentation(kernel, Z, scale, 1e-3, choice.rows)
    assert rebuilt.features_t is None
    values = np.sin(Z[:, :2])
    queries = _points(20, d=4, seed=6)
    np.testing.assert_allclose(kept.features(queries) @ kept.solve(values), rebuilt.features(queries) @ rebuilt.solve(values), rtol=1e-7, atol=1e-9)
    np.testing.assert_allclose(kept.sample_weights(kept.features(queries)), rebuilt.sample_weights(rebuilt.features(queries)), rtol=1e-6, atol=1e-8)
    assert kept.extended(queries[:3]).features_t is None  # an update drops it (the kernel path serves the new samples)
