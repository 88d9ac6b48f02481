r"""How a fitted embedding represents its feature space: the one seam between the estimator and its consumers.

A representation maps a query ``(x, u)`` to a feature vector ``K(x, u)`` of ``n_features``
entries and values on the samples (e.g. a cost ``c(y_i)``) to feature weights ``a``, so that
every embedded quantity is ``a^T K(x, u)``. :class:`ExactRepresentation` is the regularised
Gram system (``K`` over the samples, ``a = (G + lambda I)^{-1} c`` through one Cholesky
factor); :class:`EmptyRepresentation` is the no-data case (no features: the embedding is its
prior). Consumers size everything by :attr:`Representation.n_features`.
"""

from __future__ import annotations

import copy
from abc import ABC, abstractmethod
from collections.abc import Callable, Sequence
from typing import Any

import casadi as ca
import numpy as np
import scipy.linalg

from ..base.errors import NonFiniteError, SingularGramError
from ..base.symbolic_arrays import SymbolicArrays, relabelled, subset
from ..blocks.kernels import Kernel, ProductKernel, _as_gaussian
from .cholesky import CholeskyFactor
from .selection import LeaveOneOutResult, select_by_loo

__all__ = [
    "Representation", "CentredRepresentation", "ExactRepresentation", "EmptyRepresentation", "ActionFeatures", "product_action_features",
    "check_finite", "prefixed", "unprefixed",
]


class Representation(ABC):
    """Features of queries and feature weights of sample values.

    Queries are raw joint inputs ``[x, u]`` (rows), unscaled: the representation applies the
    embedding's feature scaling itself.
    """

    n_features: int

    @abstractmethod
    def features(self, Z: np.ndarray) -> np.ndarray:
        """``K`` for every row of ``Z`` (n, n_states + n_inputs): shape (n, n_features)."""

    @abstractmethod
    def symbolic_features(self, z: Any, arrays: Any = None) -> Any:
        """``K(z)`` for a CasADi column ``z = [x; u]``: a column of shape (n_features, 1); with ``arrays``
        (CasADi forms of :meth:`symbolic_arrays` by name, rows possibly padded) of their shape."""

    def symbolic_arrays(self) -> SymbolicArrays | None:
        """The numeric arrays of :meth:`symbolic_features` (the features' rows labelled ``"features"``),
        None when the kernel has no such form (:meth:`~pikempc.blocks.Kernel.symbolic_arrays`)."""
        return None

    @abstractmethod
    def solve(self, values: np.ndarray) -> np.ndarray:
        """Feature weights of values on the samples: (n_samples,) or (n_samples, k) -> (n_features,) or (n_features, k)."""

    def coefficients(self, targets: np.ndarray) -> np.ndarray:
        """The feature weights of the regression targets of the fit (and updates): ``solve(targets)``,
        unless the representation keeps a more consistent form of them."""
        return self.solve(targets)

    @abstractmethod
    def sample_weights(self, features: np.ndarray) -> np.ndarray:
        """``beta = W K`` over the samples for feature rows (n, n_features): shape (n, n_samples)."""

    @abstractmethod
    def action_features(self, n_states: int, actions: np.ndarray) -> "ActionFeatures":
        """The factored features of the state/input product over a fixed action set."""

    def to_arrays(self) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
        """The fitted state as JSON metadata and named arrays, so that :meth:`from_arrays` rebuilds it
        bit-identically without refitting (:mod:`pikempc.embedding.persistence`). The kernel and the
        feature scale are the embedding's, not stored here."""
        raise NotImplementedError(f"{type(self).__name__} defines no to_arrays(): it cannot be saved")

    def prior_variance(self, Z: np.ndarray) -> np.ndarray:
        """``k(z, z)`` of the joint kernel for every row of ``Z`` (n, n_states + n_inputs): shape (n,)."""
        raise NotImplementedError(f"{type(self).__name__} does not define the kernel's prior variance k(z, z)")

    def support(self, Z: np.ndarray) -> np.ndarray:
        r"""Data support ``s(z) = K(z)^T (G + lambda I)^{-1} K(z) / k(z, z)`` in [0, 1] for every row of ``Z``: shape (n,).

        One minus the kernel ridge posterior variance over the prior variance: near 1 where the
        samples pin the regression down, near 0 far from them (where the embedding is its prior).
        Clipped to [0, 1] against rounding; 0 where ``k(z, z) = 0``.
        """
        features = self.features(Z)
        if features.shape[1] == 0:
            return np.zeros(features.shape[0])
        explained = np.einsum("ij,ij->i", features, self.sample_weights(features))
        prior = self.prior_variance(Z)
        ratio = np.divide(explained, prior, out=np.zeros_like(explained), where=prior > 0)
        return np.clip(ratio, 0.0, 1.0)


