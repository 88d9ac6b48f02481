"""Reproduce PAPER.md section 5.2: F-16 closed-loop trajectory prediction, PIKE vs data-driven vs prior.

The embedding maps an initial condition x0 (13 states) to the whole closed-loop trajectory
(N steps x 13 states, LQR + GCAS, start mode "roll"). M sample trajectories from the spec's box
carry 1 % observation noise; held-out test initial conditions from the same box are scored
against their noise-free true trajectories. The prior is the prior plant flown by the same
controller; all four prior readings of the spec (section 18) are run on the same samples.
Both embeddings use a Gaussian kernel on standardised x0 and select their length scale and
lambda by leave-one-out on their own targets (Y for data-driven, Y - prior for PIKE). For the
selection only, the targets are divided by a per-state scale (the state's standard deviation
over the sample), so that the leave-one-out score weighs all 13 states alike instead of being
dominated by the positions and the altitude (in feet), and restricted to every 10th time step
(the trajectories are smooth in time, so the scores barely change and it is ten times cheaper).
The final fit with the selected pair uses every time step in model units (for fixed
hyperparameters the scaling would change nothing); see :class:`ScaledEmbedding`.

Data efficiency (``rmse_by_M``): with the primary prior, the same protocol (scale, selection by
leave-one-out, final fit) is rerun on nested subsets of the one sample, the first M trajectories
of the data set above (M in 50, 100, 200, 500; ``--quick``: 25, 50, 100), scored on the same
held-out initial conditions. No new data are generated: the subsets come from the data set of
the main run, whose M is the largest of the sweep, and the row for that M is the main run.

Data generation as a study (``pikempc.experiments``): every closed-loop run of the study (the
true plant and the four prior readings, each from the M sample and the held-out initial
conditions) is a task of at most ``CHUNK`` initial conditions (``simulate_task``), run on
``--executor serial|processes|dask`` (default processes; serial with ``--quick``, whose few
seconds of simulation do not repay the workers' start-up) with ``--workers N``, ``--scheduler
ADDRESS`` (a running Dask scheduler) and ``--cache DIR`` (the tasks' records, float64 states in
base64, 24 MB per data seed with ``--quick`` and 0.55 GB without: a rerun simulates only what is
missing; it replaces the former ``--cache-dir`` data-set cache). A task redraws its
initial conditions from its configuration's seed (``default_rng(seed)`` for the samples,
``default_rng([seed, 1])`` for the test set, as ``generate_dataset`` and the serial script did)
and uses no other randomness; the 1 % observation noise is drawn afterwards from the samples'
stream, so the data set equals ``f16.generate_dataset(M, rng=seed)`` and every executor writes
the same JSON (timings and ``execution`` aside). The fits and figures run in the main process.
``--seeds K`` (default 1) repeats the study on the data seeds ``seed, ..., seed + K - 1``, each
as ``--seed`` alone would run it; the top-level results are those of the first, ``by_seed`` and
``across_seeds`` summarise all.

Writes into ``--out``: ``f16_prediction.json`` (per-state RMSE per method and reading, prior
divergence counts, timings, the sweep over M, the per-seed summaries),
``f16_prediction_<reading>.png`` (states vs time: true, prior, PIKE, data-driven, for a few test
cases) and ``f16_prediction_by_M.png`` (RMSE of h and psi vs M, log-log), both for the first seed.

    MPLBACKEND=Agg python examples/f16_prediction.py --out out --quick [--seed N] [--seeds K]
        [--executor serial|processes|dask] [--workers N] [--scheduler ADDRESS] [--cache DIR]
"""

from __future__ import annotations

import argparse
import base64
import functools
import json
import sys
import time
from pathlib import Path

import numpy as np

import pikempc.models.f16 as f16
import pikempc as pk

sys.path.insert(0, str(Path(__file__).resolve().parent))
import _study  # noqa: E402  examples/_study.py: --executor, --workers, --scheduler, --cache

