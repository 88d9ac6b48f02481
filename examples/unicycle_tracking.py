"""PAPER.md 5.3: nonholonomic target tracking with PIKE, data-driven embeddings, the prior and an oracle.

Every run tracks the same target from the same x0 over N = 60 steps under the same sampled
disturbance sequence per seed (common random numbers); each seed draws a new data sample.

Runs (``method``, M, sigma), in ``runs``:
  pike (500, 0.75, the residual form, ``FORM``), pike_paper_form (500, 0.75, the paper's form,
  PAPER.md section 6), data_driven (500 and 5000, sigma 0.75 and 3), prior (no data),
  oracle (true model at its mean disturbance, no data), pike_continuous (500, 0.75, IPOPT,
  residual form), pike_auto (500, the library's defaults: ``KernelEmbedding(prior,
  regularization="loo")`` selects lambda and the state and input length scales, and falls back
  to the prior away from the data).

A variant whose data region covers the target path (x1 in [-1.2, 5.2], x2 in [-1.2, 1.2], x3 in
[-pi, pi]; its own data sample per seed), in ``wide_data_region.runs``: pike and pike_paper_form
(500, 0.75), pike_auto (500) and data_driven (5000, sigma 3), same target, x0 and disturbance
sequences.

lambda is selected by leave-one-out on each embedding's mean regression targets (Y for the
data-driven embedding, Y - F~ for PIKE); for M > 1000 the selection uses the first 1000
samples (the O(M^3) eigendecomposition of a 5000 x 5000 Gram matrix costs minutes on the
2-core machines). ``fit_time_s`` is the fit with the selected lambda plus the controller's
precomputation (everything before the first step); the selection is timed separately.

``--quick``: two seeds, and the M = 5000 runs (both regions) on the first seed only.

The runs go through ``pikempc.experiments``: one task per seed and run (``study_task``), on 2
worker processes by default, serially with ``--quick`` (too short to repay the workers'
start-up); ``--executor serial|processes|dask``, ``--workers``, ``--scheduler``, ``--cache``.
Every task draws its seed's data samples and disturbance sequence
from ``np.random.default_rng([base_seed, seed, 0])``, ``[.., 2]`` (wide region) and ``[.., 1]``
explicitly, as the serial loop did (common random numbers across runs), and the runs that
shared one leave-one-out selection of lambda (pike, pike_continuous, pike_paper_form) still use
the one made with the first of them (the residual-form pike run), each task making it again:
every executor writes the same JSON (timings and ``execution`` aside).

Usage::

    MPLBACKEND=Agg python3 examples/unicycle_tracking.py --out DIR [--quick] [--seed N] [--seeds K] [--blas-threads K]
        [--executor serial|processes|dask] [--workers N] [--scheduler ADDRESS] [--cache DIR]

Writes ``DIR/unicycle_tracking.json`` and ``DIR/unicycle_tracking.png``.
"""

from __future__ import annotations

import argparse
import os

import _blas  # examples/_blas.py: BLAS threads, set before numpy is imported
import _study  # examples/_study.py: --executor, --workers, --scheduler, --cache


def _parse(argv: list[str] | None = None) -> argparse.Namespace:
    return _study.parse_with_executor(_blas.seeded_parser(__doc__.split("\n")[0], quick_help="two seeds, the M=5000 runs on the first only (well under a minute)"), argv)


ARGS = _parse() if __name__ == "__main__" else None
if ARGS is not None:
    _blas.configure(ARGS.blas_threads)
os.environ.setdefault("MPLBACKEND", "Agg")

import json  # noqa: E402
import time  # noqa: E402
from dataclasses import dataclass  # noqa: E402

import numpy as np  # noqa: E402

import pikempc as pk  # noqa: E402
from pikempc.models import unicycle as uc  # noqa: E402

LOO_SUBSET = 1000
#: The form of the embedded cost of the "pike" runs (PAPER.md section 6); "pike_paper_form" runs the paper's.
FORM = "residual"
#: The data region of the variant that covers the target path (x1 up to 4.9).
WIDE_LOW = np.array([-1.2, -1.2, -np.pi])
WIDE_HIGH = np.array([5.2, 1.2, np.pi])
PRIOR, MEAN_MODEL, PLANT = uc.prior_model(), uc.mean_model(), uc.true_model()  # one instance each: their batched steps are built once
#: Steps whose target lies inside the data region |z_1|, |z_2| <= 1.2 (t = 0..22).
INSIDE = np.all(np.abs(uc.target(uc.N_STEPS)) <= uc.STATE_HIGH[:2] + 1e-9, axis=1)
#: The same for the wide data region (every step).
INSIDE_WIDE = np.all((uc.target(uc.N_STEPS) >= WIDE_LOW[:2] - 1e-9) & (uc.target(uc.N_STEPS) <= WIDE_HIGH[:2] + 1e-9), axis=1)


