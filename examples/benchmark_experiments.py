"""Benchmark of pikempc.experiments (issue 13): the spring-mass-damper study on serial, processes and Dask.

In one run: ``examples/spring_mass_damper.py --quick --seeds 10`` (``--full``: the full study)
as a fresh process per executor, serial, 2 worker processes and a Dask ``LocalCluster`` of 2
workers (its start-up included), with the wall times, their ratios to serial and whether the
JSON records are identical (timings and ``execution`` aside); then the overhead per task of a
study of 200 trivial tasks on each executor (start-up included, and without it: the difference
to a study of one task per worker, which starts the same pool, per task). Goals: quick at most 0.8x serial, full at most 0.6x, overhead
under 50 ms per task.

    MPLBACKEND=Agg python examples/benchmark_experiments.py --out out/bench_experiments [--seeds 10] [--full] [--tasks 200]

Writes ``OUT/benchmark_experiments.json``.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import _study  # noqa: E402

EXAMPLE = Path(__file__).resolve().parent / "spring_mass_damper.py"
GOALS = {"quick": 0.8, "full": 0.6, "overhead_s": 0.05}


def trivial(config: dict, rng: np.random.Generator) -> dict:
    """A task that does nothing: its time is the executor's overhead."""
    return {"i": config["i"], "draw": float(rng.uniform())}


def study_wall_times(out: Path, seeds: int, full: bool, workers: int) -> dict:
    """Each executor's wall time of the spring-mass-damper script, in a fresh process."""
    results = {}
    for executor in _study.EXECUTORS:
        target = out / executor
        cmd = [sys.executable, str(EXAMPLE), "--out", str(target), "--seeds", str(seeds), "--executor", executor, "--workers", str(workers)]
        cmd += [] if full else ["--quick"]
        start = time.perf_counter()
        proc = subprocess.run(cmd, capture_output=True, text=True, env=dict(os.environ, MPLBACKEND="Agg"))
        wall = time.perf_counter() - start
        if proc.returncode != 0:
            raise SystemExit(f"{executor}: the study failed:\n{proc.stderr[-3000:]}")
        results[executor] = {"wall_s": wall, "json": json.loads((target / "spring_mass_damper.json").read_text())}
        print(f"  {executor:<10} {wall:8.1f} s", file=sys.stderr, flush=True)
    return results


def overhead(n_tasks: int, workers: int) -> dict:
    """Seconds per task of a trivial study: with start-up, and the marginal cost past one task per worker."""
    from pikempc.experiments import Study

    function = _study.function(__file__, "trivial")
    out = {}
    for executor in _study.EXECUTORS:
        times = {}
        for n in (workers, n_tasks):
            study = Study(function, configurations=[{"i": i} for i in range(n)], name="trivial")
            start = time.perf_counter()
            table = study.run(executor=executor, workers=workers, progress=False)
            times[n] = time.perf_counter() - start
            assert len(table) == n
        out[executor] = {
            "wall_s": times[n_tasks], "one_task_per_worker_wall_s": times[workers],
            "per_task_with_startup_s": times[n_tasks] / n_tasks,
            "per_task_marginal_s": max(times[n_tasks] - times[workers], 0.0) / (n_tasks - workers),
        }
        print(f"  {executor:<10} {n_tasks} tasks {times[n_tasks]:6.2f} s, {workers} tasks {times[workers]:6.2f} s", file=sys.stderr, flush=True)
    return out


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("out/bench_experiments"))
    parser.add_argument("--seeds", type=int, default=10, help="data seeds of the study (default 10)")
    parser.add_argument("--full", action="store_true", help="the full study (about 11 minutes serially) instead of --quick")
    parser.add_argument("--tasks", type=int, default=200, help="tasks of the trivial study (default 200)")
    parser.add_argument("--workers", type=int, default=2)
    args = parser.parse_args(argv)
    if args.tasks <= args.workers:
        parser.error("--tasks: expected more tasks than workers")
    args.out.mkdir(parents=True, exist_ok=True)
    kind = "full" if args.full else "quick"
    load_start = os.getloadavg()[0]  # other processes share the cores: the ratios depend on it
    print(f"spring-mass-damper, {kind}, --seeds {args.seeds}:", file=sys.stderr)
    runs = study_wall_times(args.out, args.seeds, args.full, args.workers)
    serial = runs["serial"]["wall_s"]
    reference = _study.without_timings(runs["serial"]["json"])
    study = {
        e: {"wall_s": r["wall_s"], "ratio_to_serial": r["wall_s"] / serial, "identical_to_serial": _study.without_timings(r["json"]) == reference}
        for e, r in runs.items()
    }
    print("trivial study (overhead per task):", file=sys.stderr)
    per_task = overhead(args.tasks, args.workers)
    result = {
        "study": {"example": "spring_mass_damper.py", "kind": kind, "seeds": args.seeds, "workers": args.workers, "tasks": runs["serial"]["json"]["execution"]["tasks"], "executors": study},
        "overhead": {"tasks": args.tasks, "executors": per_task},
        "identical_json_across_executors": all(s["identical_to_serial"] for s in study.values()),
        "goals": {
            f"{kind}_ratio_at_most": GOALS[kind],
            "met_processes": study["processes"]["ratio_to_serial"] <= GOALS[kind],
            "met_dask": study["dask"]["ratio_to_serial"] <= GOALS[kind],
            "overhead_per_task_at_most_s": GOALS["overhead_s"],
            "overhead_met": {e: v["per_task_with_startup_s"] < GOALS["overhead_s"] for e, v in per_task.items()},
        },
        "machine": {"cpu_count": os.cpu_count(), "load_average_1min_at_start": load_start, "load_average_1min_at_end": os.getloadavg()[0]},
    }
    path = args.out / "benchmark_experiments.json"
    path.write_text(json.dumps(result, indent=2))
    print(f"\n{'executor':<10} {'wall s':>8} {'x serial':>9} {'identical':>9} {'task ms':>8} {'marg. ms':>8}")
    for e in _study.EXECUTORS:
        s, o = study[e], per_task[e]
        print(f"{e:<10} {s['wall_s']:8.1f} {s['ratio_to_serial']:9.2f} {str(s['identical_to_serial']):>9} {o['per_task_with_startup_s'] * 1e3:8.2f} {o['per_task_marginal_s'] * 1e3:8.2f}")
    print(f"wrote {path}")
    return result


if __name__ == "__main__":
    main()