READINGS = ("tables", "gravity", "tables+gravity", "literal")
PRIMARY = "tables"
LENGTH_SCALES = [1.0, 2.0, 3.0, 5.0, 8.0, 13.0, 21.0, 34.0, 55.0, 89.0, 144.0, 233.0, 377.0]
LAMBDAS = np.logspace(-8, 2, 21)
PLOT_STATES = ("vt", "alpha", "phi", "theta", "psi", "h")
SWEEP_M, SWEEP_M_QUICK = (50, 100, 200, 500), (25, 50, 100)
SWEEP_STATES = ("h", "psi")
DT, NOISE = 0.01, 0.01
CHUNK = 100  # initial conditions per simulation task


def log(msg: str) -> None:
    print(msg, flush=True)


def initial_conditions(seed: int, M: int, n_test: int) -> np.ndarray:
    """The M sample then the ``n_test`` held-out initial conditions of data seed ``seed``, shape (M + n_test, 13).

    The samples are the first draws of ``default_rng(seed)`` (as in ``f16.generate_dataset``), the
    test set those of ``default_rng([seed, 1])``.
    """
    return np.vstack([f16.sample_initial_conditions(M, np.random.default_rng(seed)),
                      f16.sample_initial_conditions(n_test, np.random.default_rng([seed, 1]))])


@functools.lru_cache(maxsize=1)
def simulator() -> f16.ClosedLoopSimulator:
    """The closed-loop simulator of the study (dt = DT, reference gains), built once per process."""
    return f16.ClosedLoopSimulator(dt=DT)


def simulate_task(config: dict, rng: np.random.Generator) -> dict:
    """One task: the closed-loop runs of rows ``start:stop`` of :func:`initial_conditions` under ``plant``.

    ``config``: ``seed``, ``M``, ``n_test``, ``n_steps``, ``plant`` (``"true"`` or a prior
    reading), ``start``, ``stop``. The initial conditions derive from the configuration alone and
    the simulation is deterministic, so ``rng`` is unused. The record holds the 13 plant states
    after the initial one (float64, base64, shape (stop - start, n_steps, 13)) and the status bits.
    """
    x0 = initial_conditions(config["seed"], config["M"], config["n_test"])[config["start"]:config["stop"]]
    res = simulator().simulate(x0, int(config["n_steps"]), params=config["plant"])
    states = np.ascontiguousarray(res.states[:, 1:, :13], dtype="<f8")
    return {"states": {"shape": list(states.shape), "float64": base64.b64encode(states.tobytes()).decode("ascii")},
            "status": [int(v) for v in res.status], "simulation_s": res.wall_time_s}


def configurations(seeds: list[int], M: int, n_test: int, n_steps: int) -> list[dict]:
    """Every simulation task: per data seed and plant (true, then the readings), chunks of ``CHUNK`` rows."""
    return [{"seed": s, "M": M, "n_test": n_test, "n_steps": n_steps, "plant": plant, "start": a, "stop": min(a + CHUNK, M + n_test)}
            for s in seeds for plant in ("true", *READINGS) for a in range(0, M + n_test, CHUNK)]


def collect_runs(rows: list[dict]) -> dict[tuple[int, str], tuple[np.ndarray, np.ndarray]]:
    """``(seed, plant) -> (states (M + n_test, N, 13), status (M + n_test,))`` from the task rows.

    Each row's encoded states are removed from it once decoded (they are the bulk of the memory).
    """
    parts: dict[tuple[int, str], list[dict]] = {}
    for row in rows:
        parts.setdefault((row["seed"], row["plant"]), []).append(row)
    runs = {}
    for key, chunks in parts.items():
        chunks.sort(key=lambda r: r["start"])
        states = [_decode(r.pop("states")) for r in chunks]
        runs[key] = (np.concatenate(states), np.concatenate([np.asarray(r["status"], dtype=int) for r in chunks]))
    return runs


def _decode(encoded: dict) -> np.ndarray:
    return np.frombuffer(base64.b64decode(encoded["float64"]), dtype="<f8").reshape(encoded["shape"])


