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


# ------------------------------------------------------------------ the automatic search
def smd_problem(m, seed=3):
    """A damped oscillator with a force input, its undamped prior, ``m`` noisy samples."""
    model = pk.ContinuousModel(
        lambda t, x, u, p: ca.vertcat(x[1], -x[0] - p["b"] * x[1] + u[0]), states=2, inputs=1, parameters={"b": 0.5}
    )
    true = pk.discretize(model, 0.1, "rk4")
    g = np.random.default_rng(seed)
    X, U = g.uniform(-1, 1, (m, 2)), g.uniform(-1, 1, (m, 1))
    return true.with_parameters(b=0.0), X, U, true(X, U) + 0.01 * g.normal(size=(m, 2))


def refit_loo(prior, X, U, Y, ell_x, ell_u, lam):
    """Mean squared leave-one-out error by M refits of KernelEmbedding (no closed form involved)."""
    errs = []
    for i in range(X.shape[0]):
        keep = np.arange(X.shape[0]) != i
        emb = pk.KernelEmbedding(
            prior=prior, kernel=pk.GaussianKernel(ell_x), input_kernel=pk.GaussianKernel(ell_u), regularization=lam, fallback=False
        ).fit(X[keep], U[keep], Y[keep])
        errs.append(Y[i] - emb.predict(X[i], U[i])[0])
    return np.mean(np.square(errs))


def test_automatic_selection_agrees_with_an_explicit_leave_one_out_loop():
    prior, X, U, Y = smd_problem(16)
    emb = pk.KernelEmbedding(prior=prior, regularization="loo").fit(X, U, Y)
    sel = emb.selection_
    assert isinstance(sel, pk.HyperparameterSelection) and set(sel.hyperparameters) == {"first__length_scale", "second__length_scale"}
    ell_x, ell_u, lam = sel.state_length_scale, sel.input_length_scale, sel.regularization
    assert float(emb.kernel_.first.length_scale) == ell_x and float(emb.kernel_.second.length_scale) == ell_u
    assert emb.regularization_ == lam
    # the reported score is the explicit leave-one-out error at the selection ...
    np.testing.assert_allclose(sel.score, refit_loo(prior, X, U, Y, ell_x, ell_u, lam), rtol=1e-6)
    # ... lambda is the explicit argmin over the searched grid at the selected length scales ...
    explicit = [refit_loo(prior, X, U, Y, ell_x, ell_u, g) for g in sel.regularizations]
    assert lam == sel.regularizations[int(np.argmin(explicit))]
    # ... and no half grid step (the fine stage's) of either length scale lowers the explicit error by more than 0.1 %
    for name, grid in sel.grids.items():
        ratio = (grid[1] / grid[0]) ** 0.5
        for factor in (ratio, 1 / ratio):
            ells = (ell_x * factor, ell_u) if name.startswith("first") else (ell_x, ell_u * factor)
            best = min(refit_loo(prior, X, U, Y, *ells, g) for g in sel.regularizations)
            assert best >= sel.score * (1 - 1e-3)


def test_automatic_selection_is_the_default_only_without_given_kernels():
    prior, X, U, Y = smd_problem(20)
    auto = pk.KernelEmbedding(prior=prior, regularization="loo").fit(X, U, Y)
    fixed = pk.KernelEmbedding(prior=prior, kernel=pk.GaussianKernel(0.5), regularization="loo").fit(X, U, Y)
    assert isinstance(auto.selection_, pk.HyperparameterSelection)
    assert isinstance(fixed.selection_, pk.LeaveOneOutResult) and float(fixed.kernel_.first.length_scale) == 0.5
    # an explicit mode searches the given kernels' length scales too
    searched = pk.KernelEmbedding(prior=prior, kernel=pk.GaussianKernel(0.5), regularization="loo", length_scales="separate").fit(X, U, Y)
    assert searched.selection_.hyperparameters == auto.selection_.hyperparameters
    # and the selection is a deterministic function of the data
    again = pk.KernelEmbedding(prior=prior, regularization="loo").fit(X, U, Y)
    assert again.selection_.hyperparameters == auto.selection_.hyperparameters and again.regularization_ == auto.regularization_


def test_repr_of_a_fitted_embedding_shows_the_selected_values():
    prior, X, U, Y = smd_problem(20)
    emb = pk.KernelEmbedding(prior=prior, regularization="loo")
    assert repr(emb) == "KernelEmbedding(physics-informed, kernel=None, regularization='loo', form='residual')"
    emb.fit(X, U, Y)
    sel = emb.selection_
    text = repr(emb)
    for value in (sel.regularization, sel.state_length_scale, sel.input_length_scale):
        assert f"{value:.3g}" in text
    assert "selected: lambda=" in text and "state length scale=" in text and "input length scale=" in text
    fixed = pk.KernelEmbedding(kernel=pk.GaussianKernel(0.5), regularization="loo").fit(X, None, Y)
    assert repr(fixed).endswith(f"selected: lambda={fixed.regularization_:.3g}, state length scale=0.5)")


