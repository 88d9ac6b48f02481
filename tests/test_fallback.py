"""The fallback to the prior away from the data (issue 9, item 3): the correction shrunk by the data support."""

from __future__ import annotations

import pickle

import casadi as ca
import numpy as np
import pytest

import pikempc as pk
from pikempc.embedding.fallback import TOLERANCE
from pikempc.embedding.landmarks import pivoted_cholesky
from pikempc.models import unicycle as uc

G_TRUE, DAMPING, DT = 9.81, 0.5, 0.05


def pendulum(g: float, b: float) -> pk.DiscreteModel:
    rhs = lambda t, x, u, p: ca.vertcat(x[1], -p["g"] * ca.sin(x[0]) - p["b"] * x[1] + u[0])  # noqa: E731
    return pk.discretize(pk.ContinuousModel(rhs, states=2, inputs=1, parameters={"g": g, "b": b}), DT, "rk4")


PLANT = pendulum(G_TRUE, DAMPING)
PRIORS = {"wrong_g": pendulum(7.0, DAMPING), "no_damping": pendulum(G_TRUE, 0.0)}


def disc(n, radius, gen):
    r, phi = radius * np.sqrt(gen.uniform(size=n)), gen.uniform(0, 2 * np.pi, n)
    return np.column_stack([r * np.cos(phi), r * np.sin(phi)])


def ring(n, radius, gen):
    phi = gen.uniform(0, 2 * np.pi, n)
    return radius * np.column_stack([np.cos(phi), np.sin(phi)])


def pendulum_data(prior_name, radius, seed, M=300):
    gen = np.random.default_rng(seed)
    X, U = disc(M, radius, gen), gen.uniform(-1, 1, (M, 1))
    return PRIORS[prior_name], X, U, PLANT(X, U) + 1e-3 * gen.normal(size=X.shape), gen


def mean_error(model, X, U):
    return float(np.linalg.norm(model(X, U) - PLANT(X, U), axis=1).mean())


@pytest.mark.parametrize("prior_name", sorted(PRIORS))
@pytest.mark.parametrize("radius", [0.25, 1.0])
def test_falls_back_to_the_prior_three_to_six_data_radii_away(prior_name, radius):
    """With LOO-selected hyperparameters: PIKE's error at most 1.1x the prior's at 3 and 6 data radii,
    and inside the data region the fallback costs under 5 % of PIKE's accuracy (its error, near the edge of the data)."""
    for seed in range(3):
        prior, X, U, Y, gen = pendulum_data(prior_name, radius, 1000 * seed)
        emb = pk.KernelEmbedding(prior, regularization="loo").fit(X, U, Y)
        assert emb.fallback_rank_ is not None
        plain = pk.KernelEmbedding(prior, regularization="loo", fallback=False).fit(X, U, Y)
        for k in (3, 6):
            Xq, Uq = ring(200, k * radius, gen), gen.uniform(-1, 1, (200, 1))
            assert mean_error(emb, Xq, Uq) <= 1.1 * mean_error(prior, Xq, Uq), (prior_name, radius, seed, k)
        Xq, Uq = disc(200, radius, gen), gen.uniform(-1, 1, (200, 1))
        assert mean_error(emb, Xq, Uq) <= 1.05 * mean_error(plain, Xq, Uq)
        assert mean_error(emb, Xq, Uq) < 0.2 * mean_error(prior, Xq, Uq)


