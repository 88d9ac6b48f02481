"""examples/unicycle_obstacle.py: both forms and the Monte Carlo calibration of the collision probability (slow)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.slow
def test_obstacle_reports_calibration_for_both_forms(tmp_path):
    env = dict(os.environ, MPLBACKEND="Agg")
    proc = subprocess.run(
        [sys.executable, str(ROOT / "examples" / "unicycle_obstacle.py"), "--out", str(tmp_path), "--quick", "--seed", "2"],
        cwd=ROOT, env=env, capture_output=True, text=True, timeout=900,
    )
    assert proc.returncode == 0, proc.stderr
    data = json.loads((tmp_path / "unicycle_obstacle.json").read_text())
    assert data["forms"] == ["residual", "paper"] and data["runs_form"] == "residual"
    assert {r["form"] for r in data["runs"]} == {"residual"} and {r["form"] for r in data["runs_paper_form"]} == {"paper"}
    assert {r["method"] for r in data["runs_paper_form"]} == {"action_set_lp", "action_set_lp_feasible", "mpc"}
    for r in data["all_seeds"]:
        cal = r["calibration"]
        pairs = np.array(cal["pairs"])
        assert cal["n_draws"] >= 2000
        assert pairs.shape == (data["n_steps"], 2)
        np.testing.assert_allclose(pairs[:, 0], r["embedded_collision_probability"])
        np.testing.assert_allclose(pairs[:, 1], r["monte_carlo_collision_probability"])
        assert np.all((pairs[:, 1] >= 0) & (pairs[:, 1] <= 1))
        err = np.abs(pairs[:, 0] - pairs[:, 1])
        assert cal["mean_abs_error"] == pytest.approx(err.mean()) and cal["max_abs_error"] == pytest.approx(err.max())
    for form in data["forms"]:
        assert set(data["calibration_summary"][form]) == {"action_set_lp", "action_set_lp_feasible", "mpc"}
        assert all(isinstance(c, bool) for c in data["lp_entered_disk"][form])
