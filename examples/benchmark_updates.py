"""What an online update costs the NLP controllers: their step before and right after ``embedding.update``.

The action-set controller recomputes only its O(n_features P) parts after an update. The MPC and
the continuous-u controller take the embedding's data as NLP parameters
(:mod:`pikempc.embedding.data_parameters`): an update refills them, and the NLP is rebuilt only
when the data outgrow its capacity (an exact embedding without a window grows it geometrically;
``rank`` and ``max_samples`` bound it, so those never rebuild). This measures, on the unicycle in
the current (PIKE, the prior of ``pikempc.models.unicycle``), for M = 100 and 600 samples, exact
and rank 100: the median of 5 ordinary steps; the median and the largest step right after each of
20 one-sample updates, and how many rebuilds those caused; and, as the baseline of a controller
whose data are constants, the median of 3 fresh builds plus their first warm step. Single-threaded BLAS.

    MPLBACKEND=Agg python3 examples/benchmark_updates.py --out DIR

Writes ``DIR/benchmark_updates.json``.
"""

from __future__ import annotations

import argparse

import _blas  # examples/_blas.py: BLAS threads, set before numpy is imported

_parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
_parser.add_argument("--out", required=True, help="output directory for benchmark_updates.json")
_blas.add_argument(_parser)
ARGS = _parser.parse_args() if __name__ == "__main__" else None
if ARGS is not None:
    _blas.configure(ARGS.blas_threads)

import json  # noqa: E402
import os  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402

import pikempc as pk  # noqa: E402
from pikempc.models import unicycle as uc  # noqa: E402

HORIZON, REPEATS, UPDATES = 10, 5, 20


def _timed(step) -> float:
    start = time.perf_counter()
    step()
    return time.perf_counter() - start


def measure(make, M: int, rank: int | None, data) -> dict:
    """Steps of the controller ``make(embedding)`` before and after one-sample updates, and a fresh build's cost."""
    X, U, Y = data.X, data.U, data.Y
    emb = pk.KernelEmbedding(uc.prior_model(), kernel=pk.GaussianKernel(2.0), input_kernel=pk.GaussianKernel(10.0), regularization=1e-3, rank=rank)
    emb.fit(X[:M], U[:M], Y[:M])
    ctrl, reference = make(emb)
    x = np.array([0.1, 0.0, 0.5])
    ctrl.step(x, 0, reference)  # the first step (a cold solve) is not counted
    plain = [_timed(lambda t=t: ctrl.step(x, t, reference)) for t in range(1, 1 + REPEATS)]
    builds = ctrl.n_builds
    after = []
    for k in range(UPDATES):
        emb.update(X[M + k : M + k + 1], U[M + k : M + k + 1], Y[M + k : M + k + 1])
        after.append(_timed(lambda k=k: ctrl.step(x, 10 + k, reference)))
    rebuilds = ctrl.n_builds - builds

    def fresh() -> None:  # the old cost of an update: a new NLP, and its first warm step
        new, _ = make(emb)
        new.step(x, 0, reference)
        new.step(x, 1, reference)

    fresh_s = float(np.median([_timed(fresh) for _ in range(3)]))
    return {
        "M": M, "rank": rank, "step_s": float(np.median(plain)), "step_after_update_s": float(np.median(after)),
        "max_step_after_update_s": float(np.max(after)), "updates": UPDATES, "rebuilds": int(rebuilds), "fresh_build_and_step_s": fresh_s,
    }


def _mpc(emb):
    problem = pk.MPCProblem(emb, horizon=HORIZON, stage_cost=pk.TrackingCost([0, 1]), input_box=uc.INPUT_BOX)
    return pk.MPCController(problem, compile=False), np.tile([0.3, 0.2], (HORIZON, 1))  # (the fresh builds would hit the compiled cache)


def _continuous(emb):
    actions = pk.ActionSetController(emb, actions=uc.action_set(), cost=pk.TrackingCost([0, 1]))
    return pk.ContinuousController(actions, box=uc.INPUT_BOX), np.array([0.3, 0.2])


def main(args: argparse.Namespace) -> dict:
    data = uc.sample_data(600 + UPDATES, rng=1, current=-0.5)
    out: dict = {"experiment": "the step of the NLP controllers before and after an online update", "load_average": list(os.getloadavg()), "rows": []}
    for name, make in (("mpc_rti_h10", _mpc), ("continuous", _continuous)):
        for M in (100, 600):
            for rank in (None, 100):
                row = {"controller": name, **measure(make, M, rank, data)}
                out["rows"].append(row)
                print(
                    f"{name:<12} M={M:>4} rank={str(rank):>4}: step {row['step_s'] * 1e3:6.1f} ms, after an update {row['step_after_update_s'] * 1e3:6.1f} ms "
                    f"(largest {row['max_step_after_update_s'] * 1e3:6.1f}, {row['rebuilds']} rebuilds in {UPDATES} updates); "
                    f"a fresh build and step {row['fresh_build_and_step_s'] * 1e3:7.1f} ms", flush=True,
                )
    os.makedirs(args.out, exist_ok=True)
    with open(os.path.join(args.out, "benchmark_updates.json"), "w") as fh:
        json.dump(out, fh, indent=2)
    return out


if __name__ == "__main__":
    main(ARGS)
