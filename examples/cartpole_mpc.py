"""Cart-pole stabilisation under the cart limit |p| <= 0.5: PIKE vs its wrong prior vs the oracle, exact-penalty vs hard constraint.

The cart-pole of :mod:`pikempc.models.cartpole` starts near the limit with the pole falling
towards it (:func:`~pikempc.models.cartpole.initial_state`), so catching the pole pushes the
cart against ``|p| <= 0.5``. An H = 10 MPC (stage cost ``10 p^2 + 0.1 v^2 + 10 theta^2 +
0.1 omega^2 + 0.01 F^2``, the prior's LQR terminal cost for every model) predicts with

- ``pike``: an embedding with the wrong prior (cart mass 0.5 instead of 1, pole mass 0.2
  instead of 0.3, no friction), fitted on M sampled transitions of the true plant
  (``regularization="loo"``, ``standardize=True``);
- ``prior``: the prior alone;
- ``oracle``: the true model (at its mean disturbance, 0);

each with the position limit as an exact-penalty constraint (the default, penalty 1e3) and as a
hard one (``hard=True``), on the true plant with a Gaussian force disturbance (std 0.2 N), for
several seeds (data, start and disturbance). Per run: the stabilisation error
``E = sum_k p_k^2 + theta_k^2`` over the closed loop, the closed-loop cost ``J`` (the MPC's
objective on the realised trajectory: stage costs plus the exact penalty of the realised
violations, so a controller cannot gain by leaving the limit), the largest closed-loop violation
``max(|p| - 0.5, 0)``, the largest predicted violation (``details["state_violation"]``), the
failed steps (fallbacks; ``infeasible`` among them), whether the pole stayed up (``|theta| <
pi/2`` throughout and ``|p|, |theta| < 0.1`` over the last 20 steps) and the step times.

Writes ``cartpole_mpc.json`` and ``cartpole_mpc.png`` into ``--out``.
Run: ``python examples/cartpole_mpc.py --out out [--quick] [--seed N] [--M 300] [--solver ipopt]``.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import _blas  # examples/_blas.py: the --blas-threads option
import casadi as ca
import numpy as np
from threadpoolctl import threadpool_limits

import pikempc as pk
from pikempc.models import cartpole as cp

Q, R = np.array([10.0, 0.1, 10.0, 0.1]), np.array([0.01])
HORIZON, SETTLE = 10, 20
MODELS, MODES = ("pike", "prior", "oracle"), ("exact_penalty", "hard")


def stage_cost(x, u, r):
    return ca.bilin(ca.DM(np.diag(Q)), x, x) + float(R[0]) * u[0] ** 2


def closed_loop_cost(res: pk.SimulationResult) -> float:
    """The MPC's objective on the closed loop: ``sum_k l(x_{k+1}, u_k) + penalty (s + s^2)``, ``s = max(|p_{k+1}| - 0.5, 0)``."""
    x, u = res.states[1:], res.inputs
    s = np.maximum(np.abs(x[:, 0]) - cp.POSITION_LIMIT, 0.0)
    return float(np.sum(x**2 @ Q + u**2 @ R + pk.mpc.DEFAULT_STATE_PENALTY * (s + s**2)))


def position_limit(hard: bool) -> pk.StateConstraint:
    inf = np.inf
    return pk.state_box([-cp.POSITION_LIMIT, -inf, -inf, -inf], [cp.POSITION_LIMIT, inf, inf, inf], hard=hard, name="cart_limit")


def fit(M: int, seed: int) -> tuple[pk.KernelEmbedding, float]:
    data = cp.sample_data(M, rng=seed)
    start = time.perf_counter()
    emb = pk.KernelEmbedding(prior=cp.prior_model(), regularization="loo", standardize=True).fit(data.X, data.U, data.Y)
    return emb, time.perf_counter() - start


