"""Speed figures of the control layer on the unicycle tracking problem (PAPER.md 5.3).

Prints, each as the median over repetitions:

1. one action-set control step at M = 500, P = 210 (PIKE, quadratic fast path);
2. a whole 60-step closed-loop run at M = 500 including the fit (fixed lambda) and the
   controller's precomputation, for PIKE and for the data-driven embedding;
3. the same for the data-driven embedding at M = 5000, with the Gram / Cholesky breakdown;
4. one continuous-u step at M = 500 with IPOPT and with sqpmethod.

Targets of issue 3: (1) <= 0.2 ms, (2) <= 25 ms, (3) <= 1.0 s, (4) <= 5 ms.
The figures depend on the machine's load (printed first). BLAS runs single-threaded by
default (other processes competing for the two cores slow OpenBLAS's threads down by large
factors); ``--blas-threads 2`` measures the threaded case.

Usage::

    python3 examples/benchmark_control.py [--quick] [--blas-threads K] [--seed N]
"""

from __future__ import annotations

import argparse
import os
import shutil
import sys

_parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
_parser.add_argument("--quick", action="store_true", help="fewer repetitions")
_parser.add_argument("--seed", type=int, default=0)
_parser.add_argument("--blas-threads", type=int, default=None, help="BLAS threads (default 1 unless set in the environment)")
ARGS = _parser.parse_args() if __name__ == "__main__" else None
if ARGS is not None:
    # Single-threaded BLAS unless asked otherwise (as in examples/unicycle_tracking.py): on the
    # shared 2-core machines OpenBLAS threads competing with other processes make a 500 x 500
    # Cholesky factorisation ~100x slower. --blas-threads 2 measures the threaded case.
    for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
        if ARGS.blas_threads:
            os.environ[_var] = str(ARGS.blas_threads)
        else:
            os.environ.setdefault(_var, "1")
sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

import time  # noqa: E402

import numpy as np  # noqa: E402
import scipy.linalg  # noqa: E402

import pikempc as pk  # noqa: E402
from models import unicycle as uc  # noqa: E402

LAMBDA = 1e-3


def _controller(data, M, prior, continuous=None):
    emb = pk.KernelEmbedding(prior=prior, kernel=pk.GaussianKernel(0.75), regularization=LAMBDA).fit(data.X[:M], data.U[:M], data.Y[:M])
    ctrl = pk.ActionSetController(emb, uc.action_set(), pk.TrackingCost([0, 1]))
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


def main(args: argparse.Namespace) -> None:
    reps = 3 if args.quick else 7
    print(f"load average: {', '.join(f'{v:.2f}' for v in os.getloadavg())} on {os.cpu_count()} cores; "
          f"OPENBLAS_NUM_THREADS={os.environ.get('OPENBLAS_NUM_THREADS', 'unset')}")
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
    print(f"[1] action-set step, M=500, P=210 (PIKE): median {np.median(steps) * 1e3:.3f} ms, "
          f"10th percentile {np.percentile(steps, 10) * 1e3:.3f} ms  (target <= 0.2 ms)")

    # 1b. the same with the prior's batched step over the actions JIT-compiled (built once per prior and action set)
    if shutil.which("gcc") or shutil.which("cc"):
        start = time.perf_counter()
        jitted = pk.ActionSetController(ctrl.values.embedding, uc.action_set(), pk.TrackingCost([0, 1]), jit=True)
        compile_time = time.perf_counter() - start
        steps = np.concatenate(
            [pk.simulate(uc.true_model(), jitted, uc.X0, uc.N_STEPS, reference=ref, disturbance=uc.disturbance, rng=r).step_times for r in range(reps)]
        )
        print(f"[1b] the same with jit=True: median {np.median(steps) * 1e3:.3f} ms (one-off compilation {compile_time:.1f} s)")

    # 2. whole 60-step run including the fit
    for name, p in (("PIKE", prior), ("data-driven", None)):
        runs = [whole_run(data, 500, p, r) for r in range(reps)]
        ctl = np.array([r[0] for r in runs])
        wall = np.array([r[1] for r in runs])
        built = np.array([r[2] for r in runs])
        print(f"[2] 60-step run incl. fit, M=500 {name}: median {np.median(ctl) * 1e3:.1f} ms (fit+precompute "
              f"{np.median(built) * 1e3:.1f} ms; wall incl. plant {np.median(wall) * 1e3:.1f} ms)  (target <= 25 ms)")

    from pikempc.control.action_values import _batched_model

    fresh = uc.prior_model()
    start = time.perf_counter()
    _batched_model(fresh.symbolic, 3, uc.action_set().actions, owner=fresh)
    print(f"    (not included above: the one-off build of the prior's batched step over the 210 actions, "
          f"cached per prior and action set: {(time.perf_counter() - start) * 1e3:.1f} ms)")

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
        print(f"[4] continuous-u step, M=500, {solver}: median {np.median(times) * 1e3:.2f} ms, max {times.max() * 1e3:.2f} ms, "
              f"mean iterations {np.mean(iters):.1f}  (target <= 5 ms)")


if __name__ == "__main__":
    main(ARGS)
