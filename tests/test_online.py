"""Online updates, ``KernelEmbedding.update`` (issue 11, item 2): update = refit, windows, controllers, bad input."""

from __future__ import annotations

import numpy as np
import pytest

import pikempc as pk
from pikempc.models import unicycle as uc

KW = dict(kernel=pk.GaussianKernel(2.0), input_kernel=pk.GaussianKernel(10.0), regularization=1e-3)


@pytest.fixture(scope="module")
def data():
    return uc.sample_data(160, rng=3, current=-0.5)


def _emb(**kw):
    return pk.KernelEmbedding(uc.prior_model(), **{**KW, **kw})


def _queries(data):
    return data.X[::7] + 0.05, data.U[::7]


@pytest.mark.parametrize("extra", [{"fallback": False}, {}, {"rank": 40, "fallback": False}, {"rank": 40}, {"form": "paper"}])
def test_update_equals_refit(data, extra):
    X, U, Y = data.X, data.U, data.Y
    emb = _emb(**extra).fit(X[:100], U[:100], Y[:100])
    if "rank" in extra:  # the landmarks are chosen at the fit; the refit uses the same ones
        landmarks = emb.representation_.base.centres if hasattr(emb.representation_, "base") else emb.representation_.centres
    for lo, hi in ((100, 101), (101, 130), (130, 160)):
        emb.update(X[lo:hi], U[lo:hi], Y[lo:hi])
    assert emb.n_samples_ == 160 and emb.data_version_ == 3
    Xq, Uq = _queries(data)
    if "rank" in extra:
        ref = _emb(**extra).fit(X, U, Y)
        base = getattr(ref.representation_, "base", ref.representation_)
        from pikempc.embedding.low_rank import LowRankRepresentation
        rows = np.array([int(np.flatnonzero(np.all(np.isclose(ref.Z_, c), axis=1))[0]) for c in landmarks])
        fixed = LowRankRepresentation(ref.kernel_, ref.Z_, ref.feature_scale_, ref.regularization_, rows)
        np.testing.assert_allclose(emb.representation_.solve(emb.Y_ - emb.prior_Y_), fixed.solve(ref.Y_ - ref.prior_Y_), rtol=1e-8, atol=1e-10)
        assert isinstance(base, LowRankRepresentation)
        return
    ref = _emb(**extra).fit(X, U, Y)
    np.testing.assert_allclose(emb.predict(Xq, Uq), ref.predict(Xq, Uq), rtol=1e-8, atol=1e-10)
    np.testing.assert_allclose(emb.support(Xq, Uq), ref.support(Xq, Uq), rtol=1e-8, atol=1e-10)
    cost = pk.TrackingCost([0, 1])
    np.testing.assert_allclose(emb.embed(cost)(Xq, Uq, [0.2, 0.1]), ref.embed(cost)(Xq, Uq, [0.2, 0.1]), rtol=1e-8, atol=1e-10)


def test_a_window_equals_a_fit_on_the_last_samples(data):
    X, U, Y = data.X, data.U, data.Y
    emb = _emb(fallback=False, max_samples=60).fit(X[:50], U[:50], Y[:50])
    for lo in range(50, 160, 22):
        emb.update(X[lo : lo + 22], U[lo : lo + 22], Y[lo : lo + 22])
    assert emb.n_samples_ == 60
    np.testing.assert_array_equal(emb.X_, X[100:160])
    ref = _emb(fallback=False).fit(X[100:], U[100:], Y[100:])
    Xq, Uq = _queries(data)
    np.testing.assert_allclose(emb.predict(Xq, Uq), ref.predict(Xq, Uq), rtol=1e-7, atol=1e-9)
    assert _emb(max_samples=30).fit(X, U, Y).n_samples_ == 30


def test_updates_from_no_data_and_past_the_rank(data):
    X, U, Y = data.X, data.U, data.Y
    emb = _emb(rank=50).fit(np.zeros((0, 3)), np.zeros((0, 2)), np.zeros((0, 3)))
    np.testing.assert_array_equal(emb.predict(X[:3], U[:3]), uc.prior_model()(X[:3], U[:3]))
    emb.update(X[:30], U[:30], Y[:30])
    assert emb.n_features_ == 30  # exact while it has at most rank samples
    emb.update(X[30:], U[30:], Y[30:])
    assert emb.n_features_ == 50 and emb.n_samples_ == 160


