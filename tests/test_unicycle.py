"""The unicycle of PAPER.md 5.3: dynamics, disturbance, prior, data, action set, target."""

from __future__ import annotations

import numpy as np
import pytest

import pikempc as pk
from pikempc.models import unicycle as uc


def test_prior_is_true_model_without_disturbance():
    gen = np.random.default_rng(0)
    X = pk.uniform_box(uc.STATE_LOW, uc.STATE_HIGH, 20, gen)
    U = uc.INPUT_BOX.sample(20, gen)
    np.testing.assert_allclose(uc.prior_model()(X, U), uc.true_model()(X, U, np.zeros((20, 3))))


def test_disturbance_adds_to_derivative_held_over_step():
    """Straight driving (omega = 0, w3 = 0): x moves by (v sin x3 + w1, v cos x3 + w2) dt exactly."""
    x = np.array([[0.2, -0.1, 0.7]])
    u = np.array([[0.9, 0.0]])
    w = np.array([[0.3, 0.05, 0.0]])
    y = uc.true_model()(x, u, w)
    expected = x + uc.DT * np.array([[0.9 * np.sin(0.7) + 0.3, 0.9 * np.cos(0.7) + 0.05, 0.0]])
    np.testing.assert_allclose(y, expected, atol=1e-12)


def test_rk4_matches_accurate_integration():
    x = np.array([[0.0, 0.0, 0.3]])
    u = np.array([[1.2, 8.0]])
    w = np.array([[0.1, 0.2, 0.05]])
    # exact solution: x3(t) = x3 + (u2 + w3) t, integrate sin/cos in closed form
    r = u[0, 1] + w[0, 2]
    T = uc.DT
    th = x[0, 2]
    x1 = u[0, 0] * (np.cos(th) - np.cos(th + r * T)) / r + w[0, 0] * T
    x2 = u[0, 0] * (np.sin(th + r * T) - np.sin(th)) / r + w[0, 1] * T
    y = uc.true_model()(x, u, w)[0]
    np.testing.assert_allclose(y, [x1, x2, th + r * T], atol=5e-5)


def test_disturbance_distribution():
    draws = uc.sample_disturbances(np.random.default_rng(1), 20000)
    assert draws.shape == (20000, 3) and np.all(draws >= 0)
    np.testing.assert_allclose(draws.mean(axis=0), 0.1, rtol=0.03)
    np.testing.assert_allclose(draws.std(axis=0), 0.1, rtol=0.05)  # exponential: std = mean
    assert uc.disturbance(np.random.default_rng(0)).shape == (3,)


def test_mean_model_is_close_to_monte_carlo_mean():
    x = np.array([0.1, 0.2, 0.4])
    u = np.array([1.0, 5.0])
    W = uc.sample_disturbances(np.random.default_rng(2), 40000)
    mc = uc.true_model()(np.repeat(x[None], len(W), 0), u[None], W).mean(axis=0)
    np.testing.assert_allclose(uc.mean_model()(x, u)[0], mc, atol=3e-4)


def test_data_actions_target():
    data = uc.sample_data(300, rng=3)
    assert data.X.shape == (300, 3) and data.U.shape == (300, 2) and data.Y.shape == (300, 3)
    assert np.all(data.X >= uc.STATE_LOW) and np.all(data.X <= uc.STATE_HIGH)
    assert np.all(uc.INPUT_BOX.contains(data.U))
    again = uc.sample_data(300, rng=3)
    np.testing.assert_array_equal(data.Y, again.Y)
    A = uc.action_set()
    assert A.actions.shape == (210, 2)
    np.testing.assert_allclose(A.actions.min(axis=0), [0.2, -10.1])
    np.testing.assert_allclose(A.actions.max(axis=0), [1.2, 10.1])
    z = uc.target()
    assert z.shape == (60, 2)
    np.testing.assert_allclose(uc.tri([-1.0, -0.5, 0.0, 0.5, 1.0, 2.0, 3.0]), [0.5, 0.0, -0.5, 0.0, 0.5, -0.5, 0.5])
    np.testing.assert_allclose(z[0], [-1.0, 0.5])
    outside = np.flatnonzero(np.abs(z[:, 0]) > 1.2 + 1e-9)
    assert outside[0] == 23  # leaves the data region after about 22 steps


def test_tracking_error():
    states = np.zeros((3, 3))
    ref = np.array([[1.0, 0.0], [0.0, 2.0]])
    assert uc.tracking_error(states, ref) == pytest.approx(5.0)
    with pytest.raises(pk.ShapeError, match="expected shapes"):
        uc.tracking_error(states, ref[:1])


@pytest.mark.slow
def test_paper_claims_on_one_seed():
    """PIKE (M=500) tracks within a small factor of the oracle; data-driven (M=500) is clearly worse."""
    data = uc.sample_data(500, rng=0)
    cost, A, ref = pk.TrackingCost([0, 1]), uc.action_set(), uc.target()
    pike = pk.KernelEmbedding(prior=uc.prior_model(), kernel=pk.GaussianKernel(0.75), regularization="loo").fit(data.X, data.U, data.Y)
    dd = pk.KernelEmbedding(kernel=pk.GaussianKernel(0.75), regularization="loo").fit(data.X, data.U, data.Y)
    errors = {}
    for name, ctrl in {
        "pike": pk.ActionSetController(pike, actions=A, cost=cost),
        "dd": pk.ActionSetController(dd, actions=A, cost=cost),
        "oracle": pk.greedy_controller(uc.mean_model(), actions=A, cost=cost),
    }.items():
        res = pk.simulate(uc.true_model(), ctrl, uc.X0, 60, reference=ref, disturbance=uc.disturbance, rng=1)
        errors[name] = uc.tracking_error(res.states, ref)
    assert errors["pike"] < 3 * errors["oracle"]
    assert errors["dd"] > 5 * errors["pike"]


def test_tracking_error_of_a_simulation_result_is_the_sum_of_its_per_step_errors():
    plant = uc.true_model()
    greedy = pk.greedy_controller(uc.prior_model(), actions=uc.action_set((3, 5)), cost=pk.TrackingCost([0, 1]))
    ref = uc.target(6)
    res = pk.simulate(plant, greedy, uc.X0, 6, reference=ref, disturbance=uc.disturbance, rng=0)
    independent = sum(float(np.sum((res.states[k + 1, :2] - ref[k]) ** 2)) for k in range(6))
    assert uc.tracking_error(res) == pytest.approx(independent, rel=1e-12)
    assert uc.tracking_error(res.states, ref) == pytest.approx(independent, rel=1e-12)
    with pytest.raises(TypeError, match="no reference"):
        uc.tracking_error(res, ref)
