"""The functional forms of an embedding's symbolic features and mean prediction."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:  # pragma: no cover
    from .estimator import KernelEmbedding

__all__ = ["symbolic_features", "symbolic_mean"]


def symbolic_features(embedding: "KernelEmbedding", x: Any, u: Any = None) -> Any:
    """``K(x, u)`` as a CasADi column of shape (n_features, 1) for CasADi columns ``x``, ``u``."""
    return embedding.symbolic_features(x, u)


def symbolic_mean(embedding: "KernelEmbedding", x: Any, u: Any = None) -> Any:
    """Mean prediction ``f~(x, u) + coef_^T K(x, u)`` as a CasADi column of shape (n_outputs, 1)."""
    return embedding.symbolic_mean(x, u)
