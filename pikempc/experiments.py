"""Studies over many configurations: serial, on local processes, or on a Dask cluster, cached and resumable.

A study is a function of one configuration and a random generator, returning a record::

    def one_run(config: dict, rng: numpy.random.Generator) -> dict: ...

    study = Study(one_run, configurations=grid(seed=range(10), M=[50, 500]))
    table = study.run(executor="processes", workers=2, cache="out/cache")
    table.to_csv("out/study.csv")

``rng`` is ``numpy.random.default_rng(seed_of(config))``: seeded by the configuration itself, so
serial, process and Dask runs give identical records. The function must be importable by the
workers (a module-level function of an importable module or script). With ``cache`` every record
is written to ``cache/<hash of the configuration>.json`` as soon as it is computed, so an
interrupted study resumes where it stopped. A configuration whose task raises does not stop the
others: the study runs them all, keeps (and caches) their records, and then raises a
:class:`StudyError` naming every failed configuration. BLAS runs with ``blas_threads`` threads in every task
(threadpoolctl), so that workers do not oversubscribe the cores. Dask is an optional extra
(``pip install pikempc[dask]``): without a scheduler address a ``LocalCluster`` on 127.0.0.1 is
started for the run and closed after it.
"""

from __future__ import annotations

import csv
import hashlib
import itertools
import json
import multiprocessing
import os
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import KW_ONLY, dataclass
from pathlib import Path
from typing import Any

import numpy as np
from threadpoolctl import threadpool_limits
from tqdm.auto import tqdm

from .base.errors import ValidationError
from .base.validation import as_int

__all__ = ["Study", "StudyTable", "StudyError", "grid", "seed_of", "EXECUTORS"]

EXECUTORS = ("serial", "processes", "dask")


def grid(**axes: Iterable[Any]) -> list[dict[str, Any]]:
    """Every combination of the given values, as configurations: ``grid(seed=range(2), M=[5, 50])`` has 4.

    Parameters
    ----------
    **axes : iterable
        The values of each configuration key.

    Returns
    -------
    list of dict
        One configuration per combination, the last key varying fastest.
    """
    names = list(axes)
    values = [list(v) for v in axes.values()]
    return [dict(zip(names, combo)) for combo in itertools.product(*values)]


def _canonical(config: Mapping[str, Any]) -> str:
    try:
        return json.dumps(config, sort_keys=True, separators=(",", ":"), default=_jsonable)
    except TypeError as exc:
        raise ValidationError(f"configuration: expected JSON-serialisable values, got {dict(config)!r} ({exc})") from None


def _jsonable(value: Any) -> Any:
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    raise TypeError(f"{type(value).__name__} is not JSON-serialisable")


def seed_of(config: Mapping[str, Any]) -> int:
    """A 63-bit seed derived from the configuration alone (SHA-256 of its canonical JSON).

    Parameters
    ----------
    config : mapping
        A configuration with JSON-serialisable values.

    Returns
    -------
    int
    """
    return int.from_bytes(hashlib.sha256(_canonical(config).encode()).digest()[:8], "little") >> 1


def _run_one(function: Callable[..., Any], config: dict[str, Any], blas_threads: int) -> dict[str, Any]:
    """One task: the record of ``function(config, rng)`` with BLAS limited to ``blas_threads``."""
    with threadpool_limits(limits=blas_threads, user_api="blas"):
        record = function(dict(config), np.random.default_rng(seed_of(config)))
    if not isinstance(record, Mapping):
        raise TypeError(f"study function: expected a dict record, got {type(record).__name__}")
    return dict(record)


@dataclass
class StudyTable:
    """The records of a study, one row per configuration (the configuration's keys, then the record's).

    Parameters
    ----------
    rows : list of dict
        One dict per configuration, in configuration order.
    """

    rows: list[dict[str, Any]]

    def __len__(self) -> int:
        return len(self.rows)

    def __iter__(self) -> Iterator[dict[str, Any]]:
        return iter(self.rows)

    def column(self, name: str) -> list[Any]:
        """One column over the rows.

        Parameters
        ----------
        name : str
            A key of the rows.

        Returns
        -------
        list
            The value of ``name`` in every row (None where a row lacks it).
        """
        return [row.get(name) for row in self.rows]

    def to_json(self, path: str | Path) -> Path:
        """Write the rows as a JSON list.

        Parameters
        ----------
        path : str or Path

        Returns
        -------
        Path
            The path written.
        """
        path = Path(path)
        path.write_text(json.dumps(self.rows, indent=1, default=_jsonable))
        return path

    def to_csv(self, path: str | Path) -> Path:
        """Write the rows as CSV, one column per key of any row (non-scalar values JSON-encoded).

        Parameters
        ----------
        path : str or Path

        Returns
        -------
        Path
            The path written.
        """
        path = Path(path)
        names = list(dict.fromkeys(k for row in self.rows for k in row))
        with path.open("w", newline="") as f:
            writer = csv.DictWriter(f, fieldnames=names)
            writer.writeheader()
            for row in self.rows:
                writer.writerow({k: (v if isinstance(v, (int, float, str, bool)) or v is None else json.dumps(v, default=_jsonable)) for k, v in row.items()})
        return path


