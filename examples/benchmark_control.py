"""Speed figures of the control layer on the unicycle tracking problem (PAPER.md 5.3).

Prints, each as the median over repetitions:

1. one action-set control step at M = 500, P = 210 (PIKE, quadratic fast path), also with
   the JIT-compiled prior (1b), as the LP with two chance constraints (1c), and in the
   residual form (1d, against the paper form in the same runs; 1e the residual LP), and with
   the library's defaults (1f: selected hyperparameters and the fallback to the prior, against
   fallback=False in the same runs);
2. a whole 60-step closed-loop run at M = 500 including the fit (fixed lambda) and the
   controller's precomputation, for PIKE and for the data-driven embedding;
3. the same for the data-driven embedding at M = 5000, with the Gram / Cholesky breakdown;
4. one continuous-u step at M = 500 with IPOPT and with sqpmethod.

Targets of issue 3: (1) <= 0.2 ms, (2) <= 25 ms, (3) <= 1.0 s, (4) <= 5 ms.
The figures depend on the machine's load (printed first). BLAS runs single-threaded by
default (other processes competing for the two cores slow OpenBLAS's threads down by large
factors); ``--blas-threads 2`` measures the threaded case.

Usage::

    python3 examples/benchmark_control.py --out DIR [--quick] [--seed N] [--blas-threads K]

Writes the figures (and the machine's load) to ``DIR/benchmark_control.json``.
"""

from __future__ import annotations

import argparse
import os
import shutil

import _blas  # examples/_blas.py: BLAS threads, set before numpy is imported

_parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
_parser.add_argument("--out", required=True, help="output directory for benchmark_control.json")
_parser.add_argument("--quick", action="store_true", help="fewer repetitions")
_parser.add_argument("--seed", type=int, default=0)
_blas.add_argument(_parser)
ARGS = _parser.parse_args() if __name__ == "__main__" else None
if ARGS is not None:
    _blas.configure(ARGS.blas_threads)

import json  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402
import scipy.linalg  # noqa: E402

import pikempc as pk  # noqa: E402
from pikempc.models import unicycle as uc  # noqa: E402

LAMBDA = 1e-3


def _controller(data, M, prior, continuous=None, form="residual"):
    emb = pk.KernelEmbedding(prior=prior, kernel=pk.GaussianKernel(0.75), regularization=LAMBDA, form=form).fit(data.X[:M], data.U[:M], data.Y[:M])
    ctrl = pk.ActionSetController(emb, actions=uc.action_set(), cost=pk.TrackingCost([0, 1]))
    if continuous:
        ctrl = pk.ContinuousController(ctrl, box=uc.INPUT_BOX, solver=continuous)
    return ctrl


def whole_run(data, M, prior, rng):
    """Seconds for fit + precomputation + 60 controller steps, and the wall time with the plant included."""
    start = time.perf_counter()
    ctrl = _controller(data, M, prior)
    built = time.perf_counter() - start
    res = pk.simulate(uc.true_model(), ctrl, uc.X0, uc.N_STEPS, reference=uc.target(), disturbance=uc.disturbance, rng=rng)
    wall = time.perf_counter() - start
    return built + res.control_time, wall, built, res


def _ms(values) -> float:
    return float(np.median(values) * 1e3)


