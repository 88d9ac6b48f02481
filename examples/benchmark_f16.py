"""Benchmark: batched F-16 closed-loop simulation, true and prior plants together.

Simulates ``n`` initial conditions from the spec's box with the true plant and with a prior
reading (2 n trajectories in one batch), ``steps`` RK4 steps of ``dt`` each, LQR + GCAS, and
prints the wall time (goal: 500 x 1500 steps of 0.01 s in <= 60 s on 2 cores). Then the time per
trajectory at n = 1 and n = 100 for both schedules of the mode logic (``mode_ticks="step"``, the
default, and ``"exact"``), with ``--legacy`` also for the per-step loop the simulator used before
(one CasADi call and one validity check per step, the autopilot's JSON parsed at every tick;
re-implemented here on the same compiled step), and with ``--aerobench DIR`` for AeroBench's own
GCAS simulation (``DIR``: an unpacked github.com/stanleybak/AeroBenchVVPython, run in a subprocess;
this project neither downloads nor depends on it) from the same initial state over the same time.

Usage: ``python examples/benchmark_f16.py [--n 500] [--steps 1500] [--dt 0.01] [--reading tables]
[--seed 0] [--quick] [--legacy] [--aerobench DIR] [--out DIR]``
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

import pikempc.models.f16 as f16

AEROBENCH_QUOTED_MS = 92.0  # issue 10: one AeroBench GCAS trajectory, as quoted (not measured here)

_AEROBENCH = """
import json, sys, time
d, x0, tmax = sys.argv[1], json.loads(sys.argv[2]), float(sys.argv[3])
sys.path[:0] = [d + "/code", d + "/code/aerobench/examples/gcas"]
from aerobench.run_f16_sim import run_f16_sim
from gcas_autopilot import GcasAutopilot
best = float("inf")
for _ in range(3):
    ap = GcasAutopilot(init_mode="roll", stdout=False)
    t0 = time.perf_counter()
    run_f16_sim(x0, tmax, ap, step=1 / 30, model_str="stevens")
    best = min(best, time.perf_counter() - t0)
print(json.dumps({"seconds": best}))
"""


def legacy_simulate(sim: f16.ClosedLoopSimulator, x0: np.ndarray, n_steps: int) -> np.ndarray:
    """The simulator's previous per-step loop (no recording), on its compiled step: final states (n, 16)."""
    n = x0.shape[0]
    xt = np.vstack([x0.T, np.zeros((3, n))])
    pmat = np.vstack([np.full((1, n), sim.dt), np.zeros((2, n)), sim.parameters("true", n)])
    step, no_input = sim._step.map(n), np.zeros((0, n))  # one CasADi call per step
    modes, t_pull = np.full(n, f16.MODES.index("roll")), np.full(n, np.nan)
    frozen, tick = f16.validity_bits(xt, sim.vt_range) != 0, 0.0
    for j in range(n_steps):
        tj = j * sim.dt
        while tj >= tick - 1e-9:
            f16.load_data()  # the previous mode logic parsed the data file at every tick
            modes, t_pull = f16.advance_modes(modes, t_pull, tick if abs(tj - tick) < 1e-9 else tj, xt.T)
            tick += sim.mode_period
        pmat[1], pmat[2] = modes == 1, modes == 2
        x_new = step(xt, no_input, pmat).full()
        bad = (f16.validity_bits(x_new, sim.vt_range) != 0) & ~frozen
        frozen |= bad
        x_new[:, frozen] = xt[:, frozen]
        _ = xt[11] < 0  # the altitude check
        xt = x_new
    return xt.T


def _per_trajectory_ms(run, n: int, repeats: int) -> float:
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        run()
        best = min(best, time.perf_counter() - t0)
    return 1e3 * best / n


