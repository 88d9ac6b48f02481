"""Continuous-u controller: never worse than the best action, symbolic = numeric costs, failures reported."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

import pikempc as pk
from pikempc.models import unicycle as uc
from pikempc.control import OPTIMAL, SOLVER_FAILED

COST = pk.TrackingCost([0, 1])


@pytest.fixture(scope="module")
def warm():
    data = uc.sample_data(200, rng=11)
    emb = pk.KernelEmbedding(prior=uc.prior_model(), kernel=pk.GaussianKernel(0.75), regularization=1e-3, form="paper").fit(data.X, data.U, data.Y)
    return pk.ActionSetController(emb, actions=uc.action_set((5, 11)), cost=COST)


@pytest.fixture(scope="module")
def continuous(warm):
    return pk.ContinuousController(warm, box=uc.INPUT_BOX)


def _cases(n=8, seed=4):
    gen = np.random.default_rng(seed)
    X = pk.uniform_box(uc.STATE_LOW, uc.STATE_HIGH, n, gen)
    Z = X[:, :2] + gen.uniform(-0.3, 0.3, size=(n, 2))
    return X, Z


def test_symbolic_objective_equals_numeric_action_costs(warm, continuous):
    for x, z in zip(*_cases()):
        J = warm.action_costs(x, z)
        a = warm.values.sample_weights(z)
        sym = np.array([float(continuous.embedded_cost.function(x, u, z, a)) for u in warm.actions])
        np.testing.assert_allclose(sym, J, rtol=1e-10, atol=1e-10)


def test_objective_jacobian_matches_finite_differences(warm, continuous):
    x, z = np.array([0.1, 0.2, 0.3]), np.array([0.3, 0.4])
    a = warm.values.sample_weights(z)
    u = ca.SX.sym("u", 2)
    grad = ca.Function("g", [u], [ca.jacobian(continuous.embedded_cost.function(x, u, z, a), u)])
    u0 = np.array([0.7, 1.3])
    fd = np.array([(float(continuous.embedded_cost.function(x, u0 + h, z, a)) - float(continuous.embedded_cost.function(x, u0 - h, z, a))) / 2e-6 for h in 1e-6 * np.eye(2)])
    np.testing.assert_allclose(np.asarray(grad(u0)).ravel(), fd, rtol=1e-5, atol=1e-7)


@pytest.mark.parametrize("solver", ["ipopt", "sqpmethod"])
def test_never_worse_than_best_action(warm, solver):
    ctrl = pk.ContinuousController(warm, box=uc.INPUT_BOX, solver=solver)
    improved = 0
    for x, z in zip(*_cases(10, 5)):
        step = ctrl.step(x, 0, z)
        best = warm.action_costs(x, z).min()
        assert step.info.cost <= best + 1e-8
        assert uc.INPUT_BOX.contains(step.u)[0]
        # the reported cost is the embedded cost at the returned input
        value = warm.values.embedding.embed(COST)(x[None], step.u[None], z)[0]
        assert value == pytest.approx(step.info.cost, rel=1e-9, abs=1e-9)
        improved += step.info.cost < best - 1e-6
    assert improved >= 5  # the continuous input beats the grid on most of these states


def test_solver_failure_falls_back_to_best_action(warm):
    ctrl = pk.ContinuousController(warm, box=uc.INPUT_BOX, solver_options={"ipopt.max_iter": 1})
    x, z = np.array([0.0, 0.0, 0.0]), np.array([0.05, 0.3])
    step = ctrl.step(x, 0, z)
    J = warm.action_costs(x, z)
    assert step.info.status == SOLVER_FAILED and step.info.fallback
    assert "Maximum_Iterations" in step.info.details["solver_status"]
    np.testing.assert_array_equal(step.u, warm.actions[np.argmin(J)])
    assert step.info.cost == pytest.approx(J.min(), rel=1e-10)


def test_multistart_is_at_least_as_good(warm, continuous):
    multi = pk.ContinuousController(warm, box=uc.INPUT_BOX, n_starts=3)
    for x, z in zip(*_cases(5, 6)):
        assert multi.step(x, 0, z).info.cost <= continuous.step(x, 0, z).info.cost + 1e-9


def test_numeric_cost_needs_matching_casadi_cost(warm):
    emb = warm.values.embedding
    numeric = pk.ActionSetController(emb, actions=warm.actions, cost=lambda Y, z: np.sum((Y[:, :2] - z) ** 2, axis=1), n_reference=2)
    ok = pk.ContinuousController(numeric, box=uc.INPUT_BOX, cost=lambda y, th: ca.sumsqr(y[:2] - th))
    x, z = np.array([0.1, 0.1, 0.1]), np.array([0.2, 0.2])
    assert ok.step(x, 0, z).info.status == OPTIMAL
    with pytest.raises(pk.ValidationError, match="sample weights differ"):
        pk.ContinuousController(numeric, box=uc.INPUT_BOX, cost=lambda y, th: ca.sumsqr(y[:2] - 2 * th) + y[2])
    with pytest.raises(TypeError, match="cost"):
        pk.ContinuousController(numeric, box=uc.INPUT_BOX)


def test_bad_arguments(warm):
    with pytest.raises(TypeError, match="ActionSetController"):
        pk.ContinuousController("warm")
    with pytest.raises(pk.ValidationError, match="solver"):
        pk.ContinuousController(warm, box=uc.INPUT_BOX, solver="snopt")
    with pytest.raises(pk.ValidationError, match="inside InputBox"):
        pk.ContinuousController(warm, box=pk.InputBox([0.2, -1.0], [1.5, 1.0]))
    with pytest.raises(TypeError, match="unexpected keyword"):
        pk.ContinuousController(warm, box=uc.INPUT_BOX, horizon=2)
    with pytest.raises(TypeError, match="on a model"):
        pk.ContinuousController(pk.greedy_controller(uc.prior_model(), actions=warm.actions, cost=COST), box=uc.INPUT_BOX)
    constrained = pk.ActionSetController(
        warm.values.embedding, actions=warm.actions, cost=COST, constraints=[pk.chance_constraint(lambda Y: Y[:, 0] > 0, 0.5)]
    )
    with pytest.raises(pk.ValidationError, match="unconstrained"):
        pk.ContinuousController(constrained, box=uc.INPUT_BOX)
    ctrl = pk.ContinuousController(warm)  # the box of the action set
    with pytest.raises(pk.NonFiniteError):
        ctrl.step([np.inf, 0, 0], 0, [0, 0])


def test_no_finite_action_cost_gives_nonfinite_fallback():
    """A prior undefined at the state (sqrt of a negative number): reported, never NaN as optimal."""
    prior = pk.DiscreteModel.from_function(lambda x, u, p: ca.sqrt(x + u), 1, 1)
    gen = np.random.default_rng(2)
    X, U = gen.uniform(1.0, 2.0, (30, 1)), gen.uniform(0.0, 1.0, (30, 1))
    emb = pk.KernelEmbedding(prior=prior, kernel=pk.GaussianKernel(0.5), regularization=1e-3).fit(X, U, np.sqrt(X + U))
    warm = pk.ActionSetController(emb, actions=pk.InputBox([-2.0], [1.0]).grid([4]), cost=pk.TrackingCost([0]))
    ctrl = pk.ContinuousController(warm)
    step = ctrl.step([-5.0], 0, [1.0])
    assert step.info.status == pk.control.NONFINITE and step.info.fallback and np.isnan(step.info.cost)
    np.testing.assert_array_equal(step.u, warm.actions[warm.fallback_index])
    ok = ctrl.step([1.5], 0, [1.3])
    assert np.isfinite(ok.info.cost) and ok.info.status == OPTIMAL


def test_casadi_cost_checked_away_from_zero_reference_and_on_sample_values(warm):
    emb = warm.values.embedding
    numeric = pk.ActionSetController(emb, actions=warm.actions, cost=lambda Y, z: np.sum((Y[:, :2] - z) ** 2, axis=1), n_reference=2)
    # equal to the numeric cost at z = 0 only: caught at the seeded random references
    with pytest.raises(pk.ValidationError, match="sample weights differ"):
        pk.ContinuousController(numeric, box=uc.INPUT_BOX, cost=lambda y, th: (y[0] - 3 * th[0]) ** 2 + (y[1] - 3 * th[1]) ** 2)
    # a constant offset cancels in c - c~ (same sample weights) but changes the prior term
    with pytest.raises(pk.ValidationError, match="values differ on the samples"):
        pk.ContinuousController(numeric, box=uc.INPUT_BOX, cost=lambda y, th: ca.sumsqr(y[:2] - th) + 1.0)