def main(args: argparse.Namespace) -> dict:
    os.makedirs(args.out, exist_ok=True)
    reps = 3 if args.quick else 7
    load = os.getloadavg()
    print(f"load average: {', '.join(f'{v:.2f}' for v in load)} on {os.cpu_count()} cores; "
          f"OPENBLAS_NUM_THREADS={os.environ.get('OPENBLAS_NUM_THREADS', 'unset')}")
    out: dict = {
        "benchmark": "control layer on the unicycle tracking problem (PAPER.md 5.3)",
        "seed": args.seed,
        "quick": bool(args.quick),
        "repetitions": reps,
        "load_average": list(load),
        "cpu_count": os.cpu_count(),
        "openblas_num_threads": os.environ.get("OPENBLAS_NUM_THREADS"),
        "regularization": LAMBDA,
        "targets_ms": {"action_set_step": 0.2, "run_M500": 25.0, "run_M5000": 1000.0, "continuous_step": 5.0},
    }
    data = uc.sample_data(5000, rng=args.seed)
    prior = uc.prior_model()
    ref = uc.target()

    # 1. one action-set step
    ctrl = _controller(data, 500, prior)
    steps = []
    for r in range(reps):
        res = pk.simulate(uc.true_model(), ctrl, uc.X0, uc.N_STEPS, reference=ref, disturbance=uc.disturbance, rng=r)
        steps.append(res.step_times)
    steps = np.concatenate(steps)
    out["action_set_step_M500_P210"] = {"median_ms": _ms(steps), "p10_ms": float(np.percentile(steps, 10) * 1e3)}
    print(f"[1] action-set step, M=500, P=210 (PIKE): median {np.median(steps) * 1e3:.3f} ms, "
          f"10th percentile {np.percentile(steps, 10) * 1e3:.3f} ms  (target <= 0.2 ms)")

    # 1b. the same with the prior's batched step over the actions JIT-compiled (built once per prior and action set)
    if shutil.which("gcc") or shutil.which("cc"):
        start = time.perf_counter()
        jitted = pk.ActionSetController(ctrl.values.embedding, actions=uc.action_set(), cost=pk.TrackingCost([0, 1]), jit=True)
        compile_time = time.perf_counter() - start
        steps = np.concatenate(
            [pk.simulate(uc.true_model(), jitted, uc.X0, uc.N_STEPS, reference=ref, disturbance=uc.disturbance, rng=r).step_times for r in range(reps)]
        )
        out["action_set_step_M500_P210_jit"] = {"median_ms": _ms(steps), "compile_s": compile_time}
        print(f"[1b] the same with jit=True: median {np.median(steps) * 1e3:.3f} ms (one-off compilation {compile_time:.1f} s)")

    # 1c. the constrained LP step (two chance constraints)
    chance = [pk.chance_constraint(lambda Y: Y[:, 0] > 0.5, 0.2), pk.chance_constraint(lambda Y: Y[:, 1] > 0.5, 0.2)]
    paper = _controller(data, 500, prior, form="paper")
    lp = pk.ActionSetController(paper.values.embedding, actions=uc.action_set(), cost=pk.TrackingCost([0, 1]), constraints=chance, rng=0)
    steps = np.concatenate(
        [pk.simulate(uc.true_model(), lp, uc.X0, uc.N_STEPS, reference=ref, disturbance=uc.disturbance, rng=r).step_times for r in range(reps)]
    )
    out["lp_step_M500_P210_two_chance_constraints"] = {"median_ms": _ms(steps)}
    print(f"[1c] LP step with two chance constraints, M=500, P=210 (paper form): median {np.median(steps) * 1e3:.3f} ms")

    # 1d. the residual form (PAPER.md section 6) against the paper form, runs interleaved (same machine state)
    residual = ctrl  # the library's default form
    residual_emb = residual.values.embedding
    paired: dict[str, list] = {"paper": [], "residual": []}
    for r in range(reps):
        for name, c in (("paper", paper), ("residual", residual)):
            paired[name].append(pk.simulate(uc.true_model(), c, uc.X0, uc.N_STEPS, reference=ref, disturbance=uc.disturbance, rng=r).step_times)
    paper_ms, residual_ms = (_ms(np.concatenate(paired[k])) for k in ("paper", "residual"))
    out["action_set_step_M500_P210_residual_form"] = {"median_ms": residual_ms, "paper_form_median_ms": paper_ms, "ratio_to_paper_form": residual_ms / paper_ms}
    print(f"[1d] residual-form action-set step: median {residual_ms:.3f} ms, paper form {paper_ms:.3f} ms in the same runs "
          f"(ratio {residual_ms / paper_ms:.2f})")
    lp_residual = pk.ActionSetController(residual_emb, actions=uc.action_set(), cost=pk.TrackingCost([0, 1]), constraints=chance, rng=0)
    steps = np.concatenate(
        [pk.simulate(uc.true_model(), lp_residual, uc.X0, uc.N_STEPS, reference=ref, disturbance=uc.disturbance, rng=r).step_times for r in range(reps)]
    )
    out["lp_step_M500_P210_two_chance_constraints_residual_form"] = {"median_ms": _ms(steps)}
    print(f"[1e] residual-form LP step with two chance constraints (indicators: O(M^2 P) per step): median {np.median(steps) * 1e3:.3f} ms")

    # 1f. the library's defaults (lambda and length scales by LOO, the fallback to the prior) against fallback=False, interleaved
    auto = pk.KernelEmbedding(prior, regularization="loo").fit(data.X[:500], data.U[:500], data.Y[:500])
    plain = pk.KernelEmbedding(prior, kernel=auto.kernel_.first, input_kernel=auto.kernel_.second, regularization=auto.regularization_, fallback=False)
    plain.fit(data.X[:500], data.U[:500], data.Y[:500])
    pair = {name: pk.ActionSetController(e, actions=uc.action_set(), cost=pk.TrackingCost([0, 1])) for name, e in (("fallback", auto), ("no_fallback", plain))}
    paired = {name: [] for name in pair}
    for r in range(reps):
        for name, c in pair.items():
            paired[name].append(pk.simulate(uc.true_model(), c, uc.X0, uc.N_STEPS, reference=ref, disturbance=uc.disturbance, rng=r).step_times)
    fb_ms, plain_ms = (_ms(np.concatenate(paired[k])) for k in ("fallback", "no_fallback"))
    out["action_set_step_M500_P210_library_defaults"] = {
        "median_ms": fb_ms, "no_fallback_median_ms": plain_ms, "ratio_to_no_fallback": fb_ms / plain_ms,
        "fallback_landmarks": auto.fallback_rank_, "embedding": repr(auto),
    }
    print(f"[1f] library defaults (LOO hyperparameters, fallback on {auto.fallback_rank_} landmarks): median {fb_ms:.3f} ms, "
          f"fallback=False {plain_ms:.3f} ms in the same runs (ratio {fb_ms / plain_ms:.2f})")

    # 2. whole 60-step run including the fit
    for name, p in (("PIKE", prior), ("data-driven", None)):
        runs = [whole_run(data, 500, p, r) for r in range(reps)]
        ctl = np.array([r[0] for r in runs])
        wall = np.array([r[1] for r in runs])
        built = np.array([r[2] for r in runs])
        out[f"run_M500_{'pike' if p is not None else 'data_driven'}"] = {
            "median_ms": _ms(ctl), "fit_precompute_ms": _ms(built), "wall_with_plant_ms": _ms(wall)
        }
        print(f"[2] 60-step run incl. fit, M=500 {name}: median {np.median(ctl) * 1e3:.1f} ms (fit+precompute "
              f"{np.median(built) * 1e3:.1f} ms; wall incl. plant {np.median(wall) * 1e3:.1f} ms)  (target <= 25 ms)")

    # the one-off build of a fresh prior's batched step and cost over the actions (public API: a
    # greedy controller on a new prior object builds both; later controllers on it reuse them)
    fresh = uc.prior_model()
    start = time.perf_counter()
    pk.greedy_controller(fresh, actions=uc.action_set(), cost=pk.TrackingCost([0, 1]))
    build = time.perf_counter() - start
    out["batched_prior_build_ms"] = build * 1e3
    print(f"    (not included above: the one-off build of the prior's batched step and cost over the 210 actions, "
          f"cached with the prior object: {build * 1e3:.1f} ms)")

    # 3. M = 5000 data-driven run including the fit, with the breakdown
    runs = [whole_run(data, 5000, None, r) for r in range(max(2, reps // 2))]
    ctl = np.array([r[0] for r in runs])
    built = np.array([r[2] for r in runs])
    emb = pk.KernelEmbedding(kernel=pk.GaussianKernel(0.75), regularization=LAMBDA).fit(data.X, data.U, data.Y)
    t0 = time.perf_counter()
    gram = emb.kernel_.gram(emb.Z_)
    t1 = time.perf_counter()
    gram.flat[:: gram.shape[0] + 1] += LAMBDA
    scipy.linalg.cho_factor(gram, lower=True, overwrite_a=True, check_finite=False)
    t2 = time.perf_counter()
    step5000 = np.concatenate([r[3].step_times for r in runs])
    out["run_M5000_data_driven"] = {
        "median_s": float(np.median(ctl)), "fit_precompute_s": float(np.median(built)), "gram_s": t1 - t0,
        "cholesky_s": t2 - t1, "step_median_ms": _ms(step5000),
    }
    print(f"[3] 60-step run incl. fit, M=5000 data-driven: median {np.median(ctl):.3f} s (fit+precompute {np.median(built):.3f} s: "
          f"Gram {t1 - t0:.3f} s, Cholesky {t2 - t1:.3f} s; step median {np.median(step5000) * 1e3:.3f} ms)  (target <= 1.0 s)")

    # 4. continuous-u step
    for solver in ("ipopt", "sqpmethod"):
        cc = _controller(data, 500, prior, continuous=solver)
        times, iters = [], []
        for r in range(max(1, reps // 2)):
            res = pk.simulate(uc.true_model(), cc, uc.X0, uc.N_STEPS, reference=ref, disturbance=uc.disturbance, rng=r)
            times.append(res.step_times)
            iters += [info.details["iterations"] for info in res.infos]
        times = np.concatenate(times)
        out[f"continuous_step_M500_{solver}"] = {"median_ms": _ms(times), "max_ms": float(times.max() * 1e3), "mean_iterations": float(np.mean(iters))}
        print(f"[4] continuous-u step, M=500, {solver}: median {np.median(times) * 1e3:.2f} ms, max {times.max() * 1e3:.2f} ms, "
              f"mean iterations {np.mean(iters):.1f}  (target <= 5 ms)")

    path = os.path.join(args.out, "benchmark_control.json")
    with open(path, "w") as fh:
        json.dump(out, fh, indent=2)
    print(f"wrote {path}")
    return out


if __name__ == "__main__":
    main(ARGS)
