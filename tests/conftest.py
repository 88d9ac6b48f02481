"""Shared helpers for the core test suite: independent numpy references (no pikempc code)."""

from __future__ import annotations

import os

import numpy as np
import pytest

# MPCController(compile="auto") is the default: the suite builds hundreds of small controllers, so it
# runs them uncompiled (the compiled ones, compile=True, are tested in tests/test_mpc_codegen.py)
os.environ.setdefault("PIKEMPC_COMPILE", "0")


def rbf(A, B, ell):
    """Reference Gaussian kernel by explicit pairwise differences (independent of pikempc)."""
    A = np.atleast_2d(np.asarray(A, float))
    B = np.atleast_2d(np.asarray(B, float))
    ell = np.broadcast_to(np.asarray(ell, float), (A.shape[1],))
    D = (A[:, None, :] - B[None, :, :]) / ell
    return np.exp(-0.5 * np.sum(D**2, axis=2))


def product_rbf(X1, U1, X2, U2, ell_x, ell_u):
    return rbf(X1, X2, ell_x) * rbf(U1, U2, ell_u)


def krr_coef(G, T, lam):
    """(G + lam I)^-1 T by a plain dense solve."""
    return np.linalg.solve(G + lam * np.eye(G.shape[0]), T)


def linear_flow(A, dt):
    from scipy.linalg import expm

    return expm(A * dt)


def sine_data(m=20, seed=0):
    """``m`` points uniform in [-1, 1]^2 and ``sin`` of them with 1 % noise: a small regression set."""
    g = np.random.default_rng(seed)
    X = g.uniform(-1, 1, (m, 2))
    return X, np.sin(X) + 0.01 * g.normal(size=X.shape)


@pytest.fixture
def rng():
    return np.random.default_rng(12345)


def assert_executors_agree(script: str, tmp_path, seed: int) -> None:
    """``examples/<script>.py --quick --seeds 1`` on the serial and the process executor writes the same non-timing JSON."""
    import importlib.util
    import json
    import os
    import subprocess
    import sys
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    env = dict(os.environ, MPLBACKEND="Agg")
    for executor in ("serial", "processes"):
        proc = subprocess.run(
            [sys.executable, str(root / "examples" / f"{script}.py"), "--out", str(tmp_path / executor), "--quick", "--seeds", "1", "--seed", str(seed), "--executor", executor],
            cwd=root, env=env, capture_output=True, text=True, timeout=900,
        )
        assert proc.returncode == 0, proc.stderr
    spec = importlib.util.spec_from_file_location("_study_helpers", root / "examples" / "_study.py")
    helpers = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(helpers)
    serial, procs = (json.loads((tmp_path / e / f"{script}.json").read_text()) for e in ("serial", "processes"))
    assert serial["execution"]["executor"] == "serial" and procs["execution"]["executor"] == "processes" and serial["seeds"] == 1
    assert helpers.without_timings(serial) == helpers.without_timings(procs)

