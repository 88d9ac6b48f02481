"""Embedding invariants, each against an independent numpy reference (own Gram + np.linalg.solve)."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest
from scipy.stats import norm

import pikempc as pk
from conftest import krr_coef, product_rbf, rbf, sine_data

SX, SU, LAM = 0.4, 0.8, 1e-4


def smd(b):
    m = pk.ContinuousModel(
        lambda t, x, u, p: ca.vertcat(x[1], -x[0] - p["b"] * x[1] + u[0]),
        states=["q", "v"],
        inputs=["F"],
        parameters={"b": b},
    )
    return pk.discretize(m, 0.1, "rk4")


@pytest.fixture(scope="module")
def system():
    true = smd(0.5)
    prior = true.with_parameters(b=0.0)
    g = np.random.default_rng(0)
    X = g.uniform(-1, 1, (30, 2))
    U = g.uniform(-1, 1, (30, 1))
    Y = true(X, U) + 1e-3 * g.normal(size=(30, 2))
    Xq = g.uniform(-1, 1, (9, 2))
    Uq = g.uniform(-1, 1, (9, 1))
    return true, prior, X, U, Y, Xq, Uq


def make(prior=None, lam=LAM, **kw):
    """The embedding of the paper's formulas (no fallback to the prior: tests/test_fallback.py)."""
    kw.setdefault("fallback", False)
    return pk.KernelEmbedding(prior=prior, kernel=pk.GaussianKernel(SX), input_kernel=pk.GaussianKernel(SU), regularization=lam, **kw)


def test_pike_mean_is_krr_on_prior_residuals(system):
    true, prior, X, U, Y, Xq, Uq = system
    emb = make(prior).fit(X, U, Y)
    G = product_rbf(X, U, X, U, SX, SU)
    Ftil = prior(X, U)
    alpha = krr_coef(G, Y - Ftil, LAM)
    expected = prior(Xq, Uq) + product_rbf(Xq, Uq, X, U, SX, SU) @ alpha
    np.testing.assert_allclose(emb.predict(Xq, Uq), expected, rtol=1e-8, atol=1e-10)
    np.testing.assert_allclose(emb.coef_, alpha, rtol=1e-7, atol=1e-9)
    np.testing.assert_allclose(emb.prior_Y_, Ftil, rtol=1e-14)
    assert emb.regularization_ == LAM and emb.n_samples_ == 30


def test_data_driven_mean_is_plain_krr(system):
    _, _, X, U, Y, Xq, Uq = system
    emb = make(None).fit(X, U, Y)
    G = product_rbf(X, U, X, U, SX, SU)
    expected = product_rbf(Xq, Uq, X, U, SX, SU) @ krr_coef(G, Y, LAM)
    np.testing.assert_allclose(emb.predict(Xq, Uq), expected, rtol=1e-8, atol=1e-10)
    assert emb.prior_Y_ is None


def test_lambda_is_unscaled(system):
    # W = (G + lambda I)^-1, not (G + lambda M I)^-1
    _, _, X, U, Y, Xq, Uq = system
    lam = 0.05
    emb = make(None, lam=lam).fit(X, U, Y)
    G = product_rbf(X, U, X, U, SX, SU)
    K = product_rbf(Xq, Uq, X, U, SX, SU)
    np.testing.assert_allclose(emb.predict(Xq, Uq), K @ krr_coef(G, Y, lam), rtol=1e-9)
    assert not np.allclose(emb.predict(Xq, Uq), K @ krr_coef(G, Y, lam * 30), rtol=1e-3)


def test_features_and_weights(system):
    _, prior, X, U, Y, Xq, Uq = system
    emb = make(prior).fit(X, U, Y)
    K = product_rbf(Xq, Uq, X, U, SX, SU)
    np.testing.assert_allclose(emb.features(Xq, Uq), K, rtol=1e-10, atol=1e-14)
    G = product_rbf(X, U, X, U, SX, SU)
    beta = np.linalg.solve(G + LAM * np.eye(30), K.T).T
    np.testing.assert_allclose(emb.weights(Xq, Uq), beta, rtol=1e-7, atol=1e-8)
    # the mean is the prior plus the residuals weighted by beta
    np.testing.assert_allclose(emb.predict(Xq, Uq), prior(Xq, Uq) + beta @ (Y - prior(X, U)), rtol=1e-7, atol=1e-9)


