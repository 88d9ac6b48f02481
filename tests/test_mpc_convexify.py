"""The symbolic eigenvalue clipping of the compiled RTI (pikempc.mpc.convexify) against NumPy's eigh."""

import casadi as ca
import numpy as np
import pytest

from pikempc.mpc.convexify import clip_diagonal_blocks, jacobi_clip_function


def clipped_by_eigh(B, margin):
    """The reference: eigenvalues of the symmetric part raised to ``margin`` (NumPy's LAPACK eigh)."""
    S = 0.5 * (B + B.T)
    values, vectors = np.linalg.eigh(S)
    return S + (vectors * np.maximum(margin - values, 0.0)) @ vectors.T


def blocks_of(k, rng):
    """Symmetric test blocks: scales from 1e-8 to 1e3 per row, a decoupled row, diagonal, zero, repeated eigenvalues."""
    out = []
    for _ in range(12):
        X = rng.standard_normal((k, k)) * np.exp(rng.uniform(-18, 7, k))[:, None]
        out.append(X + X.T)
    coupled = out[0].copy()
    coupled[0, 1:] = coupled[1:, 0] = 0.0
    Q = np.linalg.qr(rng.standard_normal((k, k)))[0]
    out += [coupled, np.diag(rng.standard_normal(k)), np.zeros((k, k)), Q @ np.diag([-1.0] * (k // 2) + [2.0] * (k - k // 2)) @ Q.T]
    return out


@pytest.mark.parametrize("k", [1, 2, 3, 5, 6, 7, 8, 12, 16])
def test_jacobi_clip_matches_eigh(k):
    rng = np.random.default_rng(k)
    margin = 1e-7
    clip = jacobi_clip_function(k, margin)
    for B in blocks_of(k, rng):
        C = np.asarray(clip(B))
        R = clipped_by_eigh(B, margin)
        assert np.max(np.abs(C - R)) <= 1e-12 * max(1.0, np.max(np.abs(R)))
        assert np.min(np.linalg.eigvalsh(0.5 * (C + C.T))) >= margin - 1e-12 * max(1.0, np.max(np.abs(R)))


def test_positive_definite_block_is_kept():
    rng = np.random.default_rng(0)
    X = rng.standard_normal((5, 5))
    B = X @ X.T + np.eye(5)
    np.testing.assert_allclose(np.asarray(jacobi_clip_function(5, 1e-7)(B)), B, rtol=0, atol=1e-14)


def test_too_few_sweeps_are_visible():
    """The sweep count matters (this test fails if the sweeps were ignored)."""
    rng = np.random.default_rng(3)
    X = rng.standard_normal((8, 8))
    B = X + X.T
    rough = np.asarray(jacobi_clip_function(8, 1e-7, sweeps=1)(B))
    assert np.max(np.abs(rough - clipped_by_eigh(B, 1e-7))) > 1e-6


def test_clip_diagonal_blocks_of_mixed_sizes():
    rng = np.random.default_rng(1)
    sizes = [5, 5, 3, 1, 5]
    starts = np.cumsum([0] + sizes)
    perm = rng.permutation(starts[-1])  # blocks need not be contiguous
    blocks = [np.sort(perm[a:b]) for a, b in zip(starts[:-1], starts[1:])]
    n = starts[-1]
    H = np.zeros((n, n))
    for b in blocks:
        X = rng.standard_normal((b.size, b.size))
        H[np.ix_(b, b)] = X + X.T
    rows, cols = np.nonzero(np.ones((n, n)) * np.any([np.isin(np.arange(n), b)[:, None] & np.isin(np.arange(n), b)[None, :] for b in blocks], axis=0))
    sp = ca.Sparsity.triplet(n, n, rows.tolist(), cols.tolist())
    Hs = ca.MX.sym("H", sp)
    f = ca.Function("clip", [Hs], [clip_diagonal_blocks(Hs, blocks, 1e-7)])
    out = np.asarray(ca.densify(f(ca.DM(sp, H[rows, cols]))))
    expected = np.zeros((n, n))
    for b in blocks:
        expected[np.ix_(b, b)] = clipped_by_eigh(H[np.ix_(b, b)], 1e-7)
    np.testing.assert_allclose(out, expected, rtol=0, atol=1e-12)
