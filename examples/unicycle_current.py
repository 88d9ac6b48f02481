"""The vehicle of PAPER.md 5.3 in a uniform head current the prior does not know: where the prior's error matters.

Everything as PAPER.md 5.3 (dynamics, Exp(scale 0.1) disturbance held over each 0.1 s step,
data region [-1.2, 1.2]^2 x [-pi, pi], input box, M = 500, the 210-action grid, the one-step
cost E||(y1, y2) - z_t||^2, N = 60) except:

* the true plant adds a uniform current of -0.5 m/s to x1' (``uc.true_model(current=-0.5)``);
  the prior (``uc.prior_model()``) knows neither the current nor the disturbance;
* the target is the 5.3 triangle path slowed so that it stays in the data region,
  ``z_t = (s_t, tri(s_t))``, ``s_t = -1 + 0.035 (t + 1)``;
* ``x0 = (-1, 0.5, 3 pi / 4)``.

Runs (``method``, ``form``, M, sigma), all from the same x0 under the same disturbance sequence
per seed (common random numbers), each seed with a new data sample:
  pike (residual and paper form, 500, 0.75), prior (greedy on the prior), oracle (greedy on the
  true model with its current at the mean disturbance), data_driven (500 with sigma 0.75 and 3;
  5000 with sigma 3), pike_continuous (ContinuousController, IPOPT) and pike_mpc (H = 10 MPC,
  IPOPT; stage cost of examples/unicycle_mpc.py), both forms each.

lambda is selected by leave-one-out on each embedding's mean regression targets (Y for the
data-driven embedding, Y - F~ for PIKE; ``regularization="loo"``), for M > 1000 on the first
1000 samples and then refitted on all M with the selected value. ``fit_time_s`` covers the
selection, the fit and the controller's precomputation (everything before the first step).

``--quick``: two seeds, the M = 5000 and the MPC runs on the first seed only.

The runs go through ``pikempc.experiments``: one task per seed and run (``study_task``), on 2
worker processes by default, serially with ``--quick`` (too short to repay the workers'
start-up); ``--executor serial|processes|dask``, ``--workers``, ``--scheduler``, ``--cache``.
Every task draws its seed's data sample and disturbance sequence
from ``np.random.default_rng([base_seed, seed, 0])`` and ``[base_seed, seed, 1]`` explicitly, as
the serial loop did, so every run of a seed meets the same disturbances (common random numbers)
and every executor writes the same JSON (timings and ``execution`` aside).

Usage::

    MPLBACKEND=Agg python3 examples/unicycle_current.py --out DIR [--quick] [--seed N] [--seeds K]
        [--executor serial|processes|dask] [--workers N] [--scheduler ADDRESS] [--cache DIR]

Writes ``DIR/unicycle_current.json`` and ``DIR/unicycle_current.png``.
"""

from __future__ import annotations

import argparse
import os

import _blas  # examples/_blas.py: BLAS threads, set before numpy is imported
import _study  # examples/_study.py: --executor, --workers, --scheduler, --cache


def _parse(argv: list[str] | None = None) -> argparse.Namespace:
    return _study.parse_with_executor(_blas.seeded_parser(__doc__.split("\n")[0], quick_help="two seeds, the M=5000 and MPC runs on the first only"), argv)


ARGS = _parse() if __name__ == "__main__" else None
if ARGS is not None:
    _blas.configure(ARGS.blas_threads)
os.environ.setdefault("MPLBACKEND", "Agg")

import json  # noqa: E402
import time  # noqa: E402
from dataclasses import dataclass  # noqa: E402

import casadi as ca  # noqa: E402
import numpy as np  # noqa: E402

import pikempc as pk  # noqa: E402
from pikempc.models import unicycle as uc  # noqa: E402

CURRENT = uc.CURRENT
X0 = uc.CURRENT_X0
N_STEPS = uc.N_STEPS
HORIZON = 10
LOO_SUBSET = 1000
PRIOR = uc.prior_model()
ORACLE_MODEL = uc.mean_model(current=CURRENT)
PLANT = uc.true_model(current=CURRENT)


target = uc.current_target  # z_t = (s_t, tri(s_t)), s_t = -1 + 0.035 (t + 1)


def stage_cost(x, u, r):
    """The MPC's stage cost (as examples/unicycle_mpc.py): tracking of (x1, x2) plus a small input penalty."""
    return ca.sumsqr(x[:2] - r) + 1e-3 * ca.sumsqr(u / ca.DM([1.0, 10.0]))