def test_zero_samples_is_the_prior(system):
    _, prior, _, _, _, Xq, Uq = system
    emb = make(prior).fit(np.zeros((0, 2)), np.zeros((0, 1)), np.zeros((0, 2)))
    assert emb.n_samples_ == 0
    np.testing.assert_array_equal(emb.predict(Xq, Uq), prior(Xq, Uq))
    cost = lambda Y: np.sum(Y**2, axis=1)  # noqa: E731
    np.testing.assert_allclose(emb.expectation(cost, Xq, Uq), cost(prior(Xq, Uq)), rtol=1e-14)
    assert emb.weights(Xq, Uq).shape == (9, 0)
    dd = make(None).fit(np.zeros((0, 2)), np.zeros((0, 1)), np.zeros((0, 2)))
    np.testing.assert_array_equal(dd.predict(Xq, Uq), np.zeros((9, 2)))


def test_far_from_samples_is_the_prior(system):
    _, prior, X, U, Y, _, _ = system
    emb = make(prior).fit(X, U, Y)
    far_x = np.array([[30.0, -30.0], [0.0, 50.0]])
    far_u = np.array([[0.0], [0.0]])
    np.testing.assert_allclose(emb.predict(far_x, far_u), prior(far_x, far_u), rtol=1e-13, atol=1e-13)
    # far in the input only
    near_x, far_u2 = X[:2], np.array([[40.0], [-40.0]])
    np.testing.assert_allclose(emb.predict(near_x, far_u2), prior(near_x, far_u2), rtol=1e-13, atol=1e-13)
    # while near the data the correction is visible
    assert np.max(np.abs(emb.predict(X, U) - prior(X, U))) > 1e-3


def test_perfect_prior_noise_free_reproduces_truth(system):
    true, _, X, U, _, Xq, Uq = system
    Y = true(X, U)
    emb = make(true).fit(X, U, Y)
    np.testing.assert_allclose(emb.coef_, 0.0, atol=1e-14)
    np.testing.assert_allclose(emb.predict(Xq, Uq), true(Xq, Uq), rtol=1e-13, atol=1e-14)
    cost = lambda Y: (Y[:, 0] > 0.1).astype(float)  # noqa: E731
    np.testing.assert_allclose(emb.expectation(cost, Xq, Uq), cost(true(Xq, Uq)), atol=1e-14)
    far = np.array([[5.0, 5.0]])
    np.testing.assert_allclose(emb.predict(far, [[0.5]]), true(far, [[0.5]]), rtol=1e-13)


def test_pike_beats_data_driven_out_of_sample(system):
    true, prior, X, U, Y, _, _ = system
    g = np.random.default_rng(5)
    Xo, Uo = g.uniform(1.5, 3.0, (20, 2)), g.uniform(-1, 1, (20, 1))
    e_pike = np.abs(make(prior).fit(X, U, Y).predict(Xo, Uo) - true(Xo, Uo)).max()
    e_dd = np.abs(make(None).fit(X, U, Y).predict(Xo, Uo) - true(Xo, Uo)).max()
    e_prior = np.abs(prior(Xo, Uo) - true(Xo, Uo)).max()
    assert e_pike <= 1.01 * e_prior and e_pike < 0.1 * e_dd


def test_expectation_of_identity_equals_predict(system):
    _, prior, X, U, Y, Xq, Uq = system
    for p in (prior, None):
        emb = make(p).fit(X, U, Y)
        mean = emb.predict(Xq, Uq)
        for j in range(2):
            np.testing.assert_allclose(emb.expectation(lambda Yv, j=j: Yv[:, j], Xq, Uq), mean[:, j], rtol=1e-9, atol=1e-12)
        # a (n, 1) result is accepted too
        np.testing.assert_allclose(emb.expectation(lambda Yv: Yv[:, :1], Xq, Uq), mean[:, 0], rtol=1e-9, atol=1e-12)