def test_controllers_see_the_update(data):
    X, U, Y = data.X, data.U, data.Y
    emb = _emb().fit(X[:40], U[:40], Y[:40])
    cost = pk.TrackingCost([0, 1])
    ctrl = pk.ActionSetController(emb, actions=uc.action_set((4, 7)), cost=cost)
    cont = pk.ContinuousController(ctrl, box=uc.INPUT_BOX)
    x, r = np.array([0.1, 0.0, 0.5]), np.array([0.3, 0.2])
    ctrl.step(x, 0, r), cont.step(x, 0, r)
    emb.update(X[40:], U[40:], Y[40:])
    fresh = pk.ActionSetController(_emb().fit(X, U, Y), actions=uc.action_set((4, 7)), cost=cost)
    np.testing.assert_allclose(ctrl.action_costs(x, r), fresh.action_costs(x, r), rtol=1e-8, atol=1e-10)
    step = cont.step(x, 0, r)
    assert step.info.cost == pytest.approx(emb.embed(cost)(x[None], step.u[None], r)[0], rel=1e-8)


def test_simulate_learns_online(data):
    emb = _emb().fit(np.zeros((0, 3)), np.zeros((0, 2)), np.zeros((0, 3)))
    ctrl = pk.ActionSetController(emb, actions=uc.action_set((4, 7)), cost=pk.TrackingCost([0, 1]))
    ref = uc.target(12)
    res = pk.simulate(uc.true_model(current=-0.5), ctrl, uc.X0, 12, reference=ref, disturbance=uc.disturbance, rng=0, learn=True)
    assert emb.n_samples_ == 12 and res.update_times.shape == (12,) and np.all(res.update_times > 0)
    np.testing.assert_allclose(emb.X_, res.states[:-1])
    np.testing.assert_allclose(emb.Y_, res.states[1:])
    with pytest.raises(TypeError, match="learn=True: expected a controller on a KernelEmbedding"):
        pk.simulate(uc.true_model(), pk.greedy_controller(uc.prior_model(), actions=uc.action_set((3, 3)), cost=pk.TrackingCost([0, 1])),
                    uc.X0, 2, reference=ref, learn=True)


def test_rejected_updates_leave_the_embedding_unchanged(data):
    X, U, Y = data.X, data.U, data.Y
    emb = _emb().fit(X[:50], U[:50], Y[:50])
    before = emb.predict(X[:5], U[:5]).copy()
    state = (emb.n_samples_, emb.data_version_, emb.representation_)
    bad = [
        ((X[50:52, :2], U[50:52], Y[50:52]), pk.ShapeError, "X"),
        ((X[50:52], U[50:52], Y[50:52, :2]), pk.ShapeError, "Y"),
        ((X[50:52], None, Y[50:52]), pk.ShapeError, "U: expected inputs"),
        ((np.array([[np.nan, 0.0, 0.0]]), U[:1], Y[:1]), pk.ValidationError, "X"),
        ((X[:1], U[:1], np.array([[np.inf, 0.0, 0.0]])), pk.ValidationError, "Y"),
    ]
    for args, exc, match in bad:
        with pytest.raises(exc, match=match):
            emb.update(*args)
        assert (emb.n_samples_, emb.data_version_, emb.representation_) == state
    np.testing.assert_array_equal(emb.predict(X[:5], U[:5]), before)
    with pytest.raises(pk.NotFittedError):
        _emb().update(X[:2], U[:2], Y[:2])
    with pytest.raises(pk.ValidationError, match="max_samples"):
        _emb(max_samples=0).fit(X, U, Y)


def test_mpc_rebuilds_after_an_update(data):
    X, U, Y = data.X, data.U, data.Y
    emb = _emb().fit(X[:40], U[:40], Y[:40])
    cost = pk.TrackingCost([0, 1])
    mpc = pk.MPCController(pk.MPCProblem(emb, horizon=3, stage_cost=cost, input_box=uc.INPUT_BOX), solver="ipopt")
    x, r = np.array([0.1, 0.0, 0.5]), np.tile([0.3, 0.2], (3, 1))
    mpc.step(x, 0, r)
    emb.update(X[40:], U[40:], Y[40:])
    mpc.reset()
    fresh = pk.MPCController(pk.MPCProblem(_emb().fit(X, U, Y), horizon=3, stage_cost=cost, input_box=uc.INPUT_BOX), solver="ipopt")
    np.testing.assert_allclose(mpc.step(x, 0, r).u, fresh.step(x, 0, r).u, rtol=1e-6, atol=1e-8)


