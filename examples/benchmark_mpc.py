"""Benchmark: the H-step MPC step time per solver, compiled or not, on the unicycle tracking problem.

Every solver configuration (:data:`CONFIGURATIONS`: IPOPT, fatrop, sqpmethod, the real-time
iteration with one, two or three (the default) QPs per step on daqp, compiled or not, its cold start by a full
IPOPT solve instead of 6 QPs, the step's first Hessian reused, on qrqp and HPIPM, with the
Gauss-Newton Hessian) runs the same
closed-loop runs in one process, so their ratios are measured under the same load. Per
configuration: build time, median / p90 / p99 / max step time (seconds of ``controller.step``,
measured by the simulator; the first step of a run is a cold start), median solver iterations,
solver fallbacks (RTI's full solves after a failed QP), controller fallbacks (failed steps) and
the mean and median tracking error over the runs (the same disturbance seeds for every solver),
the ratio of the mean to IPOPT's (the 5 % criterion of the default; the closed loop is
sensitive, so single runs differ by 10-20 %), the same ratio without the first
:data:`TRANSIENT_STEPS` steps (the cold start's transient dominates the sum) and the speed-up of
the median step over IPOPT's. Beside them, PIKE's references: the default controller on the
prior alone and on the oracle (the true model at its mean disturbance), the same runs. The machine's load average is stored: other
processes on the 2 cores inflate the times.

Compiled variants (suffix ``_c``, ``MPCController(..., compile=True)``; skipped without a C
compiler) run the same runs; their build time includes the compilation. For the configurations
that CasADi can generate (RTI on qrqp, sqpmethod), ``generated_c`` times the C of
``controller.generate_c`` (compiled with ``-O2`` into a shared library, called through
``casadi.external``) on the inputs of the compiled controller's warm steps of one extra run,
against that controller's own step times in the same run, and the largest difference of their inputs.

``--grid``: every (M, H) of M in {500, 2000} and H in {5, 10, 20} in one run (``--quick``: M = 100,
H in {5, 10}, one short run each), all in ``benchmark_mpc.json`` under ``grid``, and a figure of
the step-time distributions, ``benchmark_mpc.png``.
Run: ``python examples/benchmark_mpc.py [--quick] [--grid] [--solvers ipopt rti rti_c] [--out DIR]``.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import tempfile
import time
from pathlib import Path

import casadi as ca
import numpy as np

import pikempc as pk
from pikempc.models import unicycle as uc
from pikempc.mpc.codegen import STEP_INPUTS, find_compiler

#: name -> (solver, solver_options, compile) of every configuration measured
CONFIGURATIONS = {
    "ipopt": ("ipopt", None, False),
    "ipopt_c": ("ipopt", None, True),
    "fatrop": ("fatrop", None, False),
    "fatrop_c": ("fatrop", None, True),
    "sqpmethod": ("sqpmethod", None, False),
    "sqpmethod_c": ("sqpmethod", None, True),
    "rti1": ("rti", {"iterations": 1}, False),
    "rti2": ("rti", {"iterations": 2}, False),
    "rti1_c": ("rti", {"iterations": 1}, True),
    "rti2_c": ("rti", {"iterations": 2}, True),
    "rti": ("rti", None, False),  # three QPs per step (exact Hessian, daqp), cold starts by 6 QPs
    "rti_c": ("rti", None, True),  # the default where a C compiler is found (compile="auto")
    "rti_ipopt_cold_c": ("rti", {"cold_iterations": 0}, True),  # cold starts by a full IPOPT solve
    "rti_reuse_hessian_c": ("rti", {"reuse_hessian": True}, True),
    "rti_qrqp_c": ("rti", {"qpsol": "qrqp"}, True),
    "rti_gn_c": ("rti", {"hessian": "gauss-newton", "iterations": 2, "convexify_margin": 1e-3}, True),
    "rti_hpipm": ("rti", {"qpsol": "hpipm"}, False),
}
#: the grid's configurations (--grid): each solver's default form, compiled and not
GRID_CONFIGURATIONS = ("ipopt", "ipopt_c", "rti", "rti_c", "rti2_c", "sqpmethod_c")
#: the tracking error is also reported without the first steps (the cold start's transient dominates the sum)
TRANSIENT_STEPS = 5


def stage_cost(x, u, r):
    """Tracking of (x1, x2) plus a small input penalty (omega scaled by its range)."""
    return ca.sumsqr(x[:2] - r) + 1e-3 * ca.sumsqr(u / ca.DM([1.0, 10.0]))


def run(M: int, H: int, n_steps: int, seed: int, repeats: int, names: list[str]) -> dict:
    data = uc.sample_data(M, rng=seed)
    t0 = time.perf_counter()
    # lambda and the length scale by leave-one-out, as a user fits it: with the fixed 1e-3 of SOCKS's
    # workload this embedding tracked worse than its prior (E 0.43 against 0.30 with the default
    # controller); with lambda alone by leave-one-out (length 0.75, the paper's) it chose lambda = 1 and
    # barely beat the prior (0.294 against 0.297), on a closed loop that leaves the data's box (x1 to
    # 4.8 against +-1.2): the selected length (about 60) carries the learned current beyond the data
    emb = pk.KernelEmbedding(prior=uc.prior_model(), kernel=pk.GaussianKernel(0.75), regularization="loo",
                             length_scales="shared").fit(data.X, data.U, data.Y)
    fit_time = time.perf_counter() - t0
    print(f"  PIKE at M = {M}: {emb.kernel_}, lambda = {emb.regularization_:.3g}, fit in {fit_time:.2f} s", flush=True)
    problem = pk.MPCProblem(emb, horizon=H, stage_cost=stage_cost, n_reference=2, input_box=uc.INPUT_BOX)
    controllers, build = {}, {}
    if find_compiler() is None:
        names = [n for n in names if not CONFIGURATIONS[n][2]]
        print("  no C compiler: compiled variants skipped", flush=True)
    for name in names:
        solver, options, compile = CONFIGURATIONS[name]
        t0 = time.perf_counter()
        controllers[name] = pk.MPCController(problem, solver=solver, solver_options=options, actions=uc.action_set(), compile=compile)
        build[name] = time.perf_counter() - t0
    log = {name: {"times": [], "iterations": [], "errors": [], "steady_errors": [], "fallbacks": 0, "solver_fallbacks": 0} for name in names}
    for r in range(repeats):  # the configurations interleaved, run by run: the same load for all
        for name in names:
            res = pk.simulate(uc.true_model(), controllers[name], uc.X0, n_steps, reference=uc.target(n_steps),
                              disturbance=uc.disturbance, rng=seed + 100 + r)
            entry = log[name]
            entry["times"].append(res.step_times)
            entry["iterations"].append([info.iterations for info in res.infos])
            entry["errors"].append(uc.tracking_error(res.states, res.references))
            entry["steady_errors"].append(float(np.sum(res.tracking_errors((0, 1))[TRANSIENT_STEPS:])))
            entry["fallbacks"] += int(np.sum(res.fallback))
            entry["solver_fallbacks"] += sum(bool(info.details.get("solver_fallback", False)) for info in res.infos)
            print(f"  repeat {r + 1}/{repeats} {name}: median step {1e3 * np.median(res.step_times):.2f} ms, "
                  f"tracking error {entry['errors'][-1]:.4f}", flush=True)
    out = {"M": M, "horizon": H, "n_steps": n_steps, "repeats": repeats, "fit_time_s": fit_time,
           "embedding": {"kernel": repr(emb.kernel_), "regularization": float(emb.regularization_),
                         "fallback_rank": int(getattr(emb.representation_, "fallback_rank", 0))},
           "cpu_count": os.cpu_count(), "load_average_1min": os.getloadavg()[0], "solvers": {}}
    for name in names:
        entry = log[name]
        t, warm = np.concatenate(entry["times"]), np.concatenate([np.asarray(x)[1:] for x in entry["times"]])
        out["solvers"][name] = {
            "solver": CONFIGURATIONS[name][0],
            "solver_options": CONFIGURATIONS[name][1],
            "compile": CONFIGURATIONS[name][2],
            "build_time_s": build[name],
            "step_time_s": {"median": float(np.median(t)), "p90": float(np.percentile(t, 90)), "p99": float(np.percentile(t, 99)),
                            "max": float(np.max(t)), "p99_after_first_step": float(np.percentile(warm, 99))},
            "iterations": {"median": float(np.median(np.concatenate(entry["iterations"]))), "max": int(np.max(np.concatenate(entry["iterations"])))},
            "tracking_error": {"mean": float(np.mean(entry["errors"])), "median": float(np.median(entry["errors"])),
                               "runs": [float(e) for e in entry["errors"]]},
            "tracking_error_after_transient": {"steps_left_out": TRANSIENT_STEPS, "mean": float(np.mean(entry["steady_errors"])),
                                               "runs": [float(e) for e in entry["steady_errors"]]},
            "solver_fallback_steps": int(entry["solver_fallbacks"]),
            "fallback_steps": int(entry["fallbacks"]),
        }
    if "ipopt" in out["solvers"]:
        ref = out["solvers"]["ipopt"]
        for s in out["solvers"].values():
            # the criterion: ratio of the mean errors over the paired runs (same seeds for every solver)
            s["tracking_error_vs_ipopt"] = s["tracking_error"]["mean"] / ref["tracking_error"]["mean"]
            s["tracking_error_median_vs_ipopt"] = s["tracking_error"]["median"] / ref["tracking_error"]["median"]
            s["tracking_error_after_transient_vs_ipopt"] = s["tracking_error_after_transient"]["mean"] / ref["tracking_error_after_transient"]["mean"]
            s["speedup_vs_ipopt"] = ref["step_time_s"]["median"] / s["step_time_s"]["median"]
    for name, s in out["solvers"].items():
        plain = name[:-2] if name.endswith("_c") else None  # (rti_c against rti: the compiled and uncompiled forms)
        if plain in out["solvers"]:
            s["speedup_vs_uncompiled"] = out["solvers"][plain]["step_time_s"]["median"] / s["step_time_s"]["median"]
        solver, options, compiled = CONFIGURATIONS[name]
        if compiled and name in ("rti_qrqp_c", "sqpmethod_c"):  # the generated C solves its QPs with qrqp: against a qrqp controller
            s["generated_c"] = generated_c(controllers[name], min(n_steps, 30), seed)
    out["times"] = {name: np.concatenate(log[name]["times"]).tolist() for name in names}
    out["reference_models"] = reference_models(H, n_steps, seed, repeats)
    return out


def reference_models(H: int, n_steps: int, seed: int, repeats: int) -> dict:
    """PIKE's references: the default MPC controller on the prior alone and on the oracle (the true
    model at its mean disturbance), the same runs and seeds, their mean tracking errors (whole run
    and after the transient)."""
    out = {}
    for label, model in (("prior", uc.prior_model()), ("oracle", uc.mean_model())):
        problem = pk.MPCProblem(model, horizon=H, stage_cost=stage_cost, n_reference=2, input_box=uc.INPUT_BOX)
        ctrl = pk.MPCController(problem, actions=uc.action_set())
        runs = [pk.simulate(uc.true_model(), ctrl, uc.X0, n_steps, reference=uc.target(n_steps), disturbance=uc.disturbance, rng=seed + 100 + r)
                for r in range(repeats)]
        errors = [res.tracking_errors((0, 1)) for res in runs]
        out[label] = {"solver": ctrl.solver, "compiled": ctrl.compiler is not None,
                      "tracking_error_mean": float(np.mean([e.sum() for e in errors])),
                      "tracking_error_after_transient_mean": float(np.mean([e[TRANSIENT_STEPS:].sum() for e in errors])),
                      "median_step_s": float(np.median(np.concatenate([res.step_times for res in runs])))}
    return out


def generated_c(ctrl: pk.MPCController, n_steps: int, seed: int) -> dict:
    """The generated C step (shared library, ``-O2``, through casadi.external) against the compiled controller's steps."""
    ctrl.reset()
    plant, target, rng = uc.true_model(), uc.target(n_steps + ctrl.horizon), np.random.default_rng(seed + 100)
    x, recorded, own = uc.X0.copy(), [], []
    for t in range(n_steps):
        window = target[t : t + ctrl.horizon]
        inputs = ctrl.c_step_inputs(x, t, window)
        step = ctrl.step(x, t, window)
        if t > 0 and not step.info.details["solver_fallback"] and not step.info.fallback:
            recorded.append((inputs, step.u))
            own.append(step.info.solve_time)
        x = plant(x, step.u)[0] + uc.disturbance(rng)
    with tempfile.TemporaryDirectory() as folder:
        t0 = time.perf_counter()
        paths = ctrl.generate_c(folder)
        lib = Path(folder) / "libmpc_step.so"
        subprocess.run([find_compiler(), "-shared", "-fPIC", "-O2", str(paths["source"]), "-o", str(lib), "-lm"], check=True)
        compile_time, source_bytes = time.perf_counter() - t0, os.path.getsize(paths["source"])
        fn = ca.external("mpc_step", str(lib))
        times, diff = [], 0.0
        for inputs, u in recorded:
            args = [ca.DM(inputs[k]) for k in STEP_INPUTS]
            t0 = time.perf_counter()
            out = fn(*args)
            times.append(time.perf_counter() - t0)
            diff = max(diff, float(np.max(np.abs(np.asarray(out[0]).ravel() - u))))
    return {"steps": len(times), "generate_and_compile_s": compile_time, "median_step_s": float(np.median(times)),
            "p99_step_s": float(np.percentile(times, 99)), "controller_median_step_s": float(np.median(own)),
            "ratio_generated_to_controller": float(np.median(times) / np.median(own)), "max_input_difference": diff,
            "c_source_bytes": source_bytes}