def per_trajectory_times(args: argparse.Namespace, x0: np.ndarray) -> dict:
    """ms per trajectory at n = 1 and n = 100 for each tick mode (and the legacy loop, AeroBench)."""
    sims = {mt: f16.ClosedLoopSimulator(dt=args.dt, mode_ticks=mt) for mt in f16.MODE_TICKS}
    out: dict = {}
    for n in (1, 100):
        row = {}
        for mt, sim in sims.items():
            sim.simulate(x0[:n], 10)  # build the chunks of this n
            row[mt] = _per_trajectory_ms(lambda: sim.simulate(x0[:n], args.steps), n, 3 if n == 1 else 1)
        if args.legacy:
            sim = sims["step"]
            new, old = sim.simulate(x0[:n], args.steps).states[:, -1], legacy_simulate(sim, x0[:n], args.steps)
            row["legacy_max_state_difference"] = float(np.max(np.abs(new - old)))
            row["legacy"] = _per_trajectory_ms(lambda: legacy_simulate(sim, x0[:n], args.steps), n, 3 if n == 1 else 1)
        out[f"n{n}"] = row
    if args.aerobench is not None:
        done = subprocess.run([sys.executable, "-c", _AEROBENCH, str(args.aerobench), json.dumps(x0[0].tolist()),
                               str(args.steps * args.dt)], capture_output=True, text=True, timeout=600)
        if done.returncode == 0:
            out["aerobench_n1"] = 1e3 * json.loads(done.stdout.strip().splitlines()[-1])["seconds"]
        else:
            out["aerobench_error"] = done.stderr.strip().splitlines()[-1:] or ["failed"]
    out["aerobench_quoted_n1"] = AEROBENCH_QUOTED_MS
    return out


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=500, help="initial conditions (trajectories per plant)")
    ap.add_argument("--steps", type=int, default=1500, help="RK4 steps per trajectory")
    ap.add_argument("--dt", type=float, default=0.01, help="step, s")
    ap.add_argument("--reading", default="tables", choices=list(f16.READINGS[1:]), help="prior reading")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--quick", action="store_true", help="50 trajectories x 300 steps")
    ap.add_argument("--legacy", action="store_true", help="also time the previous per-step loop")
    ap.add_argument("--aerobench", type=Path, default=None, metavar="DIR", help="also time AeroBench from DIR")
    ap.add_argument("--out", type=Path, default=None, help="write benchmark_f16.json here")
    args = ap.parse_args(argv)
    if args.quick:
        args.n, args.steps = 50, 300

    print(f"cores available: {os.cpu_count()}")
    t0 = time.perf_counter()
    sim = f16.ClosedLoopSimulator(dt=args.dt)
    t_build = time.perf_counter() - t0
    x0 = f16.sample_initial_conditions(max(args.n, 100), args.seed)
    params = np.vstack([np.tile(f16.plant_parameters("true"), (args.n, 1)),
                        np.tile(f16.plant_parameters(args.reading), (args.n, 1))])
    t0 = time.perf_counter()
    res = sim.simulate(np.vstack([x0[:args.n], x0[:args.n]]), args.steps, params=params, progress="true+prior")
    t_sim = time.perf_counter() - t0
    bad_true, bad_prior = (int(np.count_nonzero(~res.valid[s])) for s in (slice(0, args.n), slice(args.n, None)))
    out = {"n_per_plant": args.n, "steps": args.steps, "dt": args.dt, "reading": args.reading,
           "build_time_s": t_build, "simulation_time_s": t_sim, "invalid_true": bad_true, "invalid_prior": bad_prior,
           "invalid_reasons": res.invalid_counts()}
    print(f"build/compile: {t_build:.2f} s")
    print(f"{args.n} true + {args.n} prior ({args.reading}) trajectories x {args.steps} steps of {args.dt} s: "
          f"{t_sim:.2f} s  ({'within' if t_sim <= 60 else 'above'} the 60 s goal)")
    print(f"invalid trajectories: true {bad_true}, prior {bad_prior}; reasons {res.invalid_counts()}")
    per = out["per_trajectory_ms"] = per_trajectory_times(args, x0)
    print(f"ms per trajectory ({args.steps} steps of {args.dt} s, best of 3 at n = 1):")
    for key in ("n1", "n100"):
        row = per[key]
        line = f"  n = {key[1:]:>3}: step {row['step']:7.1f}, exact {row['exact']:7.1f}"
        if "legacy" in row:
            line += (f", legacy per-step loop {row['legacy']:7.1f} (x{row['legacy'] / row['step']:.1f} the step mode; "
                     f"final states differ by {row['legacy_max_state_difference']:.1e})")
        print(line)
    ab = per.get("aerobench_n1")
    print("  AeroBench n = 1: " + (f"{ab:.1f} ms measured (x{ab / per['n1']['step']:.1f} the step mode)" if ab else
          f"not measured ({per.get('aerobench_error', ['no --aerobench'])[0]})") + f"; {AEROBENCH_QUOTED_MS:.0f} ms quoted")
    if args.out is not None:
        args.out.mkdir(parents=True, exist_ok=True)
        (args.out / "benchmark_f16.json").write_text(json.dumps(out, indent=1))
    return out


if __name__ == "__main__":
    main()