def sample_dataset(seed: int, M: int, states: np.ndarray, status: np.ndarray, from_cache: bool = False,
                   elapsed: float = 0.0) -> f16.TrajectoryDataset:
    """The data set of ``f16.generate_dataset(M, rng=seed, noise=NOISE)`` from the runs of its M samples.

    ``states`` (M, N, 13) and ``status`` (M,) are the true plant's runs from the first M rows of
    :func:`initial_conditions`. Invalid runs are dropped (each under its first reason, as
    ``generate_dataset`` does), then the noise is drawn from ``default_rng(seed)`` after the
    initial conditions.
    """
    gen = np.random.default_rng(seed)
    x0 = f16.sample_initial_conditions(M, gen)
    keep, dropped = np.ones(M, dtype=bool), {}
    for bit, name in f16.INVALID_REASONS.items():
        hit = keep & ((status & bit) != 0)
        if bit <= 8 or np.any(hit):  # the four original reasons always, the later ones when they drop a run
            dropped[name] = int(np.count_nonzero(hit))
        keep &= ~hit
    y_clean = states[keep]
    y = f16.add_observation_noise(y_clean, gen, NOISE) if NOISE > 0 else y_clean.copy()
    settings = {"M": M, "n_steps": states.shape[1], "dt": DT, "noise": NOISE, "seed": seed, "source": "f16_prediction tasks"}
    return f16.TrajectoryDataset(x0=x0[keep], y=y, y_clean=y_clean, t=np.arange(1, states.shape[1] + 1) * DT,
                                 n_requested=M, dropped=dropped, settings=settings, generation_time_s=elapsed,
                                 from_cache=from_cache)


class TrajectoryPrior:
    """The prior as the embedding needs it: ``prior(X, U) -> (n, N * 13)`` on numpy batches.

    Looks up the prior plant's noise-free closed-loop trajectory of every row of X among the runs
    of the study (:func:`simulate_task`; rows ``x0`` with trajectories ``states`` (n, N, 13) and
    status bits ``status``). Runs that left the valid set are kept (frozen at their last finite
    state if they became non-finite) and counted by :meth:`invalid`, never dropped.
    """

    def __init__(self, x0: np.ndarray, states: np.ndarray, status: np.ndarray) -> None:
        rows = [np.ascontiguousarray(r, dtype=float).tobytes() for r in x0]
        self._traj = {k: s.reshape(-1) for k, s in zip(rows, states)}
        self.status = {k: int(v) for k, v in zip(rows, status)}

    def __call__(self, X: np.ndarray, U: np.ndarray) -> np.ndarray:
        return np.stack([self._traj[np.ascontiguousarray(row, dtype=float).tobytes()] for row in X])

    def invalid(self, X: np.ndarray) -> np.ndarray:
        """Status bit masks of the prior runs from the rows of X, shape (n,)."""
        return np.array([self.status[np.ascontiguousarray(row, dtype=float).tobytes()] for row in X])


def rmse_per_state(pred: np.ndarray, true: np.ndarray) -> dict[str, float]:
    """RMSE over test cases and time, per state: pred/true of shape (n, N, 13)."""
    err = np.sqrt(np.mean((pred - true) ** 2, axis=(0, 1)))
    return {name: float(v) for name, v in zip(f16.STATE_NAMES, err)}


class ScaledEmbedding:
    """PIKE (with a prior) or the data-driven embedding (without), hyperparameters chosen on scaled targets.

    Why: ``KernelEmbedding(regularization="loo")`` scores the summed squared leave-one-out error
    over all outputs, which for raw trajectories is dominated by the states measured in feet.
    The selection therefore runs on the targets divided by ``scale`` (one value per output,
    shape (N * 13,)), restricted to every ``select_every``-th time step (smooth in time, so the
    scores barely change, ten times cheaper). The target of the selection is ``Y - prior(X)``:
    the leave-one-out error of PIKE equals that of a data-driven fit to the prior's residuals.
    The final fit uses the selected pair on all outputs in model units; for fixed
    hyperparameters dividing the targets by a scale and multiplying the prediction back changes
    nothing, so no scaling is needed there. Only public ``KernelEmbedding`` API is used.
    """

    def __init__(self, prior: TrajectoryPrior | None, scale: np.ndarray, select_every: int = 10) -> None:
        self.prior, self.scale, self.select_every = prior, scale, select_every

    def fit(self, X: np.ndarray, Y: np.ndarray) -> "ScaledEmbedding":
        T = Y if self.prior is None else Y - self.prior(X, np.zeros((len(X), 0)))
        cols = np.arange(Y.shape[1]).reshape(-1, 13)[self.select_every - 1::self.select_every].ravel()
        sel = pk.KernelEmbedding(kernel=pk.GaussianKernel(3.0), regularization="loo", standardize=True,
                                 regularization_grid=LAMBDAS, length_scale_grid=LENGTH_SCALES)
        sel.fit(X, None, T[:, cols] / self.scale[cols])
        self.length_scale, self.regularization = float(sel.selection_.length_scale), float(sel.regularization_)
        self.model = pk.KernelEmbedding(prior=self.prior, kernel=pk.GaussianKernel(self.length_scale),
                                        regularization=self.regularization, standardize=True).fit(X, None, Y)
        return self

    def predict(self, X: np.ndarray) -> np.ndarray:
        return self.model.predict(X)