def print_table(result: dict) -> None:
    print(f"M={result['M']}, H={result['horizon']}: fit {result['fit_time_s'] * 1e3:.1f} ms")
    print(f"{'solver':<17} {'build s':>8} {'median ms':>10} {'p99 ms':>8} {'p99 warm':>9} {'iter':>5} {'fallb.':>7} {'error':>7} "
          f"{'vs ipopt':>9} {'(median)':>9} {'steady':>7} {'speed-up':>9} {'vs plain':>9}")
    for name, s in result["solvers"].items():
        st = s["step_time_s"]
        print(f"{name:<17} {s['build_time_s']:>8.2f} {st['median'] * 1e3:>10.2f} {st['p99'] * 1e3:>8.2f} {st['p99_after_first_step'] * 1e3:>9.2f} "
              f"{s['iterations']['median']:>5.0f} {s['solver_fallback_steps'] + s['fallback_steps']:>7d} {s['tracking_error']['mean']:>7.4f} "
              f"{s.get('tracking_error_vs_ipopt', float('nan')):>9.3f} {s.get('tracking_error_median_vs_ipopt', float('nan')):>9.3f} "
              f"{s.get('tracking_error_after_transient_vs_ipopt', float('nan')):>7.3f} "
              f"{s.get('speedup_vs_ipopt', float('nan')):>9.1f} {s.get('speedup_vs_uncompiled', float('nan')):>9.1f}")
    for label, r in result["reference_models"].items():
        print(f"  PIKE's reference, the default controller on the {label} model: tracking error {r['tracking_error_mean']:.4f} "
              f"({r['tracking_error_after_transient_mean']:.4f} after the first {TRANSIENT_STEPS} steps), median step {r['median_step_s'] * 1e3:.2f} ms")
    for name, s in result["solvers"].items():
        g = s.get("generated_c")
        if g:
            print(f"  generated C of {name}: {g['c_source_bytes'] / 1e3:.0f} kB, generated and compiled in {g['generate_and_compile_s']:.1f} s; "
                  f"median step {g['median_step_s'] * 1e3:.3f} ms against the controller's {g['controller_median_step_s'] * 1e3:.3f} ms "
                  f"(ratio {g['ratio_generated_to_controller']:.2f}), inputs equal to {g['max_input_difference']:.1e}")


