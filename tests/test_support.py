"""Data support ``s(q) = K(q)^T (G + lambda I)^{-1} K(q) / k(q, q)``: against a direct numpy formula,
its limits, its record in the closed loop and its panel in the plot."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import product_rbf, rbf

import pikempc as pk
from pikempc.models import unicycle as uc
from pikempc.control import ControllerBase, ControlStep, StepInfo

COST = pk.TrackingCost([0, 1])


def _data(m=25, seed=0):
    g = np.random.default_rng(seed)
    X, U = g.uniform(-1, 1, (m, 2)), g.uniform(-1, 1, (m, 1))
    Y = X + 0.1 * U + 0.01 * g.normal(size=X.shape)
    return X, U, Y


def _prior(X, U):
    return X


def _direct(Xq, Uq, X, U, ell_x, ell_u, lam):
    """diag(K (G + lam I)^-1 K^T) for a Gaussian product kernel (k(q, q) = 1), by a dense solve."""
    G = product_rbf(X, U, X, U, ell_x, ell_u)
    K = product_rbf(Xq, Uq, X, U, ell_x, ell_u)
    return np.sum(K * np.linalg.solve(G + lam * np.eye(len(X)), K.T).T, axis=1)


def test_matches_the_direct_formula():
    X, U, Y = _data()
    g = np.random.default_rng(1)
    Xq, Uq = g.uniform(-1.5, 1.5, (40, 2)), g.uniform(-1.5, 1.5, (40, 1))
    emb = pk.KernelEmbedding(_prior, kernel=pk.GaussianKernel(0.7), input_kernel=pk.GaussianKernel(1.3), regularization=1e-3).fit(X, U, Y)
    np.testing.assert_allclose(emb.support(Xq, Uq), _direct(Xq, Uq, X, U, 0.7, 1.3, 1e-3), rtol=1e-10, atol=1e-12)
    # standardised features: the same formula on the scaled inputs
    emb = pk.KernelEmbedding(_prior, kernel=pk.GaussianKernel(0.9), regularization=1e-2, standardize=True).fit(X, U, Y)
    sx, su = X.std(axis=0), U.std(axis=0)
    np.testing.assert_allclose(emb.support(Xq, Uq), _direct(Xq / sx, Uq / su, X / sx, U / su, 0.9, 0.9, 1e-2), rtol=1e-10, atol=1e-12)
    # autonomous, and one query point as a 1-D array
    emb = pk.KernelEmbedding(kernel=pk.GaussianKernel(0.5), regularization=1e-3).fit(X, Y=Y)
    G, K = rbf(X, X, 0.5), rbf(Xq, X, 0.5)
    expected = np.sum(K * np.linalg.solve(G + 1e-3 * np.eye(len(X)), K.T).T, axis=1)
    np.testing.assert_allclose(emb.support(Xq), expected, rtol=1e-10, atol=1e-12)
    assert emb.support(Xq[0]).shape == (1,)
    assert emb.support(Xq[0])[0] == pytest.approx(expected[0], rel=1e-10)


def test_non_unit_prior_variance():
    """A kernel whose k(q, q) is not 1 (a scaled Gaussian): the ratio is taken against its diagonal."""

    class Scaled(pk.GaussianKernel):
        def evaluate(self, a, b=None):
            return 4.0 * super().evaluate(a, b)

        def evaluate_diag(self, a):
            return 4.0 * super().evaluate_diag(a)

        def symbolic(self, centres, z):
            return 4.0 * super().symbolic(centres, z)

    X, _, Y = _data()
    emb = pk.KernelEmbedding(kernel=Scaled(0.8), regularization=1e-1).fit(X, Y=Y)
    G, K = 4.0 * rbf(X, X, 0.8), 4.0 * rbf(X[:7] + 0.3, X, 0.8)
    expected = np.sum(K * np.linalg.solve(G + 1e-1 * np.eye(len(X)), K.T).T, axis=1) / 4.0
    np.testing.assert_allclose(emb.support(X[:7] + 0.3), expected, rtol=1e-10)
    assert np.all(expected < 1)


def test_one_at_the_samples_as_lambda_vanishes():
    X, U, Y = _data(15)
    for lam, tol in ((1e-10, 1e-6), (1e-6, 1e-3)):
        emb = pk.KernelEmbedding(_prior, kernel=pk.GaussianKernel(0.5), regularization=lam).fit(X, U, Y)
        s = emb.support(X, U)
        assert np.all(s >= 1 - tol) and np.all(s <= 1)
    # a larger lambda shrinks it: s = g (g + lambda)^-1 at an isolated sample
    emb = pk.KernelEmbedding(kernel=pk.GaussianKernel(1e-3), regularization=1.0).fit(X, U, Y)
    np.testing.assert_allclose(emb.support(X, U), 0.5, rtol=1e-9)


def test_zero_far_away_and_monotone_along_a_ray():
    X, U, Y = _data(40, seed=3)
    emb = pk.KernelEmbedding(_prior, kernel=pk.GaussianKernel(0.4), regularization=1e-4).fit(X, U, Y)
    assert np.all(emb.support(X + 50.0, U) < 1e-12)
    centre, radius = X.mean(axis=0), np.max(np.linalg.norm(X - X.mean(axis=0), axis=1))
    g = np.random.default_rng(4)
    for _ in range(5):
        d = g.normal(size=2)
        d /= np.linalg.norm(d)
        t = np.linspace(1.0, 6.0, 60) * radius
        s = emb.support(centre + t[:, None] * d, np.zeros(1))
        assert np.all(np.diff(s) <= 1e-12), "the support must decay along a ray leaving the data"
        assert s[-1] < 1e-6 < s[0]


def test_in_the_unit_interval_on_random_queries():
    X, U, Y = _data(30, seed=5)
    X = np.vstack([X, X[:5] + 1e-9])  # near-duplicates: rounding in the solve
    U = np.vstack([U, U[:5]])
    Y = np.vstack([Y, Y[:5]])
    g = np.random.default_rng(6)
    Xq, Uq = np.vstack([g.uniform(-3, 3, (300, 2)), X]), np.vstack([g.uniform(-3, 3, (300, 1)), U])
    for lam in (1e-10, 1e-3, 10.0):
        s = pk.KernelEmbedding(_prior, kernel=pk.GaussianKernel(0.6), regularization=lam).fit(X, U, Y).support(Xq, Uq)
        assert s.shape == (335,) and s.dtype == np.float64
        assert np.all((s >= 0) & (s <= 1))


def test_no_data_is_zero_support():
    emb = pk.KernelEmbedding(_prior, kernel=pk.GaussianKernel(0.6)).fit(np.zeros((0, 2)), np.zeros((0, 1)), np.zeros((0, 2)))
    np.testing.assert_array_equal(emb.support(np.ones((4, 2)), np.ones((4, 1))), np.zeros(4))


def test_bad_input():
    X, U, Y = _data(10)
    with pytest.raises(pk.NotFittedError, match=r"not fitted yet: call fit\(X, U, Y\) first"):
        pk.KernelEmbedding(_prior).support(X, U)
    emb = pk.KernelEmbedding(_prior, kernel=pk.GaussianKernel(0.6)).fit(X, U, Y)
    with pytest.raises(pk.ShapeError, match="X: expected 2 columns"):
        emb.support(np.zeros((3, 3)), np.zeros((3, 1)))
    with pytest.raises(pk.ShapeError, match="U: expected inputs of shape"):
        emb.support(X)
    with pytest.raises(pk.ShapeError, match="U: expected 3 rows"):
        emb.support(X[:3], U[:2])
    with pytest.raises(pk.ShapeError, match="U: expected 1 columns"):
        emb.support(X[:3], np.zeros((3, 2)))
    with pytest.raises(pk.NonFiniteError):
        emb.support([[np.nan, 0.0]], [0.0])


# ------------------------------------------------------------------------- closed loop
@pytest.fixture(scope="module")
def pike_controller():
    data = uc.sample_data(120, rng=2)
    emb = pk.KernelEmbedding(prior=uc.prior_model(), kernel=pk.GaussianKernel(0.75), regularization=1e-3).fit(data.X, data.U, data.Y)
    return pk.ActionSetController(emb, actions=uc.action_set((5, 11)), cost=COST)


def test_controllers_expose_their_embedding(pike_controller):
    emb = pike_controller.values.embedding
    assert pike_controller.embedding is emb
    assert pk.greedy_controller(uc.prior_model(), actions=pike_controller.actions, cost=COST).embedding is None
    assert pk.ContinuousController(pike_controller, box=uc.INPUT_BOX, solver="sqpmethod").embedding is emb
    stage = lambda x, u, r: (x[0] - r[0]) ** 2 + (x[1] - r[1]) ** 2  # noqa: E731
    assert pk.MPCController(pk.MPCProblem(emb, horizon=2, stage_cost=stage, n_reference=2, input_box=uc.INPUT_BOX)).embedding is emb
    assert pk.MPCController(pk.MPCProblem(uc.prior_model(), horizon=2, stage_cost=stage, n_reference=2, input_box=uc.INPUT_BOX)).embedding is None


def test_simulate_records_the_support(pike_controller):
    ref = uc.target(10)
    res = pk.simulate(uc.true_model(), pike_controller, uc.X0, 10, reference=ref, disturbance=uc.disturbance, rng=0)
    assert res.support.shape == (10,)
    np.testing.assert_allclose(res.support, pike_controller.embedding.support(res.states[:-1], res.inputs), rtol=1e-12)
    assert np.all((res.support >= 0) & (res.support <= 1))
    greedy = pk.greedy_controller(uc.prior_model(), actions=pike_controller.actions, cost=COST)
    assert pk.simulate(uc.true_model(), greedy, uc.X0, 3, reference=ref, disturbance=uc.disturbance, rng=0).support is None
    assert pk.simulate(uc.true_model(), pike_controller, uc.X0, 0, reference=ref).support.shape == (0,)


class _CountingEmbedding:
    def __init__(self):
        self.calls = []

    def support(self, X, U=None):
        self.calls.append((np.array(X), None if U is None else np.array(U)))
        return np.full(len(X), 0.25)


class _Proportional(ControllerBase):
    n_states, n_inputs, n_reference = 1, 1, 0

    def __init__(self):
        self.embedding = _CountingEmbedding()

    def _step(self, x, t, reference):
        assert not self.embedding.calls, "support must not be computed inside the control steps"
        return ControlStep(-x, StepInfo("optimal", 0.0, 0.0))


def test_support_is_one_batched_call_after_the_loop():
    plant = pk.DiscreteModel.from_function(lambda x, u, p: x + 0.1 * u, 1, 1, dt=0.1)
    ctrl = _Proportional()
    res = pk.simulate(plant, ctrl, [1.0], 6)
    assert len(ctrl.embedding.calls) == 1
    X, U = ctrl.embedding.calls[0]
    np.testing.assert_array_equal(X, res.states[:-1])
    np.testing.assert_array_equal(U, res.inputs)
    np.testing.assert_array_equal(res.support, np.full(6, 0.25))


def test_plot_shows_the_support(pike_controller):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ref = uc.target(6)
    res = pk.simulate(uc.true_model(), pike_controller, uc.X0, 6, reference=ref, disturbance=uc.disturbance, rng=0)
    fig = res.plot()  # no label: no legend warning (warnings are errors in the test run)
    assert len(fig.axes) == 5 and fig.axes[4].get_ylabel() == "support"
    np.testing.assert_allclose(fig.axes[4].lines[0].get_ydata()[: res.n_steps], res.support)
    greedy = pk.greedy_controller(uc.prior_model(), actions=pike_controller.actions, cost=COST)
    other = pk.simulate(uc.true_model(), greedy, uc.X0, 6, reference=ref, disturbance=uc.disturbance, rng=0)
    assert len(other.plot(label="prior").axes) == 4
    other.plot(axes=fig.axes, label="prior")  # overlay into the five panels
    plt.close("all")
