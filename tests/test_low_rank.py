"""The low-rank (Nystroem) embedding, ``KernelEmbedding(rank=r)`` (issue 11), against independent numpy formulas."""

from __future__ import annotations

import pickle

import casadi as ca
import numpy as np
import pytest

import pikempc as pk
from conftest import product_rbf
from pikempc.embedding.low_rank import LowRankRepresentation, low_rank_loo
from pikempc.embedding.representation import ExactRepresentation
from pikempc.models import unicycle as uc

ELL, ELL_U, LAM = 2.0, 10.0, 1e-3  # the inputs span [-1, 1] x [-10, 10]: a wide input kernel keeps the Gram of low numerical rank


@pytest.fixture(scope="module")
def data():
    return uc.sample_data(300, rng=5, current=-0.5)


def _fit(data, rank, prior=True, **kw):
    kw.setdefault("fallback", False)
    return pk.KernelEmbedding(uc.prior_model() if prior else None, kernel=pk.GaussianKernel(ELL), input_kernel=pk.GaussianKernel(ELL_U), regularization=LAM, rank=rank, **kw).fit(
        data.X, data.U, data.Y
    )


def _sor(X, U, T, Xl, Ul, Xq, Uq, lam):
    """Subset of regressors with fixed landmark points: phi(q)^T (K_pM K_Mp + lam K_pp)^{-1} K_pM T."""
    K_Mp = product_rbf(X, U, Xl, Ul, ELL, ELL_U)
    K_pp = product_rbf(Xl, Ul, Xl, Ul, ELL, ELL_U)
    a = np.linalg.solve(K_Mp.T @ K_Mp + lam * K_pp, K_Mp.T @ T)
    return product_rbf(Xq, Uq, Xl, Ul, ELL, ELL_U) @ a


def _landmarks(emb):
    Z = emb.representation_.centres * emb.feature_scale_
    return Z[:, : emb.n_states_], Z[:, emb.n_states_ :]


def test_prediction_is_the_subset_of_regressors_formula(data):
    emb = _fit(data, 40)
    assert isinstance(emb.representation_, LowRankRepresentation) and emb.n_features_ == 40
    prior = uc.prior_model()
    Xq, Uq = data.X[:20] + 0.03, data.U[:20]
    Xl, Ul = _landmarks(emb)
    expected = prior(Xq, Uq) + _sor(data.X, data.U, data.Y - prior(data.X, data.U), Xl, Ul, Xq, Uq, LAM)
    np.testing.assert_allclose(emb.predict(Xq, Uq), expected, rtol=1e-6, atol=1e-8)


def test_rank_of_at_least_m_is_the_exact_embedding(data):
    exact = _fit(data, None)
    for rank in (300, 1000):
        emb = _fit(data, rank)
        assert isinstance(emb.representation_, ExactRepresentation) and emb.n_features_ == 300
        np.testing.assert_array_equal(emb.predict(data.X[:5], data.U[:5]), exact.predict(data.X[:5], data.U[:5]))


def test_errors_fall_as_the_rank_grows(data):
    exact = _fit(data, None)
    Xq, Uq = data.X[::3] + 0.02, data.U[::3]
    errors = [np.abs(_fit(data, r).predict(Xq, Uq) - exact.predict(Xq, Uq)).max() for r in (5, 20, 80, 200)]
    assert all(b < a for a, b in zip(errors, errors[1:])), errors
    assert errors[-1] < 0.05 * errors[0]


