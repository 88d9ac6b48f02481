"""Contract checks for kernels, in the spirit of scikit-learn's ``check_estimator``."""

from __future__ import annotations

from typing import Any

import casadi as ca
import numpy as np

from ..base.validation import Rng
from .kernel_base import Hyperparameter, Kernel

__all__ = ["check_kernel"]

#: Sizes of the random point sets the checks use.
_N_A, _N_B = 8, 4
#: Central finite-difference step for the Jacobian check.
_FD_STEP = 1e-6


def check_kernel(kernel: Kernel, n_dim: int, rng: Rng = 0) -> None:
    """Check that ``kernel`` keeps the :class:`~pikempc.blocks.kernels.Kernel` contract on R^n_dim.

    On random points (standard normal, drawn from ``rng``) it checks, in order:

    * the Gram matrix is symmetric (to 1e-12) and positive semi-definite (smallest eigenvalue
      >= -1e-10 n);
    * :meth:`~Kernel.diag` equals the Gram's diagonal (to 1e-12);
    * :meth:`~Kernel.evaluate` equals calling the kernel, for a Gram and a cross-Gram (to 1e-12);
    * cross-Grams agree with the Gram: ``k(a, b)`` with the off-diagonal block of the Gram of
      ``[a; b]``, ``k(b, a)`` with ``k(a, b)^T`` and ``k(a, copy of a)`` with ``k(a)``
      (relative 1e-10, absolute 1e-12: the two may be computed by different formulas);
    * :meth:`~Kernel.symbolic` on an SX and on an MX column equals the numeric kernel
      (relative 1e-12, absolute 1e-14), and its Jacobian in ``z`` (``casadi.jacobian``)
      equals central finite differences of the numeric kernel (relative 1e-5, absolute 1e-8);
    * :meth:`~Kernel.symbolic_diag`, where the kernel defines it, equals :meth:`~Kernel.diag`
      (relative 1e-12, absolute 1e-14);
    * ``with_hyperparameters(**{h.name: h.value for h in hyperparameters})`` returns a new
      kernel of the same type with equal hyperparameters and Gram;
    * ``type(kernel)(**kernel.get_params())`` rebuilds a kernel with an equal Gram.

    Parameters
    ----------
    kernel : Kernel
    n_dim : int
        The dimension of the points (for a product kernel, more than its ``split``).
    rng : int, numpy.random.Generator or None, default 0

    Raises
    ------
    AssertionError
        At the first failed check, naming the kernel, the check and the largest discrepancy.
    TypeError
        If ``kernel`` is not a :class:`~pikempc.blocks.kernels.Kernel`.
    """
    if not isinstance(kernel, Kernel):
        raise TypeError(f"kernel: expected a pikempc Kernel, got {type(kernel).__name__}")
    n_dim = int(n_dim)
    gen = np.random.default_rng(rng)
    a, b = gen.normal(size=(_N_A, n_dim)), gen.normal(size=(_N_B, n_dim))
    name = f"check_kernel({kernel!r}, n_dim={n_dim})"

    gram = _check_gram(kernel, a, name)
    _close(f"{name}: diag(a) against the Gram's diagonal", kernel.diag(a), np.diag(gram), 1e-12, 1e-12)
    cross = kernel(a, b)
    _close(f"{name}: evaluate(a, b) against kernel(a, b)", kernel.evaluate(a, b), cross, 1e-12, 1e-12)
    _close(f"{name}: evaluate(a) against kernel(a)", kernel.evaluate(a), gram, 1e-12, 1e-12)
    _check_cross(kernel, a, b, gram, cross, name)
    for sym in (ca.SX, ca.MX):
        _check_symbolic(kernel, a, b, sym, name)
    _check_rebuilds(kernel, a, gram, name)


def _close(what: str, actual: Any, expected: Any, rtol: float, atol: float) -> None:
    """Raise AssertionError unless ``|actual - expected| <= atol + rtol |expected|`` everywhere."""
    actual, expected = np.asarray(actual, dtype=np.float64), np.asarray(expected, dtype=np.float64)
    if actual.shape != expected.shape:
        raise AssertionError(f"{what}: expected shape {expected.shape}, got {actual.shape}")
    err = np.abs(actual - expected)
    excess = err - (atol + rtol * np.abs(expected))
    if not np.all(excess <= 0):  # also false for NaN
        i = np.unravel_index(np.argmax(np.where(np.isnan(excess), np.inf, excess)), excess.shape)
        raise AssertionError(
            f"{what}: differs by {err[i]:.3g} at index {tuple(int(k) for k in i)} (got {actual[i]!r}, "
            f"expected {expected[i]!r}; tolerance rtol={rtol:g}, atol={atol:g})"
        )


