"""Benchmark the embedding: fit versus a bare Cholesky factorisation, and per-point queries.

For M in {500, 1000, 2000, 5000} samples of a 5-dimensional (x, u) (3 states, 2 inputs), prints
the median over repeats of

- ``gram``: the Gram matrix alone (``GaussianKernel.gram``),
- ``cho``: a bare ``scipy.linalg.cho_factor`` of a same-size SPD matrix,
- ``fit``: ``KernelEmbedding.fit`` (validation, Gram, factorisation, coefficient solve), for the
  data-driven embedding and for PIKE with a CasADi prior,
- the ratio ``fit / (gram + cho)`` (goal: <= 1.5),
- one mean prediction and one embedded expectation at a new point: ``expectation`` (which
  solves for the cost's sample weights, O(M^2)) and an ``EmbeddedCost`` whose weights are
  precomputed (O(M d) per point).

Then the automatic hyperparameter selection (``regularization="loo"`` without kernels: lambda and
the state and input length scales, :mod:`pikempc.embedding.search`) on the unicycle data of
PAPER.md 5.3 (``standardize=True``), PIKE and data-driven, at M in ``--selection-sizes``
(default 500 and 5000): seconds, evaluations, the selected values and their leave-one-out score;
and, at the first size, the full search measured in the same run: every pair of the automatic
search's final (widened) grids, one eigendecomposition of the full Gram matrix each.

    python examples/benchmark_embedding.py [--out DIR] [--quick] [--seed N] [--sizes 500 1000] [--repeats 5]
                                           [--selection-sizes 500 5000] [--blas-threads K]

BLAS runs single-threaded by default (examples/_blas.py: OpenBLAS threads competing with other
processes on a shared 2-core machine slow the eigendecompositions down by large factors);
``--blas-threads 2`` measures the threaded case. With ``--out`` the figures (and the machine's
load) are also written to ``DIR/benchmark_embedding.json``.
"""

from __future__ import annotations

import argparse
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import _blas  # noqa: E402  (examples/_blas.py: BLAS threads, set before numpy is imported)

if __name__ == "__main__":
    _pre = argparse.ArgumentParser(add_help=False)
    _blas.add_argument(_pre)
    _blas.configure(_pre.parse_known_args()[0].blas_threads)

import json  # noqa: E402
import time  # noqa: E402
import warnings  # noqa: E402
from pathlib import Path  # noqa: E402

import casadi as ca  # noqa: E402
import numpy as np  # noqa: E402
import scipy.linalg  # noqa: E402

import pikempc as pk  # noqa: E402


