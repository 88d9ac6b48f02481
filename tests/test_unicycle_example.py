"""The unicycle tracking example's JSON contract (slow: runs the example in --quick mode)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from conftest import assert_executors_agree

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.slow
def test_example_quick_writes_the_contract(tmp_path):
    env = dict(os.environ, MPLBACKEND="Agg")
    proc = subprocess.run(
        [sys.executable, str(ROOT / "examples" / "unicycle_tracking.py"), "--out", str(tmp_path), "--quick", "--seed", "3"],
        cwd=ROOT, env=env, capture_output=True, text=True, timeout=600,
    )
    assert proc.returncode == 0, proc.stderr
    data = json.loads((tmp_path / "unicycle_tracking.json").read_text())
    assert (tmp_path / "unicycle_tracking.png").stat().st_size > 0
    methods = {run["method"] for run in data["runs"]}
    assert methods == {"pike", "pike_paper_form", "data_driven", "prior", "oracle", "pike_continuous", "pike_auto"}
    assert {(r["method"], r["M"]) for r in data["runs"]} >= {("pike", 500), ("pike_paper_form", 500), ("data_driven", 500), ("data_driven", 5000), ("pike_continuous", 500)}
    forms = {r["method"]: r["form"] for r in data["runs"]}
    assert forms["pike_paper_form"] == "paper" and forms["pike"] != "paper" and forms["prior"] is None
    wide = data["wide_data_region"]
    assert wide["data_region"]["high"][0] == 5.2
    assert {(r["method"], r["M"], r["sigma"]) for r in wide["runs"]} == {("pike", 500, 0.75), ("pike_paper_form", 500, 0.75), ("pike_auto", 500, None), ("data_driven", 5000, 3.0)}
    # the wide region covers the whole target path
    assert all(r["tracking_error_outside_data_region"]["steps"] == 0 for r in wide["runs"])
    for run in data["runs"] + wide["runs"]:
        E = run["tracking_error"]
        assert E["min"] <= E["median"] <= E["max"]
        assert run["fit_time_s"] >= 0 and run["control_time_s"] > 0
        assert 0 < run["step_time_s"]["median"] <= run["step_time_s"]["max"]
        if run["M"]:
            assert all(lam is not None and lam > 0 for lam in run["regularization"])


@pytest.mark.slow
def test_serial_and_process_executors_write_the_same_json(tmp_path):
    assert_executors_agree("unicycle_tracking", tmp_path, seed=3)
