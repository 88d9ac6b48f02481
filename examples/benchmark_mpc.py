"""Benchmark: the H-step MPC step time at M = 500, H = 10 on the unicycle tracking problem (goal <= 30 ms median).

Prints the fit and build times, the median / 90th percentile / max step time over closed-loop
runs (seconds of ``controller.step``, measured by the simulator; the first step of a run is a
cold start), the median solver iterations and the number of fallback steps. The machine's load
average is printed and stored: other processes on the 2 cores inflate the times.
Run: ``python examples/benchmark_mpc.py [--quick] [--solver sqpmethod] [--out DIR]``.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

import casadi as ca
import numpy as np

import pikempc as pk
from pikempc.models import unicycle as uc


def stage_cost(x, u, r):
    """Tracking of (x1, x2) plus a small input penalty (omega scaled by its range)."""
    return ca.sumsqr(x[:2] - r) + 1e-3 * ca.sumsqr(u / ca.DM([1.0, 10.0]))


def run(M: int, H: int, n_steps: int, seed: int, repeats: int, solver: str = "ipopt") -> dict:
    data = uc.sample_data(M, rng=seed)
    t0 = time.perf_counter()
    emb = pk.KernelEmbedding(prior=uc.prior_model(), kernel=pk.GaussianKernel(0.75), regularization=1e-3).fit(data.X, data.U, data.Y)
    fit_time = time.perf_counter() - t0
    problem = pk.MPCProblem(emb, horizon=H, stage_cost=stage_cost, n_reference=2, input_box=uc.INPUT_BOX)
    t0 = time.perf_counter()
    controller = pk.MPCController(problem, solver=solver, actions=uc.action_set())
    build_time = time.perf_counter() - t0
    times, iterations, errors, fallbacks = [], [], [], []
    for r in range(repeats):
        res = pk.simulate(uc.true_model(), controller, uc.X0, n_steps, reference=uc.target(n_steps), disturbance=uc.disturbance, rng=seed + 100 + r)
        times.append(res.step_times)
        iterations.append([info.iterations for info in res.infos])
        errors.append(uc.tracking_error(res.states, res.references))
        fallbacks.append(int(np.sum(res.fallback)))
        print(f"  repeat {r + 1}/{repeats}: median step {1e3 * np.median(res.step_times):.1f} ms, tracking error {errors[-1]:.3f}", flush=True)
    t = np.concatenate(times)
    return {
        "M": M,
        "horizon": H,
        "solver": solver,
        "n_steps": n_steps,
        "fit_time_s": fit_time,
        "build_time_s": build_time,
        "step_time_s": {"median": float(np.median(t)), "p90": float(np.percentile(t, 90)), "max": float(np.max(t))},
        "iterations": {"median": float(np.median(np.concatenate(iterations))), "max": int(np.max(np.concatenate(iterations)))},
        "tracking_error": {"median": float(np.median(errors))},
        "fallback_steps": int(np.sum(fallbacks)),
        "cpu_count": os.cpu_count(),
        "load_average_1min": os.getloadavg()[0],
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--M", type=int, default=500)
    parser.add_argument("--horizon", type=int, default=10)
    parser.add_argument("--steps", type=int, default=60)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--solver", choices=["ipopt", "sqpmethod"], default="ipopt")
    parser.add_argument("--quick", action="store_true", help="one repeat of 30 steps")
    parser.add_argument("--out", type=Path, default=None, help="directory for benchmark_mpc.json")
    args = parser.parse_args()
    steps, repeats = (30, 1) if args.quick else (args.steps, args.repeats)
    print(f"MPC benchmark ({args.solver}): M={args.M}, H={args.horizon}, {steps} steps x {repeats} runs (load average {os.getloadavg()[0]:.2f})", flush=True)
    result = run(args.M, args.horizon, steps, args.seed, repeats, args.solver)
    st = result["step_time_s"]
    print(f"fit {result['fit_time_s'] * 1e3:.1f} ms, NLP build {result['build_time_s']:.2f} s")
    print(f"step time: median {st['median'] * 1e3:.1f} ms, p90 {st['p90'] * 1e3:.1f} ms, max {st['max'] * 1e3:.1f} ms "
          f"(goal: median <= 30 ms); {args.solver} iterations median {result['iterations']['median']:.0f}, "
          f"fallback steps {result['fallback_steps']}")
    if args.out is not None:
        args.out.mkdir(parents=True, exist_ok=True)
        (args.out / "benchmark_mpc.json").write_text(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