@dataclass(frozen=True)
class RunSpec:
    method: str
    M: int = 0
    sigma: float | None = None
    form: str | None = None

    @property
    def label(self) -> str:
        names = {"pike": "PIKE", "pike_continuous": "PIKE continuous-u", "pike_mpc": f"PIKE MPC H={HORIZON}", "prior": "prior only", "oracle": "oracle", "data_driven": "data-driven"}
        text = names[self.method]
        if self.method.startswith("pike"):
            text += f" ({self.form})" + ("" if self.sigma is None else f" $\\sigma$={self.sigma:g}")
        if self.method == "data_driven":
            text += f" M={self.M} " + ("LOO $\\sigma$" if self.sigma is None else f"$\\sigma$={self.sigma:g}")
        return text


#: PIKE selects lambda and its state and input length scales by leave-one-out (sigma None: the
#: library's automatic search); one PIKE run keeps sigma = 0.75 as in PAPER.md 5.3, for comparison.
#: The data-driven runs use the fixed sigma of PAPER.md 5.3, plus one with the automatic search.
RUNS = (
    RunSpec("pike", 500, None, "residual"),
    RunSpec("pike", 500, None, "paper"),
    RunSpec("pike", 500, 0.75, "residual"),
    RunSpec("prior"),
    RunSpec("oracle"),
    RunSpec("data_driven", 500, 0.75),
    RunSpec("data_driven", 500, 3.0),
    RunSpec("data_driven", 5000, 3.0),
    RunSpec("data_driven", 500, None),
    RunSpec("pike_continuous", 500, None, "residual"),
    RunSpec("pike_continuous", 500, None, "paper"),
    RunSpec("pike_mpc", 500, None, "residual"),
    RunSpec("pike_mpc", 500, None, "paper"),
)


def embedding(spec: RunSpec, regularization: float | str) -> pk.KernelEmbedding:
    # without a prior both forms are the data-driven embedding (the library reports form_ "paper")
    prior, form = (PRIOR, spec.form) if spec.method.startswith("pike") else (None, "paper")
    kernel = None if spec.sigma is None else pk.GaussianKernel(spec.sigma)
    return pk.KernelEmbedding(prior, kernel=kernel, regularization=regularization, form=form)


def fit(spec: RunSpec, data: pk.TransitionData) -> pk.KernelEmbedding:
    """The run's embedding, lambda by leave-one-out (on the first LOO_SUBSET samples when M is larger)."""
    X, U, Y = data.X[: spec.M], data.U[: spec.M], data.Y[: spec.M]
    n = min(spec.M, LOO_SUBSET)
    emb = embedding(spec, "loo").fit(X[:n], U[:n], Y[:n])
    if n < spec.M:
        emb = embedding(spec, emb.regularization_).fit(X, U, Y)
    return emb


def build_controller(spec: RunSpec, data: pk.TransitionData) -> tuple[pk.control.Controller, pk.KernelEmbedding | None]:
    cost, actions = pk.TrackingCost([0, 1]), uc.action_set()
    if spec.method in ("prior", "oracle"):
        return pk.greedy_controller(PRIOR if spec.method == "prior" else ORACLE_MODEL, actions=actions, cost=cost), None
    emb = fit(spec, data)
    if spec.method == "pike_mpc":
        problem = pk.MPCProblem(emb, horizon=HORIZON, stage_cost=stage_cost, n_reference=2, input_box=uc.INPUT_BOX)
        return pk.MPCController(problem, actions=actions), emb
    ctrl = pk.ActionSetController(emb, actions=actions, cost=cost)
    if spec.method == "pike_continuous":
        ctrl = pk.ContinuousController(ctrl, box=uc.INPUT_BOX)
    return ctrl, emb


def _hyperparameters(emb: pk.KernelEmbedding | None) -> dict | None:
    if emb is None:
        return None
    out = {"regularization": float(emb.regularization_), "form_": emb.form_}
    for h in emb.kernel_.hyperparameters:
        out[h.name] = np.asarray(h.value, dtype=np.float64).tolist()
    return out


