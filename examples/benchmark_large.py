"""Large data (issue 11, item 4): the low-rank embedding's fit time, memory, accuracy and control loop against M.

Every configuration runs in a fresh subprocess (this script with ``--worker``), so that its peak
memory (``resource.getrusage(RUSAGE_SELF).ru_maxrss`` of that process, which includes the
interpreter with numpy and CasADi: ``baseline_rss_mb`` is the same figure before any data) and
its time are its own. Single-threaded BLAS (``--blas-threads`` to change). Sections:

1. ``fit_scaling``: fit time and peak memory against M = 10^4, 10^5, 10^6 (5-D inputs: the
   unicycle's 3 states + 2 inputs, ``uc.sample_data(M)``) for ranks 100, 500, 2000, the
   data-driven embedding with sigma 3, lambda 1e-3 (SOCKS's workload); the exact fit at M = 5000
   (the reference of the first goal), 10^4 and 2 10^4. The data generation is not timed.
2. ``accuracy``: prediction RMSE on 2000 held-out uniform transitions, exact and low rank, at
   M = 5000, 10^4, 2 10^4 (data-driven as above; PIKE, with the prior and the default fallback,
   at M = 5000): against the noise-free mean next state (``uc.mean_model()``, the goal's
   figure), against the observed next states, and the RMS difference to the exact predictions;
   for rank 500, data-driven, also on the landmarks of the earlier rule (greedy pivoted Cholesky
   on a random pool of 4 r = 2000 samples: ``greedy_pool_4r_rank_500``).
3. ``spring_mass_damper``: the error-vs-M curve of examples/spring_mass_damper.py (cumulative
   100-step rollout error from 100 initial states, median over them and the data seeds) in its
   tuned setting for M > 1000 (sigma 0.2, lambda by leave-one-out over ``TUNED_LAMBDAS``: on the
   low-rank system itself for a rank), exact up to M = 5000, continued with rank 500 (and 2000
   at 10^4) up to 10^5; PIKE and data-driven.
4. ``control``: fit + precomputation + 60 steps of the action-set controller, data-driven sigma
   3, lambda 1e-3, 210 actions, ``uc.sample_data(5000)`` (SOCKS's workload): exact and rank 500,
   same data and disturbance per seed, after one untimed fit; time (fit + precompute + the 60
   control steps, plant excluded) and tracking error E, on two paths of ``uc.true_model()``: the PAPER.md 5.3 one
   (``uc.X0``, ``uc.target()``; it leaves the data region, where the data-driven controller fails
   at any M, so E is large for both) and the slowed path of examples/unicycle_current.py, inside
   the data region (without the current). The same with the prior (PIKE, residual form, default
   fallback), and the prior alone (greedy) under the same disturbance, for scale. Then the
   rank-500 fit at M = 5000 timed step by step (``fit_breakdown_rank_500``).
5. ``online_update``: one-sample updates from M = 2000 (median of 20, after a warm-up update: the
   first update after a fit copies the factor once into a growing buffer, reported apart) against
   a refit on 2001 samples (same hyperparameters; data-driven sigma 3, lambda 1e-3, and PIKE with
   the default fallback): time ratio, the largest prediction difference on 2000 queries against a
   fit on all samples, and one triangular pass over the factor (an update makes two: its floor).

Guards: a configuration whose time, extrapolated from smaller M of the same rank (affine in M
through the two largest for a rank, else linear; cubic for the exact fit), exceeds
``--time-guard`` seconds, or whose estimated memory exceeds ``--memory-guard`` GB, is skipped
with the reason recorded; a worker that runs longer than twice the guard (+ 60 s) is killed and
recorded as such.

``--quick``: M = 10^4 and 5 10^4 with ranks 100 and 500; accuracy at M = 5000 only; the
spring-mass-damper curve to 2 10^4 on one seed; two control seeds; one update repetition.

Usage::

    python3 examples/benchmark_large.py --out DIR [--quick] [--seed N] [--time-guard S] [--memory-guard GB]

Writes ``DIR/benchmark_large.json``; prints each configuration as it finishes, then the goals
of the issue next to the measured numbers.
"""

from __future__ import annotations

import argparse
import os

import _blas  # examples/_blas.py: BLAS threads, set before numpy is imported