class ActionFeatures:
    r"""``R(x)_{ij} = k(x_i, x)\, l(u_i, a_j)`` over a fixed action set, with ``L(U, A)`` computed once.

    :meth:`contract` gives ``R(x)^T a`` (shape (P,)) in O(n_features P) without forming ``R``.
    With a ``shrinkage`` (a callable of the state giving one factor per action, shape (P,)),
    every action's features are multiplied by its factor (see :mod:`pikempc.embedding.fallback`).
    """

    def __init__(
        self, state_kernel: Kernel | None, state_centres: np.ndarray, state_scale: np.ndarray, input_gram: np.ndarray,
        shrinkage: Callable[[np.ndarray], np.ndarray] | None = None,
    ) -> None:
        self._state_kernel = state_kernel
        self._state_centres = state_centres
        self._state_scale = state_scale
        #: ``L(U, A)``, shape (n_features, P).
        self.input_gram = input_gram
        self._input_gram_t = np.ascontiguousarray(input_gram.T)  # (P, n_features): the matrix products below read rows
        self.shrinkage = shrinkage

    def shrunk(self, shrinkage: Callable[[np.ndarray], np.ndarray]) -> "ActionFeatures":
        """These features with every action's multiplied by ``shrinkage(x)`` (shape (P,))."""
        return ActionFeatures(self._state_kernel, self._state_centres, self._state_scale, self.input_gram, shrinkage)

    def _state_column(self, x: np.ndarray) -> np.ndarray:
        return self._state_kernel.evaluate((x / self._state_scale)[None, :], self._state_centres)[0]

    def contract(self, x: np.ndarray, weights: np.ndarray) -> np.ndarray:
        """``R(x)^T weights`` for a state (n_states,) and feature weights (n_features,) or (n_features, k):
        shape (P,) or (P, k)."""
        if self._state_kernel is None:
            return np.zeros((self.input_gram.shape[1],) + weights.shape[1:])
        k = self._state_column(x)
        if weights.ndim == 1:
            out = (weights * k) @ self.input_gram
            return out if self.shrinkage is None else out * self.shrinkage(x)
        out = self._input_gram_t @ (k[:, None] * weights)
        return out if self.shrinkage is None else out * self.shrinkage(x)[:, None]

    def matrix(self, x: np.ndarray) -> np.ndarray:
        """``R(x)^T``: the feature rows of the P actions at state ``x``, shape (P, n_features)."""
        if self._state_kernel is None:
            return np.zeros((self.input_gram.shape[1], 0))
        out = self._input_gram_t * self._state_column(x)
        return out if self.shrinkage is None else out * self.shrinkage(x)[:, None]