class _Cache:
    """One JSON file per configuration under a directory, written atomically."""

    def __init__(self, directory: str | Path | None, name: str) -> None:
        self.directory = None if directory is None else Path(directory)
        self.name = name
        if self.directory is not None:
            self.directory.mkdir(parents=True, exist_ok=True)

    def _path(self, config: Mapping[str, Any]) -> Path:
        digest = hashlib.sha256((self.name + "\n" + _canonical(config)).encode()).hexdigest()[:24]
        return self.directory / f"{digest}.json"

    def get(self, config: Mapping[str, Any]) -> dict[str, Any] | None:
        if self.directory is None:
            return None
        path = self._path(config)
        try:
            stored = json.loads(path.read_text())
        except (FileNotFoundError, json.JSONDecodeError):
            return None  # absent, or a write that was interrupted: compute it again
        return stored["record"] if stored.get("configuration") == json.loads(_canonical(config)) else None

    def put(self, config: Mapping[str, Any], record: dict[str, Any]) -> None:
        if self.directory is None:
            return
        path = self._path(config)
        tmp = path.with_suffix(f".tmp{os.getpid()}")
        tmp.write_text(json.dumps({"study": self.name, "configuration": json.loads(_canonical(config)), "record": record}, default=_jsonable))
        os.replace(tmp, path)


@dataclass
class Study:
    """A function of one configuration, ``function(config, rng) -> dict``, over a list of configurations.

    Parameters
    ----------
    function : callable
        Importable by the workers (module level); returns a JSON-serialisable dict.
    configurations : sequence of dict
        E.g. from :func:`grid`; JSON-serialisable values.
    name : str
        Part of the cache key (two studies may share a cache directory).
    """

    function: Callable[..., dict[str, Any]]
    _: KW_ONLY
    configurations: Sequence[Mapping[str, Any]]
    name: str = "study"

    def run(
        self,
        *,
        executor: str = "processes",
        workers: int | None = None,
        scheduler: str | None = None,
        cache: str | Path | None = None,
        progress: bool = True,
        blas_threads: int = 1,
    ) -> StudyTable:
        """Run every configuration not in ``cache`` on ``executor`` and return the table (in configuration order).

        Parameters
        ----------
        executor : {"serial", "processes", "dask"}, default "processes"
        workers : int, optional
            Processes or Dask workers (default: the number of cores).
        scheduler : str, optional
            With ``executor="dask"``: the address of a running scheduler; None starts a local cluster.
        cache : path, optional
            The directory of the per-configuration records (resume an interrupted study).
        progress : bool, default True
            A progress bar (tqdm) of the completed configurations.
        blas_threads : int, default 1
            BLAS threads inside every task.

        Returns
        -------
        StudyTable
            One row per configuration, in configuration order (cached records included).
        """
        if executor not in EXECUTORS:
            raise ValidationError(f"executor: expected one of {list(EXECUTORS)}, got {executor!r}")
        if scheduler is not None and executor != "dask":
            raise ValidationError(f"scheduler: a scheduler address needs executor='dask', got executor={executor!r}")
        workers = as_int(workers if workers is not None else os.cpu_count() or 1, "workers", minimum=1)
        blas_threads = as_int(blas_threads, "blas_threads", minimum=1)
        configs = [dict(c) for c in self.configurations]
        keys = [_canonical(c) for c in configs]
        if len(set(keys)) != len(keys):
            raise ValidationError("configurations: expected distinct configurations (each gives one record), got repeats")
        store = _Cache(cache, self.name)
        records: dict[int, dict[str, Any]] = {}
        for i, c in enumerate(configs):
            hit = store.get(c)
            if hit is not None:
                records[i] = hit
        todo = [i for i in range(len(configs)) if i not in records]
        failures: list[tuple[dict[str, Any], BaseException]] = []
        with tqdm(total=len(configs), initial=len(records), disable=not progress, desc=self.name, unit=" run") as bar:
            for i, record, error in _execute(executor, self.function, [configs[i] for i in todo], todo, workers, scheduler, blas_threads):
                if error is not None:
                    failures.append((configs[i], error))
                    continue
                records[i] = record
                store.put(configs[i], record)
                bar.update(1)
        if failures:
            raise StudyError(failures, name=self.name, n_configurations=len(configs), cached=cache is not None) from failures[0][1]
        return StudyTable([{**configs[i], **records[i]} for i in range(len(configs))])


