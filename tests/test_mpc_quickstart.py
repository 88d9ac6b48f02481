"""The README's MPC authoring path (examples/quickstart_mpc.py) runs and does what it says."""

from __future__ import annotations

import runpy
from pathlib import Path

import numpy as np

SCRIPT = Path(__file__).resolve().parents[1] / "examples" / "quickstart_mpc.py"


def test_quickstart_script_runs(capsys):
    namespace = runpy.run_path(str(SCRIPT), run_name="__main__")
    out = capsys.readouterr().out
    assert "PIKE" in out and "prior only" in out
    errors = namespace["errors"]
    assert errors["PIKE"] < errors["prior only"]  # the embedding corrects the prior's missing drag
    result = namespace["result"]
    assert result.states.shape == (61, 2)
    assert np.all(np.abs(result.inputs) <= 2.0 + 1e-12)
    assert np.all(np.abs(np.diff(result.inputs[:, 0])) <= 0.5 + 1e-9)
    assert np.max(np.abs(result.states[:, 1])) < 0.65  # the (soft) speed limit, on the true plant
    assert all(status == "optimal" for status in result.status)