def test_expectation_matches_formula_for_nonlinear_cost(system):
    _, prior, X, U, Y, Xq, Uq = system
    emb = make(prior, form="paper").fit(X, U, Y)
    cost = lambda Yv: np.abs(Yv[:, 0] - 0.2) + (Yv[:, 1] > 0)  # noqa: E731
    c, ct = cost(Y), cost(prior(X, U))
    G = product_rbf(X, U, X, U, SX, SU)
    K = product_rbf(Xq, Uq, X, U, SX, SU)
    expected = K @ np.linalg.solve(G + LAM * np.eye(30), c - ct) + cost(prior(Xq, Uq))
    np.testing.assert_allclose(emb.expectation(cost, Xq, Uq), expected, rtol=1e-7, atol=1e-8)


def test_indicator_probability_is_sensible():
    # y = x + N(0, 0.5^2): P(y > 0 | x) = Phi(x / 0.5)
    g = np.random.default_rng(3)
    X = g.uniform(-1.5, 1.5, (400, 1))
    Y = X + 0.5 * g.normal(size=X.shape)
    emb = pk.KernelEmbedding(kernel=pk.GaussianKernel(0.3), regularization=1.0).fit(X, Y=Y)
    xq = np.linspace(-1, 1, 9)[:, None]
    p = emb.expectation(lambda Yv: (Yv[:, 0] > 0).astype(float), xq)
    assert np.all(p > -0.05) and np.all(p < 1.05)
    np.testing.assert_allclose(p, norm.cdf(xq[:, 0] / 0.5), atol=0.12)
    assert np.all(np.diff(p) > -0.05)  # increasing in x, up to sampling noise


def test_rollout_equals_repeated_predict(system):
    _, prior, X, U, Y, Xq, _ = system
    emb = make(prior).fit(X, U, Y)
    useq = np.linspace(-0.5, 0.5, 6)[:, None]
    traj = emb.rollout(Xq[:3], inputs=useq)
    assert traj.shape == (3, 7, 2)
    x = Xq[:3]
    np.testing.assert_array_equal(traj[:, 0], x)
    for k in range(6):
        x = emb.predict(x, np.repeat(useq[k : k + 1], 3, axis=0))
        np.testing.assert_allclose(traj[:, k + 1], x, rtol=1e-13, atol=1e-15)


def test_autonomous_pike_and_rollout():
    m = pk.ContinuousModel(lambda t, x, u, p: ca.vertcat(x[1], -x[0] - p["b"] * x[1]), states=2, parameters={"b": 0.5})
    true = pk.discretize(m, 0.1, "rk4")
    prior = true.with_parameters(b=0.0)
    X = np.random.default_rng(2).uniform(-0.15, 0.15, (25, 2))
    Y = true(X)
    emb = pk.KernelEmbedding(prior=prior, kernel=pk.GaussianKernel(0.2), regularization=1e-8, fallback=False).fit(X, Y=Y)
    assert emb.n_inputs_ == 0 and isinstance(emb.kernel_, pk.GaussianKernel)
    alpha = krr_coef(rbf(X, X, 0.2), Y - prior(X), 1e-8)
    xq = np.array([[0.1, 0.1], [-0.05, 0.02]])
    np.testing.assert_allclose(emb.predict(xq), prior(xq) + rbf(xq, X, 0.2) @ alpha, rtol=1e-6, atol=1e-9)
    traj = emb.rollout(xq, n_steps=4)
    x = xq
    for k in range(4):
        x = emb.predict(x)
        np.testing.assert_allclose(traj[:, k + 1], x, rtol=1e-13)
    # PIKE follows the truth much better than the prior over 4 steps
    truth = true.rollout(xq, n_steps=4)
    assert np.abs(traj - truth).max() < 0.1 * np.abs(prior.rollout(xq, n_steps=4) - truth).max()


