"""Hardening of the embedding (issue 10): pickling, clear errors at fit, callable embeddings."""

import warnings

import numpy as np
import pytest

import pikempc as pk


def _model():
    return pk.DiscreteModel.from_function(
        lambda x, u, p: x + 0.1 * (x[::-1] * p["a"] + u[0]), 2, 1, parameters={"a": 1.0}, name="toy"
    )


@pytest.fixture
def data():
    model = _model()
    rng = np.random.default_rng(0)
    X = rng.normal(size=(30, 2))
    U = rng.normal(size=(30, 1))
    Y = model(X, U) + 0.01 * rng.normal(size=(30, 2))
    return model, X, U, Y


# row 2 ------------------------------------------------------------------------------------
def test_per_dimension_length_scale_of_the_wrong_length_names_the_kernel(data):
    _, X, U, Y = data
    with pytest.raises(pk.ValidationError, match=r"kernel: GaussianKernel\(length_scale=\[0.5, 0.5, 0.5\]\) has 3 .* 2 states"):
        pk.KernelEmbedding(kernel=pk.GaussianKernel([0.5, 0.5, 0.5])).fit(X, U, Y)
    with pytest.raises(pk.ValidationError, match=r"kernel: .* 2 states"):
        pk.KernelEmbedding(kernel=pk.GaussianKernel([0.5, 0.5, 0.5])).fit(X, None, Y)
    with pytest.raises(pk.ValidationError, match=r"input_kernel: .* 1 inputs .*input_kernel defaults to kernel"):
        pk.KernelEmbedding(kernel=pk.GaussianKernel([0.5, 0.5])).fit(X, U, Y)
    emb = pk.KernelEmbedding(kernel=pk.GaussianKernel([0.5, 0.5]), input_kernel=pk.GaussianKernel(1.0)).fit(X, U, Y)
    assert emb.predict(X[:2], U[:2]).shape == (2, 2)


# row 5 ------------------------------------------------------------------------------------
def test_targets_with_more_columns_than_the_prior_predicts_name_Y(data):
    model, X, U, Y = data
    Y3 = np.hstack([Y, Y[:, :1]])
    for prior in (model, lambda X, U: X):
        with pytest.raises(pk.ShapeError, match=r"^Y: expected 2 columns \(the prior predicts 2 outputs, shape \(30, 2\)\), got 3 columns: give Y one column"):
            pk.KernelEmbedding(prior=prior).fit(X, U, Y3)


# row 6 ------------------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        (dict(length_scale_grid=[0.1, 1.0]), r"length_scale_grid: a grid is only searched with regularization='loo', got regularization=1e-06"),
        (dict(length_scales="shared"), r"length_scales: selecting length scales \('shared'\) needs regularization='loo'"),
    ],
)
def test_search_options_without_loo_are_rejected_not_ignored(data, kwargs, message):
    _, X, U, Y = data
    with pytest.raises(pk.ValidationError, match=message):
        pk.KernelEmbedding(regularization=1e-6, **kwargs).fit(X, U, Y)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", pk.SelectionAtGridEdgeWarning)
        pk.KernelEmbedding(regularization="loo", **kwargs).fit(X, U, Y)  # the same options with 'loo' are searched
    pk.KernelEmbedding(regularization=1e-6, length_scales="fixed").fit(X, U, Y)  # nothing to search: fine


# row 7 ------------------------------------------------------------------------------------
def test_overflowing_inputs_raise_at_fit_and_predict_never_returns_nan(data):
    _, X, U, Y = data
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no numpy RuntimeWarning on the way
        with pytest.raises(pk.NonFiniteError, match=r"non-finite entries in the Gram matrix .*overflow.* \d\.\d+e\+160.*standardize=True"):
            pk.KernelEmbedding().fit(X * 1e160, None, Y)
        emb = pk.KernelEmbedding(standardize=True).fit(X * 1e160, None, Y)  # the suggested fix works
        assert np.all(np.isfinite(emb.predict(X[:3] * 1e160)))
        fitted = pk.KernelEmbedding().fit(X, U, Y)
        # few far queries: exact distances, features 0, the prediction is the (zero) prior
        np.testing.assert_array_equal(fitted.predict(X[:3] * 1e160, U[:3]), np.zeros((3, 2)))
        # a large batch (norm expansion) overflows: an error, never NaN
        Q = np.random.default_rng(1).normal(size=(5000, 2)) * 1e160
        with pytest.raises(pk.NonFiniteError, match=r"non-finite entries in the feature vectors K\(x, u\)"):
            fitted.predict(Q, np.zeros((5000, 1)))


