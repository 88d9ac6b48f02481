"""Online learning (issue 11, item 3): the vehicle in a current, learning from no data over repeated laps.

Setting: the plant of examples/unicycle_current.py (PAPER.md 5.3 vehicle, Exp(scale 0.1)
disturbance held over each 0.1 s step, a uniform current of -0.5 m/s along x1 that the prior
``uc.prior_model()`` does not know), the 210-action grid, the one-step cost
E||(y1, y2) - z_t||^2. A **lap** is that example's slowed target path from its x0:
``z_t = (s_t, tri(s_t))``, ``s_t = -1 + 0.035 (t + 1)``, N = 60 steps from
``x0 = (-1, 0.5, 3 pi / 4)``. Every lap restarts at x0; the learning embeddings keep their data
across laps.

Runs per seed (each lap under its own disturbance sequence, the same for every run: common
random numbers):

* ``pike_online``: PIKE (residual form, exact) fitted on no data (it is its prior), then
  ``simulate(..., learn=True)``: every observed transition is appended by
  ``KernelEmbedding.update`` and the controller uses it from the next step on;
* ``pike_online_low_rank``: the same with ``rank=100`` (exact up to 100 samples, then the
  low-rank system on 100 landmarks chosen from the data at hand, fixed afterwards);
* ``pike_offline``: PIKE fitted offline, for lap l, on 60 l uniform samples of the 5.3 data
  region (``uc.sample_data``; the number the online embedding holds at the end of lap l), no learning;
* ``prior`` (greedy on the prior) and ``oracle`` (greedy on the true model with its current at
  the mean disturbance).

Hyperparameters are fixed for every PIKE run and every seed: selected **once** by leave-one-out
(``regularization="loo"``, the library's automatic length-scale search) on an offline sample of
500 uniform transitions (``uc.sample_data(500, rng=[seed, 99])``), then given explicitly.

Timing: per step, ``update + control`` of ``pike_online`` (from ``SimulationResult.step_times``
and ``update_times``) against refitting from scratch on the same data (fit with the same
hyperparameters + ``ActionSetController`` construction + one control step). The refit is
measured, after each lap on the recorded transitions, on every ``REFIT_EVERY``-th step (and the
lap's last step) only; the online run itself never refits. Single-threaded BLAS.

``--quick``: two seeds, three laps. Default: five seeds, ten laps.

Usage::

    MPLBACKEND=Agg python3 examples/online_learning.py --out DIR [--quick] [--seed N] [--seeds K] [--laps L]

Writes ``DIR/online_learning.json`` and ``DIR/online_learning.png``; prints one line per lap and run.
"""

from __future__ import annotations

import argparse
import os

import _blas  # examples/_blas.py: BLAS threads, set before numpy is imported


def _parse(argv: list[str] | None = None) -> argparse.Namespace:
    parser = _blas.seeded_parser(__doc__.split("\n")[0], quick_help="two seeds, three laps")
    parser.add_argument("--laps", type=int, default=None, help="laps per seed (default 10, or 3 with --quick)")
    return parser.parse_args(argv)


ARGS = _parse() if __name__ == "__main__" else None
if ARGS is not None:
    _blas.configure(ARGS.blas_threads)
os.environ.setdefault("MPLBACKEND", "Agg")

import json  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402

import pikempc as pk  # noqa: E402
from pikempc.models import unicycle as uc  # noqa: E402

CURRENT = uc.CURRENT
X0 = uc.CURRENT_X0
LAP_STEPS = uc.N_STEPS  # 60
SELECTION_SAMPLES = 500
LOW_RANK = 100
REFIT_EVERY = 10
PRIOR = uc.prior_model()
ORACLE_MODEL = uc.mean_model(current=CURRENT)
PLANT = uc.true_model(current=CURRENT)
COST = pk.TrackingCost([0, 1])
METHODS = ("pike_online", "pike_online_low_rank", "pike_offline", "prior", "oracle")
LABELS = {
    "pike_online": "PIKE online (exact)",
    "pike_online_low_rank": f"PIKE online (rank {LOW_RANK})",
    "pike_offline": "PIKE offline (60 l uniform samples)",
    "prior": "prior only",
    "oracle": "oracle",
}


