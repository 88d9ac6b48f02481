"""The large-data benchmark's JSON contract (slow: runs examples/benchmark_large.py in --quick mode)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.slow
def test_benchmark_large_quick_writes_the_contract(tmp_path):
    env = dict(os.environ, MPLBACKEND="Agg")
    proc = subprocess.run(
        [sys.executable, str(ROOT / "examples" / "benchmark_large.py"), "--out", str(tmp_path), "--quick"],
        cwd=ROOT, env=env, capture_output=True, text=True, timeout=900,
    )
    assert proc.returncode == 0, proc.stderr
    data = json.loads((tmp_path / "benchmark_large.json").read_text())
    assert data["quick"]
    scaling = data["fit_scaling"]
    assert {(r["M"], r["rank"]) for r in scaling} == {(5000, None), (10000, None), (10000, 100), (50000, 100), (10000, 500), (50000, 500)}
    for r in scaling:
        assert "skipped" in r or (r["fit_s"] > 0 and r["peak_rss_mb"] >= r["baseline_rss_mb"] > 0)
    assert all("fit_s" in r for r in scaling if r["rank"] is not None)  # the quick low-rank fits are well inside the guard
    acc = {(a["M"], a["pike"]): a for a in data["accuracy"]}
    assert set(acc) == {(5000, False), (5000, True)}
    greedy = acc[(5000, False)]["greedy_pool_4r_rank_500"]
    assert greedy["rmse_vs_mean_model"] > 0 and greedy["rms_difference_to_exact"] > 0
    for a in acc.values():
        rows = {r["rank"]: r for r in a["rows"]}
        assert set(rows) == {None, 100, 500}
        assert rows[None]["rms_difference_to_exact"] == 0
        assert all(r["rmse_vs_mean_model"] > 0 and r["rmse_vs_observed"] > 0 for r in rows.values())
    curve = data["spring_mass_damper"]["curve"]
    assert [(c["M"], c["rank"]) for c in curve] == [(2000, None), (5000, None), (5000, 500), (10000, 500), (20000, 500)]
    for c in curve:
        for key in ("pike", "data_driven", "prior"):
            assert c[key]["q1"] <= c[key]["median"] <= c[key]["q3"]
    for path in ("paper_path", "in_region_path"):
        for key in ("exact", "rank_500", "pike_exact", "pike_rank_500"):
            runs = data["control_loop"][path][key]["runs"]
            assert len(runs) == 2 and all(r["loop_s"] > 0 and r["tracking_error"] > 0 for r in runs)
    for key in ("data_driven", "pike"):
        u = data["online_update"][key]
        assert u["update_s"] > 0 and u["refit_s"] > 0 and u["max_prediction_difference"] < 1e-8
        assert 0 < u["triangular_pass_s"] < u["update_s"] and len(u["update_all_s"]) == 20
    breakdown = data["control_loop"]["fit_breakdown_rank_500"]
    assert breakdown["pool_is_all_samples"] and breakdown["n_landmarks"] == 500 and breakdown["landmarks_randomly_pivoted_cholesky_s"] < breakdown["fit_s"]
    assert data["goals"] and all(g["holds"] in (True, False, None) for g in data["goals"])
