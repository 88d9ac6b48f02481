"""Trim, linearisation and LQR design of the F-16 inner loop (spec section 17)."""

from __future__ import annotations

import numpy as np
import pytest

import pikempc.models.f16 as f16


def test_trim_matches_the_published_equilibrium():
    trim = f16.trim_wings_level(502.0, 1000.0)
    eq = f16.load_data()["low_level_controller"]["v1_branch_equilibrium_full_precision"]
    assert trim.x[1] == pytest.approx(eq["xequil_alpha_theta"], rel=1e-6)
    assert trim.x[4] == trim.x[1]
    assert trim.x[12] == pytest.approx(eq["xequil_pow"], rel=1e-6)
    assert trim.u[0] == pytest.approx(eq["uequil_throttle"], rel=1e-6)
    assert trim.u[1] == pytest.approx(eq["uequil_elevator_deg"], rel=1e-6)
    residual = np.delete(trim.residual, 9)  # pn_dot = vt
    assert np.max(np.abs(residual)) < 1e-9


def test_linearization_matches_finite_differences_at_trim():
    trim = f16.trim_wings_level()
    lin = f16.linearize(trim.x, trim.u)
    f, p = f16.plant_function(), f16.plant_parameters()
    for k, h in [(1, 1e-6), (7, 1e-6), (0, 1e-3)]:
        dx = np.zeros(13)
        dx[k] = h
        fd = (np.asarray(f(0, trim.x + dx, trim.u, p).full()) - np.asarray(f(0, trim.x - dx, trim.u, p).full())).ravel() / (2 * h)
        np.testing.assert_allclose(lin.A[:, k], fd, rtol=1e-5, atol=1e-6)
    assert lin.B.shape == (13, 4) and lin.C.shape == (2, 13) and lin.D.shape == (2, 4)


def test_designed_gains_match_json_gains_within_5_percent():
    designed, ref = f16.design_gains(), f16.reference_gains()
    mask = ref.K != 0
    rel = np.abs(designed.K[mask] - ref.K[mask]) / np.abs(ref.K[mask])
    assert np.max(rel) < 0.05
    assert np.all(designed.K[~mask] == 0)
    assert designed.source == "designed"


def test_spec_lateral_weights_give_the_v1_branch_gains():
    """Spec 17's lateral weights (0,0,0,1200,3000) reproduce the v1 gains, not master's K_lat."""
    designed = f16.design_gains(q_lat=f16.Q_LAT_SPEC)
    llc = f16.load_data()["low_level_controller"]
    v1 = np.asarray(llc["v1_branch_K_lat_for_information"])
    assert np.max(np.abs(designed.K_lat - v1) / np.abs(v1)) < 0.01
    master = np.asarray(llc["K_lat"])
    assert np.max(np.abs(designed.K_lat - master) / np.abs(master)) > 0.5
    np.testing.assert_allclose(designed.K_long, np.asarray(llc["K_long"]), rtol=0.01)


def test_designed_gains_fly_the_gcas_scenario_like_the_reference_gains():
    ic = f16.load_data()["initial_conditions"]["gcas_example_master"]
    x0 = [ic[s] for s in f16.STATE_NAMES]
    ref = f16.simulate_accurate(x0, 3.51, rtol=1e-8, atol=1e-8)
    des = f16.simulate_accurate(x0, 3.51, gains=f16.design_gains(), rtol=1e-8, atol=1e-8)
    assert [m[1:] for m in des.mode_switches[0]] == [m[1:] for m in ref.mode_switches[0]]
    assert np.max(np.abs(des.states[0, :, 11] - ref.states[0, :, 11])) < 5.0  # ft


def test_gains_validation():
    with pytest.raises(ValueError, match="expected shape \\(3, 8\\)"):
        f16.LqrGains(K=np.zeros((2, 8)), alpha_eq=0.0, u_eq=np.zeros(4))
