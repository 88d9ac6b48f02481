r"""Falling back to the prior away from the data: the correction shrunk by the data support.

A physics-informed embedding is its prior plus a correction ``a^T K(x, u)``. A kernel wide enough
to fit the residuals well (as leave-one-out often selects) also extrapolates that correction far
outside the data, where it can be worse than no correction at all. :class:`FallbackRepresentation`
multiplies every feature vector by the data support ``s(z)`` in [0, 1]: every embedded quantity
becomes ``prior term + s(z) (correction)``, i.e. the embedded residual distribution mixed with a
point mass at zero residual (the prior) in the proportion ``1 - s(z)``. Near dense samples
``s`` is close to 1 (exactly 1 at a sample as lambda -> 0); far from them ``s -> 0``.

The support is computed on landmarks (:class:`LandmarkSupport`): the pivots of a greedy pivoted
Cholesky factorisation of the Gram matrix (:func:`~pikempc.embedding.landmarks.pivoted_cholesky`,
which never forms it), stopped when the largest residual diagonal falls below :data:`TOLERANCE`
times the largest ``k(z, z)``. Near the samples it is within about :data:`TOLERANCE` of the exact
support (``KernelEmbedding.support``); away from the landmarks it is lower (the Nystroem kernel's
variance is below ``k(z, z)``), so the fallback sets in sooner. With ``r`` landmarks a query costs
O(r^2) (not O(M^2)), an action set O(r^2 P) per step, a symbolic evaluation r kernel terms and an
r x r quadratic form.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import casadi as ca
import numpy as np
import scipy.linalg

from ..base.errors import ValidationError
from ..base.memo import LastState
from ..base.symbolic_arrays import SymbolicArray, SymbolicArrays, relabelled, subset
from ..blocks.kernels import Kernel, ProductKernel, _as_gaussian
from .landmarks import pivoted_cholesky, sample_pool
from .representation import ActionFeatures, CentredRepresentation, ExactRepresentation, Representation

if TYPE_CHECKING:  # pragma: no cover
    from .low_rank import LowRankRepresentation

__all__ = ["TOLERANCE", "AUTO_MAX_RANK", "LandmarkSupport", "FallbackRepresentation", "check_fallback", "with_fallback"]

#: The pivoted Cholesky stops when every residual diagonal of the Gram is below this fraction of
#: its largest diagonal: the landmark support is then within about this of the exact one.
TOLERANCE = 1e-4
#: ``fallback="auto"`` shrinks only when at most this many landmarks reach :data:`TOLERANCE`.
#: A kernel that needs more is narrow against the spread of the samples: its correction already
#: vanishes within a few length scales of them, and the fallback would only cost time.
AUTO_MAX_RANK = 50
#: The support is computed on at most this many samples (a random subset of more: a lower,
#: so more cautious, support away from dense data).
SUPPORT_POOL = 20000
#: Largest P r^2 for which the support over an action set keeps its per-action tensors.
_TENSOR_ENTRIES = 4_000_000


def check_fallback(fallback: Any) -> None:
    """Raise ValidationError unless ``fallback`` is ``"auto"``, True or False."""
    if not (isinstance(fallback, bool) or (isinstance(fallback, str) and fallback == "auto")):
        raise ValidationError(f"fallback: expected 'auto', True or False, got {fallback!r}")


def with_fallback(base: "ExactRepresentation | LowRankRepresentation", fallback: bool | str) -> Representation:
    """``base`` shrunk by its landmark support as ``fallback`` asks (``"auto"``: at most :data:`AUTO_MAX_RANK` landmarks), else ``base``.

    When ``"auto"`` declines, ``base.fallback_declined`` is set: a system extended by more samples
    (without forgetting any) needs at least as many landmarks, so its updates skip the check.
    """
    if fallback is False or (fallback == "auto" and getattr(base, "fallback_declined", False)):
        return base
    centres = base.samples[sample_pool(base.samples.shape[0], SUPPORT_POOL)]
    support = LandmarkSupport.fit(base.kernel, centres, base.regularization, max_rank=AUTO_MAX_RANK if fallback == "auto" else None)
    if support is None:
        base.fallback_declined = True
        return base
    return FallbackRepresentation(base, support, base.feature_scale)


class LandmarkSupport:
    r"""The data support ``K^T (G + lambda I)^{-1} K / k(z, z)`` on r landmark samples (Nystroem).

    With the landmarks ``p``, ``L = chol(G_pp)`` and ``F = G_{:p} L^{-T}`` (so that
    ``G ~ F F^T``), ``s(z) = k_p(z)^T A k_p(z) / k(z, z)`` with
    ``A = L^{-T} F^T F (F^T F + lambda I)^{-1} L^{-1}``: the exact support of the rank-r
    (Nystroem) kernel, in [0, 1) and within about :data:`TOLERANCE` of the exact support.
    Build with :meth:`fit`.
    """

    def __init__(self, kernel: Kernel, landmarks: np.ndarray, quadratic: np.ndarray) -> None:
        self.kernel, self.landmarks, self.quadratic = kernel, landmarks, quadratic

    @classmethod
    def fit(cls, kernel: Kernel, centres: np.ndarray, regularization: float, max_rank: int | None = None) -> "LandmarkSupport | None":
        """The landmark support of scaled samples ``centres`` (M, d), or None if it needs more than ``max_rank`` landmarks."""
        factor, landmarks = pivoted_cholesky(kernel, centres, TOLERANCE, centres.shape[0] if max_rank is None else max_rank + 1)
        if max_rank is not None and landmarks.size > max_rank:
            return None
        chol = factor[landmarks, :]  # lower triangular: chol(G_pp)
        eigval, eigvec = np.linalg.eigh(factor.T @ factor)
        eigval = np.clip(eigval, 0.0, None)
        shrink = np.divide(eigval, eigval + regularization, out=np.zeros_like(eigval), where=eigval > 0)
        root = scipy.linalg.solve_triangular(chol, eigvec, lower=True, trans="T")  # L^{-T} Q
        quadratic = (root * shrink) @ root.T
        return cls(kernel, np.ascontiguousarray(centres[landmarks]), 0.5 * (quadratic + quadratic.T))

    @property
    def rank(self) -> int:
        """The number of landmarks r."""
        return int(self.landmarks.shape[0])

    def values(self, Zs: np.ndarray) -> np.ndarray:
        """The support at scaled queries ``Zs`` (n, d): shape (n,), in [0, 1]."""
        Kp = self.kernel.evaluate(Zs, self.landmarks)
        explained = np.einsum("ij,ij->i", Kp @ self.quadratic, Kp)
        prior = self.kernel.evaluate_diag(Zs)
        return np.clip(np.divide(explained, prior, out=np.zeros_like(explained), where=prior > 0), 0.0, 1.0)

    def symbolic(self, zs: Any, arrays: Any = None) -> Any:
        """The support at a scaled CasADi column ``zs`` (d, 1): a (1, 1) expression; with ``arrays``,
        from CasADi forms of :meth:`symbolic_arrays`."""
        if arrays is None:
            kp, quadratic = self.kernel.symbolic(self.landmarks, zs), ca.DM(self.quadratic)
        else:
            kp, quadratic = self.kernel.symbolic_from(subset("support", arrays), zs), arrays["support_quadratic"]
        return ca.bilin(quadratic, kp, kp) / self.kernel.symbolic_diag(zs)

    def symbolic_arrays(self) -> SymbolicArrays | None:
        """The arrays of :meth:`symbolic`: the kernel's on the landmarks (``support.<name>``) and the
        quadratic form (``support_quadratic``), both axes labelled ``"support"``; None without a kernel form."""
        arrays = self.kernel.symbolic_arrays(self.landmarks)
        if arrays is None:
            return None
        return {**relabelled("support", arrays, {"centres": "support"}), "support_quadratic": SymbolicArray(self.quadratic, "support", "support")}

    def at_actions(self, n_states: int, state_scale: np.ndarray, actions_scaled: np.ndarray) -> "ActionSupport":
        """The support over a fixed action set (scaled actions (P, n_inputs)), for a product kernel."""
        kernel = self.kernel
        if not isinstance(kernel, ProductKernel):
            raise TypeError(f"action features need a product of a state and an input kernel, got {kernel!r}")
        input_gram = kernel.second.evaluate(self.landmarks[:, n_states:], actions_scaled)
        return ActionSupport(kernel.first, self.landmarks[:, :n_states], state_scale, input_gram, kernel.second.evaluate_diag(actions_scaled), self.quadratic)


class ActionSupport:
    """The support of the P actions at a state: ``q_j = k(x_p, x) l(u_p, a_j)``, ``s_j = q_j^T A q_j / k``, O(r^2 P)."""

    def __init__(self, state_kernel: Kernel, state_landmarks: np.ndarray, state_scale: np.ndarray, input_gram: np.ndarray, input_diag: np.ndarray, quadratic: np.ndarray) -> None:
        self._state_kernel, self._state_landmarks, self._state_scale = state_kernel, np.ascontiguousarray(state_landmarks), state_scale
        self._input_gram, self._input_diag, self._quadratic = input_gram, input_diag, quadratic
        r, P = input_gram.shape
        # s_j = k^T (A o l_j l_j^T) k: with the P tensors A o l_j l_j^T precomputed (when small), one
        # (P, r^2) x (r^2,) product per step instead of an (r, r) x (r, P) one and its reductions
        self._tensor = None
        if P * r * r <= _TENSOR_ENTRIES:
            self._tensor = np.ascontiguousarray((quadratic[None] * (input_gram.T[:, :, None] * input_gram.T[:, None, :])).reshape(P, r * r))
        self._inverse_input_diag = np.divide(1.0, input_diag, out=np.zeros_like(input_diag), where=input_diag > 0)  # 0 where k = 0
        self._memo = LastState()

    def __call__(self, x: np.ndarray) -> np.ndarray:
        """The support of every action at state ``x`` (n_states,): shape (P,) (memoised for the last state)."""
        return self._memo(x, self._support_at)

    def _support_at(self, x: np.ndarray) -> np.ndarray:
        xs = (x / self._state_scale)[None, :]
        k = self._state_kernel.evaluate(xs, self._state_landmarks)[0]
        if self._tensor is not None:
            explained = self._tensor @ np.outer(k, k).ravel()
        else:
            q = k[:, None] * self._input_gram  # (r, P)
            explained = np.einsum("ij,ij->j", self._quadratic @ q, q)
        state_diag = float(self._state_kernel.evaluate_diag(xs)[0])
        s = explained * (self._inverse_input_diag / state_diag) if state_diag > 0 else np.zeros_like(explained)
        return np.clip(s, 0.0, 1.0, out=s)


class FallbackRepresentation(Representation):
    """A representation whose features are shrunk by the landmark support: ``K(z) s(z)``.

    Solves, sample weights of given features, the prior variance and the (exact) support are
    the wrapped representation's.
    """

    def __init__(self, base: Representation, support: LandmarkSupport, feature_scale: np.ndarray) -> None:
        self.base, self.landmark_support, self.feature_scale = base, support, feature_scale
        self.n_features = base.n_features
        #: The number of landmarks (reported as ``KernelEmbedding.fallback_rank_``).
        self.fallback_rank = support.rank

    def to_arrays(self) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
        """The landmark support's arrays (:mod:`pikempc.embedding.persistence`); the wrapped representation is stored beside them."""
        return {"fallback_rank": self.fallback_rank}, {"landmarks": self.landmark_support.landmarks, "quadratic": self.landmark_support.quadratic}

    @classmethod
    def from_arrays(
        cls, meta: dict[str, Any], arrays: dict[str, np.ndarray], *, kernel: Kernel, feature_scale: np.ndarray, base: Representation
    ) -> "FallbackRepresentation":
        """The representation :meth:`to_arrays` gave, around the (loaded) ``base``."""
        landmarks, quadratic = arrays["landmarks"], arrays["quadratic"]
        if quadratic.shape != (landmarks.shape[0],) * 2:
            raise ValueError(f"inconsistent fallback arrays: {landmarks.shape[0]} landmarks, quadratic form {quadratic.shape}")
        return cls(base, LandmarkSupport(kernel, landmarks, quadratic), feature_scale)

    def shrinkage(self, Z: np.ndarray) -> np.ndarray:
        """The factor ``s(z)`` of every row of raw queries ``Z`` (n, d): shape (n,)."""
        return self.landmark_support.values(Z / self.feature_scale)

    def features(self, Z: np.ndarray) -> np.ndarray:
        return self.base.features(Z) * self.shrinkage(Z)[:, None]

    def symbolic_features(self, z: Any, arrays: Any = None) -> Any:
        return self.base.symbolic_features(z, arrays) * self.landmark_support.symbolic(z / ca.DM(self.feature_scale), arrays)

    def symbolic_arrays(self) -> SymbolicArrays | None:
        base, support = self.base.symbolic_arrays(), self.landmark_support.symbolic_arrays()
        return None if base is None or support is None else {**base, **support}

    def gaussian_length_scales(self) -> np.ndarray | None:
        """The base's :meth:`~pikempc.embedding.representation.CentredRepresentation.gaussian_length_scales`
        when the support's kernel is the same Gaussian on the same scaled inputs, else None."""
        ell = self.base.gaussian_length_scales() if isinstance(self.base, CentredRepresentation) else None
        same = ell is not None and np.array_equal(self.base.feature_scale, self.feature_scale)
        support = _as_gaussian(self.landmark_support.kernel, ell.size) if same else None
        return ell if support is not None and np.array_equal(support.length_scales(ell.size), ell) else None

    def solve(self, values: np.ndarray) -> np.ndarray:
        return self.base.solve(values)

    def coefficients(self, targets: np.ndarray) -> np.ndarray:
        return self.base.coefficients(targets)

    def sample_weights(self, features: np.ndarray) -> np.ndarray:
        return self.base.sample_weights(features)

    def prior_variance(self, Z: np.ndarray) -> np.ndarray:
        return self.base.prior_variance(Z)

    def support(self, Z: np.ndarray) -> np.ndarray:
        return self.base.support(Z)

    def action_features(self, n_states: int, actions: np.ndarray) -> ActionFeatures:
        scale = self.feature_scale
        shrinkage = self.landmark_support.at_actions(n_states, scale[:n_states], actions / scale[n_states:])
        return self.base.action_features(n_states, actions).shrunk(shrinkage)