class StudyError(RuntimeError):
    """Configurations of a study whose tasks raised; the other configurations' records were kept.

    Parameters
    ----------
    failures : list of (dict, BaseException)
        Each failed configuration with its exception (the first is also the ``__cause__``); kept
        as the attribute ``failures``.
    name : str
        The study's name.
    n_configurations : int
        How many configurations the study has.
    cached : bool
        Whether the other records went to a cache.
    """

    def __init__(self, failures: list[tuple[dict[str, Any], BaseException]], *, name: str, n_configurations: int, cached: bool) -> None:
        self.failures = failures
        kept = "cached: a rerun computes only the failed ones" if cached else "not cached: pass cache= to keep them"
        lines = [f"  {config!r}: {type(exc).__name__}: {exc}" for config, exc in failures[:10]]
        more = [f"  ... and {len(failures) - 10} more"] if len(failures) > 10 else []
        super().__init__(
            f"study {name!r}: {len(failures)} of {n_configurations} configurations failed; the other records were computed ({kept}):\n"
            + "\n".join(lines + more)
        )


def _outcome(i: int, future: Any) -> tuple[int, dict[str, Any] | None, BaseException | None]:
    try:
        return i, future.result(), None
    except Exception as exc:  # noqa: BLE001 - reported with its configuration by Study.run
        return i, None, exc


def _execute(
    executor: str, function: Callable[..., Any], configs: list[dict[str, Any]], indices: list[int], workers: int, scheduler: str | None, blas_threads: int
) -> Iterator[tuple[int, dict[str, Any] | None, BaseException | None]]:
    """Yield ``(index, record, None)``, or ``(index, None, exception)`` for a task that raised, as the tasks complete."""
    if not configs:
        return
    if executor == "serial":
        for i, c in zip(indices, configs):
            try:
                yield i, _run_one(function, c, blas_threads), None
            except Exception as exc:  # noqa: BLE001 - reported with its configuration by Study.run
                yield i, None, exc
    elif executor == "processes":
        with ProcessPoolExecutor(max_workers=min(workers, len(configs)), mp_context=multiprocessing.get_context("spawn")) as pool:
            futures = {pool.submit(_run_one, function, c, blas_threads): i for i, c in zip(indices, configs)}
            for future in as_completed(futures):
                yield _outcome(futures[future], future)
    else:
        yield from _dask(function, configs, indices, workers, scheduler, blas_threads)


def _dask(
    function: Callable[..., Any], configs: list[dict[str, Any]], indices: list[int], workers: int, scheduler: str | None, blas_threads: int
) -> Iterator[tuple[int, dict[str, Any]]]:
    try:
        import dask
        from dask.distributed import Client, LocalCluster, as_completed as dask_completed
    except ImportError:
        raise ImportError("executor='dask' needs Dask's distributed scheduler: pip install 'pikempc[dask]'") from None
    cluster = None
    if scheduler is None:
        with dask.config.set(_local_worker_config()):
            cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, host="127.0.0.1", dashboard_address=None)
    client = Client(cluster if cluster is not None else scheduler)
    try:
        futures = client.map(_run_one, [function] * len(configs), configs, [blas_threads] * len(configs), pure=False)
        where = {f.key: i for f, i in zip(futures, indices)}
        for future in dask_completed(futures):  # a task whose worker dies is retried on another (Dask's allowed-failures)
            yield _outcome(where[future.key], future)
    finally:
        client.close()
        if cluster is not None:
            cluster.close()


def _local_worker_config() -> dict[str, Any]:
    """Dask settings of the workers of a study's own LocalCluster.

    Dask's nanny gives every worker ``MALLOC_TRIM_THRESHOLD_=65536``, so that glibc hands freed
    memory back to the system at once. For numerical tasks that allocate and free large arrays this
    means page faults on every allocation: the quick spring-mass-damper study on 2 Dask workers
    took 11.0 s before and 9.4 s after (``examples/benchmark_experiments.py``; 2 processes 8.4 s,
    serial 13.0 s). The statistical profiler, which samples every task's stack each 10 ms, is off too.
    """
    import dask

    environ = {k: v for k, v in dask.config.get("distributed.nanny.pre-spawn-environ").items() if k != "MALLOC_TRIM_THRESHOLD_"}
    return {"distributed.nanny.pre-spawn-environ": environ, "distributed.worker.profile.enabled": False}
