"""F-16 trajectory data sets: initial conditions from the spec's box, closed-loop runs, 1 % noise.

A data set maps initial conditions ``x0`` (13 states) to whole closed-loop trajectories of the
13 plant states. Generated data are cached on disk as ``.npz`` files keyed by every generating
setting (a second call with the same settings loads instead of simulating).
"""

from __future__ import annotations

import hashlib
import json
import os
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from pikempc import ValidationError

from ._controller import LqrGains, reference_gains
from ._plant import plant_parameters
from ._simulate import INVALID_REASONS, ClosedLoopSimulator
from ._tables import _load_cached, load_data

__all__ = ["TrajectoryDataset", "sample_initial_conditions", "add_observation_noise", "generate_dataset",
           "dataset_cache_dir", "box_indices"]

_CACHE_VERSION = 3  # 2: the validity reasons 16, 32, 64 also drop runs; 3: segment-chunked RK4, mode_ticks


def box_indices() -> list[int]:
    """State indices of the box coordinates ``[vt, alpha, beta, phi, theta, p, q, r, h, pow]``."""
    from ._tables import STATE_NAMES

    return [STATE_NAMES.index(n) for n in load_data()["initial_conditions"]["box_for_random_draws"]["order"]]


def _generator(rng: int | np.random.Generator | None) -> np.random.Generator:
    """``np.random.default_rng(rng)`` (a Generator is returned as is), with the argument named on error."""
    try:
        return np.random.default_rng(rng)
    except TypeError:
        raise TypeError(f"rng: expected int, numpy Generator or None, got {type(rng).__name__}") from None


def sample_initial_conditions(n: int, rng: int | np.random.Generator | None = None) -> np.ndarray:
    """Draw initial conditions uniformly from the box of spec section 12.

    One ``uniform(low, high)`` draw of the 10 box coordinates per initial condition, in order,
    with ``psi = pn = pe = 0`` (the rule of the reference runs: seed 16 gives ``ref_c1..c3``).

    Parameters
    ----------
    n : int
        Number of initial conditions.
    rng : int, numpy.random.Generator or None
        Random source (never the global state).

    Returns
    -------
    array of shape (n, 13)
    """
    if not (isinstance(n, (int, np.integer)) and n >= 1):
        raise ValidationError(f"n: expected a positive int, got {n!r}")
    box = load_data()["initial_conditions"]["box_for_random_draws"]
    draws = _generator(rng).uniform(box["low"], box["high"], size=(int(n), len(box["low"])))
    x0 = np.zeros((int(n), 13))
    x0[:, box_indices()] = draws
    return x0


def add_observation_noise(y: np.ndarray, rng: int | np.random.Generator | None = None, level: float = 0.01) -> np.ndarray:
    """Add ``N(0, (level |y|)^2)`` noise independently to every entry (spec section 18).

    Parameters
    ----------
    y : array of any shape
        Noise-free recorded states.
    rng : int, numpy.random.Generator or None
    level : float
        Relative standard deviation (0.01 = 1 %).

    Returns
    -------
    array of the shape of ``y``
    """
    if not (np.isfinite(level) and level >= 0):
        raise ValidationError(f"level: expected a non-negative number, got {level!r}")
    y = np.asarray(y, dtype=float)
    return y + level * np.abs(y) * _generator(rng).standard_normal(y.shape)


def dataset_cache_dir() -> Path:
    """Default cache directory: ``$PIKEMPC_F16_DATA`` or ``~/.cache/pikempc/f16/datasets``."""
    root = os.environ.get("PIKEMPC_F16_DATA")
    return Path(root) if root else Path.home() / ".cache" / "pikempc" / "f16" / "datasets"


@dataclass(frozen=True)
class TrajectoryDataset:
    """Closed-loop trajectories of the F-16 from random initial conditions.

    Attributes
    ----------
    x0 : array of shape (M, 13)
        Initial conditions of the kept trajectories.
    y : array of shape (M, N, 13)
        Recorded plant states at ``t`` (noisy if ``noise > 0``), initial state excluded.
    y_clean : array of shape (M, N, 13)
        The same without observation noise.
    t : array of shape (N,)
        Times of the recorded states, s (``dt, 2 dt, ..., N dt``).
    n_requested : int
        Number of initial conditions simulated.
    dropped : dict of str to int
        Trajectories dropped per reason, keyed by the names of :data:`INVALID_REASONS`: "non-finite
        state", "altitude below zero", "airspeed out of range", "alpha or beta beyond 90 deg" (these
        four keys are always present, 0 when nothing was dropped for them), and "theta near +-90
        deg", "engine power outside [0, 100]", "alpha or beta beyond the aero tables" only when they
        dropped a run; a trajectory is dropped once, under its first listed reason.
    settings : dict
        Everything that generated the data set (also the cache key).
    generation_time_s : float
        Wall time of the simulation (0 when loaded from cache).
    from_cache : bool
    """

    x0: np.ndarray
    y: np.ndarray
    y_clean: np.ndarray
    t: np.ndarray
    n_requested: int
    dropped: dict
    settings: dict = field(repr=False)
    generation_time_s: float = 0.0
    from_cache: bool = False

    @property
    def M(self) -> int:
        """Number of kept trajectories."""
        return int(self.x0.shape[0])

    def flat(self, clean: bool = False) -> np.ndarray:
        """Trajectories flattened to shape (M, N * 13), time-major (all states at t1, then t2...)."""
        y = self.y_clean if clean else self.y
        return y.reshape(y.shape[0], -1)