def target(n_rows: int = LAP_STEPS) -> np.ndarray:
    """The lap's path: :func:`pikempc.models.unicycle.current_target` (that of examples/unicycle_current.py)."""
    return uc.current_target(n_rows)


def select_hyperparameters(base_seed: int) -> dict:
    """lambda and the two length scales by leave-one-out on 500 offline uniform samples (done once)."""
    data = uc.sample_data(SELECTION_SAMPLES, rng=[base_seed, 99], current=CURRENT)
    start = time.perf_counter()
    emb = pk.KernelEmbedding(PRIOR, regularization="loo").fit(data.X, data.U, data.Y)
    values = {h.name: float(np.ravel(h.value)[0]) for h in emb.kernel_.hyperparameters}
    return {
        "how": f"leave-one-out (regularization='loo', automatic length-scale search) once on {SELECTION_SAMPLES} uniform samples of the 5.3 region, rng=[base_seed, 99]; fixed afterwards for every run and seed",
        "state_length_scale": values["first__length_scale"],
        "input_length_scale": values["second__length_scale"],
        "regularization": float(emb.regularization_),
        "selection_time_s": time.perf_counter() - start,
    }


def make_embedding(hyper: dict, rank: int | None = None) -> pk.KernelEmbedding:
    return pk.KernelEmbedding(
        PRIOR, kernel=pk.GaussianKernel(hyper["state_length_scale"]), input_kernel=pk.GaussianKernel(hyper["input_length_scale"]),
        regularization=hyper["regularization"], rank=rank,
    )


def empty_embedding(hyper: dict, rank: int | None = None) -> pk.KernelEmbedding:
    """Fitted on no data: the prior, ready for updates."""
    return make_embedding(hyper, rank).fit(np.zeros((0, 3)), np.zeros((0, 2)), np.zeros((0, 3)))


def lap(ctrl, seed: int, lap_index: int, base_seed: int, learn: bool) -> pk.SimulationResult:
    rng = np.random.default_rng([base_seed, seed, lap_index, 1])
    return pk.simulate(PLANT, ctrl, X0, LAP_STEPS, reference=target(), disturbance=uc.disturbance, rng=rng, learn=learn)


def refit_times(hyper: dict, X: np.ndarray, U: np.ndarray, Y: np.ndarray, steps: list[int], state: np.ndarray, ref: np.ndarray) -> list[tuple[int, float]]:
    """Seconds of a refit from scratch on the first k + 1 transitions + controller + one step, for k in ``steps``."""
    out = []
    for k in steps:
        start = time.perf_counter()
        emb = make_embedding(hyper).fit(X[: k + 1], U[: k + 1], Y[: k + 1])
        ctrl = pk.ActionSetController(emb, actions=uc.action_set(), cost=COST)
        ctrl.step(state[k], k, ref[k])
        out.append((k + 1, time.perf_counter() - start))
    return out