def study_task(config: dict, rng: np.random.Generator) -> dict:
    """One run on one seed: the record of a module-level function of its configuration, for any executor.

    The data sample and the disturbance sequence derive from ``(base_seed, seed)`` explicitly, as
    in the serial protocol (common random numbers across runs); the study's ``rng`` is unused.
    """
    spec = RunSpec(config["method"], config["M"], config["sigma"], config["form"])
    base, s = config["base_seed"], config["seed"]
    data = uc.sample_data(max(r.M for r in RUNS), rng=np.random.default_rng([base, s, 0]), current=CURRENT)
    ref = target(N_STEPS + HORIZON - 1)  # the MPC looks H - 1 rows past the last step
    start = time.perf_counter()
    ctrl, emb = build_controller(spec, data)
    fit_time = time.perf_counter() - start
    res = pk.simulate(PLANT, ctrl, X0, N_STEPS, reference=ref, disturbance=uc.disturbance, rng=np.random.default_rng([base, s, 1]))
    errors = res.tracking_errors()
    record = {
        "E": float(errors.sum()), "fit": fit_time, "control": res.control_time, "steps": res.step_times.tolist(),
        "hyper": _hyperparameters(emb), "fallback": int(res.fallback.sum()), "status": list(res.status),
    }
    if s == 0:  # the figure's trajectories
        record.update(states=res.states.tolist(), tracking_errors=errors.tolist())
    return record


def configurations(base_seed: int, n_seeds: int, quick: bool) -> list[dict]:
    """One task per seed and run; the costliest (M = 5000, MPC, continuous) first so that workers finish together."""
    configs = [
        {"base_seed": base_seed, "seed": s, "method": spec.method, "M": spec.M, "sigma": spec.sigma, "form": spec.form}
        for s in range(n_seeds) for spec in RUNS
        if not (quick and s > 0 and (spec.M > LOO_SUBSET or spec.method == "pike_mpc"))
    ]
    cost = lambda c: 0 if c["M"] > LOO_SUBSET else 1 if c["method"] == "pike_mpc" else 2 if c["method"] == "pike_continuous" else 3  # noqa: E731
    return sorted(configs, key=cost)


def run(args: argparse.Namespace) -> dict:
    os.makedirs(args.out, exist_ok=True)
    n_seeds = args.seeds if args.seeds is not None else (2 if args.quick else 5)
    if n_seeds < 1:
        raise SystemExit(f"--seeds: expected a positive integer, got {n_seeds}")
    t_all = time.perf_counter()
    configs = configurations(args.seed, n_seeds, args.quick)
    print(f"{len(configs)} tasks on executor {args.executor!r} ...", flush=True)
    table = _study.run(_study.function(__file__, "study_task"), configs, args, name="unicycle_current")
    by_key = {(row["seed"], RunSpec(row["method"], row["M"], row["sigma"], row["form"])): row for row in table.rows}
    records: dict[RunSpec, dict[str, list]] = {spec: {k: [] for k in ("E", "fit", "control", "steps", "hyper", "fallback", "status", "seed")} for spec in RUNS}
    first: dict[str, _study.Trajectory] = {}
    for s in range(n_seeds):
        for spec in RUNS:
            row = by_key.get((s, spec))
            if row is None:
                continue  # --quick: not run on this seed
            rec = records[spec]
            for k in ("E", "fit", "control", "hyper", "fallback"):
                rec[k].append(row[k])
            rec["steps"].append(np.array(row["steps"]))
            rec["status"].extend(row["status"])
            rec["seed"].append(s)
            if s == 0:
                first[spec.label] = _study.Trajectory(row["states"], row["tracking_errors"])
            lam = "" if row["hyper"] is None else f", lambda={row['hyper']['regularization']:.1e}"
            print(f"[seed {s + 1}/{n_seeds}] {spec.label:<34} E={row['E']:9.4f}  fit={row['fit'] * 1e3:8.1f} ms  steps={row['control'] * 1e3:8.1f} ms{lam}", flush=True)
    first_data = uc.sample_data(max(r.M for r in RUNS), rng=np.random.default_rng([args.seed, 0, 0]), current=CURRENT)
    runs_json = [summarise(spec, records[spec]) for spec in RUNS]
    criterion = success_criterion(runs_json)
    out = {
        "experiment": "PAPER.md 5.3 vehicle in a uniform current of -0.5 m/s along x1 (unknown to the prior), slowed target inside the data region",
        "seeds": n_seeds,
        "base_seed": args.seed,
        "quick": bool(args.quick),
        "n_steps": N_STEPS,
        "n_actions": len(uc.action_set()),
        "x0": X0.tolist(),
        "current": CURRENT,
        "target": "z_t = (s_t, tri(s_t)), s_t = -1 + 0.035 (t + 1), t = 0..N-1",
        "tracking_error_definition": "E = sum_{t=0}^{N-1} ||(x1, x2)_{t+1} - z_t||^2",
        "regularization_convention": "W = (G + lambda I)^-1, lambda unscaled, selected by leave-one-out on the mean regression targets",
        "loo_subset": LOO_SUBSET,
        "form_note": "form: the KernelEmbedding form of a PIKE run (PAPER.md section 6); null for data_driven (without a prior both forms are the data-driven embedding) and for prior/oracle (no embedding)",
        "runs": runs_json,
        "success_criterion": criterion,
        "execution": _study.execution(args, len(configs)),
        "wall_time_s": time.perf_counter() - t_all,
    }
    with open(os.path.join(args.out, "unicycle_current.json"), "w") as fh:
        json.dump(out, fh, indent=2)
    figure(first, {spec.label: records[spec]["E"] for spec in RUNS}, first_data, os.path.join(args.out, "unicycle_current.png"))
    print_table(runs_json, criterion)
    return out


