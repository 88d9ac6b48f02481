"""Tools: discretisation, discrete models, data sampling, costs."""

from .costs import Cost, NumericCost, TrackingCost, as_cost, evaluate_cost
from .discrete_model import DiscreteModel
from .discretization import METHODS, discretize
from .sampling import TransitionData, sample_transitions, uniform_box

__all__ = [
    "DiscreteModel",
    "discretize",
    "METHODS",
    "TransitionData",
    "sample_transitions",
    "uniform_box",
    "Cost",
    "NumericCost",
    "TrackingCost",
    "as_cost",
    "evaluate_cost",
]