def run(args: argparse.Namespace) -> dict:
    os.makedirs(args.out, exist_ok=True)
    n_seeds = args.seeds if args.seeds is not None else (2 if args.quick else 5)
    n_laps = args.laps if args.laps is not None else (3 if args.quick else 10)
    t_all = time.perf_counter()
    hyper = select_hyperparameters(args.seed)
    print(
        f"hyperparameters (LOO once on {SELECTION_SAMPLES} samples): state length scale {hyper['state_length_scale']:.3g}, "
        f"input length scale {hyper['input_length_scale']:.3g}, lambda {hyper['regularization']:.1e}", flush=True,
    )
    E = {m: np.zeros((n_seeds, n_laps)) for m in METHODS}
    online_steps: list[tuple[int, float, float, float]] = []  # (samples after the step, control s, update s, total s)
    refits: list[tuple[int, float]] = []
    agreement = []
    first_seed: dict[str, list[pk.SimulationResult]] = {m: [] for m in METHODS}
    fallback_ranks = []
    low_rank_features = []
    for s in range(n_seeds):
        offline_data = uc.sample_data(LAP_STEPS * n_laps, rng=[args.seed, s, 0], current=CURRENT)
        online = {m: empty_embedding(hyper, LOW_RANK if m == "pike_online_low_rank" else None) for m in ("pike_online", "pike_online_low_rank")}
        ctrls = {m: pk.ActionSetController(e, actions=uc.action_set(), cost=COST) for m, e in online.items()}
        ctrls["prior"] = pk.greedy_controller(PRIOR, actions=uc.action_set(), cost=COST)
        ctrls["oracle"] = pk.greedy_controller(ORACLE_MODEL, actions=uc.action_set(), cost=COST)
        for l in range(n_laps):
            M_l = LAP_STEPS * (l + 1)
            offline = make_embedding(hyper).fit(offline_data.X[:M_l], offline_data.U[:M_l], offline_data.Y[:M_l])
            ctrls["pike_offline"] = pk.ActionSetController(offline, actions=uc.action_set(), cost=COST)
            for m in METHODS:
                n_before = online["pike_online"].n_samples_
                res = lap(ctrls[m], s, l, args.seed, learn=m.startswith("pike_online"))
                E[m][s, l] = float(res.tracking_errors().sum())
                if s == 0:
                    first_seed[m].append(res)
                if m == "pike_online":
                    for k in range(LAP_STEPS):
                        online_steps.append((n_before + k + 1, res.step_times[k], res.update_times[k], res.step_times[k] + res.update_times[k]))
                    emb = online[m]
                    X, U, Y = emb.X_, emb.U_, emb.Y_
                    ks = sorted(set(range(REFIT_EVERY - 1, X.shape[0], REFIT_EVERY)) | {X.shape[0] - 1})
                    ks = [k for k in ks if k >= n_before]
                    refits.extend(refit_times(hyper, X, U, Y, ks, np.vstack([np.zeros((n_before, 3)), res.states[:-1]]), np.vstack([np.zeros((n_before, 2)), target()])))
                    # the updated embedding against a refit on the same data (same hyperparameters)
                    ref = make_embedding(hyper).fit(X, U, Y)
                    Xq, Uq = res.states[:-1], res.inputs
                    agreement.append(float(np.max(np.abs(emb.predict(Xq, Uq) - ref.predict(Xq, Uq)))))
                    fallback_ranks.append(emb.fallback_rank_)
                if m == "pike_online_low_rank":
                    low_rank_features.append(int(online[m].n_features_))
            line = "  ".join(f"{m} {E[m][s, l]:.4f}" for m in METHODS)
            print(f"[seed {s + 1}/{n_seeds} lap {l + 1}/{n_laps}] samples {online['pike_online'].n_samples_:4d}  E: {line}", flush=True)
    out = summarise(args, n_seeds, n_laps, hyper, E, online_steps, refits, agreement, fallback_ranks)
    out["low_rank_features_end_of_lap"] = low_rank_features
    out["wall_time_s"] = time.perf_counter() - t_all
    with open(os.path.join(args.out, "online_learning.json"), "w") as fh:
        json.dump(out, fh, indent=2)
    figure(out, first_seed, os.path.join(args.out, "online_learning.png"))
    print_table(out)
    return out


def _stats(values) -> dict:
    v = np.asarray(values, dtype=np.float64)
    return {"median": float(np.median(v)), "min": float(v.min()), "max": float(v.max())}


