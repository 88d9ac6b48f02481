"""Embedding layer: the estimator, its symbolic cost, and hyperparameter selection."""

from .estimator import KernelEmbedding
from .selection import LeaveOneOutResult, loo_errors, select_by_loo
from .symbolic import EmbeddedCost, symbolic_features, symbolic_mean

__all__ = ["KernelEmbedding", "EmbeddedCost", "symbolic_features", "symbolic_mean", "LeaveOneOutResult", "loo_errors", "select_by_loo"]
