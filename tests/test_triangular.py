"""Triangular solves on a row-major buffer (pikempc.embedding.triangular) against scipy's dense solves."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg

from pikempc.embedding.triangular import solve_lower_rows


@pytest.fixture(scope="module")
def factor():
    gen = np.random.default_rng(0)
    A = gen.normal(size=(70, 70))
    L = np.linalg.cholesky(A @ A.T + 70 * np.eye(70))
    buffer = gen.normal(size=(100, 100))  # garbage outside the lower block and above the diagonal: never read
    buffer[:70, :70] = np.tril(L) + np.triu(gen.normal(size=(70, 70)), 1)
    return L, buffer


@pytest.mark.parametrize("shape", [(70,), (70, 1), (70, 4)])
@pytest.mark.parametrize("transpose", [False, True])
def test_solves_match_scipy(factor, shape, transpose):
    L, buffer = factor
    rhs = np.random.default_rng(1).normal(size=shape)
    expected = scipy.linalg.solve_triangular(L, rhs, lower=True, trans="T" if transpose else "N")
    out = solve_lower_rows(buffer, 70, rhs.copy(), transpose=transpose)
    np.testing.assert_allclose(out, expected, rtol=1e-12, atol=1e-13)


def test_a_leading_block_is_the_factor_of_its_leading_rows(factor):
    L, buffer = factor
    rhs = np.ones(30)
    np.testing.assert_allclose(solve_lower_rows(buffer, 30, rhs.copy()), scipy.linalg.solve_triangular(L[:30, :30], rhs, lower=True), rtol=1e-12)


def test_bad_arrays_are_rejected(factor):
    _, buffer = factor
    with pytest.raises(ValueError, match="C-contiguous float64 buffer"):
        solve_lower_rows(np.asfortranarray(buffer), 70, np.ones(70))
    with pytest.raises(ValueError, match="right-hand side with 70 rows"):
        solve_lower_rows(buffer, 70, np.ones(69))
    with pytest.raises(ValueError, match="right-hand side"):
        solve_lower_rows(buffer, 70, np.ones((70, 3))[:, ::2])
    assert solve_lower_rows(buffer, 0, np.ones(0)).shape == (0,)
