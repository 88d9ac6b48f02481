r"""A low-rank representation of the embedding on r landmark samples (Nystroem, subset of regressors).

With landmarks ``z_p`` (r of the M samples), features ``phi(z) = k(z_p, z)``, a whitening ``T``
with ``T T^T = K_pp^{-1}`` (``L^{-T}`` from the selection's factor ``L``; for landmark rows given
as such, ``V diag(e)^{-1/2}`` of ``K_pp = V diag(e) V^T`` with eigenvalues below ``1e-10 max e``
dropped) and ``B = K_Mp T`` (M x r'), ``G ~ B B^T`` (the Nystroem approximation of the Gram matrix).
The regularised regression on this kernel has the feature weights

.. math:: a(v) = T\,(B^\top B + \lambda I)^{-1} B^\top v

for values ``v`` on the samples, and the sample weights ``beta(z) = B (B^T B + lambda I)^{-1} T^T phi(z)``;
every embedded quantity stays ``a^T phi(z)``. The regression targets' ``B^T Y`` is formed with
``B^T B`` from the same rows (:meth:`LowRankRepresentation.coefficients`). The fit accumulates ``B^T B`` block by block
(:data:`~pikempc.embedding.landmarks.CHUNK_ROWS` rows), so it takes O(M r^2) time and O(M d + r^2)
memory: no M x r matrix is kept, except ``B`` itself when the landmarks were drawn from all
samples (M at most ``POOL_FACTOR r``: at most ``POOL_FACTOR r^2`` numbers), until an update.
A query costs O(r) (features) and a solve O(M r).

Landmarks: block randomly pivoted Cholesky
(:func:`~pikempc.embedding.landmarks.randomly_pivoted_cholesky`) on a random pool of at most
``POOL_FACTOR r`` samples (all of them when M is at most that), so that they follow the data's
density where the kernel needs them; it stops early (fewer than r landmarks) when the pool's
Gram is reproduced to ``1e-10``. Its factor gives the whitening (``T = L^{-T}``, ``L`` the
pivots' Cholesky factor) and, on a pool of all samples, ``B`` itself: the fit then evaluates no
kernel matrix twice. On the unicycle (r = 500, sigma 3, lambda 1e-3; ``examples/benchmark_large.py``)
its RMSE against the noise-free mean is 4.60e-3 at M = 5000, 3.64e-3 at 10^4 and 3.06e-3 at
2 10^4, against 4.79e-3, 3.70e-3 and 3.18e-3 on the landmarks of a greedy pivoted Cholesky on a
pool of 4 r (exact: 4.24e-3, 2.80e-3, 2.01e-3), and the fit at M = 5000 takes 0.073 s (0.21 s
with the greedy rule before).
"""

from __future__ import annotations

import copy
import dataclasses
from collections.abc import Iterator
from typing import Any

import numpy as np
import scipy.linalg

from ..blocks.kernels import Kernel
from .landmarks import CHUNK_ROWS, randomly_pivoted_cholesky, sample_pool
from .representation import CentredRepresentation, check_finite

__all__ = ["LowRankRepresentation", "Landmarks", "low_rank_loo", "select_landmarks", "POOL_FACTOR", "LANDMARK_BLOCK"]

#: Landmarks are chosen among at most this many times r random samples (all of them below).
POOL_FACTOR = 16
#: Candidates drawn per round of the randomly pivoted Cholesky.
LANDMARK_BLOCK = 50
_EXACT_TOLERANCE = 1e-10


def _blocks(n: int) -> Iterator[slice]:
    for start in range(0, n, CHUNK_ROWS):
        yield slice(start, min(start + CHUNK_ROWS, n))


def _whitening(kernel: Kernel, landmarks: np.ndarray) -> np.ndarray:
    """``T = V diag(e)^{-1/2}`` of ``K_pp = V diag(e) V^T`` on the kept eigenvalues: shape (r, r')."""
    e, V = scipy.linalg.eigh(kernel.gram(landmarks), check_finite=False, driver="evd")
    keep = e > 1e-10 * max(float(e[-1]), 0.0)
    return V[:, keep] / np.sqrt(e[keep])


