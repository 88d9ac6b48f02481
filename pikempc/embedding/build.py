"""The fitted representation of an embedding: exact or low rank, with or without the fallback to the prior."""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

from ..base.validation import as_int, check_positive
from ..blocks.kernels import Kernel
from .fallback import with_fallback
from .low_rank import LowRankRepresentation, low_rank_loo, select_landmarks
from .representation import EmptyRepresentation, ExactRepresentation, Representation
from .search import DEFAULT_REGULARIZATION_GRID
from .selection import HyperparameterSelection, LeaveOneOutResult

__all__ = ["check_rank", "is_low_rank", "build_representation"]


def check_rank(rank: Any) -> int | None:
    """``rank`` as None (exact) or an int >= 1, else a ValidationError."""
    return None if rank is None else as_int(rank, "rank", minimum=1, description="None (exact) or an integer rank >= 1")


def is_low_rank(rank: int | None, n_samples: int) -> bool:
    """Whether ``rank`` asks for fewer features than samples (a rank of at least M is the exact embedding)."""
    return rank is not None and rank < n_samples


def build_representation(
    kernel: Kernel,
    Z: np.ndarray,
    feature_scale: np.ndarray,
    regularization: float | str,
    *,
    rank: int | None,
    fallback: bool | str,
    targets: np.ndarray,
    selection: HyperparameterSelection | LeaveOneOutResult | None,
    regularization_grid: Any,
) -> tuple[Representation, HyperparameterSelection | LeaveOneOutResult | None, float]:
    """The representation, the selection and the lambda in use.

    ``regularization="loo"`` here (a low-rank embedding: lambda is left to this step) selects
    lambda by the closed-form leave-one-out error of the low-rank system itself
    (:func:`~pikempc.embedding.low_rank.low_rank_loo`) on its landmarks, over the selection's
    lambda grid (else ``regularization_grid``, else the default one); the length scales stay
    those of ``selection``. ``fallback`` is the estimator's option (False without a prior).
    """
    M = Z.shape[0]
    if not M:
        return EmptyRepresentation(), selection, 1.0 if isinstance(regularization, str) else float(regularization)
    if not is_low_rank(rank, M):
        base: Any = ExactRepresentation(kernel, Z, feature_scale, float(regularization))
        return with_fallback(base, fallback), selection, float(regularization)
    if isinstance(regularization, str):
        lams = _grid(selection, regularization_grid)
        landmarks = select_landmarks(kernel, Z, rank)
        scores = low_rank_loo(kernel, Z, Z[landmarks.rows], targets, lams, whitening=landmarks.whitening)
        lam = float(lams[int(np.nanargmin(scores))])
        if isinstance(selection, HyperparameterSelection):
            selection = dataclasses.replace(selection, regularization=lam, score=float(np.nanmin(scores)), regularizations=lams)
        else:
            selection = LeaveOneOutResult(None, lam, scores[None, :], np.array([np.nan]), lams)
        base = LowRankRepresentation(kernel, Z, feature_scale, lam, landmarks, targets)
    else:
        lam = float(regularization)
        base = LowRankRepresentation.fit(kernel, Z, feature_scale, lam, rank, targets)
    return with_fallback(base, fallback), selection, lam


def _grid(selection: Any, regularization_grid: Any) -> np.ndarray:
    if selection is not None and len(getattr(selection, "regularizations", ())):
        return np.asarray(selection.regularizations, dtype=np.float64)
    if regularization_grid is not None:
        return check_positive(regularization_grid, "regularization_grid").ravel()
    return DEFAULT_REGULARIZATION_GRID