def _parse(argv: list[str] | None = None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--out", help="output directory for benchmark_large.json")
    parser.add_argument("--quick", action="store_true", help="smaller M lists and ranks, fewer seeds")
    parser.add_argument("--seed", type=int, default=0, help="base seed of the data")
    parser.add_argument("--time-guard", type=float, default=None, help="skip configurations estimated to take longer (s; default 300, 60 with --quick)")
    parser.add_argument("--memory-guard", type=float, default=6.0, help="skip configurations estimated to need more memory (GB; default 6)")
    parser.add_argument("--worker", help=argparse.SUPPRESS)
    _blas.add_argument(parser)
    args = parser.parse_args(argv)
    if args.worker is None and args.out is None:
        parser.error("--out is required")
    return args


ARGS = _parse() if __name__ == "__main__" else None
if ARGS is not None:
    _blas.configure(ARGS.blas_threads)

import json  # noqa: E402
import platform  # noqa: E402
import resource  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402

import pikempc as pk  # noqa: E402
from pikempc.models import unicycle as uc  # noqa: E402

SIGMA = 3.0
LAMBDA = 1e-3
N_TEST = 2000
D_IN = 5  # 3 states + 2 inputs


def _rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0  # Linux: kilobytes


def _socks(rank, prior=None):
    return pk.KernelEmbedding(prior, kernel=pk.GaussianKernel(SIGMA), regularization=LAMBDA, rank=rank)


# ------------------------------------------------------------------------------- workers
def work_fit(cfg: dict) -> dict:
    baseline = _rss_mb()
    data = uc.sample_data(cfg["M"], rng=[cfg["seed"], 1])
    after_data = _rss_mb()
    start = time.perf_counter()
    emb = _socks(cfg["rank"]).fit(data.X, data.U, data.Y)
    fit = time.perf_counter() - start
    return {"fit_s": fit, "peak_rss_mb": _rss_mb(), "baseline_rss_mb": baseline, "rss_after_data_mb": after_data, "n_features": int(emb.n_features_)}


def _rmse(a, b) -> float:
    return float(np.sqrt(np.mean((a - b) ** 2)))


def work_accuracy(cfg: dict) -> dict:
    M = cfg["M"]
    data = uc.sample_data(M, rng=[cfg["seed"], 1])
    test = uc.sample_data(N_TEST, rng=[cfg["seed"], 2])
    mean = uc.mean_model()(test.X, test.U)
    prior = uc.prior_model() if cfg["prior"] else None
    rows = []
    exact_pred = None
    for rank in [None] + cfg["ranks"]:
        start = time.perf_counter()
        emb = _socks(rank, prior).fit(data.X, data.U, data.Y)
        fit = time.perf_counter() - start
        pred = emb.predict(test.X, test.U)
        exact_pred = pred if rank is None else exact_pred
        rows.append({
            "rank": rank, "n_features": int(emb.n_features_), "fit_s": fit,
            "rmse_vs_mean_model": _rmse(pred, mean), "rmse_vs_observed": _rmse(pred, test.Y),
            "rms_difference_to_exact": _rmse(pred, exact_pred),
        })
    out = {"rows": rows, "prior_rmse_vs_mean_model": _rmse(uc.prior_model()(test.X, test.U), mean)}
    if prior is None and 500 in cfg["ranks"]:  # the landmark rule against the earlier greedy one on a pool of 4 r
        out["greedy_pool_4r_rank_500"] = _greedy_landmarks(emb, data, test, mean, exact_pred)
    return out


def _greedy_landmarks(emb, data, test, mean, exact_pred) -> dict:
    """Rank 500 on landmarks of a greedy pivoted Cholesky on a random pool of 2000 samples (the rule before the randomly pivoted one), with ``emb``'s kernel and scaling."""
    from pikempc.embedding.landmarks import pivoted_cholesky, sample_pool
    from pikempc.embedding.low_rank import LowRankRepresentation

    Z, kernel = emb.Z_, emb.kernel_
    start = time.perf_counter()
    pool = sample_pool(Z.shape[0], 2000)
    _, pivots = pivoted_cholesky(kernel, Z[pool], 1e-10, 500)
    rep = LowRankRepresentation(kernel, Z, emb.feature_scale_, LAMBDA, pool[pivots])
    fit = time.perf_counter() - start
    pred = rep.features(np.hstack([test.X, test.U])) @ rep.solve(data.Y)  # data-driven: the mean is K^T a(Y)
    return {"fit_s": fit, "rmse_vs_mean_model": _rmse(pred, mean), "rmse_vs_observed": _rmse(pred, test.Y), "rms_difference_to_exact": _rmse(pred, exact_pred)}


def work_smd(cfg: dict) -> dict:
    import spring_mass_damper as ex  # examples/spring_mass_damper.py (this script's folder is on sys.path)
    from pikempc.models import spring_mass_damper as smd

    M, rank = cfg["M"], cfg["rank"]
    x0 = pk.uniform_box(*smd.INITIAL_STATE_REGION, ex.N_INITIAL_STATES, rng=cfg["seed"])
    truth = smd.true_model().rollout(x0, ex.HORIZON)
    prior_error = ex.cumulative_error(smd.prior_model().rollout(x0, ex.HORIZON), truth)
    out: dict = {"prior": ex.quartiles(prior_error)}
    errors: dict[str, list] = {"pike": [], "data_driven": []}
    chosen: dict[str, list] = {"pike": [], "data_driven": []}
    features: dict[str, list] = {"pike": [], "data_driven": []}  # the landmark selection may stop below the rank
    start = time.perf_counter()
    for seed in cfg["data_seeds"]:
        data = smd.sample_data(smd.FULL_REGION, M, rng=[cfg["seed"], seed, M])
        for name, prior in (("pike", smd.prior_model()), ("data_driven", None)):
            emb = pk.KernelEmbedding(prior, kernel=pk.GaussianKernel(ex.SIGMA), regularization="loo", regularization_grid=ex.TUNED_LAMBDAS, rank=rank)
            emb.fit(data.X, None, data.Y)
            errors[name].append(ex.cumulative_error(emb.rollout(x0, ex.HORIZON), truth))
            chosen[name].append(float(emb.regularization_))
            features[name].append(int(emb.n_features_))
    for name in errors:
        out[name] = ex.quartiles(np.concatenate(errors[name]))
        out[name]["median_by_seed"] = [float(np.median(e)) for e in errors[name]]
        out[name]["regularization"] = chosen[name]
        out[name]["n_features"] = features[name]
    out["time_s"] = time.perf_counter() - start
    return out


PATHS = {
    "paper_path": "PAPER.md 5.3: uc.X0, uc.target() (the path leaves the data region past x1 = 1.2)",
    "in_region_path": "the slowed path of examples/unicycle_current.py inside the data region, x0 = (-1, 0.5, 3 pi / 4), no current",
}


def _path(name: str):
    if name == "paper_path":
        return uc.X0, uc.target()
    return uc.CURRENT_X0, uc.current_target()


def work_control(cfg: dict) -> dict:
    runs = []
    x0, ref = _path(cfg["path"])
    warm = uc.sample_data(5000, rng=[cfg["seed"], 0, 3])  # one untimed fit first: the process's first one pays its memory's first touch
    _socks(cfg["rank"], uc.prior_model() if cfg["prior"] else None).fit(warm.X, warm.U, warm.Y)
    for s in range(cfg["seeds"]):
        data = uc.sample_data(5000, rng=[cfg["seed"], s, 3])
        start = time.perf_counter()
        emb = _socks(cfg["rank"], uc.prior_model() if cfg["prior"] else None).fit(data.X, data.U, data.Y)
        fitted = time.perf_counter()
        ctrl = pk.ActionSetController(emb, actions=uc.action_set(), cost=pk.TrackingCost([0, 1]))
        built = time.perf_counter()
        res = pk.simulate(uc.true_model(), ctrl, x0, uc.N_STEPS, reference=ref, disturbance=uc.disturbance, rng=np.random.default_rng([cfg["seed"], s, 4]))
        runs.append({
            "seed": s, "fit_s": fitted - start, "precompute_s": built - fitted, "steps_s": float(res.step_times.sum()),
            "loop_s": (built - start) + float(res.step_times.sum()), "tracking_error": float(uc.tracking_error(res)),
        })
        prior_ctrl = pk.greedy_controller(uc.prior_model(), actions=uc.action_set(), cost=pk.TrackingCost([0, 1]))
        prior_res = pk.simulate(uc.true_model(), prior_ctrl, x0, uc.N_STEPS, reference=ref, disturbance=uc.disturbance, rng=np.random.default_rng([cfg["seed"], s, 4]))
        runs[-1]["prior_alone_tracking_error"] = float(uc.tracking_error(prior_res))
    return {"runs": runs, "peak_rss_mb": _rss_mb()}


def work_update(cfg: dict) -> dict:
    """Fit on M - 1 samples and update to M (the first update after a fit copies the factor into its
    growing buffer: timed apart), then 20 timed one-sample updates M -> M + 20 against refits on
    M + 1 samples; the floor: one triangular pass over the factor (an update takes two)."""
    from pikempc.embedding.triangular import solve_lower_rows

    M, n_timed = 2000, 20
    data = uc.sample_data(M + n_timed, rng=[cfg["seed"], 5])
    test = uc.sample_data(N_TEST, rng=[cfg["seed"], 6])
    prior = uc.prior_model() if cfg["prior"] else None
    X, U, Y = data.X, data.U, data.Y
    first, upd, ref, passes, diffs = [], [], [], [], []
    for _ in range(cfg["reps"]):
        emb = _socks(None, prior).fit(X[: M - 1], U[: M - 1], Y[: M - 1])
        start = time.perf_counter()
        emb.update(X[M - 1 : M], U[M - 1 : M], Y[M - 1 : M])
        first.append(time.perf_counter() - start)
        for i in range(M, M + n_timed):
            start = time.perf_counter()
            emb.update(X[i : i + 1], U[i : i + 1], Y[i : i + 1])
            upd.append(time.perf_counter() - start)
        base = getattr(emb.representation_, "base", emb.representation_)
        factor = base.cholesky
        for _ in range(5):
            rhs = np.ones(factor.size)
            start = time.perf_counter()
            solve_lower_rows(factor._buffer.array, factor.size, rhs)
            passes.append(time.perf_counter() - start)
        for _ in range(3):
            start = time.perf_counter()
            fresh = _socks(None, prior).fit(X[: M + 1], U[: M + 1], Y[: M + 1])
            ref.append(time.perf_counter() - start)
        fresh = _socks(None, prior).fit(X, U, Y)
        diffs.append(float(np.max(np.abs(emb.predict(test.X, test.U) - fresh.predict(test.X, test.U)))))
    return {
        "update_s": float(np.median(upd)), "refit_s": float(np.median(ref)), "first_update_after_fit_s": float(np.median(first)),
        "triangular_pass_s": float(np.median(passes)), "update_all_s": upd, "refit_all_s": ref, "max_prediction_difference": max(diffs),
        "fallback_rank": getattr(emb, "fallback_rank_", None),
        "note": f"update_s: median of {n_timed} one-sample updates from M = 2000 on, after a warm-up update 1999 -> 2000 (the first update after a fit copies the factor into a growing buffer: first_update_after_fit_s); refit_s: median of 3 fits on 2001 samples; triangular_pass_s: one triangular solve over the factor in place (an update makes two: its memory-bound floor); max_prediction_difference: the updated embedding against a fit on all 2020 samples",
    }


def work_breakdown(cfg: dict) -> dict:
    """Where the rank-500 fit at M = 5000 spends its time: the steps of LowRankRepresentation.fit, timed apart (best of 3)."""
    import scipy.linalg

    from pikempc.embedding.low_rank import LowRankRepresentation, select_landmarks

    data = uc.sample_data(5000, rng=[cfg["seed"], 0, 3])
    rank = cfg["rank"]
    emb = _socks(rank).fit(data.X, data.U, data.Y)
    kernel, Z = emb.kernel_, emb.Z_
    choice = select_landmarks(kernel, Z, rank)
    rep = LowRankRepresentation(kernel, Z, emb.feature_scale_, LAMBDA, choice)

    def best(f):
        times = []
        for _ in range(3):
            start = time.perf_counter()
            f()
            times.append(time.perf_counter() - start)
        return min(times)

    return {
        "fit_s": best(lambda: _socks(rank).fit(data.X, data.U, data.Y)),
        "landmarks_randomly_pivoted_cholesky_s": best(lambda: select_landmarks(kernel, Z, rank)),
        "normal_equations_from_the_factor_s": best(lambda: choice.features_t @ choice.features_t.T),
        "factor_s": best(lambda: scipy.linalg.cho_factor(rep.normal_gram + LAMBDA * np.eye(rep.normal_gram.shape[0]), lower=True)),
        "solve_s": best(lambda: rep.solve(data.Y)),
        "controller_precompute_s": best(lambda: pk.ActionSetController(emb, actions=uc.action_set(), cost=pk.TrackingCost([0, 1]))),
        "n_landmarks": int(choice.rows.size),
        "pool_is_all_samples": choice.features_t is not None,
    }


WORKERS = {"breakdown": work_breakdown, "fit": work_fit, "accuracy": work_accuracy, "smd": work_smd, "control": work_control, "update": work_update}


def worker(spec: str) -> None:
    cfg = json.loads(spec)
    out = WORKERS[cfg["task"]](cfg)
    print("RESULT " + json.dumps(out), flush=True)


# ---------------------------------------------------------------------------------- driver
def launch(cfg: dict, timeout: float) -> dict:
    """Run one configuration in a fresh interpreter; its result, or the reason it has none."""
    cmd = [sys.executable, os.path.abspath(__file__), "--worker", json.dumps(cfg)]
    start = time.perf_counter()
    try:
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, env=dict(os.environ))
    except subprocess.TimeoutExpired:
        return {"skipped": f"killed after the hard timeout of {timeout:.0f} s"}
    wall = time.perf_counter() - start
    lines = [ln for ln in proc.stdout.splitlines() if ln.startswith("RESULT ")]
    if proc.returncode != 0 or not lines:
        return {"skipped": f"worker failed (exit {proc.returncode}): {proc.stderr.strip().splitlines()[-1] if proc.stderr.strip() else 'no output'}"}
    return {**json.loads(lines[-1][7:]), "worker_wall_s": wall}


