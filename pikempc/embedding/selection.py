"""Closed-form leave-one-out selection of the regularisation (and length scales) of kernel ridge regression.

The leave-one-out error from one eigendecomposition, the exhaustive grid search, the searched
length scales of a kernel (:func:`length_scale_coordinates`) and the result types; the automatic
search itself is in :mod:`pikempc.embedding.search`.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import scipy.linalg

from ..base.errors import SingularGramError
from ..base.validation import as_samples, check_positive
from ..blocks.kernels import Kernel, ProductKernel

__all__ = [
    "LeaveOneOutResult",
    "HyperparameterSelection",
    "Coordinate",
    "length_scale_coordinates",
    "loo_errors",
    "loo_profile",
    "select_by_loo",
]


@dataclass(frozen=True)
class LeaveOneOutResult:
    """Outcome of a leave-one-out search.

    Attributes
    ----------
    length_scale : float or None
        Selected length scale (None when only lambda was searched).
    regularization : float
        Selected lambda.
    scores : ndarray of shape (n_length_scales, n_regularizations)
        Mean squared leave-one-out error of every pair of the grid.
    length_scales, regularizations : ndarray
        The grid.
    """

    length_scale: float | None
    regularization: float
    scores: np.ndarray
    length_scales: np.ndarray
    regularizations: np.ndarray


@dataclass(frozen=True)
class Coordinate:
    """One searched length scale: a kernel hyperparameter, or one dimension of a per-dimension one.

    Attributes
    ----------
    name : str
        The hyperparameter's name in the joint kernel (e.g. ``"second__length_scale"``).
    columns : tuple of int
        The columns of the joint (scaled) input it acts on.
    dim : int or None
        Its index in a per-dimension length scale, None for a scalar one.
    bounds : tuple of float
        The hyperparameter's declared search bounds.
    """

    name: str
    columns: tuple[int, ...]
    dim: int | None
    bounds: tuple[float, float]

    @property
    def label(self) -> str:
        """``name``, or ``name[dim]`` for one dimension."""
        return self.name if self.dim is None else f"{self.name}[{self.dim}]"


def length_scale_coordinates(kernel: Kernel, n_columns: int, per_dimension: bool = False) -> list[Coordinate]:
    """The length scales ``kernel`` declares, with the columns each acts on.

    A :class:`~pikempc.ProductKernel` is walked into its factors (``first__`` on its leading
    ``split`` columns, ``second__`` on the rest); any other kernel contributes each declared
    hyperparameter whose name ends in ``length_scale``, acting on all its columns.

    Parameters
    ----------
    kernel : Kernel
    n_columns : int
        Number of input columns of ``kernel``.
    per_dimension : bool, default False
        One coordinate per column of each length scale instead of one per length scale.
    """
    out: list[Coordinate] = []

    def walk(k: Kernel, prefix: str, columns: tuple[int, ...]) -> None:
        if isinstance(k, ProductKernel):
            walk(k.first, prefix + "first__", columns[: k.split])
            walk(k.second, prefix + "second__", columns[k.split :])
            return
        for h in k.hyperparameters:
            if h.name.split("__")[-1] != "length_scale":
                continue
            name = prefix + h.name
            if per_dimension:
                out.extend(Coordinate(name, (c,), i, h.bounds) for i, c in enumerate(columns))
            else:
                out.append(Coordinate(name, columns, None, h.bounds))

    walk(kernel, "", tuple(range(n_columns)))
    return out


@dataclass(frozen=True, kw_only=True)
class HyperparameterSelection:
    """Outcome of the automatic search (:func:`pikempc.embedding.search.search_hyperparameters`).

    Attributes
    ----------
    regularization : float
        Selected lambda.
    hyperparameters : dict of str to float or ndarray
        Selected value of each searched length scale, by hyperparameter name (an array of shape
        (d,) for a per-dimension one); ``kernel.with_hyperparameters(**hyperparameters)`` applies them.
    score : float
        Mean squared leave-one-out error at the selection: exact on all samples when they are at
        most ``n_search_samples``, else of the Nystroem approximation on all of them.
    at_edge : tuple of str
        The hyperparameters (``"regularization"``, or a :attr:`Coordinate.label`) whose selected
        value sits on an edge of its widest grid.
    n_evaluations : int
        Gram eigendecompositions (or, for the last lambda step, Nystroem factorisations) computed.
    n_search_samples : int
        Samples the length scales were selected on (the fine stage).
    regularizations : ndarray
        The lambda grid, as widened.
    grids : dict of str to ndarray
        The grid of each coordinate (by label), as widened.
    """

    regularization: float
    hyperparameters: dict[str, Any]
    score: float
    at_edge: tuple[str, ...] = ()
    n_evaluations: int = 0
    n_search_samples: int = 0
    regularizations: np.ndarray = field(default_factory=lambda: np.zeros(0))
    grids: dict[str, np.ndarray] = field(default_factory=dict)

    def _factor(self, prefix: str | None) -> Any:
        """The value whose name starts with ``prefix`` (None: the unprefixed ones), or a dict of several."""
        names = [n for n in self.hyperparameters if (n.startswith(prefix) if prefix else "__" not in n)]
        if not names and prefix == "first__":  # autonomous: the state kernel is the joint kernel
            return self._factor(None)
        return None if not names else self.hyperparameters[names[0]] if len(names) == 1 else {n: self.hyperparameters[n] for n in names}

    @property
    def state_length_scale(self) -> Any:
        """The selected length scale of the state kernel (None if not searched; a dict if it has several)."""
        return self._factor("first__")

    @property
    def input_length_scale(self) -> Any:
        """The selected length scale of the input kernel (None if not searched, autonomous, or shared:
        a shared one is :attr:`state_length_scale`, named ``"length_scale"``)."""
        return self._factor("second__")


def loo_errors(gram: np.ndarray, targets: np.ndarray, regularizations: Sequence[float]) -> np.ndarray:
    """Mean squared leave-one-out error of ridge regression for every lambda.

    One eigendecomposition ``G = Q diag(s) Q^T`` serves the whole grid: with
    ``H = G (G + lambda I)^{-1}``, the leave-one-out residual of sample i is
    ``(t_i - (H T)_i) / (1 - H_ii)``.

    Parameters
    ----------
    gram : ndarray of shape (M, M)
    targets : ndarray of shape (M, n_outputs)
    regularizations : sequence of float (each > 0)

    Returns
    -------
    ndarray of shape (n_regularizations,)
    """
    lams = check_positive(regularizations, "regularizations").ravel()
    targets = as_samples(targets, "targets", n_samples=gram.shape[0])
    s, q = scipy.linalg.eigh(gram, check_finite=False)
    return loo_profile(s, q, targets, lams)


def loo_profile(eigenvalues: np.ndarray, eigenvectors: np.ndarray, targets: np.ndarray, regularizations: np.ndarray) -> np.ndarray:
    """:func:`loo_errors` from an eigendecomposition ``G = Q diag(s) Q^T`` already computed.

    Unvalidated (``targets`` of shape (M, n_outputs), every lambda > 0). The lambdas are
    handled together: the diagonals of ``I - H`` are one (M, M) x (M, n_lambdas) product and,
    with fewer outputs than samples, the residuals one (M, M) x (M, n_lambdas n_outputs) product.
    """
    s, q, lams = np.maximum(eigenvalues, 0.0), eigenvectors, np.asarray(regularizations, dtype=np.float64)
    qt = q.T @ targets
    shrink = lams[None, :] / (s[:, None] + lams[None, :])  # eigenvalues of I - H, (M, n_lambdas)
    leverage = (q * q) @ shrink  # diagonals of I - H, (M, n_lambdas)
    n_out = targets.shape[1]
    if n_out <= targets.shape[0]:
        squared = np.zeros_like(leverage)
        for cols in output_chunks(q.shape[0] * len(lams), n_out):
            residuals = q @ (shrink[:, :, None] * qt[:, None, cols]).reshape(q.shape[0], -1)
            squared += np.sum(residuals.reshape(q.shape[0], len(lams), -1) ** 2, axis=2)
    else:
        # Many outputs (e.g. whole trajectories): work with the (M, M) Gram of the rotated targets
        # instead of the (M, n_outputs) residuals, so that each lambda costs O(M^3), not O(M^2 n_outputs).
        target_gram = qt @ qt.T
        squared = np.empty_like(leverage)
        for k in range(len(lams)):
            rotated = q * shrink[:, k]  # Q diag(shrink): the residuals are rotated @ qt
            squared[:, k] = np.einsum("ij,ij->i", rotated @ target_gram, rotated)
    return np.sum(squared / leverage**2, axis=0) / targets.size


def output_chunks(rows: int, n_outputs: int, budget: int = 1 << 24) -> list[slice]:
    """Slices of the outputs such that a (rows, chunk) array holds at most about ``budget`` entries."""
    size = max(1, budget // max(rows, 1))
    return [slice(start, min(start + size, n_outputs)) for start in range(0, n_outputs, size)]


def select_by_loo(
    gram_for: Callable[[float], np.ndarray],
    targets: np.ndarray,
    length_scales: Sequence[float],
    regularizations: Sequence[float],
) -> LeaveOneOutResult:
    """Pick the (length scale, lambda) pair of lowest leave-one-out error.

    Parameters
    ----------
    gram_for : callable
        ``gram_for(length_scale) -> Gram matrix (M, M)``.
    targets : ndarray of shape (M, n_outputs)
        Regression targets (Y for the data-driven embedding, Y - F~ for PIKE).
    length_scales : sequence of float
        The length scales tried (each passed to ``gram_for``).
    regularizations : sequence of float
        The lambda values tried (positive).

    Returns
    -------
    LeaveOneOutResult
        The best pair and every score.
    """
    ells = list(length_scales)
    lams = check_positive(regularizations, "regularizations").ravel()
    scores = np.vstack([loo_errors(gram_for(ell), targets, lams) for ell in ells])
    if not np.any(np.isfinite(scores)):
        raise SingularGramError("leave-one-out: every score is non-finite; the Gram matrix is degenerate for this grid")
    i, j = np.unravel_index(np.nanargmin(scores), scores.shape)
    best = None if ells[i] is None else float(ells[i])
    return LeaveOneOutResult(best, float(lams[j]), scores, np.array(ells, dtype=float), lams)
