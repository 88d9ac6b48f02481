"""pikempc.experiments: identical records across executors, caching and resuming, bad input."""

from __future__ import annotations

import csv
import json
import sys
from pathlib import Path

import pytest

import pikempc as pk
from pikempc.experiments import Study, grid, seed_of

sys.path.insert(0, str(Path(__file__).parent))
import study_functions  # noqa: E402

CONFIGS = grid(seed=range(3), M=[20, 40], sigma=[1.0])


def test_grid_and_seeds():
    assert len(CONFIGS) == 6 and CONFIGS[0] == {"seed": 0, "M": 20, "sigma": 1.0}
    assert seed_of({"a": 1, "b": 2}) == seed_of({"b": 2, "a": 1}) != seed_of({"a": 1, "b": 3})
    assert 0 <= seed_of({"a": 1}) < 2**63


def test_serial_and_processes_give_identical_records(tmp_path):
    study = Study(study_functions.noisy_fit, configurations=CONFIGS, name="fit")
    serial = study.run(executor="serial", progress=False)
    procs = study.run(executor="processes", workers=2, progress=False)
    assert serial.rows == procs.rows
    assert [r["M"] for r in serial] == [20, 40] * 3 and all(r["n_features"] == r["M"] for r in serial)
    assert len({r["first_draw"] for r in serial}) == 6  # every configuration its own stream


def test_dask_local_cluster_gives_identical_records():
    """A LocalCluster on 127.0.0.1, started and closed by the study itself (dask is in the test extra)."""
    study = Study(study_functions.noisy_fit, configurations=CONFIGS[:4], name="fit")
    assert study.run(executor="dask", workers=2, progress=False).rows == study.run(executor="serial", progress=False).rows
    # the study's own cluster leaves glibc's allocator alone (Dask's nanny would set an aggressive trim threshold)
    env = Study(study_functions.worker_environment, configurations=[{"i": 0}, {"i": 1}], name="env").run(executor="dask", workers=2, progress=False)
    assert all(row["MALLOC_TRIM_THRESHOLD_"] is None and row["OPENBLAS_NUM_THREADS"] == "1" for row in env.rows), env.rows


def test_cache_resumes_and_tables_write(tmp_path):
    cache = tmp_path / "cache"
    configs = grid(i=range(6))
    with pytest.raises(RuntimeError, match="configuration 1 fails"):
        Study(study_functions.fails_on_odd, configurations=configs, name="odd").run(executor="serial", cache=cache, progress=False)
    assert len(list(cache.glob("*.json"))) == 1  # the record computed before the failure is kept
    calls = []

    def counting(config, rng):
        calls.append(config["i"])
        return {"value": config["i"] * 2}

    table = Study(counting, configurations=configs, name="odd").run(executor="serial", cache=cache, progress=False)
    assert calls == [1, 2, 3, 4, 5] and table.column("value") == [0, 2, 4, 6, 8, 10]
    assert Study(counting, configurations=configs, name="odd").run(executor="serial", cache=cache, progress=False).rows == table.rows and len(calls) == 5
    rows = json.loads(table.to_json(tmp_path / "t.json").read_text())
    assert rows == table.rows
    with table.to_csv(tmp_path / "t.csv").open() as f:
        assert [int(r["value"]) for r in csv.DictReader(f)] == [0, 2, 4, 6, 8, 10]


def test_bad_input():
    study = Study(study_functions.noisy_fit, configurations=CONFIGS, name="fit")
    with pytest.raises(pk.ValidationError, match="executor"):
        study.run(executor="threads", progress=False)
    with pytest.raises(pk.ValidationError, match="scheduler"):
        study.run(executor="serial", scheduler="tcp://127.0.0.1:8786", progress=False)
    with pytest.raises(pk.ValidationError, match="workers"):
        study.run(executor="serial", workers=0, progress=False)
    with pytest.raises(pk.ValidationError, match="distinct"):
        Study(study_functions.noisy_fit, configurations=CONFIGS + CONFIGS[:1]).run(executor="serial", progress=False)
    with pytest.raises(pk.ValidationError, match="JSON"):
        Study(study_functions.noisy_fit, configurations=[{"x": object()}]).run(executor="serial", progress=False)
    with pytest.raises(TypeError, match="dict record"):
        Study(lambda c, rng: 3, configurations=[{"i": 1}]).run(executor="serial", progress=False)