class CentredRepresentation(Representation):
    """Features ``K(z)_i = k(c_i, z / feature_scale)`` on centres ``c_i`` (scaled): the samples, or landmarks among them.

    Subclasses set ``kernel``, ``centres`` (n_features, d) and ``feature_scale`` (d,).
    """

    kernel: Kernel
    centres: np.ndarray
    feature_scale: np.ndarray

    def extended(self, Z: np.ndarray, drop: int = 0, max_landmarks: int | None = None) -> "CentredRepresentation":
        """This system without its ``drop`` oldest samples and with the raw queries ``Z`` (n, d) appended
        (a low-rank system may add landmarks up to ``max_landmarks``)."""
        raise NotImplementedError(f"{type(self).__name__} cannot be extended")

    def extended_solution(
        self, Z: np.ndarray, drop: int, targets: np.ndarray, coef: np.ndarray, max_landmarks: int | None = None, dropped: np.ndarray | None = None
    ) -> tuple["CentredRepresentation", np.ndarray]:
        """:meth:`extended` and the new system's :meth:`coefficients` (``targets``: all its samples'; ``coef``: this system's;
        ``dropped``: the targets of the ``drop`` forgotten samples, for systems that keep a form of them)."""
        out = self.extended(Z, drop, max_landmarks)
        return out, out.coefficients(targets)

    def features(self, Z: np.ndarray) -> np.ndarray:
        with np.errstate(over="ignore", invalid="ignore"):
            features = self.kernel.evaluate(Z / self.feature_scale, self.centres)
        check_finite(features, "feature vectors K(x, u)", Z, self.kernel)
        return features

    def symbolic_features(self, z: Any, arrays: Any = None) -> Any:
        z = z / ca.DM(self.feature_scale)
        if arrays is None:
            return self.kernel.symbolic(self.centres, z)
        return self.kernel.symbolic_from(subset("features", arrays), z)

    def symbolic_arrays(self) -> SymbolicArrays | None:
        arrays = self.kernel.symbolic_arrays(self.centres)
        return None if arrays is None else relabelled("features", arrays, {"centres": "features"})

    def gaussian_length_scales(self) -> np.ndarray | None:
        """The kernel's per-dimension length scales on the scaled inputs when it is one Gaussian (a product
        of Gaussians fused), else None: then ``K(z)_i = exp(c_i^T v - |v|^2 / 2 + b_i)``, ``v = (z / feature_scale
        - origin) / ell``, with :meth:`symbolic_arrays` ``scaled`` (c), ``bias`` (b) and ``origin``."""
        d = self.centres.shape[1]
        gauss = _as_gaussian(self.kernel, d)
        return None if gauss is None else gauss.length_scales(d)

    def prior_variance(self, Z: np.ndarray) -> np.ndarray:
        return self.kernel.evaluate_diag(Z / self.feature_scale)

    def action_features(self, n_states: int, actions: np.ndarray) -> ActionFeatures:
        return product_action_features(self.kernel, self.centres, self.feature_scale, n_states, actions)


