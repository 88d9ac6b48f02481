"""H-step MPC on the nonholonomic tracking problem of PAPER.md 5.3, next to the one-step action-set controller.

PIKE (physics-informed embedding, M = 500 samples, sigma = 0.75, lambda by leave-one-out) is the
prediction model of an MPC with continuous inputs for horizons H in {1, 5, 10}; the first step
uses the embedded expected cost exactly, later steps the embedding's mean prediction. The
paper's one-step action-set controller (P = 210 actions) on the same embedding is the baseline.
Each method runs over the same target and several disturbance/data seeds.

Writes ``unicycle_mpc.json`` (contract of issue 5) and ``unicycle_mpc.png`` into ``--out``.
Run: ``python examples/unicycle_mpc.py --out out [--quick] [--seed N]``.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import casadi as ca
import numpy as np

import pikempc as pk
from pikempc.models import unicycle as uc

HORIZONS = (1, 5, 10)


def stage_cost(x, u, r):
    """Tracking of (x1, x2) plus a small input penalty (omega scaled by its range)."""
    return ca.sumsqr(x[:2] - r) + 1e-3 * ca.sumsqr(u / ca.DM([1.0, 10.0]))


def fit(M: int, seed: int) -> tuple[pk.KernelEmbedding, pk.TransitionData, float]:
    data = uc.sample_data(M, rng=seed)
    start = time.perf_counter()
    emb = pk.KernelEmbedding(prior=uc.prior_model(), kernel=pk.GaussianKernel(0.75), regularization="loo").fit(data.X, data.U, data.Y)
    return emb, data, time.perf_counter() - start


def controllers(emb: pk.KernelEmbedding) -> dict[tuple[str, int], tuple[object, float]]:
    """(method, horizon) -> (controller, build seconds)."""
    out: dict[tuple[str, int], tuple[object, float]] = {}
    start = time.perf_counter()
    out[("action_set", 1)] = (pk.ActionSetController(emb, actions=uc.action_set(), cost=pk.TrackingCost([0, 1])), time.perf_counter() - start)
    for H in HORIZONS:
        start = time.perf_counter()
        problem = pk.MPCProblem(emb, horizon=H, stage_cost=stage_cost, n_reference=2, input_box=uc.INPUT_BOX)
        # H = 1 is the one-step continuous-u controller: started from the best action at every
        # step (as pikempc.ContinuousController); longer horizons warm-start from the shifted plan.
        ctrl = pk.MPCController(problem, actions=uc.action_set(), warm_start=H > 1)
        out[("mpc", H)] = (ctrl, time.perf_counter() - start)
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("out"))
    parser.add_argument("--quick", action="store_true", help="2 seeds instead of 5")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--M", type=int, default=500)
    args = parser.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    seeds = [args.seed + k for k in range(2 if args.quick else 5)]
    target = uc.target(uc.N_STEPS)
    plant = uc.true_model()
    records: dict[tuple[str, int], dict[str, list]] = {}
    first_runs: dict[str, pk.SimulationResult] = {}
    data0 = None
    for i, seed in enumerate(seeds):
        emb, data, fit_time = fit(args.M, seed)
        data0 = data if data0 is None else data0
        print(f"seed {seed}: fitted M={args.M} (lambda={emb.regularization_:.2g}) in {fit_time * 1e3:.1f} ms", flush=True)
        for (method, H), (ctrl, build) in controllers(emb).items():
            res = pk.simulate(plant, ctrl, uc.X0, uc.N_STEPS, reference=target, disturbance=uc.disturbance, rng=1000 + seed)
            err = uc.tracking_error(res.states, res.references)
            rec = records.setdefault((method, H), {"E": [], "times": [], "fit": [], "build": [], "iters": [], "fallbacks": [], "inside": [], "outside": []})
            per_step = res.tracking_errors()
            inside = np.all(np.abs(res.states[1:, :2]) <= uc.STATE_HIGH[:2], axis=1)
            rec["E"].append(err)
            rec["inside"].append(float(per_step[inside].sum()))
            rec["outside"].append(float(per_step[~inside].sum()))
            rec["times"].append(res.step_times)
            rec["fit"].append(fit_time)
            rec["build"].append(build)
            rec["iters"].append([info.details.get("iterations", 0) for info in res.infos])
            rec["fallbacks"].append(int(np.sum(res.fallback)))
            label = "action set (one step)" if method == "action_set" else f"MPC H={H}"
            if i == 0:
                first_runs[label] = res
            print(f"  {label:22s} E = {err:7.3f}  median step {1e3 * np.median(res.step_times):6.2f} ms  fallbacks {int(np.sum(res.fallback))}", flush=True)

    # comparisons (kept out of "runs"): the same H = 10 MPC predicting with the prior alone
    # (no data) and with the true model at its mean disturbance (an oracle)
    comparisons = []
    for name, model in (("prior", uc.prior_model()), ("oracle", uc.mean_model())):
        problem = pk.MPCProblem(model, horizon=10, stage_cost=stage_cost, n_reference=2, input_box=uc.INPUT_BOX)
        ctrl = pk.MPCController(problem, actions=uc.action_set())
        E, times = [], []
        for seed in seeds:
            res = pk.simulate(plant, ctrl, uc.X0, uc.N_STEPS, reference=target, disturbance=uc.disturbance, rng=1000 + seed)
            E.append(uc.tracking_error(res.states, res.references))
            times.append(res.step_times)
        t = np.concatenate(times)
        comparisons.append({
            "method": "mpc", "model": name, "horizon": 10,
            "tracking_error": {"median": float(np.median(E)), "min": float(np.min(E)), "max": float(np.max(E))},
            "step_time_s": {"median": float(np.median(t)), "max": float(np.max(t))},
        })
        print(f"  MPC H=10 on the {name:6s} model: E median {np.median(E):.3f}, median step {1e3 * np.median(t):.2f} ms", flush=True)

    runs = []
    for (method, H), rec in records.items():
        t = np.concatenate(rec["times"])
        E = np.array(rec["E"])
        runs.append({
            "method": method,
            "model": "pike",
            "horizon": H,
            "M": args.M,
            "seeds": seeds,
            "tracking_error": {"median": float(np.median(E)), "min": float(E.min()), "max": float(E.max()), "per_seed": E.tolist()},
            "tracking_error_inside_data_region": {"median": float(np.median(rec["inside"]))},
            "tracking_error_outside_data_region": {"median": float(np.median(rec["outside"]))},
            "step_time_s": {"median": float(np.median(t)), "max": float(np.max(t))},
            "control_time_s": {"median": float(np.median([np.sum(x) for x in rec["times"]]))},
            "fit_time_s": float(np.median(rec["fit"])),
            "build_time_s": float(np.median(rec["build"])),
            "iterations": {"median": float(np.median(np.concatenate(rec["iters"])))},
            "fallback_steps": int(np.sum(rec["fallbacks"])),
        })
    result = {
        "problem": "unicycle tracking (PAPER.md 5.3), continuous-input MPC vs one-step action set",
        "n_steps": uc.N_STEPS,
        "stage_cost": "||(x1, x2) - z||^2 + 1e-3 ||(v, omega / 10)||^2 (MPC); ||(x1, x2) - z||^2 (action set)",
        "runs": runs,
        "comparisons": comparisons,
    }
    (args.out / "unicycle_mpc.json").write_text(json.dumps(result, indent=2))
    print("\nmethod      H   E median  [min, max]         step median / max (ms)")
    for r in runs:
        e, s = r["tracking_error"], r["step_time_s"]
        print(f"{r['method']:10s} {r['horizon']:2d}   {e['median']:7.3f}  [{e['min']:.3f}, {e['max']:.3f}]   {1e3 * s['median']:7.2f} / {1e3 * s['max']:7.2f}")

    from pikempc.plotting import plot_mpc_tracking

    fig = plot_mpc_tracking(first_runs, target, (uc.STATE_LOW, uc.STATE_HIGH), data0.X)
    fig.savefig(args.out / "unicycle_mpc.png", dpi=120)
    print(f"wrote {args.out / 'unicycle_mpc.json'} and {args.out / 'unicycle_mpc.png'}")


if __name__ == "__main__":
    main()
