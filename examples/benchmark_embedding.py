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

    python examples/benchmark_embedding.py [--out DIR] [--quick] [--seed N] [--sizes 500 1000] [--repeats 5]

With ``--out`` the figures are also written to ``DIR/benchmark_embedding.json``.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import casadi as ca
import numpy as np
import scipy.linalg

import pikempc as pk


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
    args = parser.parse_args(argv)
    if args.sizes is None:
        args.sizes = [200, 500] if args.quick else [500, 1000, 2000, 5000]
    if args.quick:
        args.repeats = min(args.repeats, 2)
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
    if args.out is not None:
        args.out.mkdir(parents=True, exist_ok=True)
        (args.out / "benchmark_embedding.json").write_text(json.dumps({"repeats": args.repeats, "results": rows}, indent=2))


if __name__ == "__main__":
    main()
