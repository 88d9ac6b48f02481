"""examples/unicycle_current.py: its JSON contract (slow: runs the example in --quick mode) and its figure function."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from conftest import assert_executors_agree

import pikempc as pk
from pikempc.models import unicycle as uc

ROOT = Path(__file__).resolve().parents[1]
METHODS = {"pike", "pike_continuous", "pike_mpc", "prior", "oracle", "data_driven"}


def test_plot_tracking_comparison_draws_runs_and_seed_ranges():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from pikempc.plotting import plot_tracking_comparison

    ref = uc.target(6)
    ctrl = pk.greedy_controller(uc.prior_model(), actions=uc.action_set((3, 5)), cost=pk.TrackingCost([0, 1]))
    res = pk.simulate(uc.true_model(current=uc.CURRENT), ctrl, uc.X0, 6, reference=ref, disturbance=uc.disturbance, rng=0)
    fig = plot_tracking_comparison({"prior": res}, ref, {"prior": [0.1, 0.2, 0.4], "other": [1.0, 3.0]}, data=np.zeros((4, 3)), region=(-1, 1, -1, 1), title="t")
    ax, ax_e = fig.axes[:2]
    assert [t.get_text() for t in ax_e.get_yticklabels()] == ["prior", "other"]
    assert ax_e.get_xscale() == "log"
    assert any(line.get_label() == "prior" and np.allclose(line.get_xydata(), res.states[:, :2]) for line in ax.get_lines())
    plt.close(fig)


@pytest.mark.slow
def test_example_quick_writes_the_contract(tmp_path):
    env = dict(os.environ, MPLBACKEND="Agg")
    proc = subprocess.run(
        [sys.executable, str(ROOT / "examples" / "unicycle_current.py"), "--out", str(tmp_path), "--quick", "--seed", "2"],
        cwd=ROOT, env=env, capture_output=True, text=True, timeout=900,
    )
    assert proc.returncode == 0, proc.stderr
    data = json.loads((tmp_path / "unicycle_current.json").read_text())
    assert (tmp_path / "unicycle_current.png").stat().st_size > 0
    runs = data["runs"]
    assert {r["method"] for r in runs} == METHODS
    keys = {(r["method"], r["form"], r["M"], r["sigma"]) for r in runs}
    assert keys >= {
        ("pike", "residual", 500, None), ("pike", "paper", 500, None), ("pike", "residual", 500, 0.75),
        ("prior", None, 0, None), ("oracle", None, 0, None),
        ("data_driven", None, 500, 0.75), ("data_driven", None, 500, 3.0), ("data_driven", None, 5000, 3.0), ("data_driven", None, 500, None),
        ("pike_continuous", "residual", 500, None), ("pike_mpc", "residual", 500, None),
    }
    for r in runs:
        E = r["tracking_error"]
        assert E["min"] <= E["median"] <= E["max"]
        assert len(E["per_seed"]) == len(r["seeds"]) >= 1
        assert 0 < r["step_time_s"]["median"] <= r["step_time_s"]["max"]
        if r["M"]:
            assert all(lam is not None and lam > 0 for lam in r["regularization"])
        else:
            assert r["regularization"] == [None] * len(r["seeds"])
    by = {(r["method"], r["form"], r["M"], r["sigma"]): r["tracking_error"]["median"] for r in runs}
    # the oracle knows the current: it tracks better than the prior, which does not
    assert by[("oracle", None, 0, None)] < by[("prior", None, 0, None)]
    crit = data["success_criterion"]
    assert isinstance(crit["holds"], bool) and crit["factor"] == 3.0
    assert {c["against"] for c in crit["checks"]} == {r["label"] for r in runs if r["method"] in ("prior", "data_driven")}


@pytest.mark.slow
def test_serial_and_process_executors_write_the_same_json(tmp_path):
    assert_executors_agree("unicycle_current", tmp_path, seed=2)
