"""EmbeddedCost: symbolic embedded cost equals the numeric expectation; gradients; prior kinds."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

import pikempc as pk
from conftest import product_rbf


@pytest.fixture(scope="module")
def fitted():
    m = pk.ContinuousModel(
        lambda t, x, u, p: ca.vertcat(u[0] * ca.sin(x[2]), u[0] * ca.cos(x[2]), u[1] + p["w"]),
        states=3,
        inputs=2,
        parameters={"w": 0.0},
    )
    true = pk.discretize(m, 0.1, "rk4").with_parameters(w=0.3)
    prior = true.with_parameters(w=0.0)
    g = np.random.default_rng(6)
    X = g.uniform(-1, 1, (40, 3))
    U = g.uniform([0.2, -2], [1.5, 2], (40, 2))
    Y = true(X, U) + 0.01 * g.normal(size=(40, 3))
    return true, prior, X, U, Y


def emb_for(prior, X, U, Y, standardize=False):
    return pk.KernelEmbedding(
        prior=prior, kernel=pk.GaussianKernel(0.7), input_kernel=pk.GaussianKernel(1.1), regularization=1e-3, standardize=standardize, form="paper"
    ).fit(X, U, Y)


def tracking(y, theta):
    return ca.sumsqr(y[:2] - theta)


def tracking_np(theta):
    return lambda Y: np.sum((Y[:, :2] - theta) ** 2, axis=1)


QX = np.array([[0.1, -0.2, 0.5], [0.5, 0.5, -1.0], [3.0, 3.0, 0.0]])
QU = np.array([[1.0, 0.5], [0.4, -1.0], [1.0, 0.0]])


@pytest.mark.parametrize("standardize", [False, True])
def test_embedded_cost_equals_numeric_expectation(fitted, standardize):
    _, prior, X, U, Y = fitted
    emb = emb_for(prior, X, U, Y, standardize)
    ec = emb.embedded_cost(tracking, n_params=2)
    theta = np.array([0.3, -0.1])
    np.testing.assert_allclose(ec(QX, QU, theta), emb.expectation(tracking_np(theta), QX, QU), rtol=1e-9, atol=1e-12)
    # weights a(theta) = W (c(Y) - c(F~)) from an independent solve (no standardisation case)
    if not standardize:
        G = product_rbf(X, U, X, U, 0.7, 1.1)
        c = tracking_np(theta)
        a = np.linalg.solve(G + 1e-3 * np.eye(40), c(Y) - c(prior(X, U)))
        np.testing.assert_allclose(ec.weights(theta), a, rtol=1e-7, atol=1e-9)
    f = ec.function
    assert f.name_in() == ["x", "u", "reference", "weights"] and f.name_out() == ["J"]
    J0 = float(f(QX[0], QU[0], theta, ec.weights(theta)))
    assert J0 == pytest.approx(emb.expectation(tracking_np(theta), QX[:1], QU[:1])[0], rel=1e-9)


def test_gradient_in_u_matches_finite_differences(fitted):
    _, prior, X, U, Y = fitted
    emb = emb_for(prior, X, U, Y)
    ec = emb.embedded_cost(tracking, n_params=2)
    theta = np.array([0.2, 0.4])
    a = ec.weights(theta)
    x, u = ca.SX.sym("x", 3), ca.SX.sym("u", 2)
    J = ec.expression(x, u, ca.DM(theta), ca.DM(a))
    grad = ca.Function("g", [x, u], [ca.gradient(J, u)])
    cost = tracking_np(theta)
    h = 1e-6
    for x0, u0 in zip(QX[:2], QU[:2]):
        g_sym = np.asarray(grad(x0, u0)).ravel()
        fd = [
            (emb.expectation(cost, x0[None], (u0 + h * e)[None])[0] - emb.expectation(cost, x0[None], (u0 - h * e)[None])[0]) / (2 * h)
            for e in np.eye(2)
        ]
        np.testing.assert_allclose(g_sym, fd, rtol=1e-5, atol=1e-7)
        assert np.linalg.norm(g_sym) > 1e-3


def test_casadi_function_prior_and_data_driven(fitted):
    _, prior, X, U, Y = fitted
    x, u = ca.SX.sym("x", 3), ca.SX.sym("u", 2)
    fun = ca.Function("prior", [x, u], [prior.symbolic(x, u)])
    theta = np.array([-0.3, 0.2])
    for p in (fun, None):
        emb = emb_for(p, X, U, Y)
        ec = emb.embedded_cost(tracking, n_params=2)
        np.testing.assert_allclose(ec(QX, QU, theta), emb.expectation(tracking_np(theta), QX, QU), rtol=1e-9, atol=1e-12)
    # far from the data the PIKE embedded cost is the cost of the prior
    emb = emb_for(fun, X, U, Y)
    far = np.array([[20.0, 20.0, 0.0]])
    ec = emb.embedded_cost(tracking, n_params=2)
    assert ec(far, QU[:1], theta)[0] == pytest.approx(tracking_np(theta)(prior(far, QU[:1]))[0], rel=1e-12)


def test_cost_without_parameters_and_casadi_function_cost(fitted):
    _, prior, X, U, Y = fitted
    emb = emb_for(prior, X, U, Y)
    y = ca.SX.sym("y", 3)
    cost_fun = ca.Function("c", [y], [ca.sumsqr(y)])
    for cost in (lambda yy, th: ca.sumsqr(yy), cost_fun):
        ec = emb.embedded_cost(cost)
        np.testing.assert_allclose(ec(QX, QU), emb.expectation(lambda Yv: np.sum(Yv**2, axis=1), QX, QU), rtol=1e-9)


def test_symbolic_features_match_numeric(fitted):
    _, prior, X, U, Y = fitted
    emb = emb_for(prior, X, U, Y, standardize=True)
    x, u = ca.SX.sym("x", 3), ca.SX.sym("u", 2)
    f = ca.Function("K", [x, u], [pk.symbolic_features(emb, x, u)])
    np.testing.assert_allclose(np.asarray(f(QX[0], QU[0])).ravel(), emb.features(QX[:1], QU[:1])[0], rtol=1e-12, atol=1e-15)


def test_numeric_prior_has_no_symbolic_form(fitted):
    _, prior, X, U, Y = fitted
    emb = emb_for(lambda Xa, Ua: prior(Xa, Ua), X, U, Y)
    with pytest.raises(TypeError, match="pass a DiscreteModel or a casadi.Function"):
        emb.embedded_cost(tracking, n_params=2)


def test_embedded_cost_bad_cost(fitted):
    _, prior, X, U, Y = fitted
    emb = emb_for(prior, X, U, Y)
    with pytest.raises(pk.ShapeError, match=r"cost: expected a scalar expression, got shape \(2, 1\)"):
        emb.embedded_cost(lambda y, th: y[:2] - th, n_params=2)
    with pytest.raises(TypeError, match="cost: expected a callable cost"):
        emb.embedded_cost(3.0)
    # a numpy-style cost over rows fails on CasADi symbols: the message says how it is called
    with pytest.raises(TypeError, match=r"written with CasADi operations .* y of shape \(3, 1\)"):
        emb.embedded_cost(lambda Y, th: np.sum((Y[:, :2] - th) ** 2, axis=1), n_params=2)
    with pytest.raises(ValueError, match="n_params: expected a non-negative integer"):
        emb.embedded_cost(tracking, n_params=-1)
    ec = emb.embedded_cost(tracking, n_params=2)
    with pytest.raises(pk.ShapeError, match="reference: expected 2 columns"):
        ec.weights([1.0, 2.0, 3.0])


def test_embedded_cost_unfitted():
    with pytest.raises(pk.NotFittedError, match="not fitted yet"):
        pk.KernelEmbedding().embedded_cost(tracking, n_params=2)
    x = ca.SX.sym("x", 1)
    with pytest.raises(pk.NotFittedError, match="not fitted yet"):
        pk.symbolic_features(pk.KernelEmbedding(), x)


def test_autonomous_and_zero_sample_embedded_cost():
    step = pk.DiscreteModel.from_function(lambda x, u, p: ca.vertcat(x[1], -0.5 * x[0]), states=2)
    g = np.random.default_rng(9)
    X = g.uniform(-1, 1, (20, 2))
    Y = step(X) + 0.05
    cost = lambda y, th: ca.sumsqr(y - th)  # noqa: E731
    theta = np.array([0.1, 0.2])
    xq = np.array([[0.2, -0.3], [0.9, 0.1]])
    emb = pk.KernelEmbedding(prior=step, kernel=pk.GaussianKernel(0.6), regularization=1e-4).fit(X, Y=Y)
    ec = emb.embedded_cost(cost, n_params=2)
    np.testing.assert_allclose(ec(xq, reference=theta), emb.expectation(lambda Yv: np.sum((Yv - theta) ** 2, axis=1), xq), rtol=1e-9)
    # gradient in x (autonomous: the only decision-free variable) against central differences
    x = ca.SX.sym("x", 2)
    gfun = ca.Function("g", [x], [ca.gradient(ec.expression(x, ca.DM(0, 1), ca.DM(theta), ca.DM(ec.weights(theta))), x)])
    h = 1e-6
    fd = [(ec(xq[:1] + h * e, reference=theta)[0] - ec(xq[:1] - h * e, reference=theta)[0]) / (2 * h) for e in np.eye(2)]
    np.testing.assert_allclose(np.asarray(gfun(xq[0])).ravel(), fd, rtol=1e-5, atol=1e-7)
    # zero samples: the embedded cost is the cost of the prior
    emb0 = pk.KernelEmbedding(prior=step).fit(np.zeros((0, 2)), Y=np.zeros((0, 2)))
    ec0 = emb0.embedded_cost(cost, n_params=2)
    np.testing.assert_allclose(ec0(xq, reference=theta), np.sum((step(xq) - theta) ** 2, axis=1), rtol=1e-13)
