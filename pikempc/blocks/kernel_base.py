"""The kernel protocol: numeric and symbolic evaluation, declared hyperparameters, constructor parameters.

:class:`Kernel` is the base of :class:`~pikempc.blocks.kernels.GaussianKernel`,
:class:`~pikempc.blocks.kernels.ProductKernel` and any user kernel; import it from
:mod:`pikempc.blocks.kernels`.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..base.params import Parameters
from ..base.symbolic_arrays import SymbolicArrays
from ..base.validation import as_samples

__all__ = ["Hyperparameter", "Kernel"]


@dataclass(frozen=True, eq=False)
class Hyperparameter:
    """A hyperparameter a kernel declares: its name, current value and search bounds.

    Parameters
    ----------
    name : str
        The keyword :meth:`Kernel.with_hyperparameters` accepts for it (for a factor of a
        :class:`~pikempc.blocks.kernels.ProductKernel`, prefixed like ``first__length_scale``).
    value : ndarray
        The current value: a 0-d array (scalar) or of shape (d,) (one per dimension); read-only.
    bounds : tuple of float
        ``(low, high)``: the range a search (a grid, an optimiser) should stay within. The
        kernel's constructor does not enforce it; it only rejects invalid values.
    """

    name: str
    value: np.ndarray
    bounds: tuple[float, float]

    def __post_init__(self) -> None:
        value = np.array(self.value, dtype=np.float64)
        value.setflags(write=False)
        object.__setattr__(self, "value", value)
        object.__setattr__(self, "bounds", (float(self.bounds[0]), float(self.bounds[1])))

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Hyperparameter):
            return NotImplemented
        return self.name == other.name and self.bounds == other.bounds and np.array_equal(self.value, other.value)

    __hash__ = None  # type: ignore[assignment]  # the value is an array


def reject_unknown(where: str, given: Iterable[str], known: Iterable[str], what: str, hint: str = "") -> None:
    """Raise ``TypeError`` naming the keywords of ``given`` that are not in ``known``."""
    known = list(known)
    unknown = sorted(set(given) - set(known))
    if unknown:
        raise TypeError(
            f"{where}() got unexpected keyword argument(s): {', '.join(unknown)}; "
            f"the kernel has {what} {known}{hint}"
        )


class Kernel(Parameters, ABC):
    """A positive-definite kernel on R^d.

    Numeric evaluation takes arrays of shape (n_samples, d) (samples are rows); symbolic
    evaluation takes numeric centres and one CasADi column vector.

    A subclass implements :meth:`evaluate` and :meth:`symbolic`, stores each constructor
    argument under its own name (so that :meth:`get_params` can read it back, as in
    scikit-learn), and declares its :attr:`hyperparameters`; :meth:`evaluate_diag` has a
    generic (slow) default. :func:`pikempc.blocks.check_kernel` tests the contract.
    """

    # -- numeric -----------------------------------------------------------------------------

    def __call__(self, a: np.ndarray, b: np.ndarray | None = None) -> np.ndarray:
        """Cross-Gram matrix ``k(a_i, b_j)`` of shape (n_a, n_b); ``b=None`` gives the Gram of ``a``."""
        a = as_samples(a, "a")
        return self.evaluate(a, None if b is None else as_samples(b, "b", n_dim=a.shape[1]))

    @abstractmethod
    def evaluate(self, a: np.ndarray, b: np.ndarray | None = None) -> np.ndarray:
        """Like calling the kernel, without validation (for hot paths whose arrays are already checked).

        Parameters
        ----------
        a : ndarray of shape (n_a, d)
            Finite float samples (rows).
        b : ndarray of shape (n_b, d), optional
            Finite float samples; None: ``a`` itself.

        Returns
        -------
        ndarray of shape (n_a, n_b)
            The cross-Gram matrix ``k(a_i, b_j)``.
        """

    def gram(self, a: np.ndarray) -> np.ndarray:
        """Gram matrix of ``a``: symmetric (to rounding) and positive semi-definite.

        Parameters
        ----------
        a : array_like of shape (n, d)

        Returns
        -------
        ndarray of shape (n, n)
        """
        return self(a)

    def diag(self, a: np.ndarray) -> np.ndarray:
        """Diagonal ``k(a_i, a_i)`` of the Gram of ``a``, without forming the Gram.

        Parameters
        ----------
        a : array_like of shape (n, d)

        Returns
        -------
        ndarray of shape (n,)
        """
        return self.evaluate_diag(as_samples(a, "a"))

    def evaluate_diag(self, a: np.ndarray) -> np.ndarray:
        """Like :meth:`diag`, without validation.

        The default evaluates the kernel one sample at a time; subclasses override it.

        Parameters
        ----------
        a : ndarray of shape (n, d)
            Finite float samples (rows).

        Returns
        -------
        ndarray of shape (n,)
        """
        return np.array([self.evaluate(a[i : i + 1])[0, 0] for i in range(a.shape[0])], dtype=np.float64)

    # -- symbolic ----------------------------------------------------------------------------

    @abstractmethod
    def symbolic(self, centres: np.ndarray, z: Any) -> Any:
        """Column ``k(centres_i, z)`` of shape (n_centres, 1) for a CasADi column ``z`` (SX or MX).

        Parameters
        ----------
        centres : array_like of shape (n_centres, d)
            Numeric centres (samples are rows).
        z : casadi.SX or casadi.MX of shape (d, 1)

        Returns
        -------
        casadi.SX or casadi.MX of shape (n_centres, 1)
        """

    def symbolic_arrays(self, centres: np.ndarray) -> SymbolicArrays | None:
        """The numeric arrays of :meth:`symbolic` on ``centres``, for :meth:`symbolic_from`; None (the default) when the kernel has no such form.

        A kernel with this form lets controllers take an embedding's samples as NLP parameters,
        so that an online update changes parameter values instead of rebuilding the NLP
        (:class:`~pikempc.embedding.data_parameters.DataParameters`); without it they rebuild.

        Parameters
        ----------
        centres : array_like of shape (n_centres, d)

        Returns
        -------
        dict of str to SymbolicArray, or None
            Arrays with one row per centre are labelled ``rows="centres"``; a zero row must
            give a finite feature.
        """
        return None

    def symbolic_from(self, arrays: Mapping[str, Any], z: Any) -> Any:
        """:meth:`symbolic` from CasADi forms (constants or parameters) of :meth:`symbolic_arrays`.

        Parameters
        ----------
        arrays : mapping of str to casadi.DM, casadi.SX or casadi.MX
            The forms of :meth:`symbolic_arrays`, by name and of the same shapes (rows may be padded).
        z : casadi.SX or casadi.MX of shape (d, 1)

        Returns
        -------
        casadi.SX or casadi.MX of shape (n_rows, 1)

        Raises
        ------
        NotImplementedError
            For a kernel without :meth:`symbolic_arrays`.
        """
        raise NotImplementedError(f"{type(self).__name__} has no symbolic_arrays form")

    def symbolic_diag(self, z: Any) -> Any:
        """``k(z, z)`` for a CasADi column ``z`` (d, 1): a (1, 1) expression.

        Needed by the symbolic form of an embedding's fallback to its prior (the data support
        divides by it). The default raises; stationary kernels return their constant.

        Parameters
        ----------
        z : casadi.SX or casadi.MX of shape (d, 1)

        Returns
        -------
        casadi.SX or casadi.MX of shape (1, 1)

        Raises
        ------
        NotImplementedError
            Unless the kernel defines it.
        """
        raise NotImplementedError(
            f"{type(self).__name__} defines no symbolic_diag(z) (the kernel's k(z, z) on a CasADi column), which the "
            "symbolic form of the fallback to the prior needs: define it, or fit the embedding with fallback=False"
        )

    # -- hyperparameters and constructor parameters ------------------------------------------

    @property
    def hyperparameters(self) -> tuple[Hyperparameter, ...]:
        """The hyperparameters this kernel declares (none by default)."""
        return ()

    def with_hyperparameters(self, **values: Any) -> Kernel:
        """A new kernel like this one with the given hyperparameter values.

        Parameters
        ----------
        **values
            ``name=value`` for names in :attr:`hyperparameters`.

        Returns
        -------
        Kernel
            A new kernel; this one is unchanged.

        Notes
        -----
        The default rebuilds the kernel as ``type(self)(**{**self.get_params(), **values})``,
        so each hyperparameter must be a constructor argument of the same name; a kernel whose
        hyperparameters are not (a composite one, like the product) overrides this method.

        Raises
        ------
        TypeError
            For a name the kernel does not declare.
        ValidationError
            For an invalid value (raised by the constructor).
        """
        reject_unknown("with_hyperparameters", values, [h.name for h in self.hyperparameters], "hyperparameters")
        return type(self)(**{**self.get_params(), **values})

    def set_params(self, **params: Any) -> Kernel:
        """Set constructor arguments in place and return ``self`` (scikit-learn's convention).

        The new arguments are validated by the constructor first, so an invalid value leaves
        the kernel unchanged. Prefer :meth:`with_hyperparameters`, which returns a new kernel:
        a kernel may be shared (by both factors of a product, or by a fitted embedding).

        Parameters
        ----------
        **params
            ``name=value`` for constructor arguments.

        Returns
        -------
        self

        Raises
        ------
        TypeError
            For a name that is not a constructor argument.
        """
        reject_unknown("set_params", params, self._param_names(), "parameters")
        rebuilt = type(self)(**{**self.get_params(), **params})
        self.__dict__.clear()
        self.__dict__.update(rebuilt.__dict__)
        return self