def memory_estimate_gb(M: int, rank: int | None) -> float:
    """Rough peak: the exact Gram and its factor in place (M^2 doubles, plus the data), or a low rank's O(M d + r^2 + block r)."""
    data = M * (3 + 2 + 3) * 8 * 6  # X, U, Y, Z and copies while generating
    if rank is None:
        return (1.2 * M * M * 8 + data) / 1e9
    return (data + 8 * rank * rank * 8 + 3 * 4096 * rank * 8) / 1e9


def run(args: argparse.Namespace) -> dict:
    os.makedirs(args.out, exist_ok=True)
    quick = args.quick
    guard = args.time_guard if args.time_guard is not None else (60.0 if quick else 300.0)
    timeout = 2.0 * guard + 60.0
    out: dict = {
        "experiment": "issue 11 item 4: low-rank embedding at large M",
        "quick": bool(quick), "seed": args.seed, "time_guard_s": guard, "memory_guard_gb": args.memory_guard,
        "blas_threads": os.environ.get("OPENBLAS_NUM_THREADS"), "machine": {"cpus": os.cpu_count(), "load_average": list(os.getloadavg()), "python": platform.python_version()},
        "workload": f"data-driven KernelEmbedding, GaussianKernel({SIGMA:g}) on the joint 5-D [x, u], lambda {LAMBDA:g}, uc.sample_data(M) (PAPER.md 5.3 region)",
        "memory_note": "peak_rss_mb: ru_maxrss of the configuration's own fresh process (includes baseline_rss_mb, the interpreter with numpy and CasADi, and the generated data)",
    }
    t_all = time.perf_counter()

    # 1. fit scaling
    Ms = [10_000, 50_000] if quick else [10_000, 100_000, 1_000_000]
    ranks = [100, 500] if quick else [100, 500, 2000]
    exact_Ms = [5000, 10_000] if quick else [5000, 10_000, 20_000]
    configs = [(M, None) for M in exact_Ms] + [(M, r) for r in ranks for M in Ms]
    scaling = []
    for M, rank in configs:
        row: dict = {"M": M, "rank": rank}
        done = [s for s in scaling if s["rank"] == rank and "fit_s" in s]
        estimate = None
        if done:
            base = max(done, key=lambda s: s["M"])
            estimate = base["fit_s"] * (M / base["M"]) ** (3 if rank is None else 1)
            if rank is not None and len(done) > 1:  # affine in M: the landmark choice on the pool of 4 r samples does not grow with M
                small = sorted(done, key=lambda s: s["M"])[-2]
                slope = max(0.0, (base["fit_s"] - small["fit_s"]) / (base["M"] - small["M"]))
                estimate = base["fit_s"] + slope * (M - base["M"])
        mem = memory_estimate_gb(M, rank)
        row["estimated_memory_gb"] = mem
        if estimate is not None:
            row["estimated_fit_s"] = estimate
        if estimate is not None and estimate > guard:
            row["skipped"] = f"estimated fit {estimate:.0f} s (from M = {base['M']}) exceeds the time guard of {guard:.0f} s"
        elif mem > args.memory_guard:
            row["skipped"] = f"estimated memory {mem:.1f} GB exceeds the memory guard of {args.memory_guard:g} GB"
        else:
            row.update(launch({"task": "fit", "M": M, "rank": rank, "seed": args.seed}, timeout))
        scaling.append(row)
        if "fit_s" in row:
            print(f"[fit] M={M:>8} rank={str(rank):>5}  fit {row['fit_s']:8.2f} s  peak RSS {row['peak_rss_mb']:7.0f} MB (baseline {row['baseline_rss_mb']:.0f} MB)", flush=True)
        else:
            print(f"[fit] M={M:>8} rank={str(rank):>5}  skipped: {row['skipped']}", flush=True)
    out["fit_scaling"] = scaling

    # 2. accuracy against the exact embedding
    acc = []
    for M in ([5000] if quick else [5000, 10_000, 20_000]):
        for prior in ([False, True] if M == 5000 else [False]):
            if 1.1 * memory_estimate_gb(M, None) > args.memory_guard:
                acc.append({"M": M, "pike": prior, "skipped": "exact embedding over the memory guard"})
                continue
            row = {"M": M, "pike": prior, **launch({"task": "accuracy", "M": M, "ranks": ranks if M <= 10_000 or not quick else [500], "prior": prior, "seed": args.seed}, timeout)}
            acc.append(row)
            for r in row.get("rows", []):
                print(f"[accuracy] M={M:>6} {'PIKE' if prior else 'data-driven'} rank={str(r['rank']):>5}  RMSE vs mean model {r['rmse_vs_mean_model']:.3e}  vs observed {r['rmse_vs_observed']:.3e}  to exact {r['rms_difference_to_exact']:.2e}  fit {r['fit_s']:.2f} s", flush=True)
            if "greedy_pool_4r_rank_500" in row:
                g = row["greedy_pool_4r_rank_500"]
                print(f"[accuracy] M={M:>6} data-driven rank=  500 on greedy landmarks (pool of 4 r, the earlier rule)  RMSE vs mean model {g['rmse_vs_mean_model']:.3e}  vs observed {g['rmse_vs_observed']:.3e}  to exact {g['rms_difference_to_exact']:.2e}", flush=True)
            if "skipped" in row:
                print(f"[accuracy] M={M} skipped: {row['skipped']}", flush=True)
    out["accuracy"] = acc

    # 3. spring-mass-damper curve past M = 5000
    if quick:
        smd_configs, data_seeds = [(2000, None), (5000, None), (5000, 500), (10_000, 500), (20_000, 500)], [0]
    else:
        smd_configs = [(1000, None), (2000, None), (5000, None), (5000, 500), (10_000, 500), (10_000, 2000), (20_000, 500), (50_000, 500), (100_000, 500)]
        data_seeds = [0, 1]
    curve = []
    for M, rank in smd_configs:
        row = {"M": M, "rank": rank, "data_seeds": data_seeds, **launch({"task": "smd", "M": M, "rank": rank, "data_seeds": data_seeds, "seed": args.seed}, timeout)}
        curve.append(row)
        if "pike" in row:
            print(f"[spring-mass-damper] M={M:>6} rank={str(rank):>5}  pike {row['pike']['median']:.3e}  data-driven {row['data_driven']['median']:.3e}  prior {row['prior']['median']:.3e}  ({row['time_s']:.1f} s)", flush=True)
        else:
            print(f"[spring-mass-damper] M={M} rank={rank} skipped: {row['skipped']}", flush=True)
    out["spring_mass_damper"] = {"setting": "tuned (examples/spring_mass_damper.py, M > 1000): sigma 0.2, lambda by leave-one-out over TUNED_LAMBDAS; error: cumulative 100-step rollout error, median and quartiles over 100 initial states x the data seeds", "curve": curve}

    # 4. the unicycle control loop
    seeds = 2 if quick else 5
    control: dict = {}
    for path in PATHS:
        control[path] = {"path": PATHS[path]}
        for prior, rank in ((False, None), (False, 500), (True, None), (True, 500)):
            row = launch({"task": "control", "rank": rank, "seeds": seeds, "seed": args.seed, "path": path, "prior": prior}, timeout)
            key = ("pike_" if prior else "") + ("exact" if rank is None else f"rank_{rank}")
            control[path][key] = row
            if "runs" in row:
                loop = [r["loop_s"] for r in row["runs"]]
                E = [r["tracking_error"] for r in row["runs"]]
                print(f"[control] {path:<14} M=5000 {key:>13}  loop (fit + precompute + 60 steps) median {np.median(loop):.3f} s  E median {np.median(E):.4f}  per seed {np.round(E, 4).tolist()}  (prior alone median {np.median([r['prior_alone_tracking_error'] for r in row['runs']]):.4f})", flush=True)
            else:
                print(f"[control] {path} {key} skipped: {row['skipped']}", flush=True)
    out["control_loop"] = {"setting": "uc.true_model() (no current), 60 steps, 210 actions, sigma 3 lambda 1e-3, uc.sample_data(5000) per seed (same data and disturbance for every run of a seed); exact / rank_500: data-driven (SOCKS's workload); pike_*: the same with the prior (residual form, default fallback); prior_alone_tracking_error: greedy on the prior under the same disturbance; loop_s = fit + precompute + the 60 control steps (plant excluded)", **control}
    row = launch({"task": "breakdown", "rank": 500, "seed": args.seed}, timeout)
    out["control_loop"]["fit_breakdown_rank_500"] = row
    if "fit_s" in row:
        print("[breakdown] rank 500 fit at M = 5000: " + ", ".join(f"{k} {v * 1e3:.1f} ms" for k, v in row.items() if k.endswith("_s") and k != "worker_wall_s"), flush=True)

    # 5. one online update at M = 2000
    upd = {}
    for prior in (False, True):
        key = "pike" if prior else "data_driven"
        row = launch({"task": "update", "prior": prior, "reps": 1 if quick else 5, "seed": args.seed}, timeout)
        upd[key] = row
        if "update_s" in row:
            print(f"[update] M=2000 {key:>11}  update {row['update_s'] * 1e3:.2f} ms (first after the fit {row['first_update_after_fit_s'] * 1e3:.1f} ms; one triangular pass {row['triangular_pass_s'] * 1e3:.2f} ms)  refit {row['refit_s'] * 1e3:.1f} ms  ratio {row['refit_s'] / row['update_s']:.1f}x  max difference {row['max_prediction_difference']:.1e}", flush=True)
    out["online_update"] = upd

    out["goals"] = goals(out)
    out["wall_time_s"] = time.perf_counter() - t_all
    with open(os.path.join(args.out, "benchmark_large.json"), "w") as fh:
        json.dump(out, fh, indent=2)
    print_goals(out["goals"])
    print(f"wrote {os.path.join(args.out, 'benchmark_large.json')} in {out['wall_time_s']:.0f} s")
    return out