class ExactRepresentation(CentredRepresentation):
    """The regularised Gram system of the samples: ``W = (G + lambda I)^{-1}``, factored once.

    Parameters
    ----------
    kernel : Kernel
        The joint kernel on scaled ``[x, u]``.
    centres : ndarray of shape (M, d)
        The scaled sample inputs ``Z / feature_scale``.
    feature_scale : ndarray of shape (d,)
    regularization : float
        lambda, added unscaled.
    """

    def __init__(self, kernel: Kernel, centres: np.ndarray, feature_scale: np.ndarray, regularization: float) -> None:
        self.kernel, self.centres, self.feature_scale = kernel, centres, feature_scale
        self.samples = centres  # the scaled sample inputs (here also the centres of the features)
        self.regularization = float(regularization)
        self.n_features = int(centres.shape[0])
        self.cholesky = CholeskyFactor.from_lapack(self._factor())

    def _factor(self) -> tuple[np.ndarray, bool]:
        M, lam = self.n_features, self.regularization
        with np.errstate(over="ignore", invalid="ignore"):
            gram = self.kernel.gram(self.centres)
        check_finite(gram, "Gram matrix", self.centres * self.feature_scale, self.kernel)
        gram.flat[:: M + 1] += lam
        try:
            # gram.T is the same (symmetric) matrix in Fortran order: LAPACK factors it in place
            return scipy.linalg.cho_factor(gram.T, lower=True, overwrite_a=True, check_finite=False)
        except np.linalg.LinAlgError:
            suggestion = max(10.0 * lam, 1e-8)
            raise SingularGramError(
                f"the regularised Gram matrix G + lambda I is not numerically positive definite for "
                f"regularization={lam:g} ({M} samples, kernel {self.kernel!r}); try "
                f"regularization >= {suggestion:g}, remove duplicate samples, or use regularization='loo'"
            ) from None

    def extended(self, Z: np.ndarray, drop: int = 0, max_landmarks: int | None = None) -> "ExactRepresentation":
        """This system without its ``drop`` oldest samples and with the raw queries ``Z`` (n, d) appended.

        The Cholesky factor is downdated (O(drop M^2)) and extended in place (O(M^2 n)), not recomputed.
        """
        return self._extended(Z, drop)[0]

    def extended_solution(
        self, Z: np.ndarray, drop: int, targets: np.ndarray, coef: np.ndarray, max_landmarks: int | None = None, dropped: np.ndarray | None = None
    ) -> tuple["ExactRepresentation", np.ndarray]:
        """:meth:`extended` and the new system's ``solve(targets)``, from this one's ``coef = solve(targets[:M])``.

        Without a drop, by the bordered system: with ``C`` the new samples' kernel columns and
        ``S = L22 L22^T`` the Schur complement of the appended factor,
        ``x2 = S^{-1} (t2 - C^T coef)`` and ``x1 = coef - A^{-1} C x2``, where
        ``A^{-1} C = L^{-T} L21^T`` reuses the appended rows: two triangular passes over the
        factor in all (a full solve of ``targets`` would take two per target column).
        """
        if drop:
            out = self._extended(Z, drop)[0]
            return out, out.solve(targets)
        out, cross = self._extended(Z, 0)
        m = self.n_features
        lower = out.cholesky.lower()
        x2 = scipy.linalg.cho_solve((np.array(lower[m:, m:]), True), targets[m:] - cross.T @ coef, check_finite=False)
        x1 = coef - self.cholesky.solve_transposed(np.ascontiguousarray(lower[m:, :m].T)) @ x2
        return out, np.concatenate([x1, x2])

    def _extended(self, Z: np.ndarray, drop: int) -> tuple["ExactRepresentation", np.ndarray]:
        scaled = Z / self.feature_scale
        factor, centres = self.cholesky, self.centres
        if drop:
            factor, centres = factor.without_leading(drop), centres[drop:]
        with np.errstate(over="ignore", invalid="ignore"):
            cross, corner = self.kernel.evaluate(centres, scaled), self.kernel.gram(scaled)
        check_finite(cross, "kernel values of the new samples", Z, self.kernel)
        corner.flat[:: corner.shape[0] + 1] += self.regularization
        try:
            factor = factor.appended(cross, corner)
        except np.linalg.LinAlgError:
            raise SingularGramError(
                f"update: the regularised Gram matrix with the new samples is not numerically positive definite "
                f"(regularization={self.regularization:g}; duplicate samples?)"
            ) from None
        out = copy.copy(self)
        if drop:  # fewer or other samples: the fallback is decided again
            out.fallback_declined = False
        out.centres = out.samples = np.vstack([centres, scaled])
        out.n_features, out.cholesky = int(out.centres.shape[0]), factor
        return out, cross

    def to_arrays(self) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
        """Metadata and arrays of the fitted system (:mod:`pikempc.embedding.persistence`); the kernel is the embedding's."""
        meta, arrays = self.cholesky.to_arrays()
        state = {"regularization": self.regularization, "cholesky": meta, "fallback_declined": bool(getattr(self, "fallback_declined", False))}
        return state, {"centres": self.centres, **prefixed("cholesky", arrays)}

    @classmethod
    def from_arrays(cls, meta: dict[str, Any], arrays: dict[str, np.ndarray], *, kernel: Kernel, feature_scale: np.ndarray) -> "ExactRepresentation":
        """The system :meth:`to_arrays` gave, without refactoring it."""
        out = cls.__new__(cls)
        out.kernel, out.feature_scale = kernel, feature_scale
        out.centres = out.samples = arrays["centres"]
        out.regularization = float(meta["regularization"])
        out.n_features = int(out.centres.shape[0])
        out.cholesky = CholeskyFactor.from_arrays(meta["cholesky"], unprefixed("cholesky", arrays))
        out.fallback_declined = bool(meta.get("fallback_declined", False))
        if out.cholesky.size != out.n_features:
            raise ValueError(f"the Cholesky factor has {out.cholesky.size} rows for {out.n_features} samples")
        return out

    @staticmethod
    def leave_one_out(
        kernel_for: Callable[[Any], Kernel], centres: np.ndarray, targets: np.ndarray, length_scales: Sequence[Any], regularizations: np.ndarray
    ) -> LeaveOneOutResult:
        """Closed-form leave-one-out over a (length scale, lambda) grid of this system (:func:`select_by_loo`).

        ``kernel_for(length_scale)`` gives the joint kernel of a grid point (``None``: the given one).
        """
        return select_by_loo(lambda ell: kernel_for(ell).gram(centres), targets, length_scales, regularizations)

    def solve(self, values: np.ndarray) -> np.ndarray:
        return self.cholesky.solve(values)

    def sample_weights(self, features: np.ndarray) -> np.ndarray:
        return self.solve(features.T).T