# row 9 ------------------------------------------------------------------------------------
def test_a_casadi_function_of_x_u_p_is_a_prior_when_p_is_empty(data):
    model, X, U, Y = data
    with pytest.raises(TypeError, match=r"prior: a casadi.Function of \(x, u, p\) carries no default parameters, and its p has 1 entries: pass the DiscreteModel itself"):
        pk.KernelEmbedding(prior=model.function).fit(X, U, Y)
    fixed = pk.DiscreteModel.from_function(lambda x, u, p: x + 0.1 * (x[::-1] + u[0]), 2, 1)
    assert fixed.function.n_in() == 3 and fixed.function.numel_in(2) == 0
    by_function = pk.KernelEmbedding(prior=fixed.function).fit(X, U, Y)
    by_model = pk.KernelEmbedding(prior=fixed).fit(X, U, Y)
    np.testing.assert_allclose(by_function.predict(X[:5], U[:5]), by_model.predict(X[:5], U[:5]), rtol=1e-12, atol=1e-14)
    import casadi as ca

    x, u = ca.SX.sym("x", 2), ca.SX.sym("u", 1)
    np.testing.assert_allclose(
        ca.evalf(ca.substitute(by_function.symbolic_mean(x, u), ca.vertcat(x, u), ca.DM([0.3, -0.2, 0.5]))).full().ravel(),
        by_model.predict([0.3, -0.2], [0.5]).ravel(), rtol=1e-12,
    )
    # Functions of (x) and (x, u) keep working
    xu = ca.Function("f", [x, u], [x + u[0]])
    np.testing.assert_allclose(pk.KernelEmbedding(prior=xu).fit(X, U, Y)._prior(X, U), X + U, rtol=1e-12)
    auto = ca.Function("g", [x], [2 * x])
    np.testing.assert_allclose(pk.KernelEmbedding(prior=auto).fit(X, None, Y)._prior(X, np.zeros((30, 0))), 2 * X)
    with pytest.raises(pk.ShapeError, match=r"^Y: expected 2 columns \(the prior predicts 2 outputs"):
        pk.KernelEmbedding(prior=fixed.function).fit(X, U, np.hstack([Y, Y[:, :1]]))


# row 16 -----------------------------------------------------------------------------------
def test_an_embedding_is_called_like_a_model(data):
    model, X, U, Y = data
    for prior in (None, model):
        emb = pk.KernelEmbedding(prior=prior).fit(X, U, Y)
        np.testing.assert_array_equal(emb(X[:4], U[:4]), emb.predict(X[:4], U[:4]))
        np.testing.assert_array_equal(emb(X[0], U[0]), emb.predict(X[0], U[0]))
    auto = pk.KernelEmbedding().fit(X, None, Y)
    np.testing.assert_array_equal(auto(X[:3]), auto.predict(X[:3]))
    with pytest.raises(pk.NotFittedError):
        pk.KernelEmbedding()(X, U)
    assert "embedding(X, U)" in pk.KernelEmbedding.__call__.__doc__


def test_readme_has_the_one_cost_convention_table():
    from pathlib import Path

    text = (Path(__file__).resolve().parents[1] / "README.md").read_text(encoding="utf-8")
    assert "**One cost convention.**" in text and text.index("**One cost convention.**") > text.index("| `simulate` →")
    assert "`embedding(X, U)` is `embedding.predict(X, U)`" in text
