"""Batched F-16 closed-loop simulation and the trajectory data set generator."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

import pikempc.models.f16 as f16
import pikempc as pk

MANIFEST = Path(__file__).resolve().parent / "data" / "f16_reference" / "manifest.json"  # a copy of ../shared/data/f16/reference


@pytest.fixture(scope="module")
def sim():
    return f16.ClosedLoopSimulator(dt=0.01)


def test_batch_equals_single_runs_and_params_per_trajectory(sim):
    x0 = f16.sample_initial_conditions(3, 1)
    params = np.vstack([f16.plant_parameters(r) for r in ("true", "tables", "gravity")])
    batch = sim.simulate(x0, 200, params=params)
    for i in range(3):
        single = sim.simulate(x0[i:i + 1], 200, params=params[i])
        np.testing.assert_array_equal(batch.states[i], single.states[0])
        assert batch.mode_switches[i] == single.mode_switches[0]
    assert not np.allclose(batch.states[0], batch.states[1])


def test_box_draws_reproduce_the_reference_initial_conditions():
    if not MANIFEST.exists():
        pytest.skip("reference manifest not available")
    runs = json.loads(MANIFEST.read_text())["runs"]
    want = np.array([runs[f"ref_c{i}_gcas_box.csv"]["x0_13"] for i in (1, 2, 3)])
    np.testing.assert_array_equal(f16.sample_initial_conditions(3, 16), want)


def test_rng_is_explicit_and_deterministic():
    a = f16.sample_initial_conditions(5, 3)
    b = f16.sample_initial_conditions(5, np.random.default_rng(3))
    np.testing.assert_array_equal(a, b)
    with pytest.raises(TypeError, match="rng: expected int"):
        f16.sample_initial_conditions(5, "seed")
    y = np.full((200, 50), -3.0)
    n1, n2 = f16.add_observation_noise(y, 7), f16.add_observation_noise(y, 7)
    np.testing.assert_array_equal(n1, n2)
    assert np.std((n1 - y) / 3.0) == pytest.approx(0.01, rel=0.05)
    np.testing.assert_array_equal(f16.add_observation_noise(np.zeros(4), 1), np.zeros(4))


def test_invalid_trajectories_are_reported_not_hidden(sim):
    # Started in standby, the box aircraft dives through 1000 ft before GCAS engages and ends
    # below ground (spec section 10).
    x0 = f16.sample_initial_conditions(2, 4)
    res = sim.simulate(x0, 1500, init_mode="standby")
    assert np.all(res.status & 2)
    assert np.all(res.first_invalid_time > 0) and np.all(res.first_invalid_time <= 15.0)
    assert res.invalid_counts()["altitude below zero"] == 2
    # A non-finite plant (NaN parameter) is flagged and frozen at its last finite state.
    bad = sim.simulate(x0, 5, params=np.array([[32.17, 32.17, 1.0, 0.0], [np.nan, 32.17, 1.0, 0.0]]))
    assert bad.status[0] == 0 and bad.status[1] & 1
    assert np.all(np.isfinite(bad.states)) and np.all(bad.states[1, -1] == x0[1].tolist() + [0, 0, 0])


def test_dataset_drops_and_counts_invalid_runs(tmp_path):
    ds = f16.generate_dataset(3, n_steps=1500, rng=4, init_mode="standby", cache_dir=False)
    assert ds.M == 0 and ds.n_requested == 3
    assert ds.dropped == {"non-finite state": 0, "altitude below zero": 3, "airspeed out of range": 0,
                          "alpha or beta beyond 90 deg": 0}


def test_dataset_noise_shapes_and_cache(tmp_path):
    ds = f16.generate_dataset(4, n_steps=50, rng=11, cache_dir=tmp_path)
    assert ds.y.shape == (4, 50, 13) and ds.flat().shape == (4, 650)
    np.testing.assert_allclose(ds.t, 0.01 * np.arange(1, 51))
    rel = (ds.y - ds.y_clean)[ds.y_clean != 0] / np.abs(ds.y_clean[ds.y_clean != 0])
    assert 0.007 < np.std(rel) < 0.013
    assert not ds.from_cache and len(list(tmp_path.glob("*.npz"))) == 1
    again = f16.generate_dataset(4, n_steps=50, rng=11, cache_dir=tmp_path)
    assert again.from_cache
    np.testing.assert_array_equal(again.y, ds.y)
    other = f16.generate_dataset(4, n_steps=50, rng=12, cache_dir=tmp_path)
    assert not other.from_cache and len(list(tmp_path.glob("*.npz"))) == 2
    # the noise-free record is the closed loop from x0
    sim = f16.ClosedLoopSimulator(dt=0.01)
    np.testing.assert_array_equal(sim.simulate(ds.x0, 50).states[:, 1:, :13], ds.y_clean)


def test_argument_errors(sim):
    with pytest.raises(ValueError, match="x0: expected shape"):
        sim.simulate(np.zeros((2, 5)), 10)
    with pytest.raises(ValueError, match="n_steps"):
        sim.simulate(np.zeros((1, 13)), 0)
    with pytest.raises(ValueError, match="mode: expected one of"):
        sim.simulate(f16.sample_initial_conditions(1, 0), 10, init_mode="cruise")
    with pytest.raises(TypeError, match="gains"):
        f16.ClosedLoopSimulator(gains="reference")


def test_errors_are_pikempc_errors(sim):
    with pytest.raises(pk.ShapeError, match=r"x0: expected shape \(n_traj, 13\)"):
        sim.simulate(np.zeros((2, 5)), 10)
    with pytest.raises(pk.NonFiniteError, match="x0: expected finite"):
        sim.simulate(np.full((1, 13), np.nan), 10)
    with pytest.raises(pk.ShapeError, match=r"params: expected shape \(4,\) or \(2, 4\), got \(2, 5\)"):
        sim.parameters(np.zeros((2, 5)), 2)
    with pytest.raises(pk.ValidationError, match="mode: expected one of"):
        sim.simulate(f16.sample_initial_conditions(1, 0), 10, init_mode="cruise")
    with pytest.raises(pk.ValidationError, match="reading: expected one of"):
        f16.plant_parameters("halved")
    with pytest.raises(pk.ShapeError, match=r"K: expected shape \(3, 8\)"):
        f16.LqrGains(K=np.zeros((2, 8)), alpha_eq=0.0, u_eq=np.zeros(4))
    with pytest.raises(pk.ValidationError, match="simulator: expected dt=0.02"):
        f16.generate_dataset(2, n_steps=2, dt=0.02, simulator=sim, cache_dir=False)
