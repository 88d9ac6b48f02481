"""The residual form of the embedded cost (PAPER.md section 6), against independent references."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

import pikempc as pk
from conftest import product_rbf
from pikempc.models import unicycle as uc

LAM, ELL = 1e-3, 0.75


@pytest.fixture(scope="module")
def data():
    return uc.sample_data(120, rng=21)


def _fit(data, form, prior=True, **kw):
    return pk.KernelEmbedding(
        prior=uc.prior_model() if prior else None, kernel=pk.GaussianKernel(ELL), regularization=LAM, form=form, **kw
    ).fit(data.X, data.U, data.Y)


def _queries(n=4, seed=3):
    gen = np.random.default_rng(seed)
    return pk.uniform_box(uc.STATE_LOW, uc.STATE_HIGH, n, gen), uc.INPUT_BOX.sample(n, gen), gen.uniform(-1, 1, (n, 2))


def test_residual_form_is_the_formula(data):
    """c(f~) + sum_i beta_i [c(f~ + r_i) - c(f~)], beta = W K, with an independent kernel and dense solve."""
    emb = _fit(data, "residual")
    prior = uc.prior_model()
    R = data.Y - prior(data.X, data.U)
    G = product_rbf(data.X, data.U, data.X, data.U, ELL, ELL)
    cost = pk.Cost(lambda y, reference: ca.sumsqr(y[:2] - reference) + ca.cos(y[2]), n_reference=2)
    c = lambda Y, r: np.sum((Y[:, :2] - r) ** 2, axis=1) + np.cos(Y[:, 2])  # noqa: E731
    embedded = emb.embed(cost)
    for x, u, r in zip(*_queries()):
        f = prior(x[None], u[None])[0]
        beta = np.linalg.solve(G + LAM * np.eye(len(R)), product_rbf(data.X, data.U, x[None], u[None], ELL, ELL)[:, 0])
        expected = c(f[None], r)[0] + beta @ (c(f + R, r) - c(f[None], r)[0])
        assert embedded(x[None], u[None], r)[0] == pytest.approx(expected, rel=1e-8, abs=1e-10)
        # the CasADi form of a cost not quadratic in y: the second-order expansion in the residuals
        grad = np.concatenate([2 * (f[:2] - r), [-np.sin(f[2])]])
        hess = np.diag([2.0, 2.0, -np.cos(f[2])])
        m, S = beta @ R, np.einsum("i,ij,ik->jk", beta, R, R)
        second_order = c(f[None], r)[0] + grad @ m + 0.5 * np.sum(hess * S)
        assert float(embedded.function(x, u, r, np.zeros(0))) == pytest.approx(second_order, rel=1e-8, abs=1e-10)
        assert second_order == pytest.approx(expected, rel=1e-3, abs=1e-5)


def test_residual_equals_paper_form_for_linear_costs(data):
    paper, residual = _fit(data, "paper"), _fit(data, "residual")
    linear = pk.Cost(lambda y, reference: 2.0 * y[0] - 0.5 * y[2] + reference[0], n_reference=1)
    X, U, R = _queries()
    r = R[:, :1]
    for x, u, ref in zip(X, U, r):
        a, b = paper.embed(linear)(x[None], u[None], ref)[0], residual.embed(linear)(x[None], u[None], ref)[0]
        assert b == pytest.approx(a, rel=1e-9, abs=1e-10)
    np.testing.assert_allclose(residual.predict(X, U), paper.predict(X, U), rtol=1e-12)


def test_both_forms_are_the_data_driven_embedding_without_a_prior(data):
    paper, residual = _fit(data, "paper", prior=False), _fit(data, "residual", prior=False)
    assert residual.form_ == "paper" and residual.form == "residual"
    X, U, R = _queries()
    for cost in (pk.TrackingCost([0, 1]), pk.NumericCost(lambda Y, r: (Y[:, 0] > 0).astype(float))):
        for x, u, r in zip(X, U, R):
            ref = r if cost.n_reference else None
            assert residual.embed(cost)(x[None], u[None], ref)[0] == pytest.approx(paper.embed(cost)(x[None], u[None], ref)[0], rel=1e-12)


def test_tracking_fast_path_generic_path_and_symbolic_path_agree(data):
    emb = _fit(data, "residual")
    actions = uc.action_set((3, 5))
    fast = emb.embed(pk.TrackingCost([0, 1], weights=[1.0, 3.0]))
    generic = emb.embed(pk.Cost(lambda y, reference: (y[0] - reference[0]) ** 2 + 3.0 * (y[1] - reference[1]) ** 2, n_reference=2))
    numeric = emb.embed(pk.NumericCost(lambda Y, r: (Y[:, 0] - r[0]) ** 2 + 3.0 * (Y[:, 1] - r[1]) ** 2, n_reference=2))
    fast_actions, generic_actions = fast.over_actions(actions.actions), generic.over_actions(actions.actions)
    for x, _, r in zip(*_queries(3, 7)):
        Xq = np.repeat(x[None], len(actions), 0)
        expected = numeric(Xq, actions.actions, r)
        np.testing.assert_allclose(fast(Xq, actions.actions, r), expected, rtol=1e-9, atol=1e-11)
        np.testing.assert_allclose(generic(Xq, actions.actions, r), expected, rtol=1e-9, atol=1e-11)
        np.testing.assert_allclose(fast_actions.values(x, r), expected, rtol=1e-9, atol=1e-11)
        np.testing.assert_allclose(generic_actions.values(x, r), expected, rtol=1e-9, atol=1e-11)
        for j in (0, 7):
            for ec in (fast, generic):
                assert float(ec.function(x, actions.actions[j], r, np.zeros(0))) == pytest.approx(expected[j], rel=1e-9, abs=1e-11)
    assert fast.n_weights == 0 and fast.weights(np.zeros(2)).shape == (0,)


def test_residual_chance_constraint_is_the_embedded_indicator(data):
    emb = _fit(data, "residual")
    prior = uc.prior_model()
    R = data.Y - prior(data.X, data.U)
    G = product_rbf(data.X, data.U, data.X, data.U, ELL, ELL)
    inside = lambda Y: np.hypot(Y[:, 0] - 0.3, Y[:, 1]) < 0.4  # noqa: E731
    actions = uc.action_set((3, 4))
    ctrl = pk.ActionSetController(emb, actions=actions, cost=pk.TrackingCost([0, 1]), constraints=[pk.chance_constraint(inside, 0.5)], mixed="argmax")
    x, r = np.array([0.2, 0.0, 0.3]), np.array([0.3, 0.0])
    step = ctrl.step(x, 0, r)
    gamma = step.info.details.get("gamma")
    K = product_rbf(data.X, data.U, np.repeat(x[None], len(actions), 0), actions.actions, ELL, ELL)
    beta = np.linalg.solve(G + LAM * np.eye(len(R)), K)  # (M, P)
    F = prior(np.repeat(x[None], len(actions), 0), actions.actions)
    expected = np.array([inside(F[j : j + 1])[0] + beta[:, j] @ (inside(F[j] + R) - float(inside(F[j : j + 1])[0])) for j in range(len(actions))])
    got = step.info.details["constraint_values"]
    np.testing.assert_allclose(got, expected @ gamma if gamma is not None else expected[step.info.details["action_index"]], atol=1e-9)


def test_residual_form_converges_to_the_closed_form_on_a_linear_gaussian_system():
    """x' = A x + B u + w, w ~ N(0, s^2 I), prior with the wrong A: E|y - z|^2 = |A x + B u - z|^2 + 2 s^2.

    RMS error over 6 data seeds, with a consistent regularisation rate lambda = 0.01 sqrt(M).
    """
    A, A_prior, B, s = np.array([[0.9, 0.2], [-0.1, 0.8]]), np.eye(2), np.array([[0.0], [0.5]]), 0.1
    prior = pk.DiscreteModel.from_function(lambda x, u, p: ca.mtimes(ca.DM(A_prior), x) + ca.mtimes(ca.DM(B), u), states=2, inputs=1)
    x, u, z = np.array([0.2, -0.1]), np.array([0.3]), np.array([0.5, 0.4])
    truth = np.sum((A @ x + B @ u - z) ** 2) + 2 * s**2
    prior_alone = np.sum((A_prior @ x + B @ u - z) ** 2)
    rms = {}
    for M in (100, 1600):
        errors = []
        for seed in range(6):
            gen = np.random.default_rng(seed)
            X, U = gen.uniform(-1, 1, (M, 2)), gen.uniform(-1, 1, (M, 1))
            Y = X @ A.T + U @ B.T + s * gen.normal(size=(M, 2))
            emb = pk.KernelEmbedding(prior, kernel=pk.GaussianKernel(1.0), regularization=0.01 * np.sqrt(M), form="residual").fit(X, U, Y)
            errors.append(emb.embed(pk.TrackingCost([0, 1]))(x[None], u[None], z)[0] - truth)
        rms[M] = float(np.sqrt(np.mean(np.square(errors))))
    assert rms[1600] < 0.5 * rms[100]
    assert rms[1600] < 0.05 * truth < abs(prior_alone - truth)


def test_controllers_run_in_the_residual_form(data):
    emb = _fit(data, "residual")
    cost = pk.TrackingCost([0, 1])
    warm = pk.ActionSetController(emb, actions=uc.action_set((4, 7)), cost=cost)
    continuous = pk.ContinuousController(warm, box=uc.INPUT_BOX)
    x, r = np.array([0.1, 0.0, 0.5]), np.array([0.3, 0.2])
    step = continuous.step(x, 0, r)
    assert step.info.cost <= warm.action_costs(x, r).min() + 1e-9
    assert step.info.cost == pytest.approx(emb.embed(cost)(x[None], step.u[None], r)[0], rel=1e-9, abs=1e-12)
    problem = pk.MPCProblem(emb, horizon=3, stage_cost=cost, input_box=uc.INPUT_BOX,
                            chance_constraints=[pk.ChanceConstraint(pk.disk([0.8, 0.8], 0.2), delta=0.1)])
    mpc = pk.MPCController(problem)
    out = mpc.step(x, 0, np.tile(r, (3, 1)))
    assert out.info.status == "optimal" and mpc.transcription.n_weights == 0


def test_unknown_form_is_a_clear_error(data):
    with pytest.raises(pk.ValidationError, match=r"form: expected one of \['paper', 'residual'\], got 'mean'"):
        _fit(data, "mean")


def test_costs_quadratic_in_y_are_detected_symbolically():
    tracking = pk.TrackingCost([0, 2], weights=[1.0, 4.0])
    written = pk.Cost(lambda y, reference: (y[0] - reference[0]) ** 2 + 4.0 * (y[2] - reference[1]) ** 2, n_reference=2)
    np.testing.assert_allclose(written.hessian(3), tracking.hessian(3), atol=1e-14)
    Y, r = np.random.default_rng(0).normal(size=(5, 3)), np.array([0.3, -0.2])
    np.testing.assert_allclose(written.gradient_values(Y, r), tracking.gradient_values(Y, r), rtol=1e-14)
    assert pk.Cost(lambda y, reference: ca.cos(y[0]), n_reference=0).hessian(2) is None
    assert pk.Cost(lambda y, reference: reference[0] * y[0] ** 2, n_reference=1).hessian(1) is None  # depends on the reference
    assert pk.NumericCost(lambda Y, r: Y[:, 0] ** 2).hessian(1) is None


def test_continuous_controller_checks_a_given_casadi_cost_in_the_residual_form(data):
    emb = _fit(data, "residual")
    numeric = pk.ActionSetController(emb, actions=uc.action_set((3, 5)), cost=lambda Y, z: np.sum((Y[:, :2] - z) ** 2, axis=1), n_reference=2)
    ok = pk.ContinuousController(numeric, box=uc.INPUT_BOX, cost=lambda y, r: ca.sumsqr(y[:2] - r))
    assert ok.embedded_cost.form == "residual"
    with pytest.raises(pk.ValidationError, match="embedded values differ"):
        pk.ContinuousController(numeric, box=uc.INPUT_BOX, cost=lambda y, r: (y[0] - 3 * r[0]) ** 2 + (y[1] - 3 * r[1]) ** 2)


def test_active_outputs_and_the_narrow_residual_basis(data):
    cost = pk.Cost(lambda y, reference: (y[0] - reference[0]) ** 2 + 0.5 * y[2], n_reference=1)
    np.testing.assert_array_equal(cost.active_outputs(3), [0, 2])
    np.testing.assert_array_equal(pk.TrackingCost([1, 0]).active_outputs(3), [0, 1])
    emb = _fit(data, "residual")
    active, basis = emb.embed(cost)._residual_basis()
    assert basis.shape == (emb.n_features_, 3) and active.tolist() == [0, 2]
    numeric = pk.NumericCost(lambda Y, r: (Y[:, 0] - r[0]) ** 2 + 0.5 * Y[:, 2], n_reference=1)
    X, U, _ = _queries()
    np.testing.assert_allclose(emb.embed(cost)(X, U, [0.2]), emb.embed(numeric)(X, U, [0.2]), rtol=1e-9, atol=1e-11)
