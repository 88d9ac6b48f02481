r"""Automatic leave-one-out selection of lambda and of the kernels' length scales.

:func:`search_hyperparameters` selects lambda and every ``length_scale`` hyperparameter a
kernel declares (of the state kernel and of the input kernel **separately**, or one per
dimension) by the closed-form leave-one-out error of :func:`~pikempc.loo_errors`. One
eigendecomposition of a Gram matrix scores a whole lambda grid, so the search runs over the
length scales only, each evaluated point profiling lambda out.

The algorithm (constants of this module, in capitals):

1. **Data-derived grids.** For each length scale, the pairwise distances of the (scaled) columns
   it acts on, over ``DISTANCE_SAMPLES`` random samples, give a geometric grid of
   ``GRID_POINTS`` values from their 5 % quantile to 4 times their 95 % quantile (clipped to the
   hyperparameter's declared bounds). lambda starts on
   ``logspace(-10, 0, 21)`` (times the mean Gram diagonal, 1 for Gaussian kernels); its bottom is
   a floor, not an edge to widen or warn about: below it the scores drown in the
   eigendecomposition's rounding and the Cholesky factor of the fit may fail, and a lambda there
   only says that the leave-one-out error prefers (near) interpolation (e.g. almost noise-free
   data).
2. **Coarse stage** on ``COARSE_SAMPLES`` random samples: coordinate-wise line searches over the
   grids (each coordinate in turn, the others held, until a whole pass changes nothing). When
   the best value of a coordinate sits on an edge of its grid, that grid widens by two steps
   beyond the edge, at most ``MAX_WIDENINGS`` times per side (and within the hyperparameter's
   declared bounds); lambda's grid widens upwards by two decades, at most ``MAX_LAMBDA_WIDENINGS``
   times.
   A walk moves only while the score falls by more than ``TOLERANCE`` (0.1 %) per step: on a
   plateau (e.g. residuals that are constant over the data, where every wide kernel scores the
   same to 1e-5) it stops where the plateau begins instead of walking to the widest grid.
3. **Fine stage** on ``subsample`` random samples (a superset of the coarse ones; all samples
   when there are fewer): the same walks from the coarse optimum with half the grid step
   (``REFINEMENTS = 2`` adds a quarter step: on the unicycle data at M = 500 it doubles the time
   and lowers the leave-one-out score by at most 1 %).
4. **lambda on all samples** when there are more than ``subsample``: the leave-one-out profile of
   the Nystroem approximation of the full Gram matrix on the fine-stage samples as landmarks,
   ``O(M m^2)`` instead of ``O(M^3)`` (:func:`nystroem_profile`).

Accuracy (unicycle data of PAPER.md 5.3, ``standardize=True``, PIKE and data-driven, measured
with single-threaded BLAS): at M = 500 the search scores within 0.2 % of the exhaustive search
over every pair of its final grids (0.2 s against 0.9-1.2 s); at M = 2000 (3 seeds) the subsample
and Nystroem steps select the same values as the same search on all samples in 4 of 6 cases,
with an exact leave-one-out error on all samples equal or up to 0.5 % lower; at
M = 5000 (PIKE: the same values; data-driven: 0.3 % higher, lambda one decade apart) in 2-3 s
against 85-186 s. The Nystroem score is within 1 % of the exact one in these cases.

The eigendecompositions use LAPACK's divide and conquer (``driver="evd"``): 10-25 % faster
than scipy's default here single-threaded, and much less slowed down by OpenBLAS threads
competing with other processes.

A value still on an edge of its widest grid is reported in ``at_edge`` (the estimator warns with
:class:`~pikempc.SelectionAtGridEdgeWarning`). User grids are searched as given: no widening, no
refinement, no warning. The subsamples are drawn with ``numpy.random.default_rng(0)``, so a
selection is a deterministic function of the data.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
import scipy.linalg
from scipy.spatial.distance import pdist
from threadpoolctl import threadpool_limits

from ..base.errors import SingularGramError
from ..blocks.kernels import Kernel
from .low_rank import low_rank_loo
from .selection import Coordinate, HyperparameterSelection, loo_profile

__all__ = ["search_hyperparameters", "nystroem_profile"]

SEED = 0
DISTANCE_SAMPLES = 400
GRID_POINTS = 5
COARSE_SAMPLES = 300
SUBSAMPLE = 1000
MAX_WIDENINGS = 3
REFINEMENTS = 1  # fine-stage steps: half a grid step (2: then a quarter)
MAX_PASSES = 6
TOLERANCE = 1e-3  # a move must lower the score by this fraction
DEFAULT_REGULARIZATION_GRID = np.logspace(-10, 0, 21)
LAMBDA_STEPS_PER_WIDENING = 4  # two decades at the grid's half-decade step
MAX_LAMBDA_WIDENINGS = 3


class _Lambdas:
    """The lambda candidates and their widening: every candidate is scored, the searched range grows."""

    def __init__(self, grid: np.ndarray | None, scale: float) -> None:
        if grid is None:
            logs = np.log10(DEFAULT_REGULARIZATION_GRID * scale)
            extra = LAMBDA_STEPS_PER_WIDENING * MAX_LAMBDA_WIDENINGS
            self.values = 10.0 ** (logs[0] + (logs[1] - logs[0]) * np.arange(len(logs) + extra))
            self.start, self.widen = (0, len(logs) - 1), True
        else:
            self.values, self.start, self.widen = np.asarray(grid, dtype=np.float64), (0, len(grid) - 1), False

    def best(self, scores: np.ndarray) -> tuple[int, bool]:
        """Index of the lowest score in the (widened) range, and whether it is on an edge of all candidates.

        The bottom of the automatic grid is a floor, not an edge (see the module).
        """
        lo, hi = self.start
        finite = np.where(np.isfinite(scores), scores, np.inf)
        while True:
            k = lo + int(np.argmin(finite[lo : hi + 1]))
            if self.widen and k == hi and hi < len(scores) - 1:
                hi = min(len(scores) - 1, hi + LAMBDA_STEPS_PER_WIDENING)
            else:
                return k, len(scores) > 2 and (k == len(scores) - 1 or (k == 0 and not self.widen))

    def grid(self, scores: np.ndarray) -> np.ndarray:
        """The widened grid whose minimum :meth:`best` returned (for reporting)."""
        k, _ = self.best(scores)
        lo, hi = self.start
        lo, hi = min(lo, k), max(hi, k)
        return self.values[lo : hi + 1]


class _Axis:
    """The grid of one coordinate: ``value(k)`` for positions ``k`` (integers; quarters in the fine stage)."""

    def __init__(self, coordinate: Coordinate, grid: np.ndarray | None, Z: np.ndarray) -> None:
        self.coordinate, self.step = coordinate, 0.0
        if grid is not None:
            self.user, self.values = True, np.sort(grid)
            self.lo, self.hi = 0, len(grid) - 1
            return
        self.user = False
        d = pdist(Z[:, list(coordinate.columns)])
        d = d[d > 0]
        low, high = (np.quantile(d, 0.05), 4.0 * np.quantile(d, 0.95)) if d.size else (1.0, 1.0)
        low, high = np.clip([low, high], *coordinate.bounds)
        self.log0 = np.log(low)
        self.step = np.log(high / low) / (GRID_POINTS - 1) if high > low else 0.0
        self.lo, self.hi = 0, GRID_POINTS - 1 if self.step > 0 else 0
        self.widenings = [0, 0]

    def value(self, k: float) -> float:
        return float(self.values[int(k)]) if self.user else float(np.exp(self.log0 + k * self.step))

    def widen(self, k: int) -> bool:
        """Widen by two steps beyond the edge ``k`` sits on, if allowed; True if widened."""
        if self.user or self.step == 0 or k not in (self.lo, self.hi):
            return False
        side = 0 if k == self.lo else 1
        new = k - 2 if side == 0 else k + 2
        low, high = self.coordinate.bounds
        if self.widenings[side] >= MAX_WIDENINGS or not low <= self.value(new) <= high:
            return False
        self.widenings[side] += 1
        self.lo, self.hi = min(self.lo, new), max(self.hi, new)
        return True

    def grid(self) -> np.ndarray:
        return self.values if self.user else np.array([self.value(k) for k in range(self.lo, self.hi + 1)])


class _Scorer:
    """Leave-one-out profiles over the lambda candidates for length-scale positions, cached, on one data set."""

    def __init__(self, kernel: Kernel, axes: list[_Axis], Z: np.ndarray, targets: np.ndarray, lambdas: _Lambdas, progress: Any = None) -> None:
        self.kernel, self.axes, self.Z, self.targets, self.lambdas = kernel, axes, Z, targets, lambdas
        self.cache: dict[tuple[float, ...], np.ndarray] = {}
        self.progress = progress

    def kernel_at(self, position: tuple[float, ...]) -> Kernel:
        values: dict[str, Any] = {}
        for axis, k in zip(self.axes, position):
            c = axis.coordinate
            if c.dim is None:
                values[c.name] = axis.value(k)
            else:
                values.setdefault(c.name, []).append(axis.value(k))
        return self.kernel.with_hyperparameters(**values) if values else self.kernel

    def profile(self, position: tuple[float, ...]) -> np.ndarray:
        if position not in self.cache:
            s, q = scipy.linalg.eigh(self.kernel_at(position).gram(self.Z), check_finite=False, driver="evd")
            self.cache[position] = loo_profile(s, q, self.targets, self.lambdas.values)
            if self.progress is not None:
                self.progress.update(1)
        return self.cache[position]

    def score(self, position: tuple[float, ...]) -> float:
        scores = self.profile(position)
        return float(scores[self.lambdas.best(scores)[0]])


def _walk(scorer: _Scorer, position: list[float], current: float, i: int, step: float) -> tuple[list[float], float]:
    """Move coordinate ``i`` by ``step`` while the score falls, widening its grid at an edge."""
    axis = scorer.axes[i]
    for sign in (1.0, -1.0):
        moved = False
        while True:
            k = position[i] + sign * step
            if not axis.lo <= k <= axis.hi and not axis.widen(axis.hi if sign > 0 else axis.lo):
                break
            trial = position[:i] + [k] + position[i + 1 :]
            score = scorer.score(tuple(trial))
            if not score < current * (1.0 - TOLERANCE):
                break
            position, current, moved = trial, score, True
        if moved:
            break
    return position, current


def _coarse(scorer: _Scorer, position: list[float]) -> list[float]:
    """A line over each coordinate's starting grid, then walks by grid steps until a pass moves nothing."""
    for i, axis in enumerate(scorer.axes):
        line = {k: scorer.score(tuple(position[:i] + [float(k)] + position[i + 1 :])) for k in range(axis.lo, axis.hi + 1)}
        position[i] = float(min(line, key=line.__getitem__))
    return _descend(scorer, position, 1.0)