def generate_dataset(
    M: int,
    n_steps: int = 1500,
    dt: float = 0.01,
    rng: int | np.random.Generator | None = None,
    noise: float = 0.01,
    params: str | np.ndarray = "true",
    gains: LqrGains | None = None,
    init_mode: str = "roll",
    cache_dir: str | Path | None | bool = None,
    progress: bool = False,
    simulator: ClosedLoopSimulator | None = None,
) -> TrajectoryDataset:
    """Simulate ``M`` closed-loop trajectories from the box, add noise, drop invalid runs.

    A run is dropped if it left the valid set at any step, for one of the reasons of
    :data:`INVALID_REASONS` (non-finite state, altitude below zero, airspeed outside the
    simulator's ``vt_range``, ``|alpha|`` or ``|beta|`` beyond 90 deg, theta near +-90 deg,
    engine power outside [0, 100], alpha or beta beyond the aerodynamic tables); the counts are
    in :attr:`TrajectoryDataset.dropped`.

    Parameters
    ----------
    M : int
        Number of initial conditions to draw.
    n_steps : int
        Steps of ``dt`` per trajectory (N).
    dt : float
        RK4 step, s.
    rng : int, numpy.random.Generator or None
        Random source for initial conditions, then noise. Only an int seed makes the data set
        cacheable.
    noise : float
        Relative observation-noise level (0.01 = 1 %).
    params : str or array of shape (4,)
        Plant (``"true"`` or a reading name, or a parameter vector).
    gains : LqrGains, optional
        Controller (reference gains by default).
    init_mode : str
        Initial GCAS mode.
    cache_dir : path, None or False
        Cache directory; None uses :func:`dataset_cache_dir`; False disables caching.
    progress : bool
        Progress bar and messages on stderr.
    simulator : ClosedLoopSimulator, optional
        Reuse a simulator (must have the same ``dt`` and gains); its ``mode_ticks`` is part of
        the cache key.

    Returns
    -------
    TrajectoryDataset
    """
    gains = gains if gains is not None else reference_gains()
    pp = plant_parameters(params) if isinstance(params, str) else np.asarray(params, dtype=float)
    settings = {
        "version": _CACHE_VERSION, "M": int(M), "n_steps": int(n_steps), "dt": float(dt), "noise": float(noise),
        "params": pp.tolist(), "K": gains.K.tolist(), "alpha_eq": gains.alpha_eq, "u_eq": gains.u_eq.tolist(),
        "init_mode": init_mode, "seed": int(rng) if isinstance(rng, (int, np.integer)) else None,
        "data_sha": hashlib.sha256(_load_cached().encode()).hexdigest()[:16],
        "mode_ticks": simulator.mode_ticks if simulator is not None else "step",
    }
    path = None
    if cache_dir is not False and settings["seed"] is not None:
        key = hashlib.sha256(json.dumps(settings, sort_keys=True).encode()).hexdigest()[:20]
        path = Path(cache_dir if cache_dir is not None else dataset_cache_dir()) / f"f16_dataset_{key}.npz"
        if path.exists():
            with np.load(path) as z:
                dropped = json.loads(str(z["dropped"]))
                if progress:
                    sys.stderr.write(f"f16 dataset: loaded {z['x0'].shape[0]} trajectories from {path}\n")
                return TrajectoryDataset(x0=z["x0"], y=z["y"], y_clean=z["y_clean"], t=z["t"],
                                         n_requested=int(z["n_requested"]), dropped=dropped, settings=settings,
                                         from_cache=True)
    gen = _generator(rng)
    t0 = time.perf_counter()
    x0 = sample_initial_conditions(M, gen)
    sim = simulator if simulator is not None else ClosedLoopSimulator(dt=dt, gains=gains)
    if sim.dt != float(dt) or not np.array_equal(sim.gains.K, gains.K):
        raise ValidationError(f"simulator: expected dt={float(dt)} and the gains of `gains`, got dt={sim.dt} "
                              f"and {'the same' if np.array_equal(sim.gains.K, gains.K) else 'other'} gains")
    res = sim.simulate(x0, n_steps, params=pp, init_mode=init_mode, progress="f16 dataset" if progress else False)
    dropped = {}
    keep = np.ones(M, dtype=bool)
    for bit, name in INVALID_REASONS.items():
        hit = keep & ((res.status & bit) != 0)
        if bit <= 8 or np.any(hit):  # the four original reasons always, the later ones when they drop a run
            dropped[name] = int(np.count_nonzero(hit))
        keep &= ~hit
    y_clean = res.states[keep, 1:, :13]
    y = add_observation_noise(y_clean, gen, noise) if noise > 0 else y_clean.copy()
    elapsed = time.perf_counter() - t0
    if progress:
        sys.stderr.write(f"f16 dataset: {int(keep.sum())} of {M} trajectories kept, dropped {dropped} ({elapsed:.1f} s)\n")
    ds = TrajectoryDataset(x0=x0[keep], y=y, y_clean=y_clean, t=res.t[1:], n_requested=int(M), dropped=dropped,
                           settings=settings, generation_time_s=elapsed)
    if path is not None:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(f".{os.getpid()}.tmp.npz")
        np.savez(tmp, x0=ds.x0, y=ds.y, y_clean=ds.y_clean, t=ds.t, n_requested=M, dropped=json.dumps(dropped),
                 settings=json.dumps(settings))
        os.replace(tmp, path)
    return ds
