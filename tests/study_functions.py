"""Study functions for tests/test_experiments.py: importable by worker processes (module level)."""

from __future__ import annotations

import numpy as np

import pikempc as pk
from pikempc.models import unicycle as uc


def noisy_fit(config: dict, rng: np.random.Generator) -> dict:
    """Fit a small embedding on a seeded sample and report its error on a seeded test set."""
    data = uc.sample_data(int(config["M"]), rng=rng)
    emb = pk.KernelEmbedding(uc.prior_model(), kernel=pk.GaussianKernel(float(config["sigma"])), regularization=1e-3).fit(data.X, data.U, data.Y)
    test = uc.sample_data(30, rng=rng)
    err = float(np.sqrt(np.mean((emb.predict(test.X, test.U) - test.Y) ** 2)))
    return {"rmse": err, "first_draw": float(rng.uniform()), "n_features": emb.n_features_}


def fails_on_odd(config: dict, rng: np.random.Generator) -> dict:
    if config["i"] % 2:
        raise RuntimeError(f"configuration {config['i']} fails")
    return {"value": config["i"] * 2}


def worker_environment(config: dict, rng: np.random.Generator) -> dict:
    """The environment variables that decide a worker's allocator and BLAS threads."""
    import os

    return {name: os.environ.get(name) for name in ("MALLOC_TRIM_THRESHOLD_", "OPENBLAS_NUM_THREADS")}


def dies_once(config: dict, rng: np.random.Generator) -> dict:
    """Kill the worker process the first time configuration 1 runs (a marker file remembers), then succeed."""
    import os
    from pathlib import Path

    marker = Path(config["marker"])
    if config["i"] == 1 and not marker.exists():
        marker.write_text("killed once")
        os._exit(1)
    return {"value": config["i"] * 2}
