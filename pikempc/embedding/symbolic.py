"""The symbolic (CasADi) forms of an embedding's features and mean prediction, as methods and as functions."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import casadi as ca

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

    def symbolic_terms(self, x: Any, u: Any = None) -> tuple[Any, Any]:
        """``(K(x, u), f~(x, u))`` on CasADi columns: the features (n_features, 1) and the prior (None without one).

        Every symbolic embedded quantity is built from these two terms; an NLP that needs several
        of them builds the terms once and passes them on.

        Parameters
        ----------
        x : CasADi column of n_states entries
        u : CasADi column of n_inputs entries, optional
            None for an autonomous system.

        Returns
        -------
        features : CasADi column of shape (n_features, 1)
        prior : CasADi column of shape (n_outputs, 1) or None
        """
        prior = None if self.prior_ is None else self.prior_.symbolic(x, u if u is not None else ca.DM(0, 1))
        return self.symbolic_features(x, u), prior

    def symbolic_features(self, x: Any, u: Any = None) -> Any:
        """``K(x, u)`` on CasADi columns (:func:`pikempc.symbolic_features` as a method).

        Parameters
        ----------
        x : CasADi column of n_states entries
        u : CasADi column of n_inputs entries, optional
            None for an autonomous system.

        Returns
        -------
        CasADi column of shape (n_features, 1)
        """
        self.check_fitted()
        return self.representation_.symbolic_features(x if self.n_inputs_ == 0 else ca.vertcat(x, u))

    def symbolic_mean(self, x: Any, u: Any = None, terms: tuple[Any, Any] | None = None) -> Any:
        """Mean prediction ``f~(x, u) + coef_^T K(x, u)`` on CasADi columns.

        Parameters
        ----------
        x : CasADi column of n_states entries
        u : CasADi column of n_inputs entries, optional
            None for an autonomous system.
        terms : tuple, optional
            ``(K(x, u), f~(x, u))`` from :meth:`symbolic_terms`, reused instead of rebuilt.

        Returns
        -------
        CasADi column of shape (n_outputs, 1)
        """
        features, prior = self.symbolic_terms(x, u) if terms is None else terms
        if self.representation_.n_features:
            mean = ca.mtimes(ca.DM(self.coef_).T, features)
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