def _normal_equations(kernel: Kernel, samples: np.ndarray, landmarks: np.ndarray, T: np.ndarray, targets: np.ndarray | None) -> tuple[np.ndarray, np.ndarray | None]:
    """``B^T B`` and ``B^T targets`` with ``B = k(samples, landmarks) T``, accumulated block by block."""
    # B is formed (not T^T (K^T K) T): whitening K^T K afterwards amplifies its rounding by the
    # inverse of K_pp's smallest kept eigenvalue and broke positive definiteness for small lambda
    gram = np.zeros((T.shape[1], T.shape[1]))
    cross = None if targets is None else np.zeros((T.shape[1], targets.shape[1]))
    for rows in _blocks(samples.shape[0]):
        B = kernel.evaluate(samples[rows], landmarks) @ T
        gram += B.T @ B
        if cross is not None:
            cross += B.T @ targets[rows]
    return 0.5 * (gram + gram.T), cross


@dataclasses.dataclass(frozen=True)
class Landmarks:
    """Landmark rows among the samples (pivot order), ``T`` with ``T T^T = K_pp^{-1}``, and
    ``B^T = (K_Mp T)^T`` (r, M) when the landmarks were drawn from all samples (else None)."""

    rows: np.ndarray
    whitening: np.ndarray
    features_t: np.ndarray | None


def select_landmarks(kernel: Kernel, samples: np.ndarray, rank: int) -> Landmarks:
    """At most ``rank`` landmarks by randomly pivoted Cholesky on a pool of ``POOL_FACTOR rank`` samples (``default_rng(0)``: deterministic)."""
    pool = sample_pool(samples.shape[0], POOL_FACTOR * rank)
    rows, pivots = randomly_pivoted_cholesky(kernel, samples[pool], _EXACT_TOLERANCE, rank, LANDMARK_BLOCK, np.random.default_rng(0))
    factor = np.tril(rows[:, pivots].T)  # the pivots' Cholesky factor L (exactly triangular in exact arithmetic)
    inverse, info = scipy.linalg.lapack.dtrtri(factor, lower=1)
    if info:  # pragma: no cover - the pivots' diagonal is at least sqrt(1e-10 max k(z, z))
        raise np.linalg.LinAlgError(f"the landmarks' Cholesky factor is singular (dtrtri info {info})")
    whitening = inverse.T  # L^{-T}
    return Landmarks(pool[pivots], whitening, rows if pool.size == samples.shape[0] else None)


