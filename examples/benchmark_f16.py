"""Benchmark: batched F-16 closed-loop simulation, true and prior plants together.

Simulates ``n`` initial conditions from the spec's box with the true plant and with a prior
reading (2 n trajectories in one batch), ``steps`` RK4 steps of ``dt`` each, LQR + GCAS, and
prints the wall time (goal: 500 x 1500 steps of 0.01 s in <= 60 s on 2 cores).

Usage: ``python examples/benchmark_f16.py [--n 500] [--steps 1500] [--dt 0.01] [--reading tables]
[--seed 0] [--quick] [--out DIR]``
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

import numpy as np

import pikempc.models.f16 as f16


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=500, help="initial conditions (trajectories per plant)")
    ap.add_argument("--steps", type=int, default=1500, help="RK4 steps per trajectory")
    ap.add_argument("--dt", type=float, default=0.01, help="step, s")
    ap.add_argument("--reading", default="tables", choices=list(f16.READINGS[1:]), help="prior reading")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--quick", action="store_true", help="50 trajectories x 300 steps")
    ap.add_argument("--out", type=Path, default=None, help="write benchmark_f16.json here")
    args = ap.parse_args(argv)
    if args.quick:
        args.n, args.steps = 50, 300

    print(f"cores available: {os.cpu_count()}")
    t0 = time.perf_counter()
    sim = f16.ClosedLoopSimulator(dt=args.dt)
    t_build = time.perf_counter() - t0
    x0 = f16.sample_initial_conditions(args.n, args.seed)
    params = np.vstack([np.tile(f16.plant_parameters("true"), (args.n, 1)),
                        np.tile(f16.plant_parameters(args.reading), (args.n, 1))])
    t0 = time.perf_counter()
    res = sim.simulate(np.vstack([x0, x0]), args.steps, params=params, progress="true+prior")
    t_sim = time.perf_counter() - t0
    bad_true, bad_prior = (int(np.count_nonzero(~res.valid[s])) for s in (slice(0, args.n), slice(args.n, None)))
    out = {"n_per_plant": args.n, "steps": args.steps, "dt": args.dt, "reading": args.reading,
           "build_time_s": t_build, "simulation_time_s": t_sim, "invalid_true": bad_true, "invalid_prior": bad_prior,
           "invalid_reasons": res.invalid_counts()}
    print(f"build/compile: {t_build:.2f} s")
    print(f"{args.n} true + {args.n} prior ({args.reading}) trajectories x {args.steps} steps of {args.dt} s: "
          f"{t_sim:.2f} s  ({'within' if t_sim <= 60 else 'above'} the 60 s goal)")
    print(f"invalid trajectories: true {bad_true}, prior {bad_prior}; reasons {res.invalid_counts()}")
    if args.out is not None:
        args.out.mkdir(parents=True, exist_ok=True)
        (args.out / "benchmark_f16.json").write_text(json.dumps(out, indent=1))
    return out


if __name__ == "__main__":
    main()