def plot(out: Path, reading: str, t: np.ndarray, curves: dict[str, np.ndarray], cases: list[int]) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    styles = {"true": dict(color="k", lw=2.0), "prior": dict(color="tab:gray", ls=":", lw=1.5),
              "pike": dict(color="tab:blue", ls="--", lw=1.5), "data_driven": dict(color="tab:red", ls="-.", lw=1.2)}
    labels = {"true": "true", "prior": f"prior ({reading})", "pike": "PIKE", "data_driven": "data-driven"}
    fig, axes = plt.subplots(len(cases), len(PLOT_STATES), figsize=(3.0 * len(PLOT_STATES), 2.4 * len(cases)),
                             squeeze=False, sharex=True)
    for r, case in enumerate(cases):
        for c, name in enumerate(PLOT_STATES):
            k = f16.STATE_NAMES.index(name)
            ax = axes[r, c]
            for key, y in curves.items():
                ax.plot(t, y[case, :, k], label=labels[key], **styles[key])
            if r == 0:
                ax.set_title(name)
            if r == len(cases) - 1:
                ax.set_xlabel("t [s]")
            if c == 0:
                ax.set_ylabel(f"test case {case}")
    axes[0, 0].legend(fontsize=7, loc="best")
    fig.suptitle(f"F-16 closed-loop trajectory prediction, prior reading '{reading}'")
    fig.tight_layout()
    path = out / f"f16_prediction_{reading.replace('+', '_')}.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_by_M(out: Path, rows: list[dict]) -> Path:
    """RMSE of h and psi vs M (log-log): PIKE, data-driven, prior; one panel per state."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import matplotlib.ticker

    Ms = [r["M"] for r in rows]
    styles = {"pike": dict(color="tab:blue", marker="o", label="PIKE"),
              "data_driven": dict(color="tab:red", marker="s", label="data-driven"),
              "prior": dict(color="tab:gray", ls=":", marker="^", label=f"prior ({PRIMARY})")}
    fig, axes = plt.subplots(1, len(SWEEP_STATES), figsize=(4.5 * len(SWEEP_STATES), 3.6), squeeze=False)
    for ax, name in zip(axes[0], SWEEP_STATES):
        for method, st in styles.items():
            ax.loglog(Ms, [r[method][name] for r in rows], **st)
        ax.set_xlabel("M (training trajectories)")
        ax.set_ylabel(f"RMSE {name} [{ {'h': 'ft', 'psi': 'rad'}.get(name, '')}]")
        ax.set_xticks(Ms, [str(m) for m in Ms])
        ax.xaxis.set_minor_locator(matplotlib.ticker.NullLocator())
        ax.set_title(name)
        ax.grid(True, which="both", alpha=0.3)
    axes[0, 0].legend(fontsize=8)
    fig.suptitle("F-16 data efficiency: nested subsets of one sample, held-out test set")
    fig.tight_layout()
    path = out / "f16_prediction_by_M.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def analyse(seed: int, runs: dict, M: int, n_test: int, n_steps: int, sweep: tuple[int, ...], out: Path | None,
            dataset: tuple[float, bool] = (0.0, False)) -> dict:
    """Steps 1-5 of the study for data seed ``seed`` from its closed-loop runs (:func:`collect_runs`): the report.

    ``out``: the directory of the figures (None: no figures); ``dataset``: the wall time of the
    simulations and whether they all came from the study's cache.
    """
    log(f"[1/5] sample: M={M} closed-loop trajectories x {n_steps} steps (dt={DT} s), 1 % noise")
    true_states, true_status = runs[(seed, "true")]
    data = sample_dataset(seed, M, true_states[:M], true_status[:M], from_cache=dataset[1], elapsed=dataset[0])
    log(f"      kept {data.M} of {data.n_requested}; dropped {data.dropped}; simulations {dataset[0]:.1f} s"
        f"{' (from cache)' if data.from_cache else ''}")

    log(f"[2/5] test: {n_test} held-out initial conditions, noise-free true trajectories")
    x_test = initial_conditions(seed, M, n_test)[M:]
    keep = true_status[M:] == 0
    if not np.all(keep):
        counts = {name: int(np.count_nonzero(true_status[M:] & bit)) for bit, name in f16.INVALID_REASONS.items()}
        log(f"      {np.count_nonzero(~keep)} true test runs left the valid set: {counts}")
    x_test, y_test = x_test[keep], true_states[M:][keep]

    log("[3/5] data-driven embedding (LOO on Y)")
    t0 = time.perf_counter()
    state_scale = np.maximum(data.y.reshape(-1, 13).std(axis=0), 1e-12)
    scale = np.tile(state_scale, n_steps)  # flattened time-major: all 13 states at t1, then t2, ...
    dd = ScaledEmbedding(None, scale).fit(data.x0, data.flat())
    pred_dd = dd.predict(x_test).reshape(y_test.shape)
    dd_time = time.perf_counter() - t0
    log(f"      length scale {dd.length_scale:g}, lambda {dd.regularization:.3g}, {dd_time:.1f} s")

    x_all = initial_conditions(seed, M, n_test)
    results: dict[str, dict] = {}
    for reading in READINGS:
        log(f"[4/5] prior '{reading}': PIKE (LOO on Y - prior) on the prior's trajectories")
        t0 = time.perf_counter()
        prior = TrajectoryPrior(x_all, *runs[(seed, reading)])
        pike = ScaledEmbedding(prior, scale).fit(data.x0, data.flat())
        pred_pike = pike.predict(x_test).reshape(y_test.shape)
        pred_prior = prior(x_test, np.zeros((len(x_test), 0))).reshape(y_test.shape)
        st = np.concatenate([prior.invalid(data.x0), prior.invalid(x_test)])
        reasons = {name: int(np.count_nonzero(st & bit)) for bit, name in f16.INVALID_REASONS.items()}
        results[reading] = {
            "pike": rmse_per_state(pred_pike, y_test), "data_driven": rmse_per_state(pred_dd, y_test),
            "prior": rmse_per_state(pred_prior, y_test), "prior_diverged": int(np.count_nonzero(st)),
            "prior_invalid_reasons": reasons, "prior_runs": int(st.size),
            "prior_diverged_test": int(np.count_nonzero(prior.invalid(x_test))),
            "pike_length_scale": pike.length_scale, "pike_lambda": pike.regularization,
            "time_s": time.perf_counter() - t0,
        }
        r = results[reading]
        log(f"      prior runs invalid: {r['prior_diverged']} of {st.size} {reasons}; PIKE length scale "
            f"{r['pike_length_scale']:g}, lambda {r['pike_lambda']:.3g}; {r['time_s']:.1f} s")
        log("      state      PIKE   data-driven     prior")
        for name in f16.STATE_NAMES:
            log(f"      {name:6s} {r['pike'][name]:9.4g} {r['data_driven'][name]:12.4g} {r['prior'][name]:10.4g}")
        if out is not None:
            cases = list(range(min(3, len(x_test))))
            fig = plot(out, reading, data.t, {"true": y_test, "prior": pred_prior, "pike": pred_pike,
                                              "data_driven": pred_dd}, cases)
            log(f"      figure: {fig}")
        if reading == PRIMARY:
            prior_primary, pike_primary = prior, pike

    log(f"[5/5] data efficiency, prior '{PRIMARY}': nested subsets (first M of the {data.M} samples), M in {sweep}")
    t0 = time.perf_counter()
    X_all, Y_all = data.x0, data.flat()
    pred_prior = prior_primary(x_test, np.zeros((len(x_test), 0))).reshape(y_test.shape)
    rmse_by_M = []
    for m in sweep:
        if m > data.M:
            log(f"      M={m}: skipped, only {data.M} samples kept")
            continue
        t1 = time.perf_counter()
        if m == data.M:  # the main run itself
            e_dd, e_pike = dd, pike_primary
        else:
            sc = np.tile(np.maximum(data.y[:m].reshape(-1, 13).std(axis=0), 1e-12), n_steps)
            e_dd = ScaledEmbedding(None, sc).fit(X_all[:m], Y_all[:m])
            e_pike = ScaledEmbedding(prior_primary, sc).fit(X_all[:m], Y_all[:m])
        row = {"M": int(m), "pike": rmse_per_state(e_pike.predict(x_test).reshape(y_test.shape), y_test),
               "data_driven": rmse_per_state(e_dd.predict(x_test).reshape(y_test.shape), y_test),
               "prior": rmse_per_state(pred_prior, y_test),
               "pike_length_scale": e_pike.length_scale, "pike_lambda": e_pike.regularization,
               "data_driven_length_scale": e_dd.length_scale, "data_driven_lambda": e_dd.regularization,
               "time_s": time.perf_counter() - t1}
        row["ratio_data_driven_over_pike"] = {s: row["data_driven"][s] / max(row["pike"][s], 1e-300)
                                              for s in SWEEP_STATES}
        rmse_by_M.append(row)
        log(f"      M={m}: {row['time_s']:.1f} s")
    sweep_time = time.perf_counter() - t0
    log("         M   h: PIKE  data-driven  prior  ratio | psi: PIKE  data-driven  prior  ratio")
    for r in rmse_by_M:
        cells = "  |".join(f" {r['pike'][s]:9.4g} {r['data_driven'][s]:10.4g} {r['prior'][s]:9.4g} "
                           f"{r['ratio_data_driven_over_pike'][s]:5.2f}x" for s in SWEEP_STATES)
        log(f"      {r['M']:4d}{cells}")
    if rmse_by_M and out is not None:
        log(f"      figure: {plot_by_M(out, rmse_by_M)}")

    prim = results[PRIMARY]
    claims = {
        "h_pike_below_data_driven": prim["pike"]["h"] < prim["data_driven"]["h"],
        "psi_pike_below_data_driven": prim["pike"]["psi"] < prim["data_driven"]["psi"],
        "h_pike_below_prior": prim["pike"]["h"] < prim["prior"]["h"],
        "psi_pike_below_prior": prim["pike"]["psi"] < prim["prior"]["psi"],
        "pike_no_worse_than_prior_on_every_state": all(prim["pike"][s] <= prim["prior"][s] for s in f16.STATE_NAMES),
        "states_where_pike_worse_than_prior": {s: [prim["pike"][s], prim["prior"][s]] for s in f16.STATE_NAMES
                                               if prim["pike"][s] > prim["prior"][s]},
        "h_ratio_data_driven_over_pike": prim["data_driven"]["h"] / max(prim["pike"]["h"], 1e-300),
        "psi_ratio_data_driven_over_pike": prim["data_driven"]["psi"] / max(prim["pike"]["psi"], 1e-300),
    }
    log(f"claims (seed {seed}, primary prior '{PRIMARY}'): {claims}")
    return {
        "M": data.M, "n_test": int(len(x_test)), "n_steps": n_steps, "dt": DT, "seed": seed,
        "primary_prior": PRIMARY,
        "rmse": {k: prim[k] for k in ("pike", "data_driven", "prior")},
        "rmse_by_prior": results, "claims_primary": claims,
        "rmse_by_M": rmse_by_M, "rmse_by_M_protocol": (
            f"prior '{PRIMARY}'; nested subsets: the first M of the {data.M} samples of the one data set "
            "(no new data), same selection protocol per M (scale = state std over the subset, LOO on "
            "every 10th step), same held-out test set"),
        "sweep_time_s": sweep_time,
        "dataset_time_s": dataset[0], "dataset_from_cache": data.from_cache,
        "dataset_dropped": data.dropped, "dataset_requested": data.n_requested,
        "data_driven_length_scale": dd.length_scale, "data_driven_lambda": dd.regularization,
    }


def across_seeds(reports: list[dict]) -> dict:
    """Per seed: the primary prior's RMSE and claims; over the seeds: median RMSE, how often each claim holds."""
    by_seed = [{"seed": r["seed"], "M": r["M"], "n_test": r["n_test"], "dataset_dropped": r["dataset_dropped"],
                "rmse": r["rmse"], "claims_primary": r["claims_primary"],
                "prior_diverged": {k: v["prior_diverged"] for k, v in r["rmse_by_prior"].items()}} for r in reports]
    median = {m: {s: float(np.median([r["rmse"][m][s] for r in reports])) for s in f16.STATE_NAMES}
              for m in ("pike", "data_driven", "prior")}
    holds = {k: sum(bool(r["claims_primary"][k]) for r in reports) for k, v in reports[0]["claims_primary"].items()
             if isinstance(v, bool)}
    return {"by_seed": by_seed, "across_seeds": {"seeds": len(reports), "median_rmse": median, "claims_hold_on_seeds": holds}}


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, required=True, help="output directory")
    ap.add_argument("--seed", type=int, default=0, help="data seed (of the first seed with --seeds)")
    ap.add_argument("--seeds", type=int, default=1, help="number of data seeds seed, seed + 1, ... (default 1)")
    ap.add_argument("--quick", action="store_true", help="M = 100, 20 test cases, 3 s trajectories, sweep M in 25, 50, 100")
    args = _study.parse_with_executor(ap, argv)  # the quick simulations take well under a second: serial by default
    if args.seeds < 1:
        ap.error(f"--seeds: expected a positive integer, got {args.seeds}")
    M, n_test, n_steps = (100, 20, 300) if args.quick else (500, 50, 1500)
    sweep = SWEEP_M_QUICK if args.quick else SWEEP_M
    seeds = [args.seed + k for k in range(args.seeds)]
    args.out.mkdir(parents=True, exist_ok=True)
    t_all = time.perf_counter()

    configs = configurations(seeds, M, n_test, n_steps)
    log(f"simulations: {len(configs)} tasks ({len(seeds)} seed(s) x {1 + len(READINGS)} plants x "
        f"{M + n_test} initial conditions in chunks of {CHUNK}) on executor {args.executor!r}")
    cached = set(Path(args.cache).glob("*.json")) if args.cache is not None and Path(args.cache).is_dir() else None
    t0 = time.perf_counter()
    table = _study.run(_study.function(__file__, "simulate_task"), configs, args, name="f16_prediction")
    dataset_time = time.perf_counter() - t0
    from_cache = cached is not None and set(Path(args.cache).glob("*.json")) <= cached  # no record computed in this run
    runs = collect_runs(table.rows)
    del table

    reports = []
    for k, seed in enumerate(seeds):
        if len(seeds) > 1:
            log(f"=== data seed {seed} ({k + 1} of {len(seeds)}) ===")
        seed_runs = {key: runs.pop(key) for key in [key for key in runs if key[0] == seed]}
        reports.append(analyse(seed, seed_runs, M, n_test, n_steps, sweep, args.out if k == 0 else None, (dataset_time, from_cache)))
    first = reports[0]
    report = {
        **{k: first[k] for k in ("M", "n_test", "n_steps", "dt", "seed")}, "quick": bool(args.quick),
        **{k: v for k, v in first.items() if k not in ("M", "n_test", "n_steps", "dt", "seed")},
        "controller": "reference (JSON) LQR gains", "integrator": "RK4, dt = 0.01 s, GCAS logic at 30 Hz",
        "seeds": len(seeds), "data_seeds": seeds, **across_seeds(reports),
        "execution": _study.execution(args, len(configs)),
        "total_time_s": time.perf_counter() - t_all,
    }
    path = args.out / "f16_prediction.json"
    path.write_text(json.dumps(report, indent=1))
    log(f"wrote {path} ({report['total_time_s']:.1f} s)")
    return report


if __name__ == "__main__":
    main()  # an exception exits with status 1; a completed run with 0
