"""The executor options of the example studies, and their run through :class:`pikempc.experiments.Study`.

Usage, in an example script::

    import _study
    _study.add_arguments(parser)              # --executor, --workers, --scheduler, --cache
    table = _study.run(_study.function(__file__, "one_task"), configurations, args, name="smd")

A study function must be importable by the workers: :func:`function` imports the script as a
module by its file name (``examples/`` put on ``sys.path`` and on ``PYTHONPATH``, which the
worker processes of ``processes`` and of a Dask ``LocalCluster`` inherit). Workers of a remote
Dask cluster, and its scheduler, need ``examples/`` on their ``PYTHONPATH`` too (see the README).
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

__all__ = ["add_arguments", "parse_with_executor", "function", "run", "execution", "without_timings", "Trajectory"]

EXAMPLES = Path(__file__).resolve().parent
EXECUTORS = ("serial", "processes", "dask")


def add_arguments(parser: argparse.ArgumentParser, default: str = "processes", default_help: str | None = None) -> None:
    """Add ``--executor``, ``--workers``, ``--scheduler`` and ``--cache`` to ``parser`` (``default`` may be None: the script decides)."""
    parser.add_argument("--executor", choices=EXECUTORS, default=default, help=f"where the configurations run (default {default_help or default})")
    parser.add_argument("--workers", type=int, default=2, help="worker processes, or Dask workers of a local cluster (default 2)")
    parser.add_argument("--scheduler", default=None, help="address of a running Dask scheduler, e.g. tcp://127.0.0.1:8786 (with --executor dask)")
    parser.add_argument("--cache", default=None, help="directory of per-configuration records: a rerun computes only the missing ones")


def parse_with_executor(parser: argparse.ArgumentParser, argv: Sequence[str] | None = None) -> argparse.Namespace:
    """Add the executor options to ``parser`` and parse; ``--executor`` defaults to serial with ``--quick``, else processes."""
    add_arguments(parser, default=None, default_help="serial with --quick, else processes")
    args = parser.parse_args(argv)
    if args.executor is None:  # a quick study is too short to repay the workers' start-up (README, "Running a study on a Dask cluster")
        args.executor = "serial" if args.quick else "processes"
    return args


def function(script: str, name: str) -> Callable[..., dict]:
    """``name`` from the example ``script`` imported under its file name, so that workers can import it."""
    path = Path(script).resolve()
    folder = str(path.parent)
    if folder not in sys.path:
        sys.path.insert(0, folder)
    parts = [p for p in os.environ.get("PYTHONPATH", "").split(os.pathsep) if p]
    if folder not in parts:
        os.environ["PYTHONPATH"] = os.pathsep.join([folder, *parts])
    return getattr(importlib.import_module(path.stem), name)


def run(study_function: Callable[..., dict], configurations: Sequence[Mapping[str, Any]], args: argparse.Namespace, name: str) -> Any:
    """The :class:`~pikempc.experiments.StudyTable` of ``configurations`` on the executor of ``args``."""
    from pikempc.experiments import Study

    if args.scheduler is not None and args.executor != "dask":
        raise SystemExit("--scheduler: needs --executor dask")
    if args.workers < 1:
        raise SystemExit(f"--workers: expected a positive integer, got {args.workers}")
    study = Study(study_function, configurations=list(configurations), name=name)
    return study.run(executor=args.executor, workers=args.workers, scheduler=args.scheduler, cache=args.cache, progress=sys.stderr.isatty())


def execution(args: argparse.Namespace, n_tasks: int) -> dict:
    """How the study ran (for the JSON; not part of the results)."""
    return {"executor": args.executor, "workers": args.workers, "scheduler": args.scheduler, "tasks": n_tasks}


def without_timings(value: Any) -> Any:
    """A JSON result less its timings (keys ending in ``_s``) and ``execution``: what every executor must give alike."""
    if isinstance(value, dict):
        return {k: without_timings(v) for k, v in value.items() if not k.endswith("_s") and k != "execution"}
    if isinstance(value, list):
        return [without_timings(v) for v in value]
    return value


class Trajectory:
    """The states and per-step tracking errors of a closed-loop run, rebuilt from a record (for the figures)."""

    def __init__(self, states: Sequence[Sequence[float]], tracking_errors: Sequence[float]) -> None:
        import numpy as np

        self.states = np.asarray(states, dtype=np.float64)
        self._errors = np.asarray(tracking_errors, dtype=np.float64)
        self.n_steps = len(self._errors)

    def tracking_errors(self) -> Any:
        return self._errors