@dataclass(frozen=True)
class RunSpec:
    method: str
    M: int
    sigma: float | None = None
    wide: bool = False  # the data region that covers the target path

    @property
    def label(self) -> str:
        names = {"pike": "PIKE", "pike_paper_form": "PIKE paper form", "data_driven": "data-driven", "prior": "prior only", "oracle": "oracle", "pike_continuous": "PIKE continuous-u", "pike_auto": "PIKE library defaults"}
        extra = f" M={self.M}" if self.M else ""
        extra += f" $\\sigma$={self.sigma:g}" if self.method == "data_driven" else ""
        extra += " (wide data region)" if self.wide else ""
        return names[self.method] + extra

    @property
    def form(self) -> str | None:
        """The embedding's form (None: no embedding)."""
        if not self.method.startswith("pike"):
            return None  # no embedding, or the data-driven one (where both forms coincide)
        return "paper" if self.method == "pike_paper_form" else FORM


RUNS = (
    RunSpec("pike", 500, 0.75),
    RunSpec("data_driven", 500, 0.75),
    RunSpec("data_driven", 5000, 0.75),
    RunSpec("data_driven", 500, 3.0),
    RunSpec("data_driven", 5000, 3.0),
    RunSpec("prior", 0),
    RunSpec("oracle", 0),
    RunSpec("pike_continuous", 500, 0.75),
    RunSpec("pike_paper_form", 500, 0.75),
    RunSpec("pike_auto", 500),
)
WIDE_RUNS = (
    RunSpec("pike", 500, 0.75, wide=True),
    RunSpec("pike_paper_form", 500, 0.75, wide=True),
    RunSpec("pike_auto", 500, wide=True),
    RunSpec("data_driven", 5000, 3.0, wide=True),
)


def embedding(spec: RunSpec, regularization: float | str) -> pk.KernelEmbedding:
    # without a prior both forms are the data-driven embedding (the library reports form_ "paper")
    prior, form = (PRIOR, spec.form) if spec.method.startswith("pike") else (None, "paper")
    kernel = None if spec.sigma is None else pk.GaussianKernel(spec.sigma)  # None: the length scales are selected too
    return pk.KernelEmbedding(prior, kernel=kernel, regularization=regularization, form=form)


def select_lambda(spec: RunSpec, data: pk.TransitionData) -> tuple[float, float]:
    """lambda by leave-one-out (on at most LOO_SUBSET samples) and the seconds it took."""
    n = min(spec.M, LOO_SUBSET)
    start = time.perf_counter()
    emb = embedding(spec, "loo").fit(data.X[:n], data.U[:n], data.Y[:n])
    return emb.regularization_, time.perf_counter() - start


def build_controller(spec: RunSpec, data: pk.TransitionData, lam: float | None) -> tuple[pk.control.Controller, float]:
    """The run's controller and the seconds its fit and precomputation took."""
    cost, actions = pk.TrackingCost([0, 1]), uc.action_set()
    start = time.perf_counter()
    if spec.method in ("prior", "oracle"):
        model = PRIOR if spec.method == "prior" else MEAN_MODEL
        ctrl = pk.greedy_controller(model, actions=actions, cost=cost)
        return ctrl, time.perf_counter() - start
    X, U, Y = data.X[: spec.M], data.U[: spec.M], data.Y[: spec.M]
    emb = embedding(spec, lam).fit(X, U, Y)
    ctrl = pk.ActionSetController(emb, actions=actions, cost=cost)
    if spec.method == "pike_continuous":
        ctrl = pk.ContinuousController(ctrl, box=uc.INPUT_BOX)
    return ctrl, time.perf_counter() - start


def _inside(spec: RunSpec) -> np.ndarray:
    """Steps whose target lies inside the run's data region."""
    return INSIDE_WIDE if spec.wide else INSIDE


def _selection_key(spec: RunSpec) -> tuple:
    """Runs with the same key share one leave-one-out selection of lambda."""
    return ("pike" if spec.method.startswith("pike") else spec.method, spec.M, spec.sigma, spec.wide)