def _descend(scorer: _Scorer, position: list[float], step: float) -> list[float]:
    """Coordinate-wise walks with ``step`` until a whole pass moves nothing (at most MAX_PASSES passes)."""
    current = scorer.score(tuple(position))
    for _ in range(MAX_PASSES):
        before = list(position)
        for i, axis in enumerate(scorer.axes):
            if axis.step > 0 or axis.user:
                position, current = _walk(scorer, position, current, i, step)
        if position == before:
            break
    return position


def _fine(scorer: _Scorer, position: list[float]) -> list[float]:
    """Coordinate-wise walks from ``position`` with half (then quarter) grid steps (automatic grids only)."""
    for step in (0.5, 0.25)[:REFINEMENTS]:
        position = _descend(scorer, position, step)
    return position


def nystroem_profile(kernel: Kernel, Z: np.ndarray, landmarks: np.ndarray, targets: np.ndarray, regularizations: np.ndarray) -> np.ndarray:
    """Leave-one-out profile over lambda of the Nystroem approximation of the Gram matrix of ``Z`` on the rows ``landmarks``.

    The low-rank embedding's own leave-one-out (:func:`~pikempc.embedding.low_rank.low_rank_loo`)
    with those rows as landmarks: O(M m^2) for M samples and m landmarks, in blocks of rows.
    """
    return low_rank_loo(kernel, Z, Z[landmarks], targets, regularizations)


