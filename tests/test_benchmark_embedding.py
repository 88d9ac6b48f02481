"""The embedding benchmark runs and writes its figures (timings themselves are not asserted)."""

from __future__ import annotations

import importlib.util
import json
import sys
from pathlib import Path

SCRIPT = Path(__file__).resolve().parents[1] / "examples" / "benchmark_embedding.py"


def test_benchmark_embedding_quick_writes_json(tmp_path, capsys):
    spec = importlib.util.spec_from_file_location("benchmark_embedding", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module
    spec.loader.exec_module(module)
    module.main(["--quick", "--sizes", "40", "80", "--repeats", "1", "--out", str(tmp_path)])
    rows = json.loads((tmp_path / "benchmark_embedding.json").read_text())["results"]
    assert [r["M"] for r in rows] == [40, 80]
    for row in rows:
        assert all(v > 0 for k, v in row.items() if k.endswith("_s"))
    assert "ratio = fit / (gram + cho)" in capsys.readouterr().out
