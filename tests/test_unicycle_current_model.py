"""The unicycle's uniform current (models/unicycle.py, ``current=``): fast checks of the plant, oracle and data."""

from __future__ import annotations

import numpy as np
import pytest

import pikempc as pk
from pikempc.models import unicycle as uc


def test_current_adds_to_x1_derivative_held_over_step():
    """Straight driving (omega = 0, w3 = 0): x1 moves by (v sin x3 + current + w1) dt exactly."""
    x = np.array([[0.2, -0.1, 0.7]])
    u = np.array([[0.9, 0.0]])
    w = np.array([[0.3, 0.05, 0.0]])
    y = uc.true_model(current=uc.CURRENT)(x, u, w)
    expected = x + uc.DT * np.array([[0.9 * np.sin(0.7) + uc.CURRENT + 0.3, 0.9 * np.cos(0.7) + 0.05, 0.0]])
    np.testing.assert_allclose(y, expected, atol=1e-12)


def test_current_is_a_constant_shift_of_w1():
    """Anywhere (turning too): the current enters exactly as a constant added to w1."""
    gen = np.random.default_rng(4)
    X = pk.uniform_box(uc.STATE_LOW, uc.STATE_HIGH, 30, gen)
    U = uc.INPUT_BOX.sample(30, gen)
    W = uc.sample_disturbances(gen, 30)
    shifted = W + np.array([-0.5, 0.0, 0.0])
    np.testing.assert_allclose(uc.true_model(current=-0.5)(X, U, W), uc.true_model()(X, U, shifted), atol=1e-12)
    assert uc.true_model(current=-0.5).n_parameters == uc.true_model().n_parameters == 3


def test_default_current_is_the_paper_plant():
    gen = np.random.default_rng(5)
    X = pk.uniform_box(uc.STATE_LOW, uc.STATE_HIGH, 10, gen)
    U = uc.INPUT_BOX.sample(10, gen)
    W = uc.sample_disturbances(gen, 10)
    np.testing.assert_array_equal(uc.true_model(current=0.0)(X, U, W), uc.true_model()(X, U, W))
    a, b = uc.sample_data(40, rng=7), uc.sample_data(40, rng=7, current=0.0)
    for A, B in ((a.X, b.X), (a.U, b.U), (a.Y, b.Y)):
        np.testing.assert_array_equal(A, B)


def test_mean_model_with_current_matches_monte_carlo_and_prior_differs():
    x = np.array([0.1, 0.2, 0.4])
    u = np.array([1.0, 5.0])
    W = uc.sample_disturbances(np.random.default_rng(2), 40000)
    plant = uc.true_model(current=uc.CURRENT)
    mc = plant(np.repeat(x[None], len(W), 0), u[None], W).mean(axis=0)
    np.testing.assert_allclose(uc.mean_model(current=uc.CURRENT)(x, u)[0], mc, atol=3e-4)
    # the prior knows neither the disturbance nor the current: it is off by (current + 0.1) dt in x1
    gap = mc - uc.prior_model()(x, u)[0]
    np.testing.assert_allclose(gap[0], (uc.CURRENT + uc.DISTURBANCE_SCALE) * uc.DT, atol=3e-4)


def test_sample_data_with_current_and_region():
    low, high = np.array([-1.2, -1.2, -np.pi]), np.array([5.2, 1.2, np.pi])
    data = uc.sample_data(400, rng=3, current=uc.CURRENT, low=low, high=high)
    assert data.X.shape == (400, 3) and data.Y.shape == (400, 3)
    assert np.all(data.X >= low) and np.all(data.X <= high) and data.X[:, 0].max() > 4.0
    # the residual of x1 against the prior averages (current + 0.1) dt
    residual = data.Y - uc.prior_model()(data.X, data.U)
    assert abs(residual[:, 0].mean() - (uc.CURRENT + 0.1) * uc.DT) < 3e-3


@pytest.mark.parametrize("current", [np.nan, np.inf])
def test_bad_current(current):
    with pytest.raises(ValueError, match="current"):
        uc.true_model(current=current)


def test_bad_region():
    with pytest.raises(ValueError, match="low, high"):
        uc.sample_data(5, rng=0, low=[0.0, 0.0], high=[1.0, 1.0])
    with pytest.raises(ValueError, match="low, high"):
        uc.sample_data(5, rng=0, low=[1.0, 0.0, 0.0], high=[0.0, 1.0, 1.0])