def search_hyperparameters(
    kernel: Kernel,
    Z: np.ndarray,
    targets: np.ndarray,
    *,
    coordinates: Sequence[Coordinate],
    length_scale_grid: np.ndarray | None = None,
    regularization_grid: np.ndarray | None = None,
    subsample: int | None = SUBSAMPLE,
    progress: Any = None,
) -> HyperparameterSelection:
    """Select lambda and the length scales ``coordinates`` of ``kernel`` by leave-one-out (see the module).

    Parameters
    ----------
    kernel : Kernel
        The joint kernel; its other hyperparameters are kept.
    Z : ndarray of shape (M, d)
        The (scaled) joint inputs, M >= 2.
    targets : ndarray of shape (M, n_outputs)
        The regression targets (``Y - F~`` for PIKE, ``Y`` without a prior).
    coordinates : sequence of Coordinate
        The length scales to search (:func:`length_scale_coordinates`); may be empty (lambda only).
    length_scale_grid : ndarray, optional
        One user grid for every coordinate (searched as given); default: data-derived grids.
    regularization_grid : ndarray, optional
        A user lambda grid (searched as given); default ``logspace(-10, 0, 21)``, widened.
    subsample : int or None, default 1000
        Samples of the fine stage; None: all.
    progress : tqdm-like, optional
        ``progress.update(1)`` after every Gram eigendecomposition (or Nystroem factorisation),
        ``progress.set_description(stage)`` at each stage.

    Returns
    -------
    HyperparameterSelection

    Notes
    -----
    BLAS runs single-threaded inside the search (threadpoolctl): its many small eigendecompositions
    are faster so on 2 cores (M = 500: 0.24 s against 0.51 s with two threads, measured).
    """
    with threadpool_limits(limits=1, user_api="blas"):
        return _search(kernel, Z, targets, coordinates, length_scale_grid, regularization_grid, subsample, progress)