@pytest.mark.parametrize("form", ["residual", "paper"])
def test_every_path_agrees_on_a_low_rank_embedding(data, form):
    emb = _fit(data, 60, form=form, fallback=True)
    assert emb.fallback_rank_ is not None
    actions = uc.action_set((3, 5)).actions
    fast = emb.embed(pk.TrackingCost([0, 1], weights=[1.0, 2.0]))
    generic = emb.embed(pk.Cost(lambda y, reference: (y[0] - reference[0]) ** 2 + 2.0 * (y[1] - reference[1]) ** 2, n_reference=2))
    x_sym, u_sym = ca.SX.sym("x", 3), ca.SX.sym("u", 2)
    mean = ca.Function("mean", [x_sym, u_sym], [emb.symbolic_mean(x_sym, u_sym)])
    for x, r in ((np.array([0.2, -0.3, 0.5]), np.array([0.1, 0.4])), (np.array([2.5, 1.0, -2.0]), np.array([-0.3, 0.2]))):
        Xq = np.repeat(x[None], len(actions), 0)
        expected = fast(Xq, actions, r)
        np.testing.assert_allclose(generic(Xq, actions, r), expected, rtol=1e-8, atol=1e-10)
        for ec in (fast, generic):
            np.testing.assert_allclose(ec.over_actions(actions).values(x, r), expected, rtol=1e-8, atol=1e-10)
            for j in (0, 11):
                assert float(ec.function(x, actions[j], r, ec.weights(r))) == pytest.approx(expected[j], rel=1e-8, abs=1e-10)
        np.testing.assert_allclose(np.asarray(mean(x, actions[4])).ravel(), emb.predict(x, actions[4])[0], rtol=1e-9, atol=1e-11)
    # the sample weights reproduce the mean correction: beta^T (Y - F~) = coef^T phi
    R = emb.Y_ - emb.prior_Y_
    np.testing.assert_allclose(emb.weights(data.X[:4], data.U[:4]) @ R, emb.predict(data.X[:4], data.U[:4]) - uc.prior_model()(data.X[:4], data.U[:4]), rtol=1e-7, atol=1e-10)


def test_low_rank_support_is_the_posterior_variance_of_the_nystroem_regression(data):
    emb = _fit(data, 30)
    Xl, Ul = _landmarks(emb)
    Xq, Uq = np.vstack([data.X[:5], data.X[:5] + 3.0]), np.vstack([data.U[:5], data.U[:5]])
    K_Mp = product_rbf(data.X, data.U, Xl, Ul, ELL, ELL_U)
    K_pp = product_rbf(Xl, Ul, Xl, Ul, ELL, ELL_U)
    phi = product_rbf(Xq, Uq, Xl, Ul, ELL, ELL_U)
    nystroem_prior = np.einsum("ij,ij->i", phi @ np.linalg.pinv(K_pp, rcond=1e-12), phi)
    posterior = LAM * np.einsum("ij,ij->i", phi @ np.linalg.inv(K_Mp.T @ K_Mp + LAM * K_pp), phi)
    np.testing.assert_allclose(emb.support(Xq, Uq), nystroem_prior - posterior, atol=1e-6)


def test_low_rank_leave_one_out_matches_an_explicit_loop(data):
    gen = np.random.default_rng(0)
    idx = gen.choice(300, 60, replace=False)
    X, U, T = data.X[idx], data.U[idx], data.Y[idx] - uc.prior_model()(data.X[idx], data.U[idx])
    landmarks = np.hstack([X[:12], U[:12]])
    kernel = pk.ProductKernel(pk.GaussianKernel(ELL), pk.GaussianKernel(ELL_U), split=3)
    lams = np.array([1e-4, 1e-2, 1.0])
    closed = low_rank_loo(kernel, np.hstack([X, U]), landmarks, T, lams)
    for k, lam in enumerate(lams):
        errs = []
        for i in range(60):
            keep = np.arange(60) != i
            errs.append(T[i] - _sor(X[keep], U[keep], T[keep], X[:12], U[:12], X[i : i + 1], U[i : i + 1], lam)[0])
        assert closed[k] == pytest.approx(np.mean(np.square(errs)), rel=1e-6)


def test_loo_selects_lambda_on_the_low_rank_system(data):
    emb = pk.KernelEmbedding(uc.prior_model(), kernel=pk.GaussianKernel(ELL), input_kernel=pk.GaussianKernel(ELL_U), regularization="loo", rank=50).fit(data.X, data.U, data.Y)
    sel = emb.selection_
    scores = low_rank_loo(emb.kernel_, emb.Z_, emb.representation_.base.centres if hasattr(emb.representation_, "base") else emb.representation_.centres,
                          emb.Y_ - emb.prior_Y_, sel.regularizations)
    assert emb.regularization_ == sel.regularization == sel.regularizations[int(np.argmin(scores))]
    auto = pk.KernelEmbedding(uc.prior_model(), regularization="loo", rank=50).fit(data.X, data.U, data.Y)
    assert isinstance(auto.selection_, pk.HyperparameterSelection) and auto.regularization_ == auto.selection_.regularization
    assert "first__length_scale" in auto.selection_.hyperparameters


