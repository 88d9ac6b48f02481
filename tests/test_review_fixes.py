"""Regression tests for defects found in review: each checks the corrected behaviour."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

import pikempc as pk


def _data(m=20, seed=0):
    g = np.random.default_rng(seed)
    X = g.uniform(-1, 1, (m, 2))
    return X, np.sin(X) + 0.01 * g.normal(size=X.shape)


def test_loo_rejects_a_zero_lambda_instead_of_selecting_a_nan_score():
    X, Y = _data()
    gram = pk.GaussianKernel(0.5).gram(X)
    with pytest.raises(pk.ValidationError, match="regularizations: expected positive finite values"):
        pk.loo_errors(gram, Y, [0.0, 1e-3])
    with pytest.raises(pk.ValidationError, match="regularizations: expected positive finite values"):
        pk.select_by_loo(lambda _: gram, Y, [None], [0.0, 1e-3])


def test_loo_accepts_one_dimensional_targets_as_one_output():
    X, Y = _data()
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
    X, Y = _data()
    U = np.random.default_rng(1).uniform(-1, 1, (20, 1))
    emb = pk.KernelEmbedding(
        kernel=pk.GaussianKernel(1.0), input_kernel=pk.GaussianKernel(5.0), regularization="loo", length_scale_grid=[0.3, 1.0]
    )
    with pytest.raises(pk.ValidationError, match="separate input_kernel or per-dimension length scales"):
        emb.fit(X, U, Y)
    with pytest.raises(pk.ValidationError, match="per-dimension length scales"):
        pk.KernelEmbedding(kernel=pk.GaussianKernel([1.0, 2.0]), regularization="loo", length_scale_grid=[0.3]).fit(X, None, Y)


def test_selection_without_a_length_scale_grid_reports_no_length_scale():
    X, Y = _data()
    emb = pk.KernelEmbedding(kernel=pk.GaussianKernel(0.4), regularization="loo").fit(X, None, Y)
    assert emb.selection_.length_scale is None
    assert emb.regularization_ in emb.selection_.regularizations
    assert np.all(np.isfinite(emb.selection_.scores))


def test_numeric_and_symbolic_kernels_agree_far_from_the_origin():
    k = pk.GaussianKernel(1e-3)
    a = np.array([[1e5, -3e4]])
    b = a + np.array([[1e-3, 0.5e-3]])
    exact = np.exp(-0.5 * (1.0 + 0.25))
    z = ca.SX.sym("z", 2)
    symbolic = float(ca.Function("k", [z], [k.symbolic(a, z)])(b.T))
    assert k(a, b)[0, 0] == pytest.approx(exact, rel=1e-6)
    assert symbolic == pytest.approx(exact, rel=1e-6)
    gram = k(np.vstack([a, b]))
    assert gram[0, 1] == pytest.approx(exact, rel=1e-6)


def test_a_prior_raising_any_error_is_reported_with_context():
    X, Y = _data()

    def broken(Xa, Ua):
        return {"a": 1}["b"]

    with pytest.raises(pk.ValidationError, match=r"prior: calling it on X of shape \(20, 2\) .* failed: 'b'"):
        pk.KernelEmbedding(prior=broken).fit(X, None, Y)


def test_a_casadi_function_prior_of_the_wrong_size_gives_a_shape_error():
    x = ca.SX.sym("x", 3)
    prior = ca.Function("prior", [x], [2 * x])
    X, Y = _data()
    with pytest.raises(pk.ShapeError, match=r"X: expected 3 columns \(the prior's states\), got 2"):
        pk.KernelEmbedding(prior=prior).fit(X, None, Y)


def test_noise_std_must_be_finite_and_one_per_state():
    model = pk.DiscreteModel.from_function(lambda x, u, p: 0.5 * x, states=2)
    X = np.zeros((4, 2))
    with pytest.raises(pk.ValidationError, match="noise_std: expected non-negative values, got nan"):
        pk.sample_transitions(model, X, noise_std=float("nan"), rng=0)
    with pytest.raises(pk.ShapeError, match=r"noise_std: expected a scalar or 2 values \(one per state\), got shape \(3,\)"):
        pk.sample_transitions(model, X, noise_std=[0.1, 0.1, 0.1], rng=0)
    per_state = pk.sample_transitions(model, np.zeros((2000, 2)), noise_std=[0.0, 0.1], rng=0)
    assert per_state.Y[:, 0].std() == 0.0 and 0.09 < per_state.Y[:, 1].std() < 0.11


def test_direct_and_matrix_product_cross_grams_agree(monkeypatch):
    import pikempc.blocks.kernels as kernels

    k = pk.GaussianKernel([0.3, 0.7, 1.1])
    g = np.random.default_rng(2)
    a, b = g.uniform(-1, 1, (3, 3)), g.uniform(-1, 1, (50, 3))
    direct = k(a, b)  # small: explicit differences
    monkeypatch.setattr(kernels, "_DIRECT_LIMIT", 0)
    np.testing.assert_allclose(k(a, b), direct, rtol=1e-12, atol=1e-15)
    diff = (a[:, None, :] - b[None, :, :]) / np.array([0.3, 0.7, 1.1])
    np.testing.assert_allclose(direct, np.exp(-0.5 * np.sum(diff**2, axis=2)), rtol=1e-14)


def test_a_discrete_model_from_an_unnamed_function_gets_the_named_signature():
    x, u, p = ca.SX.sym("a", 2), ca.SX.sym("b", 1), ca.SX.sym("c", 0)
    model = pk.DiscreteModel(ca.Function("f", [x, u, p], [2 * x + u]), signature=pk.Signature(2, inputs=1), name="double")
    assert model.function.name_in() == ["x", "u", "p"] and model.function.name_out() == ["x_next"]
    np.testing.assert_allclose(model(np.ones((2, 2)), [[1.0], [2.0]]), [[3.0, 3.0], [4.0, 4.0]])


def test_with_parameters_keeps_the_function_and_changes_only_defaults():
    m = pk.ContinuousModel(lambda t, x, u, p: -p["k"] * x, states=1, parameters={"k": 1.0})
    m2 = m.with_parameters(k=3.0)
    assert m2.function is m.function and m2.parameters == {"k": 3.0} and m.parameters == {"k": 1.0}
    assert type(m2) is pk.ContinuousModel and m2.name == m.name
