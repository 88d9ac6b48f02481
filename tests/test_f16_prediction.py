"""The F-16 trajectory embedding: x0 -> whole closed-loop trajectory, and the example script."""

from __future__ import annotations

import importlib.util
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from conftest import assert_executors_agree

import pikempc.models.f16 as f16
import pikempc as pk

ROOT = Path(__file__).resolve().parents[1]


def load_example():
    spec = importlib.util.spec_from_file_location("f16_prediction_example", ROOT / "examples" / "f16_prediction.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module
    spec.loader.exec_module(module)
    return module


def _prior(sim, reading, n_steps):
    def prior(X, U):
        return sim.simulate(X, n_steps, params=reading).states[:, 1:, :13].reshape(len(X), -1)
    return prior


def test_perfect_prior_reproduces_true_trajectories_and_bad_prior_is_corrected():
    sim = f16.ClosedLoopSimulator(dt=0.01)
    n_steps = 40
    ds = f16.generate_dataset(30, n_steps=n_steps, rng=2, noise=0.0, cache_dir=False, simulator=sim)
    x_test = f16.sample_initial_conditions(5, 99)
    truth = sim.simulate(x_test, n_steps).states[:, 1:, :13].reshape(5, -1)
    perfect = pk.KernelEmbedding(prior=_prior(sim, "true", n_steps), kernel=pk.GaussianKernel(3.0),
                                 regularization=1e-6, standardize=True).fit(ds.x0, None, ds.flat())
    np.testing.assert_allclose(perfect.predict(x_test), truth, rtol=0, atol=1e-9)
    # with the primary prior, PIKE on noise-free data is closer to the truth than the prior itself
    prior = _prior(sim, "tables", n_steps)
    pike = pk.KernelEmbedding(prior=prior, kernel=pk.GaussianKernel(3.0), regularization=1e-6,
                              standardize=True).fit(ds.x0, None, ds.flat())
    err_pike = np.sqrt(np.mean((pike.predict(x_test) - truth) ** 2))
    err_prior = np.sqrt(np.mean((prior(x_test, None) - truth) ** 2))
    assert err_pike < 0.5 * err_prior


def test_study_tasks_rebuild_generate_dataset_and_one_batch_runs(tmp_path, monkeypatch):
    """Chunked simulation tasks (through a cached serial Study) give generate_dataset's data set and the one-batch runs."""
    ex = load_example()
    monkeypatch.setattr(ex, "CHUNK", 7)  # several chunks, one of them straddling samples and test set
    seed, M, n_test, n_steps = 5, 30, 4, 300
    configs = [c for c in ex.configurations([seed], M, n_test, n_steps) if c["plant"] in ("true", "literal")]
    assert len(configs) == 10 and configs[4] == {"seed": seed, "M": M, "n_test": n_test, "n_steps": n_steps,
                                                 "plant": "true", "start": 28, "stop": 34}
    study = pk.Study(ex.simulate_task, configurations=configs, name="f16_test")
    runs = ex.collect_runs(study.run(executor="serial", cache=tmp_path, progress=False).rows)
    again = ex.collect_runs(study.run(executor="serial", cache=tmp_path, progress=False).rows)  # from the JSON cache
    x_all = ex.initial_conditions(seed, M, n_test)
    sim = f16.ClosedLoopSimulator(dt=0.01)
    for plant in ("true", "literal"):
        batch = sim.simulate(x_all, n_steps, params=plant)
        states, status = runs[(seed, plant)]
        assert np.array_equal(states, batch.states[:, 1:, :13]) and np.array_equal(status, batch.status)
        assert all(np.array_equal(a, b) for a, b in zip(runs[(seed, plant)], again[(seed, plant)]))
    # the literal reading drops runs, so the drop logic is exercised too
    states, status = runs[(seed, "literal")]
    ours = ex.sample_dataset(seed, M, states[:M], status[:M])
    ref = f16.generate_dataset(M, n_steps=n_steps, rng=seed, noise=0.01, params="literal", cache_dir=False, simulator=sim)
    assert sum(ref.dropped.values()) > 0 and ours.dropped == ref.dropped and ours.n_requested == ref.n_requested
    for name in ("x0", "y", "y_clean", "t"):
        assert np.array_equal(getattr(ours, name), getattr(ref, name)), name


@pytest.mark.slow
def test_serial_and_process_executors_write_the_same_json(tmp_path):
    assert_executors_agree("f16_prediction", tmp_path, seed=3)


@pytest.mark.slow
def test_seeds_are_the_single_seed_runs_and_a_cached_rerun_simulates_nothing(tmp_path):
    env = dict(os.environ, MPLBACKEND="Agg")
    script, cache = str(ROOT / "examples" / "f16_prediction.py"), str(tmp_path / "cache")
    for out, extra in (("two", ["--seed", "3", "--seeds", "2"]), ("one", ["--seed", "4"])):
        subprocess.run([sys.executable, script, "--out", str(tmp_path / out), "--quick", "--cache", cache, *extra],
                       check=True, env=env, capture_output=True, text=True, timeout=900)
    two, one = (json.loads((tmp_path / o / "f16_prediction.json").read_text()) for o in ("two", "one"))
    assert two["seeds"] == 2 and two["data_seeds"] == [3, 4] and [r["seed"] for r in two["by_seed"]] == [3, 4]
    assert not two["dataset_from_cache"] and one["dataset_from_cache"]  # seed 4's runs were all in the cache
    assert two["by_seed"][1]["rmse"] == one["rmse"] and two["by_seed"][1]["claims_primary"] == one["claims_primary"]
    assert two["across_seeds"]["seeds"] == 2 and set(two["across_seeds"]["median_rmse"]) == {"pike", "data_driven", "prior"}


@pytest.mark.slow
def test_example_quick_writes_the_json_contract(tmp_path):
    env = dict(os.environ, MPLBACKEND="Agg")
    subprocess.run([sys.executable, str(ROOT / "examples" / "f16_prediction.py"), "--out", str(tmp_path), "--quick",
                    "--seed", "3"], check=True, env=env, capture_output=True, text=True, timeout=900)
    rep = json.loads((tmp_path / "f16_prediction.json").read_text())
    assert rep["M"] == 100 and rep["n_test"] == 20 and rep["dataset_time_s"] > 0 and not rep["dataset_from_cache"]
    assert rep["seeds"] == 1 and rep["execution"]["executor"] == "serial" and rep["execution"]["tasks"] == 10
    assert rep["by_seed"][0]["rmse"] == rep["rmse"] and rep["by_seed"][0]["seed"] == 3
    for method in ("pike", "data_driven", "prior"):
        assert set(rep["rmse"][method]) == set(f16.STATE_NAMES)
    assert set(rep["rmse_by_prior"]) == {"tables", "gravity", "tables+gravity", "literal"}
    for r in rep["rmse_by_prior"].values():
        assert isinstance(r["prior_diverged"], int) and set(r["pike"]) == set(f16.STATE_NAMES)
    assert len(list(tmp_path.glob("f16_prediction_*.png"))) == 5  # four readings + the sweep over M
    # data efficiency: nested subsets of the one sample, the largest M is the main run
    by_M = rep["rmse_by_M"]
    assert [r["M"] for r in by_M] == [25, 50, 100]
    for r in by_M:
        for method in ("pike", "data_driven", "prior"):
            assert set(r[method]) == set(f16.STATE_NAMES)
    assert by_M[-1]["pike"] == rep["rmse"]["pike"] and by_M[-1]["data_driven"] == rep["rmse"]["data_driven"]
    assert all(r["prior"] == rep["rmse"]["prior"] for r in by_M)
    assert (tmp_path / "f16_prediction_by_M.png").exists()
    # The measured claims for the primary ("tables") prior. At these settings (quick, seeds 0 to 3)
    # PIKE beats the data-driven embedding on h and psi by factors 1.7 to 5, and the prior on psi by
    # 1.3 to 2.2. It does NOT beat the prior on h (RMSE about 7-9 ft against 4-5 ft; the 1 % noise on
    # h is about 40 ft per sample, large next to the prior's error, with M = 100), nor on pow (the
    # prior's engine is exact), so neither is asserted.
    prim, claims = rep["rmse"], rep["claims_primary"]
    for s in ("h", "psi"):
        assert prim["pike"][s] < prim["data_driven"][s]
    assert claims["h_pike_below_data_driven"] and claims["psi_pike_below_data_driven"]
    assert prim["pike"]["psi"] < prim["prior"]["psi"] and claims["psi_pike_below_prior"]