def test_prior_kinds_agree(system):
    _, prior, X, U, Y, Xq, Uq = system
    x, u = ca.SX.sym("x", 2), ca.SX.sym("u", 1)
    fun = ca.Function("prior", [x, u], [prior.symbolic(x, u)])
    numeric = lambda Xa, Ua: prior(Xa, Ua)  # noqa: E731
    ref = make(prior).fit(X, U, Y).predict(Xq, Uq)
    for p in (fun, numeric):
        np.testing.assert_allclose(make(p).fit(X, U, Y).predict(Xq, Uq), ref, rtol=1e-12, atol=1e-14)


def test_trajectory_outputs_and_prior_callable():
    # outputs need not be next states: here y = (x, 2x, 3x) for a scalar x
    g = np.random.default_rng(4)
    X = g.uniform(-1, 1, (15, 1))
    Y = np.hstack([X, 2 * X, 3 * X]) + 0.1
    prior = lambda Xa, Ua: np.hstack([Xa, 2 * Xa, 3 * Xa])  # noqa: E731
    emb = pk.KernelEmbedding(prior=prior, kernel=pk.GaussianKernel(0.5), regularization=1e-6, fallback=False).fit(X, Y=Y)
    xq = np.array([[0.3], [-0.2]])
    alpha = krr_coef(rbf(X, X, 0.5), np.full((15, 3), 0.1), 1e-6)
    np.testing.assert_allclose(emb.predict(xq), prior(xq, None) + rbf(xq, X, 0.5) @ alpha, rtol=1e-8)
    with pytest.raises(pk.ShapeError, match="rollout needs outputs that are next states"):
        emb.rollout(xq, n_steps=2)


def test_refit_forgets_old_fit(system):
    true, prior, X, U, Y, Xq, Uq = system
    emb = make(prior, lam="loo", regularization_grid=[1e-6, 1e-3]).fit(X, U, Y)
    assert emb.selection_ is not None
    emb.regularization = 1e-3
    X2, U2 = X[:12] + 0.1, U[:12]
    Y2 = true(X2, U2)
    emb.fit(X2, U2, Y2)
    fresh = make(prior, lam=1e-3).fit(X2, U2, Y2)
    assert emb.selection_ is None and emb.n_samples_ == 12 and emb.X_.shape == (12, 2)
    np.testing.assert_array_equal(emb.predict(Xq, Uq), fresh.predict(Xq, Uq))
    # an autonomous refit of the same object drops the old input dimension
    dd = make(None).fit(X, U, Y)
    dd.fit(X, Y=Y)
    assert dd.n_inputs_ == 0
    np.testing.assert_allclose(dd.predict(Xq), rbf(Xq, X, SX) @ krr_coef(rbf(X, X, SX), Y, LAM), rtol=1e-8, atol=1e-10)


def test_constructor_does_no_work():
    emb = pk.KernelEmbedding(prior="not a model", regularization=-1.0)
    assert emb.prior == "not a model" and emb.regularization == -1.0
    assert not any(k.endswith("_") for k in vars(emb))


def test_standardize_equals_scaled_length_scales(system):
    _, prior, X, U, Y, Xq, Uq = system
    Xs = X * np.array([1.0, 100.0])
    Xqs = Xq * np.array([1.0, 100.0])
    std_x, std_u = Xs.std(axis=0), U.std(axis=0)
    emb = pk.KernelEmbedding(
        kernel=pk.GaussianKernel(SX), input_kernel=pk.GaussianKernel(SU), regularization=LAM, standardize=True
    ).fit(Xs, U, Y)
    manual = pk.KernelEmbedding(
        kernel=pk.GaussianKernel(SX * std_x), input_kernel=pk.GaussianKernel(SU * std_u), regularization=LAM
    ).fit(Xs, U, Y)
    np.testing.assert_allclose(emb.feature_scale_, np.r_[std_x, std_u], rtol=1e-14)
    np.testing.assert_allclose(emb.predict(Xqs, Uq), manual.predict(Xqs, Uq), rtol=1e-9, atol=1e-12)
    ref = product_rbf(Xqs, Uq, Xs, U, SX * std_x, SU * std_u) @ krr_coef(product_rbf(Xs, U, Xs, U, SX * std_x, SU * std_u), Y, LAM)
    np.testing.assert_allclose(emb.predict(Xqs, Uq), ref, rtol=1e-8, atol=1e-10)