def test_per_dimension_and_shared_length_scales():
    prior, X, U, Y = smd_problem(24)
    per = pk.KernelEmbedding(prior=prior, regularization="loo", length_scales="per_dimension").fit(X, U, Y)
    assert per.selection_.state_length_scale.shape == (2,) and per.selection_.input_length_scale.shape == (1,)
    np.testing.assert_array_equal(per.kernel_.first.length_scale, per.selection_.state_length_scale)
    assert set(per.selection_.grids) == {"first__length_scale[0]", "first__length_scale[1]", "second__length_scale[0]"}
    assert "state length scale=[" in repr(per)
    shared = pk.KernelEmbedding(prior=prior, regularization="loo", length_scales="shared").fit(X, U, Y)
    assert float(shared.kernel_.first.length_scale) == float(shared.kernel_.second.length_scale) == shared.selection_.hyperparameters["length_scale"]


class Laplacian(pk.Kernel):
    """``exp(-|a - b|_1 / ell)`` (PSD: a product of 1-D Laplacian kernels), declaring ``length_scale``."""

    def __init__(self, length_scale=1.0):
        self.length_scale = float(length_scale)

    @property
    def hyperparameters(self):
        return (pk.blocks.kernels.Hyperparameter("length_scale", self.length_scale, (1e-5, 1e5)),)

    def evaluate(self, a, b=None):
        b = a if b is None else b
        return np.exp(-np.abs(a[:, None, :] - b[None, :, :]).sum(axis=2) / self.length_scale)

    def symbolic(self, centres, z):
        raise NotImplementedError


def test_search_works_for_any_kernel_declaring_a_length_scale():
    prior, X, U, Y = smd_problem(20)
    emb = pk.KernelEmbedding(prior=prior, kernel=Laplacian(), input_kernel=Laplacian(), regularization="loo", length_scales="separate")
    emb.fit(X, U, Y)
    assert isinstance(emb.kernel_.first, Laplacian) and emb.kernel_.first.length_scale == emb.selection_.state_length_scale
    G = laplacian_gram(X, emb.selection_.state_length_scale) * laplacian_gram(U, emb.selection_.input_length_scale)
    np.testing.assert_allclose(emb.selection_.score, pk.loo_errors(G, Y - prior(X, U), [emb.regularization_])[0], rtol=1e-8)


def laplacian_gram(A, ell):
    return np.exp(-np.abs(A[:, None, :] - A[None, :, :]).sum(axis=2) / ell)


def test_lambda_on_all_samples_beyond_the_subsample():
    prior, X, U, Y = smd_problem(60)
    emb = pk.KernelEmbedding(prior=prior, regularization="loo", selection_subsample=30).fit(X, U, Y)
    sel = emb.selection_
    assert sel.n_search_samples == 30 and sel.regularization in sel.regularizations
    # the score is of all 60 samples (Nystroem on the 30 landmarks): close to the exact one
    exact = pk.loo_errors(emb.kernel_.gram(emb.Z_), Y - prior(X, U), [sel.regularization])[0]
    np.testing.assert_allclose(sel.score, exact, rtol=0.05)
    full = pk.KernelEmbedding(prior=prior, regularization="loo", selection_subsample=None).fit(X, U, Y)
    assert full.selection_.n_search_samples == 60


def test_nystroem_profile_with_every_sample_a_landmark_is_exact():
    from pikempc.embedding.search import nystroem_profile

    prior, X, U, Y = smd_problem(25)
    kernel = pk.ProductKernel(pk.GaussianKernel(0.8), pk.GaussianKernel(1.5), split=2)
    Z, T, lams = np.hstack([X, U]), Y - prior(X, U), np.logspace(-4, 0, 5)
    np.testing.assert_allclose(nystroem_profile(kernel, Z, np.arange(25), T, lams), pk.loo_errors(kernel.gram(Z), T, lams), rtol=1e-6)


class BoundedGaussian(pk.GaussianKernel):
    """A Gaussian kernel whose declared search bounds stop at a length scale of 2."""

    @property
    def hyperparameters(self):
        return (pk.blocks.kernels.Hyperparameter("length_scale", self.length_scale, (1e-5, 2.0)),)


def test_selection_at_a_grid_edge_warns_naming_the_hyperparameter_and_value():
    g = np.random.default_rng(0)
    X = g.uniform(-10, 10, (30, 1))
    Y = 0.2 * X + 0.01 * g.normal(size=X.shape)
    # a straight line over [-10, 10] wants a length scale far above 2, where the kernel's bounds stop the grid
    with pytest.warns(pk.SelectionAtGridEdgeWarning, match=r"the selected length_scale = 2 sits on an edge"):
        emb = pk.KernelEmbedding(kernel=BoundedGaussian(), regularization="loo", length_scales="separate").fit(X, None, Y)
    assert emb.selection_.at_edge == ("length_scale",) and emb.selection_.state_length_scale == pytest.approx(2.0)
    assert issubclass(pk.SelectionAtGridEdgeWarning, UserWarning) and not issubclass(pk.SelectionAtGridEdgeWarning, pk.PikempcError)
    # without the bound the same line is an interior optimum: no warning (the suite turns warnings into errors)
    assert pk.KernelEmbedding(regularization="loo").fit(X, None, Y).selection_.at_edge == ()
    # residuals alternating in sign between neighbours: no kernel predicts them, lambda runs to the top of its widest grid
    alternating = 0.1 * (-1.0) ** np.argsort(np.argsort(X[:, 0]))[:, None]
    with pytest.warns(pk.SelectionAtGridEdgeWarning, match=r"the selected regularization = 1e\+06"):
        pk.KernelEmbedding(prior=lambda X, U: X, regularization="loo").fit(X, None, X + alternating)


