"""Online updates of a fitted embedding: append transitions without refitting, optionally in a window.

:func:`update` validates the new transitions, then builds the whole new state before it assigns
any of it, so that a rejected update leaves the embedding as it was. The hyperparameters (lambda,
the kernels, ``feature_scale_``) stay those of the fit (an embedding fitted on no data with
``regularization="loo"`` has lambda = 1: give lambda and the kernels explicitly to learn from scratch). An exact representation extends its
Cholesky factor (O(M^2) per sample) and downdates it for a window (O(M^2) per forgotten
sample); a low-rank one updates its r x r system, and makes a new sample a landmark while it has
fewer than r and the landmarks do not reproduce the Gram matrix at the sample
(:meth:`~pikempc.embedding.low_rank.LowRankRepresentation.extended`). An estimator with
``rank=r`` holds the exact system while it has at most r samples and switches to the low-rank one
(landmarks chosen then, from the data at hand) when it grows past r. The fallback's support is
recomputed on the new data (O(min(M, 20000) 50^2)).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from ..base.errors import ShapeError
from ..base.validation import as_int, as_samples
from .build import build_representation, is_low_rank
from .fallback import with_fallback
from .low_rank import LowRankRepresentation

if TYPE_CHECKING:  # pragma: no cover
    from .estimator import KernelEmbedding

__all__ = ["update", "check_max_samples", "window"]


def check_max_samples(max_samples: Any) -> int | None:
    """``max_samples`` as None (keep every sample) or an int >= 1, else a ValidationError."""
    return None if max_samples is None else as_int(max_samples, "max_samples", minimum=1, description="None or an integer >= 1")


def window(n_samples: int, max_samples: int | None) -> int:
    """How many of the oldest of ``n_samples`` samples a window of ``max_samples`` forgets."""
    return 0 if max_samples is None else max(0, n_samples - max_samples)


def update(emb: "KernelEmbedding", X: Any, U: Any, Y: Any) -> None:
    """Append the transitions ``(X, U, Y)`` to the fitted ``emb`` in place (see the module notes)."""
    emb.check_fitted()
    max_samples = check_max_samples(emb.max_samples)
    X = as_samples(X, "X", n_dim=emb.n_states_, allow_1d="point")
    n = X.shape[0]
    if U is None and emb.n_inputs_:
        raise ShapeError(f"U: expected inputs of shape ({n}, {emb.n_inputs_}), got None")
    U = np.zeros((n, 0)) if U is None else as_samples(U, "U", n_dim=emb.n_inputs_, n_samples=n, allow_1d="point")
    Y = as_samples(Y, "Y", n_dim=emb.n_outputs_, n_samples=n, allow_1d="point")
    prior = emb.prior_
    prior_Y = prior(X, U, emb.n_outputs_, targets="Y") if prior is not None else np.zeros_like(Y)
    drop = window(emb.n_samples_ + n, max_samples)
    X_all, U_all, Y_all = (np.vstack([old, new])[drop:] for old, new in ((emb.X_, X), (emb.U_, U), (emb.Y_, Y)))
    prior_all = None if prior is None else np.vstack([emb.prior_Y_, prior_Y])[drop:]
    targets = Y_all if prior_all is None else Y_all - prior_all
    Z = np.hstack([X_all, U_all]) / emb.feature_scale_
    fallback = emb.fallback if prior is not None else False
    base = getattr(emb.representation_, "base", emb.representation_)
    rank = emb.rank
    switch = is_low_rank(rank, Z.shape[0]) and not isinstance(base, LowRankRepresentation)
    if emb.n_samples_ == 0 or drop >= emb.n_samples_ or switch:
        representation, _, _ = build_representation(
            emb.kernel_, Z, emb.feature_scale_, emb.regularization_, rank=rank, fallback=fallback,
            targets=targets, selection=None, regularization_grid=None,
        )
        coef = representation.coefficients(targets)
    else:
        old_targets = emb.Y_ if prior is None else emb.Y_ - emb.prior_Y_
        extended, coef = base.extended_solution(
            np.hstack([X, U]), drop, targets, emb.coef_, max_landmarks=rank, dropped=old_targets[:drop] if drop else None
        )
        representation = with_fallback(extended, fallback)
    # nothing above changed the embedding: commit
    emb.X_, emb.U_, emb.Y_, emb.prior_Y_ = X_all, U_all, Y_all, prior_all
    emb.Z_ = Z
    emb.n_samples_ = int(X_all.shape[0])
    emb.representation_, emb.coef_ = representation, coef
    emb.fallback_rank_ = getattr(representation, "fallback_rank", None)
    emb.data_version_ += 1