def study_task(config: dict, rng: np.random.Generator) -> dict:
    """One run on one seed: the record of a module-level function of its configuration, for any executor.

    The data samples and the disturbance sequence derive from ``(base_seed, seed)`` explicitly, as
    in the serial protocol (common random numbers across runs); the study's ``rng`` is unused.
    lambda is selected with the first run of :data:`RUNS` + :data:`WIDE_RUNS` that shares the
    run's selection key, as the serial loop shared it.
    """
    spec = RunSpec(config["method"], config["M"], config["sigma"], config["wide"])
    base, s = config["base_seed"], config["seed"]
    if spec.wide:
        sample = uc.sample_data(max(r.M for r in WIDE_RUNS), rng=np.random.default_rng([base, s, 2]), low=WIDE_LOW, high=WIDE_HIGH)
    else:
        sample = uc.sample_data(max(r.M for r in RUNS), rng=np.random.default_rng([base, s, 0]))
    lam, loo_time = (None, 0.0)
    if spec.method == "pike_auto":
        lam = "loo"  # selected inside the fit, with the length scales (timed as part of it)
    elif spec.M:
        leader = next(r for r in RUNS + WIDE_RUNS if _selection_key(r) == _selection_key(spec))
        lam, loo_time = select_lambda(leader, sample)
    ctrl, fit_time = build_controller(spec, sample, lam)
    lam = ctrl.embedding.regularization_ if lam == "loo" else lam
    res = pk.simulate(PLANT, ctrl, uc.X0, uc.N_STEPS, reference=uc.target(uc.N_STEPS), disturbance=uc.disturbance, rng=np.random.default_rng([base, s, 1]))
    per_step = res.tracking_errors()
    inside = _inside(spec)
    record = {
        "E": float(per_step.sum()), "E_in": float(per_step[inside].sum()), "E_out": float(per_step[~inside].sum()),
        "fit": fit_time, "loo": loo_time, "lam": None if lam is None else float(lam), "steps": res.step_times.tolist(),
        "control": res.control_time, "fallback": int(res.fallback.sum()), "status": list(res.status),
    }
    if s == 0 and not spec.wide:  # the figure's trajectories
        record.update(states=res.states.tolist(), tracking_errors=per_step.tolist())
    return record


def configurations(base_seed: int, n_seeds: int, quick: bool) -> list[dict]:
    """One task per seed and run; the costliest (M = 5000, then continuous inputs) first so that workers finish together."""
    configs = [
        {"base_seed": base_seed, "seed": s, "method": spec.method, "M": spec.M, "sigma": spec.sigma, "wide": spec.wide}
        for s in range(n_seeds) for spec in RUNS + WIDE_RUNS
        if not (quick and spec.M > 1000 and s > 0)
    ]
    return sorted(configs, key=lambda c: 0 if c["M"] > 1000 else 1 if c["method"] == "pike_continuous" else 2)


def run(args: argparse.Namespace) -> dict:
    os.makedirs(args.out, exist_ok=True)
    n_seeds = args.seeds if args.seeds is not None else (2 if args.quick else 5)
    if n_seeds < 1:
        raise SystemExit(f"--seeds: expected a positive integer, got {n_seeds}")
    ref = uc.target(uc.N_STEPS)
    all_runs = RUNS + WIDE_RUNS
    t_all = time.perf_counter()
    configs = configurations(args.seed, n_seeds, args.quick)
    print(f"{len(configs)} tasks on executor {args.executor!r} ...", flush=True)
    table = _study.run(_study.function(__file__, "study_task"), configs, args, name="unicycle_tracking")
    by_key = {(row["seed"], RunSpec(row["method"], row["M"], row["sigma"], row["wide"])): row for row in table.rows}
    per_run: dict[RunSpec, dict[str, list]] = {spec: {k: [] for k in ("E", "E_in", "E_out", "fit", "loo", "lam", "steps", "control", "fallback", "status")} for spec in all_runs}
    first_seed: dict[str, _study.Trajectory] = {}
    for s in range(n_seeds):
        for spec in all_runs:
            row = by_key.get((s, spec))
            if row is None:
                continue  # --quick: not run on this seed
            rec = per_run[spec]
            for k in ("E", "E_in", "E_out", "fit", "loo", "lam", "control", "fallback"):
                rec[k].append(row[k])
            rec["steps"].append(np.array(row["steps"]))
            rec["status"].extend(row["status"])
            if s == 0 and not spec.wide:
                first_seed[spec.label] = _study.Trajectory(row["states"], row["tracking_errors"])
            lam_text = "" if row["lam"] is None else f", lambda={row['lam']:.1e} (LOO {row['loo']:.2f} s)"
            print(
                f"[seed {s + 1}/{n_seeds}] {spec.label:<32} E={row['E']:9.3f}  fit={row['fit'] * 1e3:8.1f} ms  "
                f"steps={row['control'] * 1e3:8.1f} ms (median {np.median(row['steps']) * 1e3:.3f} ms){lam_text}",
                flush=True,
            )
    first_data = uc.sample_data(max(r.M for r in RUNS), rng=np.random.default_rng([args.seed, 0, 0]))
    runs_json = [summarise(spec, per_run[spec]) for spec in RUNS]
    wide_json = [summarise(spec, per_run[spec]) for spec in WIDE_RUNS]
    out = {
        "experiment": "PAPER.md 5.3 nonholonomic vehicle tracking",
        "seeds": n_seeds,
        "base_seed": args.seed,
        "n_steps": uc.N_STEPS,
        "n_actions": len(uc.action_set()),
        "x0": uc.X0.tolist(),
        "tracking_error_definition": "E = sum_{t=0}^{N-1} ||(x1, x2)_{t+1} - z_t||^2",
        "regularization_convention": "W = (G + lambda I)^-1, lambda unscaled, selected by leave-one-out",
        "form": {"pike": FORM, "pike_continuous": FORM, "pike_paper_form": "paper", "note": "PAPER.md section 6; without a prior both forms are the data-driven embedding"},
        "data_region": {"low": uc.STATE_LOW.tolist(), "high": uc.STATE_HIGH.tolist()},
        "runs": runs_json,
        "wide_data_region": {
            "description": "the same task with a data region that covers the target path (own data sample per seed)",
            "data_region": {"low": WIDE_LOW.tolist(), "high": WIDE_HIGH.tolist()},
            "runs": wide_json,
        },
        "execution": _study.execution(args, len(configs)),
        "wall_time_s": time.perf_counter() - t_all,
    }
    with open(os.path.join(args.out, "unicycle_tracking.json"), "w") as fh:
        json.dump(out, fh, indent=2)
    figure(first_seed, ref, first_data, os.path.join(args.out, "unicycle_tracking.png"))
    print_table(runs_json)
    print(f"\nwide data region x1 in [{WIDE_LOW[0]:g}, {WIDE_HIGH[0]:g}]:")
    print_table(wide_json)
    return out


