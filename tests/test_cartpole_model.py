"""The ready cart-pole model (pikempc.models.cartpole): dynamics, prior, data, starts."""

from __future__ import annotations

import numpy as np
import pytest

import pikempc as pk
from pikempc.models import cartpole as cp


def test_push_from_rest_accelerates_the_cart_by_F_over_M_and_tips_the_pole_back():
    f = cp.continuous_model().function
    xdot = np.asarray(f(0.0, [0.0, 0.0, 0.0, 0.0], [2.0], [0.0])).ravel()
    M, l = cp.TRUE["M"], cp.TRUE["l"]
    np.testing.assert_allclose(xdot, [0.0, 2.0 / M, 0.0, -2.0 / (l * M)], rtol=1e-12)


def test_upright_is_an_unstable_equilibrium_of_both_models_and_the_prior_is_wrong():
    for model in (cp.true_model(), cp.prior_model()):
        np.testing.assert_allclose(model(np.zeros(4), np.zeros(1))[0], np.zeros(4), atol=1e-15)
        A, _, _ = pk.linearize(model, np.zeros(4), np.zeros(1))
        assert np.max(np.abs(np.linalg.eigvals(A))) > 1.0
    x, u = np.array([[0.1, 0.5, 0.2, -0.3]]), np.array([[3.0]])
    assert np.max(np.abs(cp.true_model()(x, u) - cp.prior_model()(x, u))) > 1e-2
    np.testing.assert_array_equal(cp.mean_model()(x, u), cp.true_model()(x, u))


def test_data_and_starts():
    data = cp.sample_data(50, rng=0)
    assert data.X.shape == (50, 4) and data.U.shape == (50, 1) and data.Y.shape == (50, 4)
    assert np.all(cp.INPUT_BOX.contains(data.U)) and np.all(np.abs(data.X) <= cp.STATE_HIGH)
    for seed in range(5):
        x0 = cp.initial_state(seed)
        assert 0.2 <= abs(x0[0]) <= 0.3 and 0.1 <= abs(x0[2]) <= 0.2 and np.sign(x0[0]) == np.sign(x0[2])
    np.testing.assert_array_equal(cp.initial_state(3), cp.initial_state(3))


def test_bad_parameters():
    with pytest.raises(pk.ValidationError, match=r"params: expected finite"):
        cp.continuous_model({**cp.TRUE, "M": 0.0})
    with pytest.raises(pk.ValidationError, match=r"params: expected finite"):
        cp.continuous_model({"M": 1.0})
