"""The MPC examples honour their JSON contracts (slow: they run the examples in quick mode)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def run_example(name: str, out: Path) -> None:
    env = dict(os.environ, MPLBACKEND="Agg")
    subprocess.run([sys.executable, str(ROOT / "examples" / name), "--out", str(out), "--quick", "--seed", "1"], check=True, env=env, cwd=ROOT, timeout=900)


@pytest.mark.slow
def test_unicycle_mpc_contract(tmp_path):
    run_example("unicycle_mpc.py", tmp_path)
    data = json.loads((tmp_path / "unicycle_mpc.json").read_text())
    runs = {(r["method"], r["horizon"]): r for r in data["runs"]}
    assert set(runs) == {("action_set", 1), ("mpc", 1), ("mpc", 5), ("mpc", 10)}
    for r in runs.values():
        assert r["tracking_error"]["median"] >= 0 and r["step_time_s"]["median"] > 0
        assert r["step_time_s"]["max"] >= r["step_time_s"]["median"]
    # looking ahead pays on this problem
    assert runs[("mpc", 10)]["tracking_error"]["median"] < runs[("action_set", 1)]["tracking_error"]["median"]
    assert (tmp_path / "unicycle_mpc.png").stat().st_size > 0


@pytest.mark.slow
def test_unicycle_obstacle_contract(tmp_path):
    run_example("unicycle_obstacle.py", tmp_path)
    data = json.loads((tmp_path / "unicycle_obstacle.json").read_text())
    methods = {r["method"]: r for r in data["runs"]}
    assert set(methods) == {"action_set_lp", "action_set_lp_feasible", "mpc"}
    delta = data["delta"]
    for r in methods.values():
        assert isinstance(r["goal_reached"], bool)
        assert isinstance(r["min_distance_to_obstacle"], float)
        assert isinstance(r["max_embedded_collision_probability"], float)
    lp, mpc = methods["action_set_lp"], methods["mpc"]
    # where the LP was feasible its policy meets delta in embedded probability
    for p, fallback in zip(lp["policy_embedded_collision_probability"], lp["fallback"]):
        assert fallback or p <= delta + 1e-7
    # with feasible mixing so does every applied action (a feasible gamma has a weighted action meeting delta)
    feasible = methods["action_set_lp_feasible"]
    for p, fallback in zip(feasible["embedded_collision_probability"], feasible["fallback"]):
        assert fallback or p <= delta + 1e-7
    # the NLP constrains the smoothed indicator; the smoothed probability meets delta at solved steps
    assert mpc["fallback_steps"] > 0 or mpc["max_smoothed_probability"] <= delta + 1e-6
    assert (tmp_path / "unicycle_obstacle.png").stat().st_size > 0


@pytest.mark.slow
def test_cartpole_mpc_contract(tmp_path):
    run_example("cartpole_mpc.py", tmp_path)
    data = json.loads((tmp_path / "cartpole_mpc.json").read_text())
    runs = {(r["model"], r["constraint"]): r for r in data["runs"]}
    assert set(runs) == {(m, c) for m in ("pike", "prior", "oracle") for c in ("exact_penalty", "hard")}
    n = len(data["seeds"])
    for r in runs.values():
        e = r["stabilisation_error"]
        assert e["min"] <= e["median"] <= e["max"] and len(e["per_seed"]) == n
        assert 0 <= r["closed_loop_cost"]["min"] <= r["closed_loop_cost"]["median"] <= r["closed_loop_cost"]["max"]
        assert r["max_violation"]["min"] >= 0 and r["max_predicted_violation"]["min"] >= 0
        assert isinstance(r["solver_failures"], int) and 0 <= r["stabilised"] <= n
        assert r["step_time_s"]["p99"] >= r["step_time_s"]["median"] > 0
    # the exact-penalty constraint never fails and stabilises the cart-pole with every model
    for m in ("pike", "prior", "oracle"):
        assert runs[(m, "exact_penalty")]["solver_failures"] == 0 and runs[(m, "exact_penalty")]["stabilised"] == n
    assert set(data["prediction_rmse"]) == {"pike", "prior", "oracle"}
    assert (tmp_path / "cartpole_mpc.png").stat().st_size > 0


@pytest.mark.slow
def test_benchmark_mpc_grid_contract(tmp_path):
    """``benchmark_mpc.py --quick --grid``: every grid point with compiled variants and the generated C's timing."""
    env = dict(os.environ, MPLBACKEND="Agg")
    # in tmp_path: CasADi's nlpsol JIT writes its temporary files into the working directory
    subprocess.run([sys.executable, str(ROOT / "examples" / "benchmark_mpc.py"), "--quick", "--grid", "--out", str(tmp_path)],
                   check=True, env=env, cwd=tmp_path, timeout=900)
    data = json.loads((tmp_path / "benchmark_mpc.json").read_text())
    assert [(g["M"], g["horizon"]) for g in data["grid"]] == [(100, 5), (100, 10)]
    for point in data["grid"]:
        solvers = point["solvers"]
        assert {"ipopt", "rti"} <= set(solvers)
        for name, s in solvers.items():
            assert s["step_time_s"]["median"] > 0 and len(point["times"][name]) > 0
            if s["compile"] and name[:-2] in solvers:
                assert s["speedup_vs_uncompiled"] > 0
            if "generated_c" in s:
                g = s["generated_c"]
                assert g["steps"] > 0 and g["median_step_s"] > 0 and g["max_input_difference"] < 1e-8
    assert (tmp_path / "benchmark_mpc.png").stat().st_size > 0
