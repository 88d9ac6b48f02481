"""Kernels evaluated on numpy arrays (Gram matrices) and on CasADi symbols, by the same object."""

from __future__ import annotations

from abc import ABC, abstractmethod
from typing import Any

import casadi as ca
import numpy as np

from ..base.errors import ValidationError
from ..base.validation import as_samples, check_positive

__all__ = ["Kernel", "GaussianKernel", "ProductKernel"]

# Below this many (n_a * n_b * d) entries a cross-Gram is computed from explicit differences
# (exact, and cheaper for a handful of query points); above it through one matrix product.
_DIRECT_LIMIT = 1 << 16


class Kernel(ABC):
    """A positive-definite kernel on R^d.

    Numeric evaluation takes arrays of shape (n_samples, d) (samples are rows);
    symbolic evaluation takes numeric centres and one CasADi column vector.
    """

    def __call__(self, a: np.ndarray, b: np.ndarray | None = None) -> np.ndarray:
        """Cross-Gram matrix ``k(a_i, b_j)`` of shape (n_a, n_b); ``b=None`` gives the Gram of ``a``."""
        a = as_samples(a, "a")
        return self.evaluate(a, None if b is None else as_samples(b, "b", n_dim=a.shape[1]))

    @abstractmethod
    def evaluate(self, a: np.ndarray, b: np.ndarray | None = None) -> np.ndarray:
        """Like calling the kernel, without validation: ``a``, ``b`` are finite float arrays (n, d).

        For hot paths whose arrays are already checked (an embedding's own samples).
        """

    @abstractmethod
    def symbolic(self, centres: np.ndarray, z: Any) -> Any:
        """Column ``k(centres_i, z)`` of shape (n_centres, 1) for a CasADi column ``z`` (SX or MX)."""

    def gram(self, a: np.ndarray) -> np.ndarray:
        """Gram matrix of ``a``, shape (n, n): symmetric (to rounding) and positive semi-definite."""
        return self(a)


class GaussianKernel(Kernel):
    """Gaussian (RBF) kernel ``exp(-||(a - b) / ell||^2 / 2)``.

    Parameters
    ----------
    length_scale : float or array_like of shape (d,)
        The bandwidth sigma, one for all dimensions or one per dimension.

    Examples
    --------
    >>> import numpy as np
    >>> k = GaussianKernel(0.5)
    >>> k(np.zeros((1, 2)), np.ones((1, 2))).round(4)
    array([[0.0183]])
    """

    def __init__(self, length_scale: float | np.ndarray = 1.0) -> None:
        self.length_scale = check_positive(length_scale, "length_scale")
        if self.length_scale.ndim > 1:
            raise ValidationError(
                f"length_scale: expected a scalar or a 1-D array, got shape {self.length_scale.shape}"
            )

    def __repr__(self) -> str:
        ell = self.length_scale
        return f"GaussianKernel(length_scale={ell.item() if ell.ndim == 0 else ell.tolist()})"

    def length_scales(self, d: int) -> np.ndarray:
        """The length scale of each of ``d`` dimensions, shape (d,)."""
        ell = self.length_scale
        if ell.ndim == 1 and ell.shape[0] != d:
            raise ValidationError(f"length_scale: expected {d} entries (one per dimension), got {ell.shape[0]}")
        return np.broadcast_to(ell, (d,))

    def evaluate(self, a: np.ndarray, b: np.ndarray | None = None) -> np.ndarray:
        b = a if b is None else b
        if b is not a and a.shape[0] * b.shape[0] * a.shape[1] <= _DIRECT_LIMIT:
            # few queries (e.g. one state against the samples): exact squared distances
            diff = (a[:, None, :] - b[None, :, :]) / self.length_scales(a.shape[1])
            return np.exp(-0.5 * np.einsum("ijk,ijk->ij", diff, diff))
        # Centre both sets (the kernel is translation invariant) so that the norm expansion
        # below does not cancel catastrophically for points far from the origin.
        centre = a.mean(axis=0) if a.shape[0] else 0.0
        ell = self.length_scales(a.shape[1])
        sa = (a - centre) / ell
        sb = sa if b is a else (b - centre) / ell
        na = np.einsum("ij,ij->i", sa, sa)
        nb = na if sb is sa else np.einsum("ij,ij->i", sb, sb)
        # One matrix product gives ||a_i||^2 + ||b_j||^2 - 2 a_i.b_j: no (n_a, n_b, d) temporary
        # and a single (n_a, n_b) buffer, transformed in place.
        left = np.column_stack([sa, na, np.ones_like(na)])
        right = np.column_stack([-2.0 * sb, np.ones_like(nb), nb])
        out = left @ right.T
        np.maximum(out, 0.0, out=out)
        out *= -0.5
        return np.exp(out, out=out)

    def symbolic(self, centres: np.ndarray, z: Any) -> Any:
        centres = as_samples(centres, "centres")
        n, d = centres.shape
        if z.shape != (d, 1):
            raise ValidationError(f"z: expected a CasADi column of shape ({d}, 1), got {z.shape}")
        ell = self.length_scales(d)
        scaled_centres = ca.DM(np.ascontiguousarray((centres / ell).T))  # (d, n)
        scaled_z = z / ca.DM(ell)
        diff = scaled_centres - ca.repmat(scaled_z, 1, n)
        return ca.exp(-0.5 * ca.sum1(diff**2)).T


class ProductKernel(Kernel):
    """Product ``k(a[:split], b[:split]) * l(a[split:], b[split:])`` of a state and an input kernel.

    Parameters
    ----------
    first, second : Kernel
        Kernels on the leading ``split`` columns and on the remaining ones.
    split : int
        Number of leading columns handled by ``first``.
    """

    def __init__(self, first: Kernel, second: Kernel, split: int) -> None:
        if not isinstance(first, Kernel) or not isinstance(second, Kernel):
            raise TypeError(f"first, second: expected Kernel instances, got {type(first).__name__}, {type(second).__name__}")
        if int(split) != split or split < 1:
            raise ValidationError(f"split: expected a positive integer, got {split!r}")
        self.first, self.second, self.split = first, second, int(split)
        self._joint: dict[int, GaussianKernel | None] = {}

    def __repr__(self) -> str:
        return f"ProductKernel({self.first!r}, {self.second!r}, split={self.split})"

    def _joint_gaussian(self, d: int) -> GaussianKernel | None:
        """Both factors Gaussian: their product is one Gaussian with per-dimension scales (cached per d)."""
        if d not in self._joint:
            joint = None
            if isinstance(self.first, GaussianKernel) and isinstance(self.second, GaussianKernel):
                first = np.broadcast_to(self.first.length_scale, (self.split,))
                second = np.broadcast_to(self.second.length_scale, (d - self.split,))
                joint = GaussianKernel(np.concatenate([first, second]))
            self._joint[d] = joint
        return self._joint[d]

    def evaluate(self, a: np.ndarray, b: np.ndarray | None = None) -> np.ndarray:
        joint = self._joint_gaussian(a.shape[1])
        if joint is not None:  # one pass over the (n_a, n_b) output instead of three
            return joint.evaluate(a, b)
        s = self.split
        b = a if b is None else b
        out = self.first.evaluate(a[:, :s], b[:, :s])
        out *= self.second.evaluate(a[:, s:], b[:, s:])
        return out

    def symbolic(self, centres: np.ndarray, z: Any) -> Any:
        centres = as_samples(centres, "centres")
        s = self.split
        return self.first.symbolic(centres[:, :s], z[:s]) * self.second.symbolic(centres[:, s:], z[s:])