def test_sample_by_sample_updates_keep_the_coefficients_of_a_refit(data):
    """60 one-sample updates (each by the bordered system, no full solve): no drift from the refit's coefficients."""
    X, U, Y = data.X, data.U, data.Y
    emb = _emb(fallback=False).fit(X[:100], U[:100], Y[:100])
    for i in range(100, 160):
        emb.update(X[i], U[i], Y[i])
    ref = _emb(fallback=False).fit(X, U, Y)
    np.testing.assert_allclose(emb.coef_, ref.coef_, rtol=1e-8, atol=1e-8 * np.abs(ref.coef_).max())
    np.testing.assert_allclose(emb.coef_, emb.representation_.solve(emb.Y_ - emb.prior_Y_), rtol=1e-9, atol=1e-9 * np.abs(ref.coef_).max())


def test_a_low_rank_update_adds_landmarks_where_the_data_is_new():
    """Landmarks stop at the tolerance inside the first region; samples of a new region become
    landmarks (up to the rank), and the result is the regression on the grown landmark set."""
    gen = np.random.default_rng(4)
    X = np.vstack([gen.uniform(-1, 1, (150, 1)), gen.uniform(6, 8, (40, 1))])
    Y = np.sin(X)
    kw = dict(kernel=pk.GaussianKernel(1.5), regularization=1e-4, rank=60, fallback=False, standardize=False)
    emb = pk.KernelEmbedding(None, **kw).fit(X[:150], None, Y[:150])
    first = emb.n_features_
    assert first < 60  # a smooth Gram: the tolerance stopped the selection
    emb.update(X[150:151], None, Y[150:151])  # one sample in the new region: the landmarks cannot reproduce it
    assert emb.n_features_ == first + 1
    emb.update(X[151:], None, Y[151:])
    grown = emb.representation_
    assert first + 1 < emb.n_features_ <= 60
    assert np.all(grown.centres[first:, 0] > 5.5)  # every new landmark is in the new region
    np.testing.assert_array_equal(grown.samples[grown.landmark_rows], grown.centres)
    # the regression on the grown landmark set, in one batch: T = chol(K_pp)^{-T}, B = K_Mp T
    kernel, P = pk.GaussianKernel(1.5), X[grown.landmark_rows]
    T = np.linalg.inv(np.linalg.cholesky(kernel(P))).T
    B = kernel(X, P) @ T
    Xq = np.linspace(-1, 8, 40)[:, None]
    expected = kernel(Xq, P) @ T @ np.linalg.solve(B.T @ B + 1e-4 * np.eye(B.shape[1]), B.T @ Y)
    np.testing.assert_allclose(emb.predict(Xq), expected, rtol=1e-6, atol=1e-7)
    assert np.max(np.abs(emb.predict(Xq[Xq[:, 0] > 6]) - np.sin(Xq[Xq[:, 0] > 6]))) < 5e-3  # it learned the new region
    again = emb.n_features_
    emb.update(X[:20] + 1e-3, None, np.sin(X[:20] + 1e-3))  # old region: already reproduced
    assert emb.n_features_ == again


def test_a_low_rank_window_keeps_the_targets_cross_term(data):
    """A window on a low-rank system downdates B^T B and B^T targets together: the weights equal the
    batch regression of the last W samples on the same landmarks, and no full pass re-forms them."""
    X, U, Y = data.X, data.U, data.Y
    emb = _emb(fallback=False, rank=30, max_samples=60).fit(X[:50], U[:50], Y[:50])
    for lo in range(50, 160, 22):
        emb.update(X[lo : lo + 22], U[lo : lo + 22], Y[lo : lo + 22])
    rep = emb.representation_
    assert emb.n_samples_ == 60 and rep.target_cross is not None
    kernel, P = rep.kernel, rep.centres
    T = np.linalg.inv(np.linalg.cholesky(kernel(P))).T
    B = kernel(emb.Z_, P) @ T
    targets = emb.Y_ - emb.prior_Y_
    expected = T @ np.linalg.solve(B.T @ B + emb.regularization_ * np.eye(B.shape[1]), B.T @ targets)
    np.testing.assert_allclose(emb.coef_, expected, rtol=1e-6, atol=1e-8 * np.abs(expected).max())
