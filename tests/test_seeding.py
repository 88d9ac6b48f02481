"""The one action seeder of the continuous-u controller and the MPC."""

from __future__ import annotations

import casadi as ca
import numpy as np

import pikempc as pk
from pikempc.models import unicycle as uc
from pikempc.control.action_values import make_action_values
from pikempc.control.seeding import ActionSeeder


def test_seeder_ranks_finite_actions_with_the_exact_input_part():
    model = uc.mean_model()
    actions = uc.action_set((3, 4))
    values = make_action_values(model, actions=actions, cost=pk.TrackingCost([0, 1]))
    u, r = ca.SX.sym("u", 2), ca.SX.sym("reference", 2)
    input_part = ca.Function("l_u", [u, r], [0.5 * ca.sumsqr(u)])
    seeder = ActionSeeder(values, input_part)
    x, ref = np.array([0.1, -0.2, 0.3]), np.array([0.4, 0.1])
    best, J = seeder.best(x, ref, n=3)
    Y = model(np.repeat(x[None], len(actions), 0), actions.actions)
    expected = np.sum((Y[:, :2] - ref) ** 2, axis=1) + 0.5 * np.sum(actions.actions**2, axis=1)
    np.testing.assert_allclose(J, expected, rtol=1e-12)
    np.testing.assert_array_equal(best, np.argsort(expected, kind="stable")[:3])


def test_seeder_excludes_non_finite_actions():
    class Values:
        actions = np.zeros((4, 1))

        def values(self, x, reference, weights=None):
            return np.array([np.nan, 3.0, np.inf, 1.0])

    best, J = ActionSeeder(Values()).best(np.zeros(1), np.zeros(0), n=4)
    np.testing.assert_array_equal(best, [3, 1])
    assert ActionSeeder(type("V", (), {"actions": np.zeros((1, 1)), "values": lambda s, x, r, w=None: np.array([np.nan])})()).best(
        np.zeros(1), np.zeros(0)
    )[0].size == 0