def summarise(args, n_seeds, n_laps, hyper, E, online_steps, refits, agreement, fallback_ranks) -> dict:
    runs = []
    for m in METHODS:
        per_lap = [{"lap": l + 1, **_stats(E[m][:, l]), "per_seed": E[m][:, l].tolist()} for l in range(n_laps)]
        runs.append({
            "method": m, "label": LABELS[m], "rank": LOW_RANK if m == "pike_online_low_rank" else None,
            "learns_online": m.startswith("pike_online"),
            "tracking_error_per_lap": per_lap,
            "tracking_error_all_laps": _stats(E[m].sum(axis=1)),
        })
    ratios = {}
    for m in ("pike_online", "pike_online_low_rank", "pike_offline"):
        ratios[m] = {
            against: [{"lap": l + 1, **_stats(E[m][:, l] / E[against][:, l])} for l in range(n_laps)] for against in ("prior", "oracle")
        }
    steps = np.array(online_steps)
    refit = np.array(refits)
    # pair every refit measurement with the online step at the same number of samples
    online_by_n: dict[int, list[float]] = {}
    for n, _, _, total in online_steps:
        online_by_n.setdefault(int(n), []).append(total)
    paired = np.array([(n, t, float(np.median(online_by_n[int(n)]))) for n, t in refits])
    bins = sorted({int(np.ceil(n / LAP_STEPS)) for n in steps[:, 0]})
    by_lap = []
    for b in bins:
        on = steps[np.ceil(steps[:, 0] / LAP_STEPS) == b]
        rf = refit[np.ceil(refit[:, 0] / LAP_STEPS) == b]
        by_lap.append({
            "lap": b, "samples": [int((b - 1) * LAP_STEPS + 1), int(b * LAP_STEPS)],
            "online_update_plus_control_s": _stats(on[:, 3]), "online_control_s": _stats(on[:, 1]), "online_update_s": _stats(on[:, 2]),
            "refit_plus_control_s": _stats(rf[:, 1]) if len(rf) else None,
        })
    return {
        "experiment": "online learning, unicycle in a -0.5 m/s current (plant of examples/unicycle_current.py), from the prior with no data, repeated laps",
        "seeds": n_seeds, "base_seed": args.seed, "quick": bool(args.quick), "laps": n_laps, "steps_per_lap": LAP_STEPS,
        "x0": X0.tolist(), "current": CURRENT, "n_actions": len(uc.action_set()),
        "lap_definition": "the slowed target path of examples/unicycle_current.py, z_t = (s_t, tri(s_t)), s_t = -1 + 0.035 (t + 1), t = 0..59, from x0; every lap restarts at x0 under its own disturbance sequence (the same for every run)",
        "tracking_error_definition": "E = sum_{t=0}^{59} ||(x1, x2)_{t+1} - z_t||^2 per lap",
        "hyperparameters": hyper,
        "offline_baseline": "pike_offline on lap l: fitted on the first 60 l of uniform samples of the 5.3 region (uc.sample_data, rng=[base_seed, seed, 0]), the number of samples the online embedding holds at the end of lap l",
        "runs": runs,
        "ratios": ratios,
        "timing": {
            "note": f"online: step_times + update_times of pike_online, every step; refit: fit from scratch with the same hyperparameters + ActionSetController + one step, measured on every {REFIT_EVERY}th step and the last of each lap (not on every step), single-threaded BLAS",
            "online_update_plus_control_s": _stats(steps[:, 3]),
            "online_update_s": _stats(steps[:, 2]),
            "online_control_s": _stats(steps[:, 1]),
            "refit_plus_control_s": _stats(refit[:, 1]),
            "refit_over_online_paired": _stats(paired[:, 1] / paired[:, 2]),
            "at_most_samples": int(steps[:, 0].max()),
            "by_lap": by_lap,
            "refit_samples": [[int(n), float(t)] for n, t in refits],
        },
        "update_vs_refit_max_prediction_difference": float(max(agreement)),
        "fallback_landmarks_end_of_lap": fallback_ranks,
    }


