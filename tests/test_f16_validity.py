"""F-16 states that leave the model: flagged and frozen, never returned as valid (issue 10).

The validity reasons of :data:`pikempc.models.f16.INVALID_REASONS` with the thresholds of
:data:`pikempc.models.f16.VALIDITY_LIMITS`, in the batched RK4 simulator and in ``simulate_accurate``,
and the guards of the accurate simulator (non-finite derivative, wall-clock budget).
"""

import time

import numpy as np
import pytest

import pikempc.models.f16 as f16

BIT = {name: bit for bit, name in f16.INVALID_REASONS.items()}


@pytest.fixture(scope="module")
def sim():
    return f16.ClosedLoopSimulator(dt=0.01)


@pytest.fixture(scope="module")
def x0():
    return f16.sample_initial_conditions(1, 0)[0]


def _with(x0, **kw):
    x = np.array(x0, dtype=float)
    for name, value in kw.items():
        x[list(f16.STATE_NAMES).index(name)] = value
    return x


def test_reasons_and_limits_are_documented():
    assert f16.INVALID_REASONS[16] == "theta near +-90 deg"
    assert f16.INVALID_REASONS[32] == "engine power outside [0, 100]"
    assert f16.INVALID_REASONS[64] == "alpha or beta beyond the aero tables"
    assert f16.INVALID_REASONS[128] == "wall-clock budget exceeded"
    assert f16.VALIDITY_LIMITS["cos_theta_min"] == 1e-3
    assert f16.VALIDITY_LIMITS["power"] == (0.0, 100.0)
    # the table ranges are the breakpoint ranges of the aerodynamic tables
    bp = f16.load_data()["aero"]["breakpoints"]
    assert f16.VALIDITY_LIMITS["alpha_deg"] == (min(bp["alpha_deg"]), max(bp["alpha_deg"]))
    assert f16.VALIDITY_LIMITS["beta_abs_deg"] == max(bp["beta_abs_deg"]) == max(bp["beta_deg"])


def test_validity_bits_thresholds(x0):
    cases = [
        ({}, 0),
        ({"theta": np.pi / 2}, 16), ({"theta": -np.pi / 2}, 16),
        ({"theta": np.arccos(2e-3)}, 0), ({"theta": np.arccos(5e-4)}, 16),
        ({"pow": 100.0}, 0), ({"pow": 0.0}, 0), ({"pow": 100.5}, 32), ({"pow": -0.5}, 32),
        ({"alpha": np.radians(45.0)}, 0), ({"alpha": np.radians(45.5)}, 64), ({"alpha": np.radians(-10.5)}, 64),
        ({"beta": np.radians(-29.9)}, 0), ({"beta": np.radians(30.5)}, 64), ({"beta": np.radians(-31)}, 64),
        ({"alpha": np.radians(100)}, 8 | 64),
        ({"vt": 0.0}, 4), ({"vt": np.nan}, 1),
    ]
    xs = np.stack([_with(x0, **kw) for kw, _ in cases], axis=1)
    np.testing.assert_array_equal(f16.validity_bits(xs, (50.0, 2500.0)), [bits for _, bits in cases])


def test_theta_at_pi_over_2_is_flagged_and_frozen(sim, x0):
    # the reproduction: started at theta = pi/2 the step gave phi, psi ~ 7e12 rad, status 0
    xs = np.stack([_with(x0, theta=np.pi / 2), x0])
    res = sim.simulate(xs, 300)
    assert res.status[0] == 16 and res.status[1] == 0
    assert res.first_invalid_time[0] == 0.0 and np.isnan(res.first_invalid_time[1])
    assert not res.valid[0] and res.valid[1]
    np.testing.assert_array_equal(res.states[0], np.broadcast_to(np.r_[xs[0], 0, 0, 0], res.states[0].shape))
    assert res.invalid_counts()["theta near +-90 deg"] == 1


@pytest.mark.parametrize("kw, reason", [
    ({"pow": 120.0}, "engine power outside [0, 100]"),
    ({"pow": -5.0}, "engine power outside [0, 100]"),
    ({"alpha": np.radians(50.0)}, "alpha or beta beyond the aero tables"),
    ({"beta": np.radians(-35.0)}, "alpha or beta beyond the aero tables"),
])
def test_initial_states_outside_the_model(sim, x0, kw, reason):
    res = sim.simulate(_with(x0, **kw)[None], 20)
    assert res.status[0] == BIT[reason] and res.first_invalid_time[0] == 0.0
    assert np.all(res.states[0] == res.states[0, 0])