class EmptyRepresentation(Representation):
    """No samples: no features, every embedded quantity is its prior term alone."""

    n_features = 0

    def features(self, Z: np.ndarray) -> np.ndarray:
        return np.zeros((Z.shape[0], 0))

    def symbolic_features(self, z: Any, arrays: Any = None) -> Any:
        return ca.DM(0, 1)

    def symbolic_arrays(self) -> SymbolicArrays:
        return {}

    def solve(self, values: np.ndarray) -> np.ndarray:
        return np.zeros_like(values)

    def sample_weights(self, features: np.ndarray) -> np.ndarray:
        return np.zeros((features.shape[0], 0))

    def support(self, Z: np.ndarray) -> np.ndarray:
        return np.zeros(Z.shape[0])

    def to_arrays(self) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
        return {}, {}

    @classmethod
    def from_arrays(cls, meta: dict[str, Any], arrays: dict[str, np.ndarray], **_: Any) -> "EmptyRepresentation":
        return cls()

    def action_features(self, n_states: int, actions: np.ndarray) -> ActionFeatures:
        return ActionFeatures(None, np.zeros((0, n_states)), np.ones(n_states), np.zeros((0, actions.shape[0])))


def product_action_features(kernel: Kernel, centres: np.ndarray, scale: np.ndarray, n_states: int, actions: np.ndarray) -> ActionFeatures:
    """The :class:`ActionFeatures` of a product kernel with scaled ``centres`` (n_features, d) over raw ``actions`` (P, n_inputs)."""
    if not isinstance(kernel, ProductKernel):
        raise TypeError(f"action features need a product of a state and an input kernel, got {kernel!r}")
    input_gram = kernel.second(centres[:, n_states:], actions / scale[n_states:])
    return ActionFeatures(kernel.first, np.ascontiguousarray(centres[:, :n_states]), scale[:n_states], input_gram)


def prefixed(prefix: str, arrays: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """``arrays`` under ``prefix/`` (a part's arrays inside its owner's, for ``to_arrays``)."""
    return {f"{prefix}/{name}": value for name, value in arrays.items()}


def unprefixed(prefix: str, arrays: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """The arrays of ``arrays`` under ``prefix/``, without it (for ``from_arrays``)."""
    return subset(prefix, arrays, separator="/")


def check_finite(values: np.ndarray, what: str, Z: np.ndarray, kernel: Kernel) -> None:
    """Raise NonFiniteError (overflow, e.g. inputs of magnitude 1e160) unless every entry is finite."""
    if np.all(np.isfinite(values)):
        return
    biggest = float(np.max(np.abs(Z))) if Z.size else 0.0
    raise NonFiniteError(
        f"non-finite entries in the {what} of kernel {kernel!r} (numerical overflow; the largest |x|, |u| "
        f"is {biggest:.3g}): rescale X and U (e.g. to unit magnitude), or fit with standardize=True"
    )
