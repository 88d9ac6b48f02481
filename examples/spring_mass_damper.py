"""Reproduce PAPER.md section 5.1: spring-mass-damper prediction with PIKE, data-driven and prior.

Writes into ``--out``: ``spring_mass_damper_phase.png`` (2 x 4 phase plots, paper-faithful
hyperparameters), ``spring_mass_damper_error.png`` (cumulative error versus M, both settings)
and ``spring_mass_damper.json`` (the error study per M, both settings, and the
partial-region generalisation check).

    python examples/spring_mass_damper.py --out out --quick [--seeds N] [--executor serial|processes|dask]
        [--workers N] [--scheduler tcp://127.0.0.1:8786] [--cache DIR]

The study runs through ``pikempc.experiments``: one task per setting, M and data seed (both
embeddings on one sample), one per phase-plot panel and one for the generalisation check, on
2 worker processes by default (serially with ``--quick``: the quick study is too short to repay
the workers' start-up on 2 cores). The data streams derive from the seeds explicitly, as in the
serial script, so every executor writes the same JSON (``elapsed_s`` and ``execution`` aside).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np

import pikempc as pk
from pikempc.models import spring_mass_damper as smd

sys.path.insert(0, str(Path(__file__).resolve().parent))
import _study  # noqa: E402  examples/_study.py: --executor, --workers, --scheduler, --cache

FULL_M = [5, 10, 20, 50, 75, 100, 200, 300, 400, 500, 600, 700, 800, 900, 1000, 1250, 1500, 2000, 2500, 5000]
QUICK_M = [5, 10, 20, 50, 100, 200, 500]
PHASE_M = [10, 50, 100, 500]
SIGMA = 0.2
HORIZON = 100
N_INITIAL_STATES = 100
PHASE_X0 = [0.1, 0.1]
TUNED_LENGTH_SCALES = [0.05, 0.1, 0.2, 0.5, 1.0]
TUNED_LAMBDAS = np.logspace(-12, -1, 23)
# Above this many samples the tuned setting keeps sigma = 0.2 and searches lambda only: one
# eigendecomposition per embedding instead of one per length scale.
TUNED_SIGMA_SEARCH_MAX_M = 1000


@dataclass(frozen=True)
class Setting:
    """How both embeddings choose their hyperparameters."""

    name: str

    def embeddings(self, m: int) -> dict[str, pk.KernelEmbedding]:
        prior = smd.prior_model()
        if self.name == "paper":
            kw = dict(kernel=pk.GaussianKernel(SIGMA), regularization=1.0 / m**2)
        else:
            grid = TUNED_LENGTH_SCALES if m <= TUNED_SIGMA_SEARCH_MAX_M else None
            kw = dict(kernel=pk.GaussianKernel(SIGMA), regularization="loo", regularization_grid=TUNED_LAMBDAS, length_scale_grid=grid)
        return {"pike": pk.KernelEmbedding(prior=prior, **kw), "data_driven": pk.KernelEmbedding(**kw)}


def cumulative_error(predicted: np.ndarray, true: np.ndarray) -> np.ndarray:
    """Sum over t = 1..N of ||x_t - xhat_t||, per trajectory: shape (n,)."""
    return np.linalg.norm(predicted[:, 1:] - true[:, 1:], axis=2).sum(axis=1)


def quartiles(values: np.ndarray) -> dict[str, float]:
    q1, med, q3 = np.percentile(values, [25, 50, 75])
    return {"median": float(med), "q1": float(q1), "q3": float(q3)}


@lru_cache(maxsize=4)
def _test_set(base_seed: int) -> tuple[np.ndarray, np.ndarray]:
    """The initial states over the full region and their true rollouts (per worker, computed once)."""
    x0 = pk.uniform_box(*smd.INITIAL_STATE_REGION, N_INITIAL_STATES, rng=base_seed)
    return x0, smd.true_model().rollout(x0, HORIZON)


def study_task(config: dict, rng: np.random.Generator) -> dict:
    """One task of the study (a module-level function of its configuration, run by any executor).

    ``config["part"]``: ``"error"`` (one setting, M and data seed: both embeddings' cumulative
    errors), ``"phase"`` (one region and M of the phase plots) or ``"generalisation"``. The data
    streams derive from the configuration's seeds explicitly, as ``rng=[base_seed, seed, M]``
    (``[base_seed, M, 7]`` and ``[base_seed, M, 11]``): the same sample for both embeddings and
    settings (common random numbers), and the numbers of the serial script. ``rng`` is unused.
    """
    base, m = int(config["base_seed"]), int(config["M"])
    if config["part"] == "error":
        x0, truth = _test_set(base)
        data = smd.sample_data(smd.FULL_REGION, m, rng=[base, int(config["seed"]), m])
        record: dict = {"errors": {}, "hyperparameters": {}}
        for name, emb in Setting(config["setting"]).embeddings(m).items():
            emb.fit(data.X, None, data.Y)
            record["errors"][name] = cumulative_error(emb.rollout(x0, HORIZON), truth).tolist()
            record["hyperparameters"][name] = {"regularization": emb.regularization_, "length_scale": float(np.ravel(emb.kernel_.length_scale)[0])}
        return record
    x0 = np.array([PHASE_X0])
    if config["part"] == "phase":
        region = smd.PARTIAL_REGION if config["region"] == "partial" else smd.FULL_REGION
        data = smd.sample_data(region, m, rng=[base, m, 7])
        runs = {name: emb.fit(data.X, None, data.Y).rollout(x0, HORIZON)[0].tolist() for name, emb in Setting("paper").embeddings(m).items()}
        return {"data": data.X.tolist(), **runs}
    if config["part"] == "generalisation":
        return generalisation_check(base, m)
    raise ValueError(f"part: expected 'error', 'phase' or 'generalisation', got {config['part']!r}")


def configurations(m_list: list[int], seeds: list[int], base_seed: int) -> list[dict]:
    """Every task of the study, the costliest (largest M, tuned) first so that workers finish together."""
    error = [{"part": "error", "setting": st, "M": m, "seed": s, "base_seed": base_seed} for st in ("tuned", "paper") for m in m_list for s in seeds]
    error.sort(key=lambda c: -c["M"])  # stable: tuned before paper at equal M
    phase = [{"part": "phase", "region": r, "M": m, "base_seed": base_seed} for r in ("partial", "full") for m in PHASE_M]
    return error + sorted(phase, key=lambda c: -c["M"]) + [{"part": "generalisation", "M": 100, "base_seed": base_seed}]


def error_study(records: dict, m_list: list[int], seeds: list[int], setting: Setting, base_seed: int, log=print) -> list[dict]:
    """Cumulative 100-step prediction errors per M (full region), pooled over data seeds (from the task records)."""
    x0, truth = _test_set(base_seed)
    prior_error = cumulative_error(smd.prior_model().rollout(x0, HORIZON), truth)
    rows = []
    for m in m_list:
        runs = [records[("error", setting.name, m, s)] for s in seeds]
        errors = {k: [np.array(r["errors"][k]) for r in runs] for k in ("pike", "data_driven")}
        row = {"M": m, **{k: quartiles(np.concatenate(v)) for k, v in errors.items()}, "prior": quartiles(prior_error)}
        row["median_by_seed"] = {k: [float(np.median(e)) for e in v] for k, v in errors.items()}
        if setting.name != "paper":
            row["hyperparameters"] = {k: [r["hyperparameters"][k] for r in runs] for k in ("pike", "data_driven")}
        rows.append(row)
        log(f"  [{setting.name}] M={m:5d}  pike {row['pike']['median']:.3e}  data-driven {row['data_driven']['median']:.3e}  prior {row['prior']['median']:.3e}")
    return rows


def phase_study(records: dict) -> dict:
    """Rollouts from x0 = [0.1, 0.1] for the phase plots (paper-faithful setting), both regions (from the task records)."""
    x0 = np.array([PHASE_X0])
    out: dict = {"true": smd.true_model().rollout(x0, HORIZON)[0], "prior": smd.prior_model().rollout(x0, HORIZON)[0]}
    for region_name in ("partial", "full"):
        for m in PHASE_M:
            out[(region_name, m)] = {k: np.array(v) for k, v in records[("phase", region_name, m)].items()}
    return out


def generalisation_check(base_seed: int, m: int = 100) -> dict:
    """Fit on the partial region, predict from initial states over the full region."""
    x0, truth = _test_set(base_seed)
    data = smd.sample_data(smd.PARTIAL_REGION, m, rng=[base_seed, m, 11])
    result = {"M": m}
    for name, emb in Setting("paper").embeddings(m).items():
        result[name] = quartiles(cumulative_error(emb.fit(data.X, None, data.Y).rollout(x0, HORIZON), truth))
    result["prior"] = quartiles(cumulative_error(smd.prior_model().rollout(x0, HORIZON), truth))
    return result


def _key(config: dict) -> tuple:
    if config["part"] == "error":
        return ("error", config["setting"], config["M"], config["seed"])
    if config["part"] == "phase":
        return ("phase", config["region"], config["M"])
    return ("generalisation",)


STYLE = {
    "true": dict(color="k", lw=2.0, label="true"),
    "prior": dict(color="tab:gray", ls="--", lw=1.2, label="prior"),
    "pike": dict(color="tab:blue", lw=1.5, label="PIKE"),
    "data_driven": dict(color="tab:red", lw=1.2, label="data-driven"),
}


def plot_phase(phase: dict, path: Path) -> None:
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, len(PHASE_M), figsize=(4 * len(PHASE_M), 7.5), sharex=True, sharey=True)
    for i, region in enumerate(("partial", "full")):
        for j, m in enumerate(PHASE_M):
            ax, run = axes[i, j], phase[(region, m)]
            ax.scatter(run["data"][:, 0], run["data"][:, 1], s=4, color="tab:green", alpha=0.5, label="samples")
            for key in ("true", "prior"):
                ax.plot(phase[key][:, 0], phase[key][:, 1], **STYLE[key])
            for key in ("pike", "data_driven"):
                ax.plot(run[key][:, 0], run[key][:, 1], **STYLE[key])
            ax.set_title(f"{region} region, M = {m}")
            ax.set_xlim(-0.2, 0.2)
            ax.set_ylim(-0.2, 0.2)
            if i == 1:
                ax.set_xlabel("position q")
            if j == 0:
                ax.set_ylabel("velocity q'")
    axes[0, 0].legend(loc="lower left", fontsize=8)
    fig.suptitle(f"Spring-mass-damper, {HORIZON}-step rollouts from x0 = {PHASE_X0} (sigma = {SIGMA}, lambda = 1/M^2)")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def plot_errors(studies: dict[str, list[dict]], path: Path) -> None:
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(studies), figsize=(6.5 * len(studies), 4.5), sharey=True)
    for ax, (title, rows) in zip(np.atleast_1d(axes), studies.items()):
        ms = [r["M"] for r in rows]
        for key in ("pike", "data_driven", "prior"):
            med = [r[key]["median"] for r in rows]
            lo = [r[key]["q1"] for r in rows]
            hi = [r[key]["q3"] for r in rows]
            ax.plot(ms, med, marker="o", ms=3, **{k: v for k, v in STYLE[key].items() if k != "lw"})
            ax.fill_between(ms, lo, hi, color=STYLE[key]["color"], alpha=0.2)
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("number of samples M")
        ax.set_title(title)
        ax.grid(True, which="both", alpha=0.3)
    np.atleast_1d(axes)[0].set_ylabel("cumulative error over 100 steps (median, quartiles)")
    np.atleast_1d(axes)[0].legend()
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("out"), help="output directory (default: out)")
    parser.add_argument("--seed", type=int, default=0, help="base random seed (default: 0)")
    parser.add_argument("--quick", action="store_true", help="shorter M list and fewer seeds (well under a minute)")
    parser.add_argument("--seeds", type=int, default=None, help="number of data seeds 0..N-1 (default 5, or 2 with --quick)")
    _study.add_arguments(parser, default=None, default_help="serial with --quick, else processes")
    args = parser.parse_args(argv)
    if args.executor is None:  # the quick study is too short to repay the workers' start-up (README, "Running a study on a Dask cluster")
        args.executor = "serial" if args.quick else "processes"
    if args.seeds is not None and args.seeds < 1:
        parser.error(f"--seeds: expected a positive integer, got {args.seeds}")
    args.out.mkdir(parents=True, exist_ok=True)
    log = lambda msg: print(msg, file=sys.stderr, flush=True)  # noqa: E731
    m_list = QUICK_M if args.quick else FULL_M
    seeds = list(range(args.seeds if args.seeds is not None else (2 if args.quick else 5)))
    start = time.perf_counter()

    configs = configurations(m_list, seeds, args.seed)
    log(f"{len(configs)} tasks (error study, phase plots, generalisation check) on executor {args.executor!r} ...")
    table = _study.run(_study.function(__file__, "study_task"), configs, args, name="spring_mass_damper")
    records = {_key(c): {k: row[k] for k in row if k not in c} for c, row in zip(configs, table.rows)}
    plot_phase(phase_study(records), args.out / "spring_mass_damper_phase.png")
    log("error study, paper-faithful setting (sigma = 0.2, lambda = 1/M^2):")
    paper = error_study(records, m_list, seeds, Setting("paper"), args.seed, log)
    log("error study, tuned setting (leave-one-out lambda and sigma, per embedding):")
    tuned = error_study(records, m_list, seeds, Setting("tuned"), args.seed, log)
    plot_errors({"paper-faithful (sigma = 0.2, lambda = 1/M^2)": paper, "tuned (leave-one-out)": tuned}, args.out / "spring_mass_damper_error.png")
    result = {
        "settings": {
            "quick": args.quick, "seed": args.seed, "data_seeds": seeds, "sigma": SIGMA, "horizon": HORIZON,
            "n_initial_states": N_INITIAL_STATES, "noise_std": smd.NOISE_STD, "dt": smd.DT,
            "tuned_length_scales": TUNED_LENGTH_SCALES, "tuned_sigma_search_max_M": TUNED_SIGMA_SEARCH_MAX_M,
            "regularization_convention": "W = (G + lambda I)^-1, lambda unscaled",
        },
        "error_study": paper,
        "error_study_tuned": tuned,
        "generalisation_partial_to_full": {"M": 100, **records[("generalisation",)]},
        "execution": _study.execution(args, len(configs)),
        "elapsed_s": time.perf_counter() - start,
    }
    (args.out / "spring_mass_damper.json").write_text(json.dumps(result, indent=2))
    log(f"wrote {args.out}/spring_mass_damper.json and figures in {result['elapsed_s']:.1f} s")
    return result


if __name__ == "__main__":
    main()