def median_time(fn, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return float(np.median(times))


def prior_model() -> pk.DiscreteModel:
    car = pk.ContinuousModel(
        lambda t, x, u, p: ca.vertcat(u[0] * ca.sin(x[2]), u[0] * ca.cos(x[2]), u[1]), states=3, inputs=2
    )
    return pk.discretize(car, 0.1)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=None, help="sample sizes (default 500 1000 2000 5000)")
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--quick", action="store_true", help="sizes 200 and 500, 2 repeats")
    parser.add_argument("--out", type=Path, default=None, help="directory for benchmark_embedding.json")
    parser.add_argument("--selection-sizes", type=int, nargs="*", default=None, help="M of the selection section (default 500 5000; --quick: 60 120)")
    _blas.add_argument(parser)
    args = parser.parse_args(argv)
    if args.sizes is None:
        args.sizes = [200, 500] if args.quick else [500, 1000, 2000, 5000]
    if args.selection_sizes is None:
        args.selection_sizes = [60, 120] if args.quick else [500, 5000]
    if args.quick:
        args.repeats = min(args.repeats, 2)
    load = os.getloadavg()
    print(f"load average: {', '.join(f'{v:.2f}' for v in load)} on {os.cpu_count()} cores; BLAS threads {os.environ.get('OPENBLAS_NUM_THREADS', 'default')}")
    rows = []
    rng = np.random.default_rng(args.seed)
    prior = prior_model()
    kernel = pk.GaussianKernel(0.75)
    cost = lambda Y: np.sum((Y[:, :2] - 0.3) ** 2, axis=1)  # noqa: E731
    header = (
        f"{'M':>5} {'gram':>9} {'cho':>9} {'fit(dd)':>9} {'fit(pike)':>10} {'ratio dd':>9} {'ratio pike':>10}"
        f" {'predict':>9} {'expect':>9} {'embedded':>9}"
    )
    print(header)
    print("-" * len(header))
    for m in args.sizes:
        X = rng.uniform(-1, 1, (m, 3))
        U = rng.uniform(-1, 1, (m, 2))
        Y = prior(X, U) + 0.01 * rng.normal(size=(m, 3))
        Z = np.hstack([X, U])
        spd = kernel.gram(Z) + 1e-3 * np.eye(m)
        t_gram = median_time(lambda: kernel.gram(Z), args.repeats)
        t_cho = median_time(lambda: scipy.linalg.cho_factor(spd, lower=True), args.repeats)
        data_driven = pk.KernelEmbedding(kernel=kernel, regularization=1e-3)
        pike = pk.KernelEmbedding(prior=prior, kernel=kernel, regularization=1e-3)
        t_fit_dd = median_time(lambda: data_driven.fit(X, U, Y), args.repeats)
        t_fit_pike = median_time(lambda: pike.fit(X, U, Y), args.repeats)
        x_new, u_new = rng.uniform(-1, 1, (1, 3)), rng.uniform(-1, 1, (1, 2))
        t_predict = median_time(lambda: pike.predict(x_new, u_new), 20)
        t_expect = median_time(lambda: pike.expectation(cost, x_new, u_new), 20)
        embedded = pike.embedded_cost(lambda y, theta: ca.sumsqr(y[:2] - theta), n_params=2)
        weights = ca.DM(embedded.weights([0.3, 0.3]))
        t_embedded = median_time(lambda: embedded.function(x_new.T, u_new.T, [0.3, 0.3], weights), 20)
        floor = t_gram + t_cho
        rows.append({
            "M": m, "gram_s": t_gram, "cho_factor_s": t_cho, "fit_data_driven_s": t_fit_dd, "fit_pike_s": t_fit_pike,
            "ratio_data_driven": t_fit_dd / floor, "ratio_pike": t_fit_pike / floor, "predict_s": t_predict,
            "expectation_s": t_expect, "embedded_cost_s": t_embedded,
        })
        print(
            f"{m:>5} {t_gram:9.4f} {t_cho:9.4f} {t_fit_dd:9.4f} {t_fit_pike:10.4f} {t_fit_dd / floor:9.2f}"
            f" {t_fit_pike / floor:10.2f} {t_predict * 1e3:7.3f}ms {t_expect * 1e3:7.3f}ms {t_embedded * 1e3:7.3f}ms"
        )
    print("times in seconds unless marked; ratio = fit / (gram + cho), goal <= 1.5")
    selection = selection_section(args.selection_sizes, args.seed) if args.selection_sizes else None
    if args.out is not None:
        args.out.mkdir(parents=True, exist_ok=True)
        report = {"repeats": args.repeats, "load_average": list(load), "results": rows, "selection": selection}
        (args.out / "benchmark_embedding.json").write_text(json.dumps(report, indent=2))


def _selected(emb: pk.KernelEmbedding, seconds: float, caught: list) -> dict:
    sel = emb.selection_
    return {
        "selection_s": seconds, "n_evaluations": sel.n_evaluations, "n_search_samples": sel.n_search_samples,
        "regularization": sel.regularization, "state_length_scale": float(sel.state_length_scale),
        "input_length_scale": float(sel.input_length_scale), "loo_score": sel.score, "at_edge": list(sel.at_edge),
        "warned": bool(caught),
    }


