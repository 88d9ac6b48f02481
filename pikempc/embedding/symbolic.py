"""The symbolic (CasADi) forms of an embedding's features and mean prediction, as methods and as functions."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import casadi as ca

from ..base.symbolic_arrays import SymbolicArray, SymbolicArrays

if TYPE_CHECKING:  # pragma: no cover
    from .estimator import KernelEmbedding

__all__ = ["SymbolicForms", "symbolic_features", "symbolic_mean"]


class SymbolicForms:
    """The CasADi forms of a fitted :class:`~pikempc.KernelEmbedding` (a base class of it)."""

    @property
    def has_symbolic_form(self) -> bool:
        """True when the symbolic forms exist: no prior, or a DiscreteModel / casadi.Function prior."""
        self.check_fitted()
        return self.prior_ is None or self.prior_.has_symbolic

    def symbolic_arrays(self) -> SymbolicArrays | None:
        """The data of the symbolic forms as named arrays, for NLP parameters that an update refills.

        The representation's (:meth:`~pikempc.embedding.representation.Representation.symbolic_arrays`:
        samples or landmarks, the fallback's support) and ``coef`` (n_features, n_outputs). The
        ``arrays`` argument of :meth:`symbolic_terms` and :meth:`symbolic_mean` takes CasADi
        forms of them (parameter symbols, rows padded with zeros up to a capacity).

        Returns
        -------
        dict of str to SymbolicArray, or None
            None when the kernel has no such form (controllers then rebuild after an update).
        """
        self.check_fitted()
        arrays = self.representation_.symbolic_arrays()
        return None if arrays is None else {**arrays, "coef": SymbolicArray(self.coef_, rows="features")}

    def symbolic_terms(self, x: Any, u: Any = None, arrays: Any = None) -> tuple[Any, Any]:
        """``(K(x, u), f~(x, u))`` on CasADi columns: the features (n_features, 1) and the prior (None without one).

        Every symbolic embedded quantity is built from these two terms; an NLP that needs several
        of them builds the terms once and passes them on.

        Parameters
        ----------
        x : CasADi column of n_states entries
        u : CasADi column of n_inputs entries, optional
            None for an autonomous system.
        arrays : mapping of str to CasADi matrices, optional
            Forms of :meth:`symbolic_arrays` (e.g. NLP parameters) instead of the fitted data as constants.

        Returns
        -------
        features : CasADi column of shape (n_features, 1)
            (as many rows as ``arrays`` has features, when given)
        prior : CasADi column of shape (n_outputs, 1) or None
        """
        prior = None if self.prior_ is None else self.prior_.symbolic(x, u if u is not None else ca.DM(0, 1))
        return self.symbolic_features(x, u, arrays), prior

    def symbolic_features(self, x: Any, u: Any = None, arrays: Any = None) -> Any:
        """``K(x, u)`` on CasADi columns (:func:`pikempc.symbolic_features` as a method).

        Parameters
        ----------
        x : CasADi column of n_states entries
        u : CasADi column of n_inputs entries, optional
            None for an autonomous system.
        arrays : mapping of str to CasADi matrices, optional
            As in :meth:`symbolic_terms`.

        Returns
        -------
        CasADi column of shape (n_features, 1)
        """
        self.check_fitted()
        return self.representation_.symbolic_features(x if self.n_inputs_ == 0 else ca.vertcat(x, u), arrays)

    def symbolic_mean(self, x: Any, u: Any = None, terms: tuple[Any, Any] | None = None, arrays: Any = None) -> Any:
        """Mean prediction ``f~(x, u) + coef_^T K(x, u)`` on CasADi columns.

        Parameters
        ----------
        x : CasADi column of n_states entries
        u : CasADi column of n_inputs entries, optional
            None for an autonomous system.
        terms : tuple, optional
            ``(K(x, u), f~(x, u))`` from :meth:`symbolic_terms`, reused instead of rebuilt.
        arrays : mapping of str to CasADi matrices, optional
            As in :meth:`symbolic_terms` (the same ones as ``terms`` were built from).

        Returns
        -------
        CasADi column of shape (n_outputs, 1)
        """
        features, prior = self.symbolic_terms(x, u, arrays) if terms is None else terms
        if features.numel():
            coef = ca.DM(self.coef_) if arrays is None else arrays["coef"]
            mean = ca.mtimes(coef.T, features)
            return mean if prior is None else prior + mean
        return prior if prior is not None else ca.DM.zeros(self.n_outputs_, 1)



def symbolic_features(embedding: "KernelEmbedding", x: Any, u: Any = None) -> Any:
    """``K(x, u)`` as a CasADi column of shape (n_features, 1) for CasADi columns ``x``, ``u``.

    Parameters
    ----------
    embedding : KernelEmbedding
        Fitted.
    x : CasADi column of n_states entries
    u : CasADi column of n_inputs entries, optional
        None for an autonomous system.

    Returns
    -------
    CasADi column of shape (n_features, 1)
    """
    return embedding.symbolic_features(x, u)


def symbolic_mean(embedding: "KernelEmbedding", x: Any, u: Any = None) -> Any:
    """Mean prediction ``f~(x, u) + coef_^T K(x, u)`` as a CasADi column of shape (n_outputs, 1).

    Parameters
    ----------
    embedding : KernelEmbedding
        Fitted, with a symbolic prior (a DiscreteModel or casadi.Function) or none.
    x : CasADi column of n_states entries
    u : CasADi column of n_inputs entries, optional
        None for an autonomous system.

    Returns
    -------
    CasADi column of shape (n_outputs, 1)
    """
    return embedding.symbolic_mean(x, u)