def _check_gram(kernel: Kernel, a: np.ndarray, name: str) -> np.ndarray:
    gram = np.asarray(kernel(a), dtype=np.float64)
    n = a.shape[0]
    if gram.shape != (n, n):
        raise AssertionError(f"{name}: expected a Gram of shape {(n, n)}, got {gram.shape}")
    if not np.all(np.isfinite(gram)):
        raise AssertionError(f"{name}: the Gram has non-finite entries")
    asym = float(np.max(np.abs(gram - gram.T)))
    if asym > 1e-12:
        raise AssertionError(f"{name}: the Gram is not symmetric: max |G - G^T| = {asym:.3g} > 1e-12")
    low = float(np.linalg.eigvalsh(0.5 * (gram + gram.T)).min())
    if low < -1e-10 * n:
        raise AssertionError(f"{name}: the Gram is not positive semi-definite: smallest eigenvalue {low:.3g} < {-1e-10 * n:.3g}")
    return gram


def _check_cross(kernel: Kernel, a: np.ndarray, b: np.ndarray, gram: np.ndarray, cross: np.ndarray, name: str) -> None:
    n = a.shape[0]
    if cross.shape != (n, b.shape[0]):
        raise AssertionError(f"{name}: expected a cross-Gram of shape {(n, b.shape[0])}, got {cross.shape}")
    joint = kernel(np.vstack([a, b]))
    _close(f"{name}: kernel(a, b) against the block of the Gram of [a; b]", cross, joint[:n, n:], 1e-10, 1e-12)
    _close(f"{name}: kernel(b, a) against kernel(a, b)^T", kernel(b, a), cross.T, 1e-10, 1e-12)
    _close(f"{name}: kernel(a, copy of a) against kernel(a)", kernel(a, a.copy()), gram, 1e-10, 1e-12)


def _check_symbolic(kernel: Kernel, a: np.ndarray, b: np.ndarray, sym: Any, name: str) -> None:
    d = a.shape[1]
    z = sym.sym("z", d)
    column = kernel.symbolic(a, z)
    kind = sym.__name__
    if column.shape != (a.shape[0], 1):
        raise AssertionError(f"{name}: symbolic({kind}) expected a column of shape {(a.shape[0], 1)}, got {column.shape}")
    fun = ca.Function("kernel_column", [z], [column, ca.jacobian(column, z)], ["z"], ["k", "dk_dz"])
    for point in b[:2]:
        value, jac = (np.asarray(out.full(), dtype=np.float64) for out in fun(point))
        _close(f"{name}: symbolic({kind}) against the numeric kernel at z={point}", value[:, 0], kernel(a, point[None])[:, 0], 1e-12, 1e-14)
        fd = np.column_stack(
            [(kernel(a, (point + _FD_STEP * e)[None]) - kernel(a, (point - _FD_STEP * e)[None]))[:, 0] / (2 * _FD_STEP) for e in np.eye(d)]
        )
        _close(f"{name}: the symbolic({kind}) Jacobian against central finite differences at z={point}", jac, fd, 1e-5, 1e-8)
    try:
        diag = ca.Function("kernel_diag", [z], [kernel.symbolic_diag(z)])
    except NotImplementedError:
        return
    for point in b[:2]:
        _close(f"{name}: symbolic_diag({kind}) against diag at z={point}", np.asarray(diag(point).full()).ravel(), kernel.diag(point[None]), 1e-12, 1e-14)


def _check_rebuilds(kernel: Kernel, a: np.ndarray, gram: np.ndarray, name: str) -> None:
    declared = kernel.hyperparameters
    if not all(isinstance(h, Hyperparameter) for h in declared):
        raise AssertionError(f"{name}: hyperparameters must be Hyperparameter instances, got {declared!r}")
    names = [h.name for h in declared]
    if len(set(names)) != len(names):
        raise AssertionError(f"{name}: hyperparameter names are not unique: {names}")
    for h in declared:
        if not h.bounds[0] < h.bounds[1]:
            raise AssertionError(f"{name}: hyperparameter {h.name!r} has empty bounds {h.bounds}")
    try:
        params = kernel.get_params()
        rebuilt = type(kernel)(**params)
    except (AttributeError, TypeError) as exc:
        raise AssertionError(f"{name}: type(kernel)(**kernel.get_params()) failed: {exc}") from None
    _close(f"{name}: the Gram of type(kernel)(**kernel.get_params())", rebuilt(a), gram, 1e-12, 1e-12)
    same = kernel.with_hyperparameters(**{h.name: h.value for h in declared})
    if same is kernel or type(same) is not type(kernel):
        raise AssertionError(f"{name}: with_hyperparameters must return a new {type(kernel).__name__}, got {same!r}")
    if tuple(same.hyperparameters) != tuple(declared):
        raise AssertionError(f"{name}: with_hyperparameters(<current values>) changed the hyperparameters to {same.hyperparameters!r}")
    _close(f"{name}: the Gram after the with_hyperparameters round trip", same(a), gram, 1e-12, 1e-12)