class LowRankRepresentation(CentredRepresentation):
    """The regularised regression on the Nystroem kernel of r landmarks (module notes).

    Build with :meth:`fit`. ``samples`` are the scaled sample inputs (M, d), ``landmarks`` the
    rows of them that carry the features.
    """

    def __init__(
        self, kernel: Kernel, samples: np.ndarray, feature_scale: np.ndarray, regularization: float, landmarks: "np.ndarray | Landmarks",
        targets: np.ndarray | None = None,
    ) -> None:
        choice = landmarks if isinstance(landmarks, Landmarks) else Landmarks(np.asarray(landmarks), _whitening(kernel, samples[landmarks]), None)
        self.kernel, self.samples, self.feature_scale = kernel, samples, feature_scale
        self.regularization = float(regularization)
        self.landmark_rows = choice.rows
        self.centres = np.ascontiguousarray(samples[choice.rows])
        self.n_features = int(choice.rows.shape[0])
        self.whitening = choice.whitening
        if choice.features_t is None:
            gram, cross = _normal_equations(kernel, samples, self.centres, self.whitening, targets)
        else:
            gram = choice.features_t @ choice.features_t.T
            gram = 0.5 * (gram + gram.T)
            cross = None if targets is None else choice.features_t @ targets
        self.normal_gram = gram  # B^T B
        self.target_cross = cross  # B^T targets, formed with B^T B (see coefficients), or None
        self.features_t = choice.features_t  # B^T (r', M) if kept (module notes), else None
        check_finite(gram, "low-rank normal equations B^T B", samples * feature_scale, kernel)
        self.cholesky = scipy.linalg.cho_factor(gram + self.regularization * np.eye(gram.shape[0]), lower=True, check_finite=False)

    @classmethod
    def fit(
        cls, kernel: Kernel, samples: np.ndarray, feature_scale: np.ndarray, regularization: float, rank: int, targets: np.ndarray | None = None
    ) -> "LowRankRepresentation":
        """Choose at most ``rank`` landmarks (:func:`select_landmarks`) and fit (with the regression ``targets``, see :meth:`coefficients`)."""
        return cls(kernel, samples, feature_scale, regularization, select_landmarks(kernel, samples, rank), targets)

    def coefficients(self, targets: np.ndarray) -> np.ndarray:
        """``solve(targets)`` for the regression targets of the fit (and of the updates since).

        Their ``B^T targets`` was formed in the same pass as ``B^T B``, from the same whitened
        rows: a solve forms ``T^T (K_pM v)`` in O(M r) instead, whose rounding (amplified by the
        whitening, up to ``1e5`` at the landmark tolerance) does not cancel against that of
        ``B^T B`` and costs accuracy at a small lambda.
        """
        if self.target_cross is None or self.target_cross.shape[1] != targets.shape[1]:
            return self.solve(targets)
        return self.whitening @ scipy.linalg.cho_solve(self.cholesky, self.target_cross, check_finite=False)

    def extended_solution(
        self, Z: np.ndarray, drop: int, targets: np.ndarray, coef: np.ndarray, max_landmarks: int | None = None, dropped: np.ndarray | None = None
    ) -> tuple["LowRankRepresentation", np.ndarray]:
        """:meth:`extended` with the regression ``targets`` of all its samples (``dropped``: those of the forgotten ones), and its :meth:`coefficients`."""
        out = self.extended(Z, drop, max_landmarks, targets=targets, dropped=dropped)
        return out, out.coefficients(targets)

    def extended(
        self, Z: np.ndarray, drop: int = 0, max_landmarks: int | None = None, targets: np.ndarray | None = None, dropped: np.ndarray | None = None
    ) -> "LowRankRepresentation":
        """This system without its ``drop`` oldest samples and with the raw queries ``Z`` (n, d) appended.

        ``B^T B`` gains the new rows' and loses the dropped ones' terms (O((n + drop) r^2)), and
        only its r x r factor is recomputed. The landmarks stay, unless ``max_landmarks`` allows
        more: then a new sample whose Nystroem residual variance exceeds the fit's tolerance
        (``1e-10`` of the largest ``k(z, z)``: the landmarks no longer reproduce the Gram there)
        becomes a landmark, the worst first, until none does or there are ``max_landmarks``
        (each addition re-forms ``B^T B``, O(M r^2)). An embedding that explores a new region
        so keeps learning there. ``targets`` (of all the new system's samples) and, after a drop,
        ``dropped`` (the forgotten samples' targets) keep ``B^T targets`` up to date
        (:meth:`coefficients`) in the same O((n + drop) r^2); without them it is formed again.
        """
        scaled = Z / self.feature_scale
        track = targets is not None and self.target_cross is not None and (not drop or dropped is not None)
        added, cross = _normal_equations(self.kernel, scaled, self.centres, self.whitening, targets[-scaled.shape[0]:] if track else None)
        check_finite(added, "low-rank normal equations of the new samples", Z, self.kernel)
        gram = self.normal_gram + added
        if drop:
            forgotten, forgotten_cross = _normal_equations(self.kernel, self.samples[:drop], self.centres, self.whitening, dropped if track else None)
            gram = gram - forgotten
            cross = cross - forgotten_cross if track else None
        out = copy.copy(self)
        out.target_cross = self.target_cross + cross if track else None
        if drop:  # fewer or other samples: the fallback is decided again
            out.fallback_declined = False
        out.samples = np.vstack([self.samples[drop:], scaled])
        out.features_t = None
        out.normal_gram = gram
        grown = max_landmarks is not None and out._add_landmarks(out.samples.shape[0] - scaled.shape[0], max_landmarks)
        if grown or (targets is not None and out.target_cross is None):  # one pass over the samples, as at the fit
            out.normal_gram, out.target_cross = _normal_equations(self.kernel, out.samples, out.centres, out.whitening, targets)
        out.cholesky = scipy.linalg.cho_factor(out.normal_gram + self.regularization * np.eye(out.normal_gram.shape[0]), lower=True, check_finite=False)
        return out

    def _add_landmarks(self, first: int, max_landmarks: int) -> bool:
        """Make samples ``first:`` landmarks by the rule of :meth:`extended` (in place, on a fresh copy); whether any was added.

        The caller forms ``B^T B`` again on the grown features.
        """
        floor = _EXACT_TOLERANCE * float(np.max(self.kernel.evaluate_diag(self.samples), initial=0.0))
        grown = False
        while self.n_features < max_landmarks:
            candidates = self.samples[first:]
            projected = self.kernel.evaluate(candidates, self.centres) @ self.whitening  # l_i = T^T k_p(z_i)
            residual = self.kernel.evaluate_diag(candidates) - np.einsum("ij,ij->i", projected, projected)
            i = int(np.argmax(residual))
            if residual[i] <= floor:
                break
            d = np.sqrt(residual[i])
            # T' = [[T, -T l / d], [0, 1 / d]] keeps T' T'^T = K_p'p'^{-1}
            T = self.whitening
            self.whitening = np.block([[T, -(T @ projected[i])[:, None] / d], [np.zeros((1, T.shape[1])), np.full((1, 1), 1.0 / d)]])
            self.centres = np.vstack([self.centres, candidates[i : i + 1]])
            self.landmark_rows = np.append(self.landmark_rows, first + i)
            self.n_features += 1
            grown = True
        return grown

    def to_arrays(self) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
        """Metadata and arrays of the fitted system (:mod:`pikempc.embedding.persistence`); the kernel is the embedding's."""
        arrays = {"samples": self.samples, "landmark_rows": self.landmark_rows, "centres": self.centres, "whitening": self.whitening}
        for name in ("features_t", "target_cross"):
            if getattr(self, name) is not None:
                arrays[name] = getattr(self, name)
        state = {"regularization": self.regularization, "fallback_declined": bool(getattr(self, "fallback_declined", False))}
        return state, {**arrays, "normal_gram": self.normal_gram, "cholesky": self.cholesky[0]}

    @classmethod
    def from_arrays(cls, meta: dict[str, Any], arrays: dict[str, np.ndarray], *, kernel: Kernel, feature_scale: np.ndarray) -> "LowRankRepresentation":
        """The system :meth:`to_arrays` gave, without refitting it (the landmarks and factors as stored)."""
        out = cls.__new__(cls)
        out.kernel, out.feature_scale, out.regularization = kernel, feature_scale, float(meta["regularization"])
        out.samples, out.landmark_rows, out.centres = arrays["samples"], arrays["landmark_rows"], arrays["centres"]
        out.whitening, out.normal_gram, out.cholesky = arrays["whitening"], arrays["normal_gram"], (arrays["cholesky"], True)
        out.features_t, out.target_cross = arrays.get("features_t"), arrays.get("target_cross")
        out.fallback_declined = bool(meta.get("fallback_declined", False))
        out.n_features = int(out.centres.shape[0])
        r = out.whitening.shape[1]
        if out.whitening.shape[0] != out.n_features or out.normal_gram.shape != (r, r) or out.cholesky[0].shape != (r, r):
            raise ValueError(f"inconsistent low-rank arrays: {out.n_features} landmarks, whitening {out.whitening.shape}, B^T B {out.normal_gram.shape}")
        return out

    # -- the Representation interface (features: CentredRepresentation, on the landmarks) -----
    def _cross(self, values: np.ndarray) -> np.ndarray:
        """``T^T K_pM values = B^T values`` (r', k) for values on the samples (M, k), block by block unless ``B`` is kept."""
        if self.features_t is not None:
            return self.features_t @ values
        out = np.zeros((self.whitening.shape[1], values.shape[1]))
        for rows in _blocks(self.samples.shape[0]):
            out += self.whitening.T @ (self.kernel.evaluate(self.centres, self.samples[rows]) @ values[rows])
        return out

    def solve(self, values: np.ndarray) -> np.ndarray:
        column = values.ndim == 1
        v = values[:, None] if column else values
        weights = self.whitening @ scipy.linalg.cho_solve(self.cholesky, self._cross(v), check_finite=False)
        return weights[:, 0] if column else weights

    def sample_weights(self, features: np.ndarray) -> np.ndarray:
        inner = scipy.linalg.cho_solve(self.cholesky, self.whitening.T @ features.T, check_finite=False)  # (r', n)
        if self.features_t is not None:
            return inner.T @ self.features_t
        out = np.empty((features.shape[0], self.samples.shape[0]))
        for rows in _blocks(self.samples.shape[0]):
            out[:, rows] = (self.kernel.evaluate(self.samples[rows], self.centres) @ (self.whitening @ inner)).T
        return out

    def support_quadratic(self) -> np.ndarray:
        """``Q = T [I - lambda (B^T B + lambda I)^{-1}] T^T``: the support is ``phi^T Q phi / k(z, z)`` (r, r)."""
        inverse = scipy.linalg.cho_solve(self.cholesky, np.eye(self.whitening.shape[1]), check_finite=False)
        middle = np.eye(inverse.shape[0]) - self.regularization * inverse
        Q = self.whitening @ middle @ self.whitening.T
        return 0.5 * (Q + Q.T)

    def support(self, Z: np.ndarray) -> np.ndarray:
        """The exact support of the low-rank regression (its posterior variance on the Nystroem kernel)."""
        phi = self.features(Z)
        explained = np.einsum("ij,ij->i", phi @ self.support_quadratic(), phi)
        prior = self.prior_variance(Z)
        return np.clip(np.divide(explained, prior, out=np.zeros_like(explained), where=prior > 0), 0.0, 1.0)


