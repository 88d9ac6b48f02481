"""Issue 9, item 3: does PIKE fall back to its prior away from the data?

A damped pendulum ``theta'' = -g/l sin(theta) - b theta' + u`` (g = 9.81, l = 1, b = 0.5),
dt = 0.05, RK4 (``pk.discretize``). Two wrong priors: g = 7 (with the true damping), and no
damping (b = 0, true g). Data: M samples with states uniform in a disc of radius R around the
origin, inputs uniform in [-1, 1], next states with Gaussian noise (std 1e-3); R = 0.25 and
R = 1, with and without ``standardize``.

Embeddings, all with ``regularization="loo"``:

* ``pike``: the library default (lambda and the state and input length scales selected, the
  correction shrunk by the data support: ``fallback="auto"``);
* ``pike_no_fallback``: the same selection with ``fallback=False``;
* ``pike_shared``, ``pike_shared_no_fallback``: one length scale shared by both kernels over the
  user grid ``logspace(-1, 1, 9)`` (0.1 .. 10; the setting of the issue's measurement), with and
  without the fallback.

Queries: held-out samples of the data distribution ("inside"), and states at 1, 3 and 6 data
radii from the data centre (random directions in the (theta, omega) plane, inputs uniform in
[-1, 1]). Error: ``|prediction - F(x, u)|`` against the noise-free true step, averaged over the
queries; reported as ratios to the prior's error, with the data support. The criterion (issue
9): the default's error at most 1.1x the prior's at 3 and 6 data radii, on every seed.

``--quick``: 2 seeds, M = 200 (about 15 s). Default: 5 seeds, M = 400 (about 1.5 min on 2 cores).
BLAS runs single-threaded unless ``--blas-threads K``.

Usage::

    MPLBACKEND=Agg python3 examples/support_study.py --out DIR [--quick] [--seed N]

Writes ``DIR/support_study.json`` and ``DIR/support_study.png``.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import _blas  # examples/_blas.py: the --blas-threads option
import casadi as ca
import numpy as np
from threadpoolctl import threadpool_limits

import pikempc as pk

G_TRUE, LENGTH, DAMPING, DT = 9.81, 1.0, 0.5, 0.05
PRIORS = {"wrong_g": {"g": 7.0, "b": DAMPING}, "no_damping": {"g": G_TRUE, "b": 0.0}}
#: (data radius R of the state disc, standardize): a small region where the residual is nearly
#: linear, and a wide one (where the LOO length scale extrapolates the correction far out)
CASES = ((0.25, False), (1.0, False), (0.25, True), (1.0, True))
U_MAX = 1.0
NOISE = 1e-3
LENGTH_SCALES = np.logspace(-1, 1, 9)
RADII = (1.0, 3.0, 6.0)


def pendulum(g: float, b: float) -> pk.DiscreteModel:
    """The pendulum with gravity ``g`` and damping ``b``, discretised by RK4 over DT."""
    rhs = lambda t, x, u, p: ca.vertcat(x[1], -p["g"] / p["l"] * ca.sin(x[0]) - p["b"] * x[1] + u[0])  # noqa: E731
    model = pk.ContinuousModel(rhs, states=["theta", "omega"], inputs=["u"], parameters={"g": g, "l": LENGTH, "b": b}, name="pendulum")
    return pk.discretize(model, DT, "rk4")


def disc(n: int, radius: float, rng: np.random.Generator) -> np.ndarray:
    """``n`` states uniform in the disc of ``radius`` around the origin."""
    r, phi = radius * np.sqrt(rng.uniform(size=n)), rng.uniform(0, 2 * np.pi, n)
    return np.column_stack([r * np.cos(phi), r * np.sin(phi)])


def ring(n: int, radius: float, rng: np.random.Generator) -> np.ndarray:
    phi = rng.uniform(0, 2 * np.pi, n)
    return radius * np.column_stack([np.cos(phi), np.sin(phi)])


def errors(true: np.ndarray, pred: np.ndarray) -> np.ndarray:
    return np.linalg.norm(pred - true, axis=1)


#: The embeddings compared (keyword arguments of KernelEmbedding besides the prior).
VARIANTS = {
    "pike": {},
    "pike_no_fallback": {"fallback": False},
    "pike_shared": {"kernel": pk.GaussianKernel(1.0), "length_scale_grid": LENGTH_SCALES},
    "pike_shared_no_fallback": {"kernel": pk.GaussianKernel(1.0), "length_scale_grid": LENGTH_SCALES, "fallback": False},
}
CRITERION = 1.1  # the default's error over the prior's, at 3 and 6 data radii


def evaluate(embs: dict[str, pk.KernelEmbedding], prior: pk.DiscreteModel, plant: pk.DiscreteModel, X: np.ndarray, U: np.ndarray) -> dict:
    """Mean errors of the prior and of every embedding, their ratios to the prior's, and the support at ``(X, U)``."""
    true = plant(X, U)
    e_prior = float(errors(true, prior(X, U)).mean())
    err = {name: float(errors(true, emb.predict(X, U)).mean()) for name, emb in embs.items()}
    s = embs["pike"].support(X, U)
    return {
        "support": {"mean": float(s.mean()), "min": float(s.min()), "max": float(s.max())},
        "error": {"prior": e_prior, **err},
        "ratio_to_prior": {name: v / e_prior for name, v in err.items()},
    }


