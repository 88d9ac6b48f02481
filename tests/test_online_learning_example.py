"""The online-learning example's JSON contract (slow: runs examples/online_learning.py in --quick mode)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.slow
def test_online_learning_quick_writes_the_contract(tmp_path):
    env = dict(os.environ, MPLBACKEND="Agg")
    proc = subprocess.run(
        [sys.executable, str(ROOT / "examples" / "online_learning.py"), "--out", str(tmp_path), "--quick", "--seed", "1"],
        cwd=ROOT, env=env, capture_output=True, text=True, timeout=600,
    )
    assert proc.returncode == 0, proc.stderr
    data = json.loads((tmp_path / "online_learning.json").read_text())
    assert (tmp_path / "online_learning.png").stat().st_size > 0
    assert data["quick"] and data["seeds"] == 2 and data["laps"] == 3 and data["steps_per_lap"] == 60
    runs = {r["method"]: r for r in data["runs"]}
    assert set(runs) == {"pike_online", "pike_online_low_rank", "pike_offline", "prior", "oracle"}
    for r in runs.values():
        assert [x["lap"] for x in r["tracking_error_per_lap"]] == [1, 2, 3]
        for x in r["tracking_error_per_lap"]:
            assert len(x["per_seed"]) == 2 and 0 < x["min"] <= x["median"] <= x["max"]
    hyper = data["hyperparameters"]
    assert hyper["regularization"] > 0 and hyper["state_length_scale"] > 0 and hyper["input_length_scale"] > 0
    # PIKE learning online beats its prior on every lap and seed (by about 4-10x in the measured runs)
    for online, prior in zip(runs["pike_online"]["tracking_error_per_lap"], runs["prior"]["tracking_error_per_lap"]):
        assert max(online["per_seed"]) < min(prior["per_seed"])
    assert {"prior", "oracle"} <= set(data["ratios"]["pike_online"])
    timing = data["timing"]
    assert timing["at_most_samples"] == 180
    assert 0 < timing["online_update_plus_control_s"]["median"] and 0 < timing["refit_plus_control_s"]["median"]
    assert [b["lap"] for b in timing["by_lap"]] == [1, 2, 3]
    assert data["update_vs_refit_max_prediction_difference"] < 1e-8
    assert len(data["low_rank_features_end_of_lap"]) == 6