def full_search(data, prior, grids: dict, lambdas: np.ndarray) -> dict:
    """Every pair of ``grids`` scored on all samples, one eigendecomposition each (the baseline)."""
    Z = np.hstack([data.X, data.U])
    Z = Z / Z.std(axis=0)
    T = data.Y - (prior(data.X, data.U) if prior is not None else 0.0)
    start = time.perf_counter()
    best = (np.inf, None)
    for a in grids["first__length_scale"]:
        for b in grids["second__length_scale"]:
            kernel = pk.ProductKernel(pk.GaussianKernel(a), pk.GaussianKernel(b), split=data.X.shape[1])
            scores = pk.loo_errors(kernel.gram(Z), T, lambdas)
            k = int(np.argmin(scores))
            if scores[k] < best[0]:
                best = (float(scores[k]), (float(a), float(b), float(lambdas[k])))
    seconds = time.perf_counter() - start
    n = len(grids["first__length_scale"]) * len(grids["second__length_scale"])
    a, b, lam = best[1]
    return {"selection_s": seconds, "n_evaluations": n, "regularization": lam, "state_length_scale": a, "input_length_scale": b, "loo_score": best[0]}


def selection_section(sizes: list[int], seed: int) -> dict:
    """The automatic selection at each size (PIKE and data-driven), and the full search at the first size."""
    from pikempc.models import unicycle as uc

    prior = uc.prior_model()
    print("\nselection: regularization='loo' picks lambda and the state and input length scales (unicycle data, standardize=True)")
    header = f"{'M':>5} {'embedding':>11} {'seconds':>8} {'evals':>6} {'lambda':>9} {'state ell':>10} {'input ell':>10} {'LOO score':>10}  at edge"
    print(header)
    print("-" * len(header))
    rows, baseline = [], []
    for m in sizes:
        data = uc.sample_data(m, rng=seed)
        for kind, p in (("pike", prior), ("data_driven", None)):
            emb = pk.KernelEmbedding(prior=p, regularization="loo", standardize=True)
            with warnings.catch_warnings(record=True) as caught:
                warnings.simplefilter("always", pk.SelectionAtGridEdgeWarning)
                start = time.perf_counter()
                emb.fit(data.X, data.U, data.Y)
                seconds = time.perf_counter() - start
            row = {"M": m, "embedding": kind, **_selected(emb, seconds, caught)}
            rows.append(row)
            print(
                f"{m:>5} {kind:>11} {seconds:8.2f} {row['n_evaluations']:>6} {row['regularization']:9.2e} {row['state_length_scale']:10.3g}"
                f" {row['input_length_scale']:10.3g} {row['loo_score']:10.4g}  {', '.join(row['at_edge']) or '-'}"
            )
            if m == sizes[0]:
                lambdas = np.logspace(-10, 6, 33)
                full = {"M": m, "embedding": kind, **full_search(data, p, emb.selection_.grids, lambdas)}
                full["automatic_over_full_time"] = seconds / full["selection_s"]
                full["automatic_over_full_loo_score"] = row["loo_score"] / full["loo_score"]
                baseline.append(full)
    for full in baseline:
        print(
            f"full search at M = {full['M']} ({full['embedding']}): {full['n_evaluations']} pairs in {full['selection_s']:.2f} s, "
            f"lambda {full['regularization']:.2e}, state ell {full['state_length_scale']:.3g}, input ell {full['input_length_scale']:.3g}, "
            f"LOO {full['loo_score']:.4g}; automatic / full: time {full['automatic_over_full_time']:.2f}, "
            f"LOO score {full['automatic_over_full_loo_score']:.4f}"
        )
    print("goals: the automatic selection under 0.5 s at M = 500 and under 10 s at M = 5000")
    return {"automatic": rows, "full_search": baseline}


if __name__ == "__main__":
    main()
