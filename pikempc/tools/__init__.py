"""Tools: discretisation, discrete models, data sampling."""

from .discrete_model import DiscreteModel
from .discretization import METHODS, discretize
from .sampling import TransitionData, sample_transitions, uniform_box

__all__ = ["DiscreteModel", "discretize", "METHODS", "TransitionData", "sample_transitions", "uniform_box"]