def test_the_prediction_is_the_prior_plus_the_shrunk_correction():
    prior, X, U, Y, gen = pendulum_data("wrong_g", 1.0, 5)
    emb = pk.KernelEmbedding(prior, regularization="loo").fit(X, U, Y)
    plain = pk.KernelEmbedding(prior, kernel=emb.kernel_.first, input_kernel=emb.kernel_.second, regularization=emb.regularization_, fallback=False).fit(X, U, Y)
    Xq, Uq = 3.0 * gen.normal(size=(40, 2)), gen.uniform(-1, 1, (40, 1))
    s = emb.representation_.shrinkage(np.hstack([Xq, Uq]))
    expected = prior(Xq, Uq) + s[:, None] * (plain.predict(Xq, Uq) - prior(Xq, Uq))
    np.testing.assert_allclose(emb.predict(Xq, Uq), expected, rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(emb.weights(Xq, Uq), s[:, None] * plain.weights(Xq, Uq), rtol=1e-9, atol=1e-10)
    assert emb.coef_ == pytest.approx(plain.coef_)


def test_landmark_support_is_the_exact_support_near_the_data_and_vanishes_far_away():
    prior, X, U, Y, gen = pendulum_data("no_damping", 1.0, 2)
    emb = pk.KernelEmbedding(prior, regularization="loo").fit(X, U, Y)
    Z = np.hstack([X, U])
    shrink = emb.representation_.shrinkage
    np.testing.assert_allclose(shrink(Z), emb.support(X, U), atol=2 * TOLERANCE)
    Xq, Uq = disc(100, 1.0, gen), gen.uniform(-1, 1, (100, 1))
    np.testing.assert_allclose(shrink(np.hstack([Xq, Uq])), emb.support(Xq, Uq), atol=2 * TOLERANCE)
    far = shrink(np.hstack([ring(50, 500.0, gen), gen.uniform(-1, 1, (50, 1))]))
    assert np.all((far >= 0) & (far < 1e-6))


def test_pivoted_cholesky_reconstructs_the_gram():
    gen = np.random.default_rng(0)
    Z = gen.uniform(-1, 1, (80, 3))
    kernel = pk.GaussianKernel(0.8)
    F, pivots = pivoted_cholesky(kernel, Z, 1e-10, 80)
    G = kernel(Z)
    assert len(set(pivots.tolist())) == len(pivots)
    assert np.max(np.abs(G - F @ F.T)) < 1e-9
    np.testing.assert_allclose(F[pivots] @ F[pivots].T, G[np.ix_(pivots, pivots)], atol=1e-12)
    assert np.allclose(np.triu(F[pivots], 1), 0.0)
    F5, p5 = pivoted_cholesky(kernel, Z, 1e-10, 5)
    assert F5.shape == (80, 5) and np.array_equal(p5, pivots[:5])


def test_auto_leaves_a_narrow_kernel_alone_and_true_forces_the_fallback():
    data = uc.sample_data(150, rng=4)
    narrow = dict(kernel=pk.GaussianKernel(0.75), regularization=1e-3)
    auto = pk.KernelEmbedding(uc.prior_model(), **narrow).fit(data.X, data.U, data.Y)
    off = pk.KernelEmbedding(uc.prior_model(), fallback=False, **narrow).fit(data.X, data.U, data.Y)
    assert auto.fallback_rank_ is None and "falls back" not in repr(auto)
    X, U = data.X[:5] + 0.1, data.U[:5]
    np.testing.assert_array_equal(auto.predict(X, U), off.predict(X, U))
    forced = pk.KernelEmbedding(uc.prior_model(), fallback=True, **narrow).fit(data.X, data.U, data.Y)
    assert forced.fallback_rank_ > pk.embedding.fallback.AUTO_MAX_RANK and "falls back to the prior" in repr(forced)
    assert np.max(np.abs(forced.predict(X, U) - off.predict(X, U))) > 0
    assert pk.KernelEmbedding(None, fallback=True, **narrow).fit(data.X, data.U, data.Y).fallback_rank_ is None


@pytest.fixture(scope="module")
def fallback_embedding():
    data = uc.sample_data(150, rng=8, current=-0.5)
    emb = pk.KernelEmbedding(uc.prior_model(), kernel=pk.GaussianKernel(2.5), regularization=1e-2, fallback=True).fit(data.X, data.U, data.Y)
    assert emb.fallback_rank_ is not None
    return emb


@pytest.mark.parametrize("form", ["residual", "paper"])
def test_every_path_shrinks_alike(fallback_embedding, form):
    """Numeric, action-set (fast and generic) and symbolic costs and the symbolic mean agree with the fallback on."""
    emb = pk.KernelEmbedding(uc.prior_model(), kernel=pk.GaussianKernel(2.5), regularization=1e-2, form=form, fallback=True).fit(
        fallback_embedding.X_, fallback_embedding.U_, fallback_embedding.Y_
    )
    actions = uc.action_set((3, 5)).actions
    fast = emb.embed(pk.TrackingCost([0, 1], weights=[1.0, 3.0]))
    generic = emb.embed(pk.Cost(lambda y, reference: (y[0] - reference[0]) ** 2 + 3.0 * (y[1] - reference[1]) ** 2 + ca.cos(y[2]), n_reference=2))
    x_sym, u_sym = ca.SX.sym("x", 3), ca.SX.sym("u", 2)
    mean = ca.Function("mean", [x_sym, u_sym], [emb.symbolic_mean(x_sym, u_sym)])
    gen = np.random.default_rng(1)
    for x in (np.array([0.2, -0.3, 0.5]), np.array([3.5, 2.0, -1.0])):  # inside and outside the data region
        r = gen.uniform(-1, 1, 2)
        Xq = np.repeat(x[None], len(actions), 0)
        for ec in (fast, generic):
            expected = ec(Xq, actions, r)
            np.testing.assert_allclose(ec.over_actions(actions).values(x, r), expected, rtol=1e-9, atol=1e-11)
            if ec is fast or form == "paper":  # the residual CasADi form of a non-quadratic cost is its second-order expansion
                for j in (0, 9):
                    assert float(ec.function(x, actions[j], r, ec.weights(r))) == pytest.approx(expected[j], rel=1e-9, abs=1e-11)
        for j in (0, 9):
            np.testing.assert_allclose(np.asarray(mean(x, actions[j])).ravel(), emb.predict(x, actions[j])[0], rtol=1e-10, atol=1e-12)


def test_controllers_and_pickling_with_the_fallback(fallback_embedding):
    emb = fallback_embedding
    cost = pk.TrackingCost([0, 1])
    ctrl = pk.ActionSetController(emb, actions=uc.action_set((4, 7)), cost=cost)
    x, r = np.array([0.1, 0.0, 0.5]), np.array([0.3, 0.2])
    step = ctrl.step(x, 0, r)
    assert step.info.cost == pytest.approx(emb.embed(cost)(x[None], step.u[None], r)[0], rel=1e-9)
    continuous = pk.ContinuousController(ctrl, box=uc.INPUT_BOX)
    c_step = continuous.step(x, 0, r)
    assert c_step.info.cost == pytest.approx(emb.embed(cost)(x[None], c_step.u[None], r)[0], rel=1e-8, abs=1e-12)
    again = pickle.loads(pickle.dumps(ctrl))
    np.testing.assert_array_equal(again.step(x, 0, r).u, step.u)
    np.testing.assert_array_equal(pickle.loads(pickle.dumps(emb)).predict(x, step.u), emb.predict(x, step.u))


def test_bad_fallback_and_a_kernel_without_symbolic_diag():
    data = uc.sample_data(30, rng=1)
    for bad in ("yes", 1, None):
        with pytest.raises(pk.ValidationError, match="fallback: expected 'auto', True or False"):
            pk.KernelEmbedding(uc.prior_model(), fallback=bad).fit(data.X, data.U, data.Y)

    class PlainGaussian(pk.GaussianKernel):
        def symbolic_diag(self, z):
            return pk.Kernel.symbolic_diag(self, z)

    emb = pk.KernelEmbedding(uc.prior_model(), kernel=PlainGaussian(3.0), fallback=True).fit(data.X, data.U, data.Y)
    assert emb.predict(data.X[:2], data.U[:2]).shape == (2, 3)
    with pytest.raises(NotImplementedError, match="symbolic_diag.*fallback=False"):
        emb.symbolic_mean(ca.SX.sym("x", 3), ca.SX.sym("u", 2))