def prediction_rmse(models: dict[str, object], n: int = 200) -> dict[str, list[float]]:
    """One-step RMSE per state of each model's mean prediction on fresh disturbed transitions."""
    test = cp.sample_data(n, rng=12345)
    out = {}
    for name, model in models.items():
        pred = pk.mpc.PredictionModel(model)
        Y = np.array([pred.next_state(x, u) for x, u in zip(test.X, test.U)])
        out[name] = np.sqrt(np.mean((Y - test.Y) ** 2, axis=0)).tolist()
    return out


def run_one(model: object, hard: bool, solver: str, x0: np.ndarray, n_steps: int, seed: int, terminal) -> tuple[dict, pk.SimulationResult]:
    problem = pk.MPCProblem(model, horizon=HORIZON, stage_cost=stage_cost, terminal_cost=terminal, input_box=cp.INPUT_BOX,
                            state_constraints=[position_limit(hard)])
    ctrl = pk.MPCController(problem, solver=solver)
    res = pk.simulate(cp.true_model(), ctrl, x0, n_steps, disturbance=cp.disturbance, rng=1000 + seed)
    p, theta = res.states[:, 0], res.states[:, 2]
    upright = bool(np.all(np.abs(theta) < np.pi / 2) and np.all(np.abs(res.states[-SETTLE:, [0, 2]]) < 0.1))
    row = {
        "E": float(np.sum(p[1:] ** 2 + theta[1:] ** 2)),
        "J": closed_loop_cost(res),
        "violation": float(max(np.max(np.abs(p)) - cp.POSITION_LIMIT, 0.0)),
        "predicted_violation": float(np.max(res.state_violation)),
        "failures": int(np.sum(res.fallback)),
        "infeasible": int(sum(s == "infeasible" for s in res.status)),
        "stabilised": upright,
        "times": res.step_times,
    }
    return row, res


def summary(values: list[float]) -> dict[str, object]:
    v = np.asarray(values, dtype=float)
    return {"median": float(np.median(v)), "min": float(v.min()), "max": float(v.max()), "per_seed": v.tolist()}


def run(args: argparse.Namespace) -> int:
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    n_seeds, n_steps, M = (2, 60, 150) if args.quick else (5, 100, args.M)
    seeds = [args.seed + k for k in range(n_seeds)]
    terminal, _ = pk.mpc.lqr_terminal_cost(cp.prior_model(), np.zeros(4), np.zeros(1), Q, R)
    rows: dict[tuple[str, str], list[dict]] = {}
    shown: dict[str, pk.SimulationResult] = {}
    shown_failures = -1
    rmse, fit_times, shown_seed = {}, [], seeds[0]
    for i, seed in enumerate(seeds):
        emb, fit_time = fit(M, seed)
        fit_times.append(fit_time)
        models = {"pike": emb, "prior": cp.prior_model(), "oracle": cp.mean_model()}
        if i == 0:
            rmse = prediction_rmse(models)
        x0 = cp.initial_state(seed)
        print(f"seed {seed}: x0 = {np.round(x0, 3).tolist()}, fitted M={M} in {fit_time:.2f} s", flush=True)
        these = {}
        for name in MODELS:
            for mode in MODES:
                row, res = run_one(models[name], mode == "hard", args.solver, x0, n_steps, seed, terminal)
                rows.setdefault((name, mode), []).append(row)
                these[(name, mode)] = res
                print(f"  {name:6s} {mode:13s} E {row['E']:8.3f}  J {row['J']:9.2f}  violation {row['violation']:.4f}  failures {row['failures']:3d}"
                      f"  stabilised {row['stabilised']}  median step {1e3 * np.median(row['times']):.1f} ms", flush=True)
        failures = rows[("prior", "hard")][-1]["failures"]
        if failures > shown_failures:  # the figure shows the seed where the hard constraint fails most
            shown, shown_failures, shown_seed = these, failures, seed
    runs = []
    for (name, mode), rs in rows.items():
        t = np.concatenate([r["times"] for r in rs])
        runs.append({
            "model": name, "constraint": mode, "solver": args.solver, "M": M if name == "pike" else None,
            "stabilisation_error": summary([r["E"] for r in rs]),
            "closed_loop_cost": summary([r["J"] for r in rs]),
            "max_violation": summary([r["violation"] for r in rs]),
            "max_predicted_violation": summary([r["predicted_violation"] for r in rs]),
            "solver_failures": int(sum(r["failures"] for r in rs)),
            "solver_failures_per_seed": [r["failures"] for r in rs],
            "infeasible_steps": int(sum(r["infeasible"] for r in rs)),
            "stabilised": int(sum(r["stabilised"] for r in rs)),
            "step_time_s": {"median": float(np.median(t)), "p99": float(np.percentile(t, 99))},
        })
    result = {
        "problem": "cart-pole stabilisation near the cart limit |p| <= 0.5 (pikempc.models.cartpole), H = 10 MPC",
        "seeds": seeds, "n_steps": n_steps, "dt": cp.DT, "M": M, "horizon": HORIZON, "penalty": pk.mpc.DEFAULT_STATE_PENALTY,
        "error": "E = sum_k p_k^2 + theta_k^2 over the closed loop; violation = max_k max(|p_k| - 0.5, 0); "
                 "closed_loop_cost = sum_k l(x_{k+1}, u_k) + penalty (s_k + s_k^2), s_k = max(|p_{k+1}| - 0.5, 0)",
        "fit_time_s": float(np.median(fit_times)),
        "prediction_rmse": rmse,
        "runs": runs,
    }
    (out / "cartpole_mpc.json").write_text(json.dumps(result, indent=2))
    print("\nmodel   constraint     E median [min, max]          J median [min, max]            violation max   failures  stabilised")
    for r in runs:
        e, j, v = r["stabilisation_error"], r["closed_loop_cost"], r["max_violation"]
        print(f"{r['model']:7s} {r['constraint']:13s}  {e['median']:8.3f} [{e['min']:.3f}, {e['max']:.3f}]"
              f"  {j['median']:9.2f} [{j['min']:.2f}, {j['max']:.2f}]  {v['max']:13.4f}"
              f"   {r['solver_failures']:8d}  {r['stabilised']}/{len(seeds)}")
    plot(shown, shown_seed, out / "cartpole_mpc.png")
    print(f"wrote {out / 'cartpole_mpc.json'} and {out / 'cartpole_mpc.png'}")
    return 0