def _find(rows, **keys):
    for r in rows:
        if all(r.get(k) == v for k, v in keys.items()):
            return r
    return None


def goals(out: dict) -> list[dict]:
    """The issue's goals next to the measured figures (None: not measured in this run)."""
    res = []
    exact5k = _find(out["fit_scaling"], M=5000, rank=None)
    r5 = _find(out["fit_scaling"], M=100_000, rank=500)
    if exact5k and "fit_s" in exact5k and r5 and "fit_s" in r5:
        res.append({"goal": "M = 1e5, r = 500 fit <= 5x the exact fit at M = 5000 (same run)", "measured": f"{r5['fit_s']:.2f} s vs 5 x {exact5k['fit_s']:.2f} s (ratio {r5['fit_s'] / exact5k['fit_s']:.2f})", "holds": r5["fit_s"] <= 5 * exact5k["fit_s"]})
    else:
        res.append({"goal": "M = 1e5, r = 500 fit <= 5x the exact fit at M = 5000 (same run)", "measured": None, "holds": None})
    r6 = _find(out["fit_scaling"], M=1_000_000, rank=500)
    if r6 and "fit_s" in r6:
        res.append({"goal": "M = 1e6, r = 500: fit < 60 s and < 4 GB", "measured": f"{r6['fit_s']:.1f} s, peak RSS {r6['peak_rss_mb'] / 1024:.2f} GB", "holds": r6["fit_s"] < 60 and r6["peak_rss_mb"] < 4096})
    else:
        res.append({"goal": "M = 1e6, r = 500: fit < 60 s and < 4 GB", "measured": None if r6 is None else r6.get("skipped"), "holds": None})
    acc = _find(out["accuracy"], M=5000, pike=False)
    if acc and "rows" in acc:
        e, r = _find(acc["rows"], rank=None), _find(acc["rows"], rank=500)
        ratio = r["rmse_vs_mean_model"] / e["rmse_vs_mean_model"]
        observed = r["rmse_vs_observed"] / e["rmse_vs_observed"]
        res.append({"goal": "rank 500 at M = 5000: prediction RMSE within 10 % of the exact embedding's (on held-out transitions, against their observed next states)", "measured": f"{r['rmse_vs_observed']:.3e} vs {e['rmse_vs_observed']:.3e} (ratio {observed:.3f})", "holds": observed <= 1.1})
        res.append({"goal": "the same against the noise-free mean next state (stricter: the noise does not mask the approximation)", "measured": f"{r['rmse_vs_mean_model']:.3e} vs {e['rmse_vs_mean_model']:.3e} (ratio {ratio:.3f})", "holds": ratio <= 1.1})
    for path in PATHS:
        for kind in ("", "pike_"):
            ctl = out["control_loop"][path]
            exact, low = ctl.get(kind + "exact", {}), ctl.get(kind + "rank_500", {})
            if "runs" not in exact or "runs" not in low:
                continue
            name = ("PIKE" if kind else "data-driven") + ", " + path
            loop = np.median([x["loop_s"] for x in low["runs"]])
            loop_e = np.median([x["loop_s"] for x in exact["runs"]])
            ratios = [a["tracking_error"] / b["tracking_error"] for a, b in zip(low["runs"], exact["runs"])]
            E_exact = float(np.median([x["tracking_error"] for x in exact["runs"]]))
            E_prior = float(np.median([x["prior_alone_tracking_error"] for x in exact["runs"]]))
            res.append({"goal": f"control loop at M = 5000, rank 500 (fit + 60 steps) < 0.1 s [{name}]", "measured": f"{loop:.3f} s median (exact {loop_e:.3f} s)", "holds": bool(loop < 0.1)})
            meaningful = E_exact <= E_prior
            note = "" if meaningful else "; the exact controller itself loses to the prior alone by far, so the ratio of two failing runs says little: not judged"
            res.append({
                "goal": f"control loop rank 500: tracking error within 10 % of the exact embedding's [{name}]",
                "measured": f"E ratio rank 500 / exact: median {np.median(ratios):.3f} [{min(ratios):.3f}, {max(ratios):.3f}] over {len(ratios)} seeds (E median: exact {E_exact:.4g}, rank 500 {np.median([x['tracking_error'] for x in low['runs']]):.4g}, prior alone {E_prior:.4g}){note}",
                "holds": bool(np.median(ratios) <= 1.1) if meaningful else None,
            })
    for key in ("data_driven", "pike"):
        u = out["online_update"].get(key, {})
        if "update_s" in u:
            ratio = u["refit_s"] / u["update_s"]
            res.append({"goal": f"one online update at M = 2000 ({key}) equals a refit to 1e-8 and is >= 50x faster", "measured": f"{u['update_s'] * 1e3:.2f} ms vs refit {u['refit_s'] * 1e3:.1f} ms ({ratio:.1f}x), max difference {u['max_prediction_difference']:.1e}", "holds": bool(ratio >= 50 and u["max_prediction_difference"] <= 1e-8)})
    return res


def print_goals(rows: list[dict]) -> None:
    print("\ngoals of issue 11 (benchmarks):")
    for g in rows:
        verdict = {True: "holds", False: "does NOT hold", None: "not measured"}[g["holds"]]
        print(f"  - {g['goal']}\n      measured: {g['measured']}  -> {verdict}")


if __name__ == "__main__":
    if ARGS.worker is not None:
        worker(ARGS.worker)
    else:
        run(ARGS)
