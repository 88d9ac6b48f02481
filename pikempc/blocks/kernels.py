"""Kernels evaluated on numpy arrays (Gram matrices) and on CasADi symbols, by the same object.

:class:`GaussianKernel` and :class:`ProductKernel` are defined here; :class:`Kernel` (the
protocol) and :class:`Hyperparameter` live in :mod:`.kernel_base` and are importable from here.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import casadi as ca
import numpy as np

from ..base.errors import ShapeError, ValidationError
from ..base.symbolic_arrays import SymbolicArray, SymbolicArrays, as_constants, relabelled, subset
from ..base.validation import as_int, as_samples, check_positive
from .kernel_base import Hyperparameter, Kernel, reject_unknown

__all__ = ["Kernel", "Hyperparameter", "GaussianKernel", "ProductKernel"]

# Below this many (n_a * n_b * d) entries a cross-Gram is computed from explicit differences
# (exact, and cheaper for a handful of query points); above it through one matrix product.
_DIRECT_LIMIT = 1 << 16
# The symbolic fused Gaussian shifts its centres by their mean when that mean lies more than this
# many length scales from the origin (GaussianKernel.symbolic): the expansion's rounding grows with
# the square of that distance, and below it stays around 1e-13 relative.
_CENTRE_BEYOND = 10.0

#: Search bounds of a length scale (as scikit-learn's RBF kernel).
LENGTH_SCALE_BOUNDS = (1e-5, 1e5)


class GaussianKernel(Kernel):
    """Gaussian (RBF) kernel ``exp(-||(a - b) / ell||^2 / 2)``.

    Parameters
    ----------
    length_scale : float or array_like of shape (d,)
        The bandwidth sigma, one for all dimensions or one per dimension. Declared as the
        hyperparameter ``length_scale`` (bounds ``(1e-5, 1e5)``).

    Examples
    --------
    >>> import numpy as np
    >>> k = GaussianKernel(0.5)
    >>> k(np.zeros((1, 2)), np.ones((1, 2))).round(4)
    array([[0.0183]])
    >>> k.with_hyperparameters(length_scale=2.0)
    GaussianKernel(length_scale=2.0)
    """

    def __init__(self, length_scale: float | np.ndarray = 1.0) -> None:
        ell = np.array(check_positive(length_scale, "length_scale"), dtype=np.float64)
        if ell.ndim > 1:
            raise ValidationError(f"length_scale: expected a scalar or a 1-D array, got shape {ell.shape}")
        ell.setflags(write=False)  # a copy: later changes to the caller's array do not reach the kernel
        self.length_scale = ell

    def __repr__(self) -> str:
        ell = self.length_scale
        return f"GaussianKernel(length_scale={ell.item() if ell.ndim == 0 else ell.tolist()})"

    @property
    def hyperparameters(self) -> tuple[Hyperparameter, ...]:
        """``(Hyperparameter("length_scale", ...),)``."""
        return (Hyperparameter("length_scale", self.length_scale, LENGTH_SCALE_BOUNDS),)

    def length_scales(self, d: int) -> np.ndarray:
        """The length scale of each of ``d`` dimensions.

        Parameters
        ----------
        d : int
            The number of dimensions; a per-dimension ``length_scale`` must have ``d`` entries.

        Returns
        -------
        ndarray of shape (d,)
            A read-only view.
        """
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

    def evaluate_diag(self, a: np.ndarray) -> np.ndarray:
        """Ones: ``k(a_i, a_i) = 1``.

        Parameters
        ----------
        a : ndarray of shape (n, d)

        Returns
        -------
        ndarray of shape (n,)
        """
        self.length_scales(a.shape[1])  # the same dimension check as evaluate
        return np.ones(a.shape[0])

    def symbolic_diag(self, z: Any) -> Any:
        return ca.DM.ones(1, 1)  # k(z, z) = 1

    def symbolic(self, centres: np.ndarray, z: Any) -> Any:
        """Column ``k(centres_i, z)``, shape (n_centres, 1), for a CasADi column ``z`` (d, 1).

        Fused form: with ``v = z / ell`` and ``C_i = centres_i / ell``,
        ``k_i = exp(C_i . v - |C_i|^2 / 2 - |v|^2 / 2)``: one matrix-vector product with the
        ``|C_i|^2`` precomputed, about 3 d + 4 operations per centre instead of 4 d + 2 for the
        differences ``C_i - v`` (for SX; for MX one product node instead of elementwise ones).
        When the mean of the centres lies more than 10 length scales from the origin, both are
        first shifted by it (``C_i - m``, ``v - m``), so that the expansion does not cancel.
        Built by :meth:`symbolic_from` on the constants of :meth:`symbolic_arrays` (``origin``,
        ``scaled`` ``C_i`` and ``bias`` ``-|C_i|^2 / 2``; a zero row gives ``exp(-|v|^2 / 2)``).

        Parameters
        ----------
        centres : array_like of shape (n_centres, d)
        z : casadi.SX or casadi.MX of shape (d, 1)

        Returns
        -------
        casadi.SX or casadi.MX of shape (n_centres, 1)
        """
        centres = as_samples(centres, "centres")
        d = centres.shape[1]
        if z.shape != (d, 1):
            raise ValidationError(f"z: expected a CasADi column of shape ({d}, 1), got {z.shape}")
        return self.symbolic_from(as_constants(self.symbolic_arrays(centres)), z)

    def symbolic_arrays(self, centres: np.ndarray) -> SymbolicArrays:
        # origin (1, d): the centres' mean when shifted, else 0; scaled (centres - origin) / ell; bias -|scaled_i|^2 / 2
        centres = as_samples(centres, "centres")
        n, d = centres.shape
        ell = self.length_scales(d)
        mean = centres.mean(axis=0) if n else np.zeros(d)
        origin = mean if np.max(np.abs(mean / ell), initial=0.0) > _CENTRE_BEYOND else np.zeros(d)
        scaled = (centres - origin) / ell
        bias = -0.5 * np.einsum("ij,ij->i", scaled, scaled)
        return {"origin": SymbolicArray(origin[None, :]), "scaled": SymbolicArray(scaled, rows="centres"), "bias": SymbolicArray(bias, rows="centres")}

    def symbolic_from(self, arrays: Mapping[str, Any], z: Any) -> Any:
        v = (z - arrays["origin"].T) * ca.DM(1.0 / self.length_scales(z.shape[0]))
        return ca.exp(ca.mtimes(arrays["scaled"], v) + arrays["bias"] - 0.5 * ca.sumsqr(v))


_FACTORS = ("first", "second")


class ProductKernel(Kernel):
    """Product ``k(a[:split], b[:split]) * l(a[split:], b[split:])`` of a state and an input kernel.

    Parameters
    ----------
    first, second : Kernel
        Kernels on the leading ``split`` columns and on the remaining ones.
    split : int
        Number of leading columns handled by ``first``.

    Notes
    -----
    The hyperparameters are the factors', prefixed scikit-learn style: ``first__length_scale``,
    ``second__length_scale`` (``first__first__length_scale`` for a nested product).
    :meth:`with_hyperparameters` also accepts an unprefixed name that a factor accepts, such as
    ``length_scale``, and sets it on every factor that does.

    When both factors are Gaussian (or products of Gaussians) the product is one Gaussian with
    per-dimension length scales; numeric and symbolic evaluation then go through it (one pass
    over the output, one exponential per centre).

    Examples
    --------
    >>> k = ProductKernel(GaussianKernel(0.5), GaussianKernel(2.0), split=2)
    >>> [h.name for h in k.hyperparameters]
    ['first__length_scale', 'second__length_scale']
    >>> k.with_hyperparameters(length_scale=1.0)
    ProductKernel(GaussianKernel(length_scale=1.0), GaussianKernel(length_scale=1.0), split=2)
    """

    def __init__(self, first: Kernel, second: Kernel, *, split: int) -> None:
        if not isinstance(first, Kernel) or not isinstance(second, Kernel):
            raise TypeError(f"first, second: expected Kernel instances, got {type(first).__name__}, {type(second).__name__}")
        self.first, self.second, self.split = first, second, as_int(split, "split", minimum=1)
        # d -> (first's length scales, second's length scales, joint Gaussian); see _joint_gaussian
        self._joint: dict[int, tuple[np.ndarray, np.ndarray, GaussianKernel]] = {}

    def __repr__(self) -> str:
        return f"ProductKernel({self.first!r}, {self.second!r}, split={self.split})"

    # -- hyperparameters -----------------------------------------------------------------------

    @property
    def hyperparameters(self) -> tuple[Hyperparameter, ...]:
        """The factors' hyperparameters, named ``first__<name>`` and ``second__<name>``."""
        return tuple(
            Hyperparameter(f"{prefix}__{h.name}", h.value, h.bounds)
            for prefix in _FACTORS
            for h in getattr(self, prefix).hyperparameters
        )

    def shared_hyperparameter_names(self) -> list[str]:
        """Unprefixed names :meth:`with_hyperparameters` sets on every factor accepting them.

        Returns
        -------
        list of str
            Sorted, e.g. ``["length_scale"]`` for two Gaussian factors.
        """
        return sorted({name for factor in (self.first, self.second) for name in _accepted(factor) if "__" not in name})

    def with_hyperparameters(self, **values: Any) -> ProductKernel:
        """A new product kernel with the given hyperparameter values.

        Parameters
        ----------
        **values
            A prefixed name (``first__length_scale=0.5``) sets one factor's hyperparameter; a
            shared unprefixed name (``length_scale=0.5``) sets it on every factor that accepts
            it. For its factor a prefixed name takes precedence over the shared one.

        Returns
        -------
        ProductKernel
            A new kernel (its factors rebuilt where they change); this one is unchanged.

        Raises
        ------
        TypeError
            For a name neither declared (nor accepted by a nested product) nor shared.
        ValidationError
            For an invalid value (raised by a factor's constructor).
        """
        unknown = set(values) - _accepted(self)
        if unknown:
            shared = self.shared_hyperparameter_names()
            hint = f" (or the shared name(s) {shared}, set on every factor declaring them)" if shared else ""
            reject_unknown("with_hyperparameters", unknown, [h.name for h in self.hyperparameters], "hyperparameters", hint)
        factors = []
        for prefix in _FACTORS:
            factor = getattr(self, prefix)
            accepted = _accepted(factor)
            own = {name: value for name, value in values.items() if "__" not in name and name in accepted}
            own.update({name[len(prefix) + 2 :]: value for name, value in values.items() if name.startswith(prefix + "__")})
            factors.append(factor.with_hyperparameters(**own) if own else factor)
        return ProductKernel(factors[0], factors[1], split=self.split)

    # -- numeric -------------------------------------------------------------------------------

    def _check_dim(self, d: int) -> None:
        if d <= self.split:
            raise ShapeError(
                f"a product kernel with split={self.split} expected more than {self.split} columns "
                f"(the first kernel's, then the second's), got {d}"
            )

    def _joint_gaussian(self, d: int) -> GaussianKernel | None:
        """Both factors Gaussian (or products of Gaussians): their product as one Gaussian on R^d.

        Cached per ``d``; the cache is checked against the factors' length-scale arrays (which
        are read-only, and replaced by ``set_params``), so it never goes stale.
        """
        first = _as_gaussian(self.first, self.split)
        second = _as_gaussian(self.second, d - self.split) if first is not None else None
        if first is None or second is None:
            return None
        hit = self._joint.get(d)
        if hit is None or hit[0] is not first.length_scale or hit[1] is not second.length_scale:
            ell = np.concatenate([first.length_scales(self.split), second.length_scales(d - self.split)])
            hit = self._joint[d] = (first.length_scale, second.length_scale, GaussianKernel(ell))
        return hit[2]

    def factors(self, a: np.ndarray, b: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """The two factor cross-Grams ``(K_first, K_second)``, each of shape (n_a, n_b).

        ``K_first = first(a[:, :split], b[:, :split])`` and ``K_second`` likewise on the
        remaining columns; their elementwise product is the kernel. Unvalidated, like
        :meth:`evaluate`.

        Parameters
        ----------
        a : ndarray of shape (n_a, d)
        b : ndarray of shape (n_b, d), optional
            None: the factors' Grams of ``a``.

        Returns
        -------
        tuple of two ndarray of shape (n_a, n_b)
        """
        self._check_dim(a.shape[1])
        s = self.split
        return (
            self.first.evaluate(a[:, :s], None if b is None else b[:, :s]),
            self.second.evaluate(a[:, s:], None if b is None else b[:, s:]),
        )

    def evaluate(self, a: np.ndarray, b: np.ndarray | None = None) -> np.ndarray:
        self._check_dim(a.shape[1])
        joint = self._joint_gaussian(a.shape[1])
        if joint is not None:  # one pass over the (n_a, n_b) output instead of three
            return joint.evaluate(a, b)
        out, second = self.factors(a, b)
        out *= second
        return out

    def evaluate_diag(self, a: np.ndarray) -> np.ndarray:
        """The product of the factors' diagonals on the split columns.

        Parameters
        ----------
        a : ndarray of shape (n, d)

        Returns
        -------
        ndarray of shape (n,)
        """
        self._check_dim(a.shape[1])
        s = self.split
        return self.first.evaluate_diag(a[:, :s]) * self.second.evaluate_diag(a[:, s:])

    # -- symbolic ------------------------------------------------------------------------------

    def symbolic_diag(self, z: Any) -> Any:
        """The product of the factors' ``k(z, z)`` on the split rows of ``z``.

        Parameters
        ----------
        z : casadi.SX or casadi.MX of shape (d, 1)

        Returns
        -------
        casadi.SX, casadi.MX or casadi.DM of shape (1, 1)
        """
        return self.first.symbolic_diag(z[: self.split]) * self.second.symbolic_diag(z[self.split :])

    def symbolic(self, centres: np.ndarray, z: Any) -> Any:
        """Column ``k(centres_i, z)``, shape (n_centres, 1), for a CasADi column ``z`` (d, 1).

        Two Gaussian factors are fused into one Gaussian (one exponential per centre); other
        factors are evaluated symbolically on their columns and multiplied.

        Parameters
        ----------
        centres : array_like of shape (n_centres, d)
        z : casadi.SX or casadi.MX of shape (d, 1)

        Returns
        -------
        casadi.SX or casadi.MX of shape (n_centres, 1)
        """
        centres = as_samples(centres, "centres")
        n, d = centres.shape
        if z.shape != (d, 1):
            raise ValidationError(f"z: expected a CasADi column of shape ({d}, 1), got {z.shape}")
        self._check_dim(d)
        joint = self._joint_gaussian(d)
        if joint is not None:
            return joint.symbolic(centres, z)
        s = self.split
        return self.first.symbolic(centres[:, :s], z[:s]) * self.second.symbolic(centres[:, s:], z[s:])

    def symbolic_arrays(self, centres: np.ndarray) -> SymbolicArrays | None:
        # the fused Gaussian's arrays, else the factors' (first.<name>, second.<name>); None if a factor has none
        centres = as_samples(centres, "centres")
        d, s = centres.shape[1], self.split
        self._check_dim(d)
        joint = self._joint_gaussian(d)
        if joint is not None:
            return joint.symbolic_arrays(centres)
        first, second = self.first.symbolic_arrays(centres[:, :s]), self.second.symbolic_arrays(centres[:, s:])
        if first is None or second is None:
            return None
        return {**relabelled("first", first, {}), **relabelled("second", second, {})}

    def symbolic_from(self, arrays: Mapping[str, Any], z: Any) -> Any:
        joint = self._joint_gaussian(z.shape[0])
        if joint is not None:
            return joint.symbolic_from(arrays, z)
        s = self.split
        return self.first.symbolic_from(subset("first", arrays), z[:s]) * self.second.symbolic_from(subset("second", arrays), z[s:])


def _as_gaussian(kernel: Kernel, d: int) -> GaussianKernel | None:
    """``kernel`` on R^d as one Gaussian (itself, or a product of Gaussians fused), else None."""
    if type(kernel) is GaussianKernel:  # a subclass may override evaluate: no fusion behind its back
        return kernel
    if isinstance(kernel, ProductKernel) and d > kernel.split:
        return kernel._joint_gaussian(d)
    return None


def _accepted(kernel: Kernel) -> set[str]:
    """The names ``kernel.with_hyperparameters`` accepts: declared, and for a product also shared."""
    if not isinstance(kernel, ProductKernel):
        return {h.name for h in kernel.hyperparameters}
    prefixed = {f"{prefix}__{name}" for prefix in _FACTORS for name in _accepted(getattr(kernel, prefix))}
    return prefixed | set(kernel.shared_hyperparameter_names())