def plot(runs: dict[tuple[str, str], pk.SimulationResult], seed: int, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(3, 1, figsize=(8, 8), sharex=True)
    colors = {"pike": "C0", "prior": "C3", "oracle": "k"}
    for (name, mode), res in runs.items():
        style = {"color": colors[name], "ls": "--" if mode == "hard" else "-", "lw": 1.0 if name == "oracle" else 1.5}
        axes[0].plot(res.time, res.states[:, 0], label=f"{name} ({mode})", **style)
        axes[1].plot(res.time, res.states[:, 2], **style)
        axes[2].step(res.time[:-1], res.inputs[:, 0], where="post", **style)
    for sign in (-1, 1):
        axes[0].axhline(sign * cp.POSITION_LIMIT, color="k", lw=0.8)
    axes[0].set_ylim(-1.0, 1.0)
    axes[1].set_ylim(-1.0, 1.0)
    axes[0].set_ylabel("cart p (m)")
    axes[1].set_ylabel("pole theta (rad)")
    axes[2].set_ylabel("force F (N)")
    axes[2].set_xlabel("t (s)")
    axes[0].legend(fontsize=7, ncol=2)
    axes[0].set_title(f"seed {seed}: exact-penalty (solid) and hard (dashed) cart limit |p| <= {cp.POSITION_LIMIT}")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--out", type=Path, default=Path("out"))
    parser.add_argument("--quick", action="store_true", help="2 seeds, 60 steps, M = 150")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--M", type=int, default=300)
    parser.add_argument("--solver", default="auto", help="the MPC solver of every controller (default 'auto')")
    _blas.add_argument(parser)
    args = parser.parse_args(argv)
    with threadpool_limits(limits=args.blas_threads or 1, user_api="blas"):  # see examples/_blas.py
        return run(args)


if __name__ == "__main__":
    raise SystemExit(main())