def _search(
    kernel: Kernel,
    Z: np.ndarray,
    targets: np.ndarray,
    coordinates: Sequence[Coordinate],
    length_scale_grid: np.ndarray | None,
    regularization_grid: np.ndarray | None,
    subsample: int | None,
    progress: Any = None,
) -> HyperparameterSelection:
    stage = (lambda name: progress.set_description(name)) if progress is not None else (lambda name: None)  # noqa: E731
    M = Z.shape[0]
    order = np.random.default_rng(SEED).permutation(M)
    n_fine = M if subsample is None else min(M, subsample)
    fine, coarse = np.sort(order[:n_fine]), np.sort(order[: min(n_fine, COARSE_SAMPLES)])
    axes = [_Axis(c, length_scale_grid, Z[order[:DISTANCE_SAMPLES]]) for c in coordinates]
    scale = float(np.mean(kernel.evaluate_diag(Z[fine[:100]])))
    lambdas = _Lambdas(regularization_grid, scale if scale > 0 else 1.0)
    fine_scorer = _Scorer(kernel, axes, Z[fine], targets[fine], lambdas, progress)
    position = [float((a.lo + a.hi) // 2) for a in axes]
    n_evaluations = 0
    if axes and all(a.user for a in axes):
        stage(f"leave-one-out: user grids on {n_fine} samples")
        position = _coarse(fine_scorer, position)
    elif axes:
        coarse_scorer = fine_scorer if len(coarse) == n_fine else _Scorer(kernel, axes, Z[coarse], targets[coarse], lambdas, progress)
        stage(f"leave-one-out: coarse stage on {len(coarse)} samples")
        position = _coarse(coarse_scorer, position)
        stage(f"leave-one-out: fine stage on {n_fine} samples")
        position = _fine(fine_scorer, position)
        if coarse_scorer is not fine_scorer:
            n_evaluations += len(coarse_scorer.cache)
    n_evaluations += len(fine_scorer.cache)
    final = fine_scorer.kernel_at(tuple(position))
    scores = fine_scorer.profile(tuple(position))
    if not np.any(np.isfinite(scores)):
        raise SingularGramError("leave-one-out: every score is non-finite; the Gram matrix is degenerate for this grid")
    if n_fine < M:
        stage(f"leave-one-out: lambda on all {M} samples (Nystroem)")
        scores = nystroem_profile(final, Z, fine, targets, lambdas.values)
        n_evaluations += 1
        if progress is not None:
            progress.update(1)
    k, lambda_at_edge = lambdas.best(scores)
    at_edge = [a.coordinate.label for a, p in zip(axes, position) if not a.user and p in (a.lo, a.hi) and a.step > 0]
    if lambda_at_edge and lambdas.widen:
        at_edge.insert(0, "regularization")
    values: dict[str, Any] = {}
    for axis, p in zip(axes, position):
        c = axis.coordinate
        if c.dim is None:
            values[c.name] = axis.value(p)
        else:
            values.setdefault(c.name, []).append(axis.value(p))
    return HyperparameterSelection(
        regularization=float(lambdas.values[k]),
        hyperparameters={n: (np.array(v) if isinstance(v, list) else v) for n, v in values.items()},
        score=float(scores[k]),
        at_edge=tuple(at_edge),
        n_evaluations=n_evaluations,
        n_search_samples=n_fine,
        regularizations=lambdas.grid(scores),
        grids={a.coordinate.label: a.grid() for a in axes},
    )