def test_controllers_run_and_pickle_on_a_low_rank_embedding(data):
    emb = _fit(data, 40, fallback="auto")
    cost = pk.TrackingCost([0, 1])
    ctrl = pk.ActionSetController(emb, actions=uc.action_set((4, 7)), cost=cost)
    x, r = np.array([0.1, 0.0, 0.5]), np.array([0.3, 0.2])
    step = ctrl.step(x, 0, r)
    assert step.info.cost == pytest.approx(emb.embed(cost)(x[None], step.u[None], r)[0], rel=1e-9)
    c_step = pk.ContinuousController(ctrl, box=uc.INPUT_BOX).step(x, 0, r)
    assert c_step.info.cost <= step.info.cost + 1e-9
    mpc = pk.MPCController(pk.MPCProblem(emb, horizon=3, stage_cost=cost, input_box=uc.INPUT_BOX))
    assert mpc.step(x, 0, np.tile(r, (3, 1))).info.status == "optimal"
    again = pickle.loads(pickle.dumps(emb))
    np.testing.assert_array_equal(again.predict(data.X[:3], data.U[:3]), emb.predict(data.X[:3], data.U[:3]))


def test_bad_rank(data):
    for bad in (0, -3, 2.5, "10", True):
        with pytest.raises(pk.ValidationError, match="rank: expected None .exact. or an integer rank >= 1"):
            pk.KernelEmbedding(uc.prior_model(), rank=bad).fit(data.X, data.U, data.Y)


def test_tiny_lambda_on_a_smooth_problem_stays_positive_definite():
    """Whitening K^T K after the fact lost positive definiteness here (the spring-mass-damper, lambda 1e-12)."""
    from pikempc.models import spring_mass_damper as smd

    data = smd.sample_data(smd.FULL_REGION, 3000, rng=[0, 0, 3000])
    emb = pk.KernelEmbedding(smd.prior_model(), kernel=pk.GaussianKernel(0.2), regularization=1e-12, rank=500).fit(data.X, None, data.Y)
    assert np.all(np.isfinite(emb.predict(data.X[:10])))


def test_the_fit_weights_stay_consistent_with_the_normal_equations_at_a_tiny_lambda():
    """With landmarks from a pool (M > 16 r), B^T targets is formed with B^T B from the same whitened
    rows: the fit equals the regression on the kept feature matrix of the same landmarks, which a
    solve through ``T^T (K_pM targets)`` does not at lambda = 1e-9 (its rounding meets the whitening)."""
    from pikempc.embedding.low_rank import Landmarks
    from pikempc.models import spring_mass_damper as smd

    data = smd.sample_data(smd.FULL_REGION, 1000, rng=3)
    emb = pk.KernelEmbedding(None, kernel=pk.GaussianKernel(0.2), regularization=1e-9, rank=40, standardize=False).fit(data.X, None, data.Y)
    rep = emb.representation_
    assert isinstance(rep, LowRankRepresentation) and rep.features_t is None  # the pool (640) is a subset
    B_t = np.ascontiguousarray((rep.kernel.evaluate(rep.samples, rep.centres) @ rep.whitening).T)
    kept = LowRankRepresentation(rep.kernel, rep.samples, rep.feature_scale, 1e-9, Landmarks(rep.landmark_rows, rep.whitening, B_t), data.Y)
    Xq = data.X[::10] + 0.01
    reference = kept.features(Xq) @ kept.coefficients(data.Y)
    scale = np.abs(reference).max()
    assert np.abs(emb.predict(Xq) - reference).max() < 1e-6 * scale
    assert np.abs(kept.features(Xq) @ rep.solve(data.Y) - reference).max() > 1e-6 * scale  # the O(M r) solve of the same targets