def summarise(spec: RunSpec, rec: dict[str, list]) -> dict:
    E = np.array(rec["E"])
    steps = np.concatenate(rec["steps"])
    return {
        "method": spec.method,
        "form": spec.form,
        "label": spec.label.replace("$\\sigma$", "sigma"),
        "M": spec.M,
        "sigma": spec.sigma,
        "horizon": HORIZON if spec.method == "pike_mpc" else 1,
        "seeds": rec["seed"],
        "tracking_error": {"median": float(np.median(E)), "min": float(E.min()), "max": float(E.max()), "per_seed": E.tolist()},
        "hyperparameters": rec["hyper"],
        "regularization": [None if h is None else h["regularization"] for h in rec["hyper"]],
        "loo_samples": min(spec.M, LOO_SUBSET),
        "fit_time_s": float(np.median(rec["fit"])),
        "control_time_s": float(np.median(rec["control"])),
        "total_time_s": float(np.median(np.array(rec["fit"]) + np.array(rec["control"]))),
        "step_time_s": {"median": float(np.median(steps)), "max": float(steps.max())},
        "fallback_steps": int(np.sum(rec["fallback"])),
        "statuses": sorted(set(rec["status"])),
    }


def success_criterion(runs: list[dict], factor: float = 3.0) -> dict:
    """Issue 9: PIKE (residual, action set, selected hyperparameters) beats the prior and every data-driven run by >= 3x on every seed."""
    pike = next(r for r in runs if r["method"] == "pike" and r["form"] == "residual" and r["sigma"] is None)
    by_seed = dict(zip(pike["seeds"], pike["tracking_error"]["per_seed"]))
    checks = []
    for r in runs:
        if r["method"] not in ("prior", "data_driven"):
            continue
        ratios = [E / by_seed[s] for s, E in zip(r["seeds"], r["tracking_error"]["per_seed"])]
        checks.append({"against": r["label"], "min_ratio": float(min(ratios)), "ratios": ratios, "holds": bool(min(ratios) >= factor)})
    return {"statement": f"PIKE (residual, action set) E at least {factor:g}x lower than the prior's and every data-driven run's, on every seed", "factor": factor, "holds": all(c["holds"] for c in checks), "checks": checks}


def figure(results: dict, errors: dict, data: pk.TransitionData, path: str) -> None:
    import matplotlib.pyplot as plt

    from pikempc.plotting import plot_tracking_comparison

    fig = plot_tracking_comparison(
        results, target(N_STEPS), errors, data=data.X[:500], region=(uc.STATE_LOW[0], uc.STATE_HIGH[0], uc.STATE_LOW[1], uc.STATE_HIGH[1]),
        title=f"Unicycle in a {CURRENT:g} m/s current along x1 (unknown to the prior); sampled states: M = 500",
    )
    fig.savefig(path, dpi=130)
    plt.close(fig)
    print(f"wrote {path}")


def print_table(runs: list[dict], criterion: dict) -> None:
    print(f"\n{'run':<36} {'M':>5} {'E median':>9} {'E min':>9} {'E max':>9} {'fit ms':>8} {'ctrl ms':>8} {'step ms':>8}  lambda")
    for r in runs:
        E = r["tracking_error"]
        lam = ", ".join(f"{v:.0e}" for v in r["regularization"] if v is not None) or "-"
        print(
            f"{r['label']:<36} {r['M']:>5} {E['median']:9.4f} {E['min']:9.4f} {E['max']:9.4f} {r['fit_time_s'] * 1e3:8.1f} "
            f"{r['control_time_s'] * 1e3:8.1f} {r['step_time_s']['median'] * 1e3:8.3f}  {lam}"
        )
    print(f"\nsuccess criterion ({criterion['statement']}): {'holds' if criterion['holds'] else 'does NOT hold'}")
    for c in criterion["checks"]:
        print(f"  vs {c['against']:<34} min ratio {c['min_ratio']:8.2f}")


if __name__ == "__main__":
    run(ARGS)