def figure(grid: list[dict], path: Path) -> None:
    """Step-time distributions (log scale) per configuration, one panel per (M, H)."""
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(grid), figsize=(3.2 * len(grid), 3.6), sharey=True, squeeze=False)
    for ax, result in zip(axes[0], grid):
        names = list(result["times"])
        ax.boxplot([1e3 * np.asarray(result["times"][n]) for n in names], whis=(1, 99), showfliers=True, flierprops={"markersize": 2})
        ax.set_xticks(range(1, len(names) + 1), names, rotation=60, fontsize=8)
        ax.set_yscale("log")
        ax.set_title(f"M = {result['M']}, H = {result['horizon']}", fontsize=9)
    axes[0][0].set_ylabel("step time [ms] (whiskers p1-p99)")
    fig.tight_layout()
    fig.savefig(path, dpi=120)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--M", type=int, default=500)
    parser.add_argument("--horizon", type=int, default=10)
    parser.add_argument("--steps", type=int, default=60)
    parser.add_argument("--repeats", type=int, default=10)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--solvers", nargs="+", choices=list(CONFIGURATIONS), default=None)
    parser.add_argument("--quick", action="store_true", help="one repeat of 30 steps (with --grid: M = 100, H in {5, 10}, 20 steps)")
    parser.add_argument("--grid", action="store_true", help="M in {500, 2000} x H in {5, 10, 20} in one run, and the figure")
    parser.add_argument("--out", type=Path, default=None, help="directory for benchmark_mpc.json (and benchmark_mpc.png with --grid)")
    args = parser.parse_args()
    steps, repeats = (30, 1) if args.quick else (args.steps, args.repeats)
    print(f"MPC benchmark: {steps} steps x {repeats} runs per solver (load average {os.getloadavg()[0]:.2f})", flush=True)
    if not args.grid:
        result = run(args.M, args.horizon, steps, args.seed, repeats, args.solvers or list(CONFIGURATIONS))
        print_table(result)
    else:
        points = [(100, 5), (100, 10)] if args.quick else [(M, H) for M in (500, 2000) for H in (5, 10, 20)]
        steps, repeats = (20, 1) if args.quick else (steps, repeats)
        grid = []
        for M, H in points:
            print(f"grid point M={M}, H={H}", flush=True)
            grid.append(run(M, H, steps, args.seed, repeats, args.solvers or list(GRID_CONFIGURATIONS)))
            print_table(grid[-1])
        result = {"grid": grid, "load_average_1min": os.getloadavg()[0]}
    if args.out is not None:
        args.out.mkdir(parents=True, exist_ok=True)
        (args.out / "benchmark_mpc.json").write_text(json.dumps(result, indent=2))
        if args.grid:
            figure(result["grid"], args.out / "benchmark_mpc.png")


if __name__ == "__main__":
    main()