def test_leaving_during_the_run_freezes_at_the_last_valid_state(sim, x0):
    # pitched up to 89.5 deg and pitching up further: theta crosses the margin within a few steps
    x = _with(x0, theta=np.radians(89.5), q=1.0, phi=0.0)
    res = sim.simulate(x[None], 200)
    assert res.status[0] & 16, res.status
    t_bad = res.first_invalid_time[0]
    assert 0.0 < t_bad < 0.2
    k = int(round(t_bad / sim.dt))
    assert np.all(np.cos(res.states[0, :k, 4]) >= f16.VALIDITY_LIMITS["cos_theta_min"])
    np.testing.assert_array_equal(res.states[0, k:], np.broadcast_to(res.states[0, k - 1], res.states[0, k:].shape))
    assert np.all(np.abs(res.states[0, :, 3]) < 10) and np.all(np.abs(res.states[0, :, 5]) < 10)  # phi, psi


def test_valid_box_runs_stay_valid(sim):
    res = sim.simulate(f16.sample_initial_conditions(50, 1), 1500)
    assert np.all(res.valid), res.invalid_counts()


# ---- the accurate simulator -------------------------------------------------------------------


def test_accurate_vt_zero_returns_quickly_flagged(x0):
    # vt = 0 made simulate_accurate hang (> 120 s) in solve_ivp on a NaN derivative (alpha_dot = 0/0)
    x = _with(x0, vt=0.0)
    t = time.perf_counter()
    res = f16.simulate_accurate(x, 5.0)
    assert time.perf_counter() - t < 5.0
    assert res.status[0] == BIT["airspeed out of range"] and res.first_invalid_time[0] == 0.0
    # with the airspeed band opened, the state reaches the integrator: the non-finite derivative stops it
    t = time.perf_counter()
    res = f16.simulate_accurate(x, 5.0, vt_range=(-np.inf, np.inf))
    assert time.perf_counter() - t < 5.0
    assert res.status[0] == BIT["non-finite state"] and res.first_invalid_time[0] == 0.0
    assert res.states.shape == (1, 151, 16) and np.all(np.isfinite(res.states))
    np.testing.assert_array_equal(res.states[0], np.broadcast_to(np.r_[x, 0, 0, 0], (151, 16)))


def test_accurate_wall_clock_budget(x0):
    t = time.perf_counter()
    res = f16.simulate_accurate(x0, 15.0, time_budget_s=0.2)
    assert time.perf_counter() - t < 3.0
    assert res.status[0] == BIT["wall-clock budget exceeded"]
    assert 0.0 <= res.first_invalid_time[0] < 15.0 and res.states.shape == (1, 451, 16)
    k = int(round(res.first_invalid_time[0] * 30))
    assert np.all(res.states[0, k:] == res.states[0, k])
    assert res.modes.shape == (1, 451)
    with pytest.raises(ValueError, match="time_budget_s: expected a positive number or None"):
        f16.simulate_accurate(x0, 1.0, time_budget_s=0)
    assert f16.simulate_accurate(x0, 0.2, time_budget_s=None).status[0] == 0


def test_accurate_theta_at_pi_over_2_is_flagged(x0):
    res = f16.simulate_accurate(_with(x0, theta=np.pi / 2), 2.0)
    assert res.status[0] == BIT["theta near +-90 deg"] and res.first_invalid_time[0] == 0.0
    assert np.all(res.states[0] == res.states[0, 0])


def test_accurate_catches_a_limit_crossed_between_samples(x0):
    # pitching over the top inside one 1/30 s interval: the adaptive integrator passes the
    # singularity (phi, psi flip by 180 deg) and no sample is near it; the event catches it.
    res = f16.simulate_accurate(_with(x0, theta=np.radians(89.5), q=1.0, phi=0.0), 1.0)
    assert res.status[0] == BIT["theta near +-90 deg"]
    assert res.first_invalid_time[0] == pytest.approx(1 / 30)
    assert np.all(res.states[0] == res.states[0, 0])


@pytest.mark.parametrize("kw, reason", [
    ({"pow": 101.0}, "engine power outside [0, 100]"),
    ({"alpha": np.radians(-12.0)}, "alpha or beta beyond the aero tables"),
    ({"beta": np.radians(31.0)}, "alpha or beta beyond the aero tables"),
])
def test_accurate_initial_states_outside_the_model(x0, kw, reason):
    res = f16.simulate_accurate(_with(x0, **kw), 1.0)
    assert res.status[0] == BIT[reason] and res.first_invalid_time[0] == 0.0


def test_accurate_valid_run_stays_valid(x0):
    res = f16.simulate_accurate(x0, 3.0, rtol=1e-8, atol=1e-8)
    assert res.status[0] == 0 and np.isnan(res.first_invalid_time[0])