def figure(out: dict, first_seed: dict, path: str) -> None:
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(17, 4.8))
    ax = axes[0]
    laps = np.arange(1, out["laps"] + 1)
    for run_ in out["runs"]:
        med = [r["median"] for r in run_["tracking_error_per_lap"]]
        lo = [r["min"] for r in run_["tracking_error_per_lap"]]
        hi = [r["max"] for r in run_["tracking_error_per_lap"]]
        line, = ax.plot(laps, med, marker="o", label=run_["label"])
        ax.fill_between(laps, lo, hi, color=line.get_color(), alpha=0.15)
    ax.set_yscale("log")
    ax.set_xlabel("lap")
    ax.set_ylabel("tracking error E per lap (median, min-max over seeds)")
    ax.legend(fontsize=8)
    ax.grid(True, which="both", alpha=0.3)
    ax = axes[1]
    z = target()
    ax.plot(z[:, 0], z[:, 1], "k--", lw=1.5, label="target")
    for m in ("prior", "oracle", "pike_online"):
        for l, res in enumerate(first_seed[m][:1] + first_seed[m][-1:]):
            if m != "pike_online" and l:
                continue
            tag = "" if m != "pike_online" else (" lap 1" if l == 0 else f" lap {out['laps']}")
            ax.plot(res.states[:, 0], res.states[:, 1], lw=1.2, label=LABELS[m] + tag)
    ax.set_xlabel("x1")
    ax.set_ylabel("x2")
    ax.set_title("first seed")
    ax.legend(fontsize=8)
    ax.set_aspect("equal", adjustable="datalim")
    ax = axes[2]
    samples = np.array(out["timing"]["refit_samples"])
    bl = out["timing"]["by_lap"]
    mid = [np.mean(b["samples"]) for b in bl]
    ax.plot(mid, [b["online_update_plus_control_s"]["median"] * 1e3 for b in bl], marker="o", label="online: update + control (median per lap)")
    ax.plot(samples[:, 0], samples[:, 1] * 1e3, ".", alpha=0.5, label="refit from scratch + control")
    ax.set_yscale("log")
    ax.set_xlabel("samples in the embedding")
    ax.set_ylabel("ms per step")
    ax.legend(fontsize=8)
    ax.grid(True, which="both", alpha=0.3)
    fig.suptitle(f"Online learning in a {CURRENT:g} m/s current: {out['seeds']} seeds, {out['laps']} laps of {LAP_STEPS} steps")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    print(f"wrote {path}")


def print_table(out: dict) -> None:
    def fmt(st):
        return f"{st['median']:.4f} [{st['min']:.4f}, {st['max']:.4f}]"

    print(f"\ntracking error per lap, median [min, max] over {out['seeds']} seeds")
    print(f"{'lap':>4}  " + "  ".join(f"{LABELS[m]:>30}" for m in METHODS))
    for l in range(out["laps"]):
        print(f"{l + 1:>4}  " + "  ".join(f"{fmt(r['tracking_error_per_lap'][l]):>30}" for r in out["runs"]))
    r = out["ratios"]["pike_online"]
    print("\nPIKE online / prior per lap: " + ", ".join(f"{x['median']:.2f}" for x in r["prior"]))
    print("PIKE online / oracle per lap: " + ", ".join(f"{x['median']:.2f}" for x in r["oracle"]))
    t = out["timing"]
    print(
        f"\nper step (median [min, max] ms, up to {t['at_most_samples']} samples): online update + control "
        f"{t['online_update_plus_control_s']['median'] * 1e3:.2f} [{t['online_update_plus_control_s']['min'] * 1e3:.2f}, {t['online_update_plus_control_s']['max'] * 1e3:.2f}]"
        f"  refit + control {t['refit_plus_control_s']['median'] * 1e3:.2f} [{t['refit_plus_control_s']['min'] * 1e3:.2f}, {t['refit_plus_control_s']['max'] * 1e3:.2f}]"
        f"  refit / online (paired) {t['refit_over_online_paired']['median']:.1f}x"
    )
    print(f"update vs refit, max prediction difference: {out['update_vs_refit_max_prediction_difference']:.2e}")


if __name__ == "__main__":
    run(ARGS)