def test_seeded_sampling_and_fit_deterministic(system):
    true, prior, *_ = system

    def run(seed):
        X = pk.uniform_box([-1, -1], [1, 1], 20, rng=seed)
        U = pk.uniform_box([-1], [1], 20, rng=seed + 1)
        d = pk.sample_transitions(true, X, U, noise_std=0.01, rng=seed)
        return make(prior).fit(d.X, d.U, d.Y).predict([[0.1, 0.2]], [[0.0]])

    np.testing.assert_array_equal(run(4), run(4))
    assert not np.array_equal(run(4), run(5))


from hypothesis import given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402


@settings(max_examples=15, deadline=None)
@given(
    seed=st.integers(0, 2**31 - 1),
    M=st.integers(1, 25),
    ell=st.floats(0.2, 3.0),
    lam=st.floats(1e-4, 1.0),
)
def test_pike_mean_is_krr_property(seed, M, ell, lam):
    g = np.random.default_rng(seed)
    X, U = g.uniform(-1, 1, (M, 2)), g.uniform(-1, 1, (M, 1))
    prior = lambda Xa, Ua: np.column_stack([Xa[:, 0] + Ua[:, 0], np.sin(Xa[:, 1])])  # noqa: E731
    Y = prior(X, U) + g.normal(size=(M, 2))
    Xq, Uq = g.uniform(-1.5, 1.5, (4, 2)), g.uniform(-1.5, 1.5, (4, 1))
    emb = pk.KernelEmbedding(prior=prior, kernel=pk.GaussianKernel(ell), regularization=lam, fallback=False).fit(X, U, Y)
    alpha = krr_coef(product_rbf(X, U, X, U, ell, ell), Y - prior(X, U), lam)
    expected = prior(Xq, Uq) + product_rbf(Xq, Uq, X, U, ell, ell) @ alpha
    np.testing.assert_allclose(emb.predict(Xq, Uq), expected, rtol=1e-7, atol=1e-8)


def test_a_prior_raising_any_error_is_reported_with_context():
    X, Y = sine_data()

    def broken(Xa, Ua):
        return {"a": 1}["b"]

    with pytest.raises(pk.ValidationError, match=r"prior: calling it on X of shape \(20, 2\) .* failed: 'b'"):
        pk.KernelEmbedding(prior=broken).fit(X, None, Y)


def test_a_casadi_function_prior_of_the_wrong_size_gives_a_shape_error():
    x = ca.SX.sym("x", 3)
    prior = ca.Function("prior", [x], [2 * x])
    X, Y = sine_data()
    with pytest.raises(pk.ShapeError, match=r"X: expected 3 columns \(the prior's states\), got 2"):
        pk.KernelEmbedding(prior=prior).fit(X, None, Y)


def test_get_params_round_trips_and_score(system):
    true, prior, X, U, Y, Xq, Uq = system
    emb = pk.KernelEmbedding(prior, kernel=pk.GaussianKernel(0.5), regularization=1e-3, form="paper", rank=20).fit(X, U, Y)
    params = emb.get_params()
    assert params["rank"] == 20 and params["form"] == "paper" and params["prior"] is prior
    copy = type(emb)(**params)
    assert not hasattr(copy, "coef_") and copy.get_params() == params
    np.testing.assert_array_equal(copy.fit(X, U, Y).predict(Xq, Uq), emb.predict(Xq, Uq))
    assert emb.set_params(regularization=1e-2) is emb and emb.regularization == 1e-2 and hasattr(emb, "coef_")
    with pytest.raises(TypeError, match="unknown parameters"):
        emb.set_params(lam=1.0)
    refit = emb.fit(X, U, Y)
    assert refit.regularization_ == 1e-2
    assert refit.score(Xq, Uq, true(Xq, Uq)) == pytest.approx(-np.mean((refit.predict(Xq, Uq) - true(Xq, Uq)) ** 2))
    assert refit.score(Xq, Uq, true(Xq, Uq)) > make(None).fit(X, U, Y).score(Xq, Uq, true(Xq, Uq))
    with pytest.raises(TypeError, match="missing the targets"):
        refit.score(Xq, Uq)