def summarise(spec: RunSpec, rec: dict[str, list]) -> dict:
    steps = np.concatenate(rec["steps"])
    E = np.array(rec["E"])
    inside = _inside(spec)
    return {
        "method": spec.method,
        "form": spec.form,
        "label": spec.label.replace("$\\sigma$", "sigma"),
        "M": spec.M,
        "sigma": spec.sigma,
        "tracking_error": {"median": float(np.median(E)), "min": float(E.min()), "max": float(E.max()), "per_seed": E.tolist()},
        "tracking_error_inside_data_region": {"median": float(np.median(rec["E_in"])), "steps": int(inside.sum())},
        "tracking_error_outside_data_region": {"median": float(np.median(rec["E_out"])), "steps": int((~inside).sum())},
        "fit_time_s": float(np.median(rec["fit"])),
        "control_time_s": float(np.median(rec["control"])),
        "total_time_s": float(np.median(np.array(rec["fit"]) + np.array(rec["control"]))),
        "step_time_s": {"median": float(np.median(steps)), "max": float(steps.max())},
        "regularization": rec["lam"],
        "loo_time_s": float(np.median(rec["loo"])),
        "loo_samples": min(spec.M, LOO_SUBSET) if spec.M else 0,
        "fallback_steps": int(np.sum(rec["fallback"])),
        "statuses": sorted(set(rec["status"])),
    }


def figure(results: dict, ref: np.ndarray, data: pk.TransitionData, path: str) -> None:
    import matplotlib.pyplot as plt

    from pikempc.plotting import plot_planar_tracking

    fig = plot_planar_tracking(
        results, ref, data=data.X[:500], region=(uc.STATE_LOW[0], uc.STATE_HIGH[0], uc.STATE_LOW[1], uc.STATE_HIGH[1]),
        title="Unicycle target tracking (first seed; sampled states: M = 500)",
    )
    fig.savefig(path, dpi=130)
    plt.close(fig)
    print(f"wrote {path}")


def print_table(runs: list[dict]) -> None:
    print(f"\n{'run':<46} {'M':>5} {'E median':>9} {'E min':>8} {'E max':>8} {'E in':>8} {'E out':>8} {'fit ms':>8} {'ctrl ms':>8} {'step ms':>8} {'max ms':>8}  lambda")
    for r in runs:
        E = r["tracking_error"]
        lam = ", ".join(f"{v:.0e}" for v in r["regularization"] if v is not None) or "-"
        print(
            f"{r['label']:<46} {r['M']:>5} {E['median']:9.3f} {E['min']:8.3f} {E['max']:8.3f} "
            f"{r['tracking_error_inside_data_region']['median']:8.3f} {r['tracking_error_outside_data_region']['median']:8.3f} {r['fit_time_s'] * 1e3:8.1f} "
            f"{r['control_time_s'] * 1e3:8.1f} {r['step_time_s']['median'] * 1e3:8.3f} {r['step_time_s']['max'] * 1e3:8.3f}  {lam}"
        )


if __name__ == "__main__":
    run(ARGS)
