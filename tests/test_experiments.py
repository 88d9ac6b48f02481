"""pikempc.experiments: identical records across executors, caching and resuming, bad input."""

from __future__ import annotations

import csv
import json
import sys
from pathlib import Path

import pytest

import pikempc as pk
from pikempc.experiments import Study, StudyError, grid, seed_of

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
    # a task that raises is reported with its configuration, and the others' records are kept
    with pytest.raises(StudyError, match=r"\{'i': 1\}: RuntimeError: configuration 1 fails") as failed:
        Study(study_functions.fails_on_odd, configurations=grid(i=range(4)), name="odd").run(executor="dask", workers=2, progress=False)
    assert sorted(c["i"] for c, _ in failed.value.failures) == [1, 3]
    # the study's own cluster leaves glibc's allocator alone (Dask's nanny would set an aggressive trim threshold)
    env = Study(study_functions.worker_environment, configurations=[{"i": 0}, {"i": 1}], name="env").run(executor="dask", workers=2, progress=False)
    assert all(row["MALLOC_TRIM_THRESHOLD_"] is None and row["OPENBLAS_NUM_THREADS"] == "1" for row in env.rows), env.rows


def test_cache_resumes_and_tables_write(tmp_path):
    cache = tmp_path / "cache"
    configs = grid(i=range(6))
    with pytest.raises(StudyError, match=r"(?s)3 of 6 configurations failed.*\{'i': 1\}: RuntimeError: configuration 1 fails") as failed:
        Study(study_functions.fails_on_odd, configurations=configs, name="odd").run(executor="serial", cache=cache, progress=False)
    assert [c for c, _ in failed.value.failures] == [{"i": 1}, {"i": 3}, {"i": 5}]
    assert len(list(cache.glob("*.json"))) == 3  # the other configurations' records are kept
    calls = []

    def counting(config, rng):
        calls.append(config["i"])
        return {"value": config["i"] * 2}

    table = Study(counting, configurations=configs, name="odd").run(executor="serial", cache=cache, progress=False)
    assert calls == [1, 3, 5] and table.column("value") == [0, 2, 4, 6, 8, 10]
    assert Study(counting, configurations=configs, name="odd").run(executor="serial", cache=cache, progress=False).rows == table.rows and len(calls) == 3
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
    with pytest.raises(StudyError, match="TypeError: study function: expected a dict record, got int") as failed:
        Study(lambda c, rng: 3, configurations=[{"i": 1}]).run(executor="serial", progress=False)
    assert isinstance(failed.value.__cause__, TypeError)


def test_a_killed_dask_worker_s_task_is_retried(tmp_path):
    """A worker that dies mid-task (os._exit) is restarted by its nanny and the task rerun: every record arrives."""
    marker = tmp_path / "killed"
    configs = [{"i": i, "marker": str(marker)} for i in range(4)]
    table = Study(study_functions.dies_once, configurations=configs, name="dies").run(executor="dask", workers=2, progress=False)
    assert marker.exists() and table.column("value") == [0, 2, 4, 6]


def test_a_failed_process_is_reported_and_the_others_kept(tmp_path):
    cache = tmp_path / "cache"
    with pytest.raises(StudyError, match="2 of 4 configurations failed") as failed:
        Study(study_functions.fails_on_odd, configurations=grid(i=range(4)), name="odd").run(executor="processes", workers=2, cache=cache, progress=False)
    assert sorted(c["i"] for c, _ in failed.value.failures) == [1, 3] and len(list(cache.glob("*.json"))) == 2
