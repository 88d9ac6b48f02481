"""Embedding layer: the estimator, its embedded costs, its representation, and hyperparameter selection."""

from .embedded_cost import EmbeddedCost
from .estimator import KernelEmbedding
from .persistence import load, save
from .symbolic import symbolic_features, symbolic_mean
from .selection import HyperparameterSelection, LeaveOneOutResult, loo_errors, select_by_loo

__all__ = ["KernelEmbedding", "EmbeddedCost", "symbolic_features", "symbolic_mean", "LeaveOneOutResult", "HyperparameterSelection", "loo_errors", "select_by_loo", "save", "load"]