def one_seed(case: dict, M: int, n_queries: int, n_curve: int, seed: int) -> dict:
    rng = np.random.default_rng(seed)
    R = case["data_radius"]
    plant, prior = pendulum(G_TRUE, DAMPING), pendulum(**PRIORS[case["prior"]])
    X, U = disc(M, R, rng), rng.uniform(-U_MAX, U_MAX, (M, 1))
    Y = plant(X, U) + NOISE * rng.normal(size=X.shape)
    embs, fit_time = {}, {}
    for name, kw in VARIANTS.items():
        start = time.perf_counter()
        embs[name] = pk.KernelEmbedding(prior, standardize=case["standardize"], regularization="loo", **kw).fit(X, U, Y)
        fit_time[name] = time.perf_counter() - start
    queries = {"inside": (disc(n_queries, R, rng), rng.uniform(-U_MAX, U_MAX, (n_queries, 1)))}
    for r in RADII:
        queries[f"{r:g}R"] = (ring(n_queries, r * R, rng), rng.uniform(-U_MAX, U_MAX, (n_queries, 1)))
    result = {
        "seed": seed,
        "selected": {name: repr(emb) for name, emb in embs.items()},
        "fallback_rank": {name: emb.fallback_rank_ for name, emb in embs.items()},
        "fit_time_s": fit_time,
        "queries": {name: evaluate(embs, prior, plant, Xq, Uq) for name, (Xq, Uq) in queries.items()},
    }
    # the support and the error ratios along the radius, for the figure
    rs = np.linspace(0.25, 8.0, n_curve)  # from R/4: at the centre itself the wrong-g prior is exact (sin 0 = 0)
    curve: dict = {"r_over_R": rs.tolist(), "support": [], **{k: [] for k in VARIANTS}}
    for r in rs:
        ev = evaluate(embs, prior, plant, ring(n_queries, r * R, rng), rng.uniform(-U_MAX, U_MAX, (n_queries, 1)))
        curve["support"].append(ev["support"]["mean"])
        for k in VARIANTS:
            curve[k].append(ev["ratio_to_prior"][k])
    result["curve"] = curve
    return result


def _stats(v: list[float]) -> dict:
    v = np.asarray(v)
    return {"median": float(np.median(v)), "min": float(v.min()), "max": float(v.max())}


def summary(runs: list[dict]) -> dict:
    """Median, min and max over the seeds of every ratio and of the support, per query set; the criterion."""
    out: dict = {}
    for q in runs[0]["queries"]:
        entry = {f"ratio_{k}": _stats([r["queries"][q]["ratio_to_prior"][k] for r in runs]) for k in VARIANTS}
        entry["support_mean"] = _stats([r["queries"][q]["support"]["mean"] for r in runs])
        entry["prior_error"] = _stats([r["queries"][q]["error"]["prior"] for r in runs])
        out[q] = entry
    worst = max(out[f"{r:g}R"]["ratio_pike"]["max"] for r in RADII if r >= 3)
    out["criterion"] = {"worst_ratio_at_3_to_6R": worst, "bound": CRITERION, "holds": bool(worst <= CRITERION)}
    return out


