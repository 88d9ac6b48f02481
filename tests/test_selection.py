"""Closed-form leave-one-out selection against an explicit refit-without-sample-i loop."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

import pikempc as pk
from conftest import krr_coef, product_rbf, rbf, sine_data

LAMS = np.logspace(-8, 0, 9)
ELLS = [0.15, 0.3, 0.6, 1.2]


def explicit_loo(gram, targets, lam):
    """Mean squared LOO error by M refits (independent of the closed form)."""
    M = gram.shape[0]
    errs = []
    for i in range(M):
        keep = np.arange(M) != i
        coef = krr_coef(gram[np.ix_(keep, keep)], targets[keep], lam)
        errs.append(targets[i] - gram[i, keep] @ coef)
    return np.mean(np.square(errs))


@pytest.fixture(scope="module")
def problem():
    m = pk.ContinuousModel(
        lambda t, x, u, p: ca.vertcat(x[1], -x[0] - p["b"] * x[1] + u[0]), states=2, inputs=1, parameters={"b": 0.5}
    )
    true = pk.discretize(m, 0.1, "rk4")
    prior = true.with_parameters(b=0.0)
    g = np.random.default_rng(11)
    X, U = g.uniform(-1, 1, (18, 2)), g.uniform(-1, 1, (18, 1))
    Y = true(X, U) + 0.02 * g.normal(size=(18, 2))
    return prior, X, U, Y


def test_loo_errors_equal_explicit_loop(problem):
    prior, X, U, Y = problem
    G = product_rbf(X, U, X, U, 0.5, 0.5)
    T = Y - prior(X, U)
    closed = pk.loo_errors(G, T, LAMS)
    explicit = np.array([explicit_loo(G, T, lam) for lam in LAMS])
    np.testing.assert_allclose(closed, explicit, rtol=1e-5)


def test_fit_loo_picks_explicit_lambda(problem):
    prior, X, U, Y = problem
    for p in (prior, None):
        T = Y - (prior(X, U) if p is not None else 0.0)
        G = product_rbf(X, U, X, U, 0.5, 0.5)
        explicit = [explicit_loo(G, T, lam) for lam in LAMS]
        emb = pk.KernelEmbedding(prior=p, kernel=pk.GaussianKernel(0.5), regularization="loo", regularization_grid=LAMS)
        emb.fit(X, U, Y)
        assert emb.regularization_ == LAMS[int(np.argmin(explicit))]
        assert emb.selection_.scores.shape == (1, len(LAMS))
        # the kernel given by the user is kept when no length-scale grid is searched
        assert emb.kernel_.first.length_scale == 0.5
        np.testing.assert_allclose(emb.selection_.scores[0], explicit, rtol=1e-5)
        # and the fit uses the selected lambda
        ref = pk.KernelEmbedding(prior=p, kernel=pk.GaussianKernel(0.5), regularization=emb.regularization_).fit(X, U, Y)
        np.testing.assert_array_equal(emb.coef_, ref.coef_)


def test_fit_loo_picks_explicit_length_scale_and_lambda(problem):
    prior, X, U, Y = problem
    T = Y - prior(X, U)
    scores = np.array([[explicit_loo(product_rbf(X, U, X, U, ell, ell), T, lam) for lam in LAMS] for ell in ELLS])
    i, j = np.unravel_index(np.argmin(scores), scores.shape)
    emb = pk.KernelEmbedding(
        prior=prior, kernel=pk.GaussianKernel(1.0), regularization="loo", regularization_grid=LAMS, length_scale_grid=ELLS
    ).fit(X, U, Y)
    assert emb.selection_.length_scale == ELLS[i] and emb.regularization_ == LAMS[j]
    np.testing.assert_allclose(emb.selection_.scores, scores, rtol=1e-5)
    assert float(emb.kernel_.first.length_scale) == ELLS[i] and float(emb.kernel_.second.length_scale) == ELLS[i]
    G = product_rbf(X, U, X, U, ELLS[i], ELLS[i])
    np.testing.assert_allclose(emb.coef_, krr_coef(G, T, LAMS[j]), rtol=1e-6, atol=1e-9)


def test_loo_autonomous_default_grid():
    g = np.random.default_rng(2)
    X = g.uniform(-1, 1, (15, 1))
    Y = np.sin(3 * X) + 0.05 * g.normal(size=X.shape)
    emb = pk.KernelEmbedding(kernel=pk.GaussianKernel(0.3), regularization="loo").fit(X, Y=Y)
    grid = np.logspace(-10, 0, 21)
    G = rbf(X, X, 0.3)
    explicit = [explicit_loo(G, Y, lam) for lam in grid]
    assert emb.regularization_ == pytest.approx(grid[int(np.argmin(explicit))], rel=1e-12)


def test_select_by_loo_direct():
    g = np.random.default_rng(8)
    X = g.uniform(-2, 2, (12, 1))
    T = np.cos(X)
    res = pk.select_by_loo(lambda ell: rbf(X, X, ell), T, ELLS, LAMS)
    scores = np.array([[explicit_loo(rbf(X, X, ell), T, lam) for lam in LAMS] for ell in ELLS])
    i, j = np.unravel_index(np.argmin(scores), scores.shape)
    assert (res.length_scale, res.regularization) == (ELLS[i], LAMS[j])
    assert isinstance(res, pk.LeaveOneOutResult)
    np.testing.assert_array_equal(res.length_scales, ELLS)


def test_loo_grid_must_be_positive(problem):
    prior, X, U, Y = problem
    with pytest.raises(pk.ValidationError, match="regularization_grid: expected positive finite values"):
        pk.KernelEmbedding(regularization="loo", regularization_grid=[0.0, 1e-3]).fit(X, U, Y)
    with pytest.raises(pk.ValidationError, match="length_scale_grid: expected positive finite values"):
        pk.KernelEmbedding(regularization="loo", length_scale_grid=[-1.0]).fit(X, U, Y)


def test_loo_errors_with_more_outputs_than_samples_equal_explicit_loop():
    # trajectory-valued targets (n_outputs > M) take the (M, M) target-Gram path
    rng = np.random.default_rng(5)
    X = rng.uniform(-1, 1, (15, 2))
    T = np.sin(X @ rng.normal(size=(2, 40))) + 0.05 * rng.normal(size=(15, 40))
    gram = rbf(X, X, 0.7)
    lams = [1e-4, 1e-2, 1.0]
    expected = [explicit_loo(gram, T, lam) for lam in lams]
    np.testing.assert_allclose(pk.loo_errors(gram, T, lams), expected, rtol=1e-8)


def test_loo_rejects_a_zero_lambda_instead_of_selecting_a_nan_score():
    X, Y = sine_data()
    gram = pk.GaussianKernel(0.5).gram(X)
    with pytest.raises(pk.ValidationError, match="regularizations: expected positive finite values"):
        pk.loo_errors(gram, Y, [0.0, 1e-3])
    with pytest.raises(pk.ValidationError, match="regularizations: expected positive finite values"):
        pk.select_by_loo(lambda _: gram, Y, [None], [0.0, 1e-3])


def test_loo_accepts_one_dimensional_targets_as_one_output():
    X, Y = sine_data()
    gram = pk.GaussianKernel(0.5).gram(X)
    np.testing.assert_allclose(pk.loo_errors(gram, Y[:, 0], [1e-2]), pk.loo_errors(gram, Y[:, :1], [1e-2]))


def test_loo_with_one_sample_is_an_error_not_a_silent_lambda():
    with pytest.raises(pk.ValidationError, match="leave-one-out needs at least 2 samples, got 1"):
        pk.KernelEmbedding(regularization="loo").fit(np.zeros((1, 2)), None, np.zeros((1, 2)))
    # with no samples at all the embedding is the prior, whatever lambda
    prior = lambda X, U: 2 * X  # noqa: E731
    emb = pk.KernelEmbedding(prior=prior, regularization="loo").fit(np.zeros((0, 2)), None, np.zeros((0, 2)))
    np.testing.assert_array_equal(emb.predict([[1.0, 2.0]]), [[2.0, 4.0]])


def test_length_scale_search_does_not_silently_drop_a_separate_input_kernel():
    X, Y = sine_data()
    U = np.random.default_rng(1).uniform(-1, 1, (20, 1))
    emb = pk.KernelEmbedding(
        kernel=pk.GaussianKernel(1.0), input_kernel=pk.GaussianKernel(5.0), regularization="loo", length_scale_grid=[0.3, 1.0]
    )
    with pytest.raises(pk.ValidationError, match="separate input_kernel or per-dimension length scales"):
        emb.fit(X, U, Y)
    with pytest.raises(pk.ValidationError, match="per-dimension length scales"):
        pk.KernelEmbedding(kernel=pk.GaussianKernel([1.0, 2.0]), regularization="loo", length_scale_grid=[0.3]).fit(X, None, Y)


def test_selection_without_a_length_scale_grid_reports_no_length_scale():
    X, Y = sine_data()
    emb = pk.KernelEmbedding(kernel=pk.GaussianKernel(0.4), regularization="loo").fit(X, None, Y)
    assert emb.selection_.length_scale is None
    assert emb.regularization_ in emb.selection_.regularizations
    assert np.all(np.isfinite(emb.selection_.scores))