def test_user_grids_are_searched_as_given_in_the_separate_search():
    prior, X, U, Y = smd_problem(20)
    ells, lams = [0.3, 0.9, 2.7], [1e-6, 1e-3]
    emb = pk.KernelEmbedding(prior=prior, regularization="loo", length_scales="separate", length_scale_grid=ells, regularization_grid=lams)
    emb.fit(X, U, Y)
    sel = emb.selection_
    assert sel.state_length_scale in ells and sel.input_length_scale in ells and sel.regularization in lams and not sel.at_edge
    T = Y - prior(X, U)
    best = min(pk.loo_errors(product_rbf(X, U, X, U, a, b), T, lams).min() for a in ells for b in ells)
    assert sel.score == pytest.approx(best, rel=1e-9)  # two coordinates on a 3-point grid: the line search is exhaustive here


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        (dict(length_scales="bogus"), "length_scales: expected None, 'fixed', 'shared', 'separate' or 'per_dimension', got 'bogus'"),
        (dict(length_scales="separate", regularization=1e-3), "length_scales: selecting length scales .'separate'. needs regularization='loo', got regularization=0.001"),
        (dict(length_scales="fixed", length_scale_grid=[1.0]), "length_scale_grid: expected None with length_scales='fixed'"),
        (dict(length_scales="separate", length_scale_grid=[0.5, -1.0]), "length_scale_grid: expected positive finite values"),
        (dict(regularization_grid=[1e-3, np.inf]), "regularization_grid: expected positive finite values"),
        (dict(selection_subsample=1), "selection_subsample: expected an integer >= 2, got 1"),
        (dict(selection_subsample="all"), "selection_subsample: expected an integer >= 2, got 'all'"),
    ],
)
def test_bad_selection_options(kwargs, message):
    prior, X, U, Y = smd_problem(12)
    with pytest.raises(pk.ValidationError, match=message):
        pk.KernelEmbedding(prior=prior, **{"regularization": "loo", **kwargs}).fit(X, U, Y)


def test_searching_a_kernel_without_length_scales_is_a_type_error():
    prior, X, U, Y = smd_problem(12)

    class Ones(pk.Kernel):
        def evaluate(self, a, b=None):
            return np.ones((a.shape[0], (a if b is None else b).shape[0]))

        def symbolic(self, centres, z):
            raise NotImplementedError

    with pytest.raises(TypeError, match="searching length scales needs a kernel that declares a length_scale hyperparameter"):
        pk.KernelEmbedding(prior=prior, kernel=Ones(), regularization="loo", length_scales="separate").fit(X, U, Y)


def test_loo_profiles_in_output_chunks_equal_the_whole(monkeypatch):
    from pikempc.embedding import low_rank, search, selection

    prior, X, U, Y = smd_problem(25)
    kernel = pk.ProductKernel(pk.GaussianKernel(0.8), pk.GaussianKernel(1.5), split=2)
    Z, lams = np.hstack([X, U]), np.logspace(-4, 0, 5)
    T = np.hstack([Y - prior(X, U), np.sin(Z)])  # 5 outputs
    whole = pk.loo_errors(kernel.gram(Z), T, lams), search.nystroem_profile(kernel, Z, np.arange(0, 25, 2), T, lams)
    monkeypatch.setattr(selection, "output_chunks", lambda rows, n: [slice(i, i + 2) for i in range(0, n, 2)])
    monkeypatch.setattr(low_rank, "CHUNK_ROWS", 4)  # the Nystroem profile accumulates blocks of rows
    np.testing.assert_allclose(pk.loo_errors(kernel.gram(Z), T, lams), whole[0], rtol=1e-12)
    np.testing.assert_allclose(search.nystroem_profile(kernel, Z, np.arange(0, 25, 2), T, lams), whole[1], rtol=1e-12)


def test_verbose_shows_the_progress_of_the_selection_and_is_silent_by_default(capsys):
    prior, X, U, Y = smd_problem(40)
    pk.KernelEmbedding(prior=prior, regularization="loo").fit(X, U, Y)
    assert capsys.readouterr().err == ""
    emb = pk.KernelEmbedding(prior=prior, regularization="loo", verbose=True).fit(X, U, Y)
    err = capsys.readouterr().err
    assert "leave-one-out" in err and f"lambda={emb.regularization_:.3g}" in err