def low_rank_loo(kernel: Kernel, samples: np.ndarray, landmarks: np.ndarray, targets: np.ndarray, regularizations: np.ndarray, *, whitening: np.ndarray | None = None) -> np.ndarray:
    r"""Mean squared leave-one-out error over lambda of the regression on the Nystroem kernel of ``landmarks``.

    The smoother is ``H = B (B^T B + lambda I)^{-1} B^T`` (module notes); with ``B^T B = W diag(s) W^T``
    and ``U = B W diag(s)^{-1/2}``, ``diag(I - H) = 1 - (U * U) h`` and the residuals are
    ``T - U (h * U^T T)``, ``h = s / (s + lambda)``. Two passes over the samples in blocks:
    O(M r^2) time, O(r^2 + CHUNK_ROWS r) memory besides the data. Same normalisation as
    :func:`~pikempc.loo_errors`. ``whitening``: a ``T`` with ``T T^T = K_pp^{-1}`` (default: from
    the eigendecomposition of ``K_pp``).
    """
    T = _whitening(kernel, landmarks) if whitening is None else whitening
    gram, cross = _normal_equations(kernel, samples, landmarks, T, targets)
    s, W = scipy.linalg.eigh(gram, check_finite=False, driver="evd")
    keep = s > 1e-10 * max(float(s[-1]), 0.0)
    s, rotate = s[keep], T @ (W[:, keep] / np.sqrt(s[keep]))  # U = k(samples, landmarks) @ rotate
    h = s[:, None] / (s[:, None] + np.asarray(regularizations, dtype=np.float64)[None, :])  # (r'', n_lambdas)
    projected = (W[:, keep] / np.sqrt(s)).T @ cross  # U^T targets, (r'', n_outputs)
    total = np.zeros(h.shape[1])
    for rows in _blocks(samples.shape[0]):
        U = kernel.evaluate(samples[rows], landmarks) @ rotate
        leverage = 1.0 - (U * U) @ h  # (c, n_lambdas)
        for k in range(h.shape[1]):
            residuals = targets[rows] - U @ (h[:, k : k + 1] * projected)
            total[k] += np.sum(np.sum(residuals**2, axis=1) / leverage[:, k] ** 2)
    return total / targets.size
