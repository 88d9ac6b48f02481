"""Benchmark: the H-step MPC step time per solver at M = 500, H = 10 on the unicycle tracking problem.

Every solver configuration (IPOPT, fatrop, the real-time iteration with one, two or three (the
default) QPs per step on qrqp, and with three on HPIPM) runs the same closed-loop runs in one process, so their ratios are
measured under the same load. Per configuration: build time, median / p90 / p99 / max step time
(seconds of ``controller.step``, measured by the simulator; the first step of a run is a cold
start), median solver iterations, solver fallbacks (RTI's full solves after a failed QP),
controller fallbacks (failed steps) and the mean and median tracking error over the runs (the
same disturbance seeds for every solver), the ratio of the mean to IPOPT's (the 5 % criterion
of the default; the closed loop is sensitive, so single runs differ by 10-20 %) and the speed-up
of the median step over IPOPT's. The machine's load average is stored: other
processes on the 2 cores inflate the times.
Run: ``python examples/benchmark_mpc.py [--quick] [--solvers ipopt rti] [--out DIR]``.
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

#: name -> (solver, solver_options) of every configuration measured
CONFIGURATIONS = {
    "ipopt": ("ipopt", None),
    "fatrop": ("fatrop", None),
    "rti1": ("rti", {"iterations": 1}),
    "rti2": ("rti", {"iterations": 2}),
    "rti": ("rti", None),  # the default: three QPs per step
    "rti_hpipm": ("rti", {"qpsol": "hpipm"}),
}


def stage_cost(x, u, r):
    """Tracking of (x1, x2) plus a small input penalty (omega scaled by its range)."""
    return ca.sumsqr(x[:2] - r) + 1e-3 * ca.sumsqr(u / ca.DM([1.0, 10.0]))


def run(M: int, H: int, n_steps: int, seed: int, repeats: int, names: list[str]) -> dict:
    data = uc.sample_data(M, rng=seed)
    t0 = time.perf_counter()
    emb = pk.KernelEmbedding(prior=uc.prior_model(), kernel=pk.GaussianKernel(0.75), regularization=1e-3).fit(data.X, data.U, data.Y)
    fit_time = time.perf_counter() - t0
    problem = pk.MPCProblem(emb, horizon=H, stage_cost=stage_cost, n_reference=2, input_box=uc.INPUT_BOX)
    controllers, build = {}, {}
    for name in names:
        solver, options = CONFIGURATIONS[name]
        t0 = time.perf_counter()
        controllers[name] = pk.MPCController(problem, solver=solver, solver_options=options, actions=uc.action_set())
        build[name] = time.perf_counter() - t0
    log = {name: {"times": [], "iterations": [], "errors": [], "fallbacks": 0, "solver_fallbacks": 0} for name in names}
    for r in range(repeats):  # the configurations interleaved, run by run: the same load for all
        for name in names:
            res = pk.simulate(uc.true_model(), controllers[name], uc.X0, n_steps, reference=uc.target(n_steps),
                              disturbance=uc.disturbance, rng=seed + 100 + r)
            entry = log[name]
            entry["times"].append(res.step_times)
            entry["iterations"].append([info.iterations for info in res.infos])
            entry["errors"].append(uc.tracking_error(res.states, res.references))
            entry["fallbacks"] += int(np.sum(res.fallback))
            entry["solver_fallbacks"] += sum(bool(info.details.get("solver_fallback", False)) for info in res.infos)
            print(f"  repeat {r + 1}/{repeats} {name}: median step {1e3 * np.median(res.step_times):.2f} ms, "
                  f"tracking error {entry['errors'][-1]:.4f}", flush=True)
    out = {"M": M, "horizon": H, "n_steps": n_steps, "repeats": repeats, "fit_time_s": fit_time,
           "cpu_count": os.cpu_count(), "load_average_1min": os.getloadavg()[0], "solvers": {}}
    for name in names:
        entry = log[name]
        t, warm = np.concatenate(entry["times"]), np.concatenate([np.asarray(x)[1:] for x in entry["times"]])
        out["solvers"][name] = {
            "solver": CONFIGURATIONS[name][0],
            "solver_options": CONFIGURATIONS[name][1],
            "build_time_s": build[name],
            "step_time_s": {"median": float(np.median(t)), "p90": float(np.percentile(t, 90)), "p99": float(np.percentile(t, 99)),
                            "max": float(np.max(t)), "p99_after_first_step": float(np.percentile(warm, 99))},
            "iterations": {"median": float(np.median(np.concatenate(entry["iterations"]))), "max": int(np.max(np.concatenate(entry["iterations"])))},
            "tracking_error": {"mean": float(np.mean(entry["errors"])), "median": float(np.median(entry["errors"])),
                               "runs": [float(e) for e in entry["errors"]]},
            "solver_fallback_steps": int(entry["solver_fallbacks"]),
            "fallback_steps": int(entry["fallbacks"]),
        }
    if "ipopt" in out["solvers"]:
        ref = out["solvers"]["ipopt"]
        for s in out["solvers"].values():
            # the criterion: ratio of the mean errors over the paired runs (same seeds for every solver)
            s["tracking_error_vs_ipopt"] = s["tracking_error"]["mean"] / ref["tracking_error"]["mean"]
            s["tracking_error_median_vs_ipopt"] = s["tracking_error"]["median"] / ref["tracking_error"]["median"]
            s["speedup_vs_ipopt"] = ref["step_time_s"]["median"] / s["step_time_s"]["median"]
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--M", type=int, default=500)
    parser.add_argument("--horizon", type=int, default=10)
    parser.add_argument("--steps", type=int, default=60)
    parser.add_argument("--repeats", type=int, default=10)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--solvers", nargs="+", choices=list(CONFIGURATIONS), default=list(CONFIGURATIONS))
    parser.add_argument("--quick", action="store_true", help="one repeat of 30 steps")
    parser.add_argument("--out", type=Path, default=None, help="directory for benchmark_mpc.json")
    args = parser.parse_args()
    steps, repeats = (30, 1) if args.quick else (args.steps, args.repeats)
    print(f"MPC benchmark: M={args.M}, H={args.horizon}, {steps} steps x {repeats} runs per solver "
          f"(load average {os.getloadavg()[0]:.2f})", flush=True)
    result = run(args.M, args.horizon, steps, args.seed, repeats, args.solvers)
    print(f"fit {result['fit_time_s'] * 1e3:.1f} ms")
    print(f"{'solver':<10} {'build s':>8} {'median ms':>10} {'p99 ms':>8} {'p99 warm':>9} {'iter':>5} {'fallb.':>7} {'error':>7} {'vs ipopt':>9} {'(median)':>9} {'speed-up':>9}")
    for name, s in result["solvers"].items():
        st = s["step_time_s"]
        print(f"{name:<10} {s['build_time_s']:>8.2f} {st['median'] * 1e3:>10.2f} {st['p99'] * 1e3:>8.2f} {st['p99_after_first_step'] * 1e3:>9.2f} "
              f"{s['iterations']['median']:>5.0f} {s['solver_fallback_steps'] + s['fallback_steps']:>7d} {s['tracking_error']['mean']:>7.4f} "
              f"{s.get('tracking_error_vs_ipopt', float('nan')):>9.3f} {s.get('tracking_error_median_vs_ipopt', float('nan')):>9.3f} "
              f"{s.get('speedup_vs_ipopt', float('nan')):>9.1f}")
    if args.out is not None:
        args.out.mkdir(parents=True, exist_ok=True)
        (args.out / "benchmark_mpc.json").write_text(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