def figure(cases: list[dict], path: Path) -> None:
    import matplotlib.pyplot as plt

    n = len(cases)
    fig, axes = plt.subplots(2, (n + 1) // 2, figsize=(5.5 * ((n + 1) // 2), 8.5), constrained_layout=True, squeeze=False)
    for ax, case in zip(axes.ravel(), cases):
        runs = case["runs"]
        r_over_R = runs[0]["curve"]["r_over_R"]
        for k, style in zip(VARIANTS, ("-", "--", ":", "-.")):
            ax.semilogy(r_over_R, np.median([r["curve"][k] for r in runs], axis=0), ls=style, label=f"{k} / prior")
        ax.axhline(1.0, color="0.5", lw=0.8)
        ax.set_xlabel("distance from the data centre / data radius R")
        ax.set_ylabel("error ratio to the prior")
        ax.set_title(f"{case['prior']}, R = {case['data_radius']:g}, standardize={case['standardize']}", fontsize="small")
        twin = ax.twinx()
        twin.plot(r_over_R, np.median([r["curve"]["support"] for r in runs], axis=0), "k-", lw=0.8, alpha=0.6, label="data support s (pike)")
        twin.set_ylim(0, 1.05)
        twin.set_ylabel("data support s")
        h1, l1 = ax.get_legend_handles_labels()
        h2, l2 = twin.get_legend_handles_labels()
        ax.legend(h1 + h2, l1 + l2, fontsize="x-small", loc="upper left")
    for ax in axes.ravel()[n:]:
        ax.set_visible(False)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--out", required=True, help="output directory for the JSON and the figure")
    parser.add_argument("--quick", action="store_true", help="two seeds, M = 200, fewer queries (under a minute)")
    parser.add_argument("--seed", type=int, default=0, help="base seed")
    _blas.add_argument(parser)
    args = parser.parse_args(argv)
    with threadpool_limits(limits=args.blas_threads or 1, user_api="blas"):  # see examples/_blas.py
        return run(args)


def run(args: argparse.Namespace) -> int:
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    n_seeds, M, n_queries, n_curve = (2, 200, 100, 17) if args.quick else (5, 400, 300, 33)
    cases = []
    for radius, standardize in CASES:
        for name in PRIORS:
            case = {"prior": name, "prior_parameters": PRIORS[name], "data_radius": radius, "standardize": standardize}
            runs = []
            for i in range(n_seeds):
                start = time.perf_counter()
                runs.append(one_seed(case, M, n_queries, n_curve, args.seed + 1000 * i))
                print(f"[{name}, R = {radius:g}, standardize={standardize}] seed {i + 1}/{n_seeds} done in {time.perf_counter() - start:.1f} s",
                      file=sys.stderr, flush=True)
            cases.append({**case, "summary": summary(runs), "runs": runs})
    doc = {
        "setting": {
            "true": {"g": G_TRUE, "l": LENGTH, "b": DAMPING}, "dt": DT, "method": "rk4", "M": M,
            "u_range": [-U_MAX, U_MAX], "noise_std": NOISE, "shared_length_scale_grid": LENGTH_SCALES.tolist(),
            "variants": {k: {n: (v.tolist() if isinstance(v, np.ndarray) else repr(v)) for n, v in kw.items()} for k, kw in VARIANTS.items()},
            "seeds": n_seeds, "queries_per_set": n_queries,
            "error": "mean |prediction - F_true(x, u)| over the queries; ratios are to the prior's mean error",
        },
        "cases": cases,
    }
    (out / "support_study.json").write_text(json.dumps(doc, indent=1))
    figure(cases, out / "support_study.png")
    for case in cases:
        sm = case["summary"]
        print(f"prior {case['prior']}, R = {case['data_radius']:g}, standardize={case['standardize']}: "
              f"criterion (pike <= {CRITERION} x prior at 3-6 R) {'holds' if sm['criterion']['holds'] else 'FAILS'} "
              f"(worst {sm['criterion']['worst_ratio_at_3_to_6R']:.3g})")
        print(f"  {'queries':8s} {'s':>6s} " + " ".join(f"{k + '/prior':>30s}" for k in VARIANTS))
        for q in ("inside",) + tuple(f"{r:g}R" for r in RADII):
            e = sm[q]
            cells = [f"{e['ratio_' + k]['median']:.3g} [{e['ratio_' + k]['min']:.3g}, {e['ratio_' + k]['max']:.3g}]" for k in VARIANTS]
            print(f"  {q:8s} {e['support_mean']['median']:6.3f} " + " ".join(f"{c:>30s}" for c in cells))
    return 0


if __name__ == "__main__":
    sys.exit(main())
