"""pikempc: model predictive control with physics-informed kernel embeddings.

A conditional kernel embedding of the dynamics, learned from transition samples and biased
towards an approximate (physics) prior model, gives the expected value of any cost of the next
state in closed form; controllers optimise it over a finite action set or over continuous inputs.
"""

from .base import (
    NonFiniteError,
    NotFittedError,
    PikempcError,
    ShapeError,
    SingularGramError,
    SolverError,
    ValidationError,
)
from .blocks import ActionSet, ContinuousModel, GaussianKernel, InputBox, Kernel, ProductKernel, Signature
from .embedding import EmbeddedCost, KernelEmbedding, LeaveOneOutResult, loo_errors, select_by_loo, symbolic_features, symbolic_mean
from .tools import DiscreteModel, TransitionData, discretize, sample_transitions, uniform_box
from .control import ActionSetController, ChanceConstraint, ContinuousController, ExpectationConstraint, StepInfo, ControlStep, TrackingCost, chance_constraint, greedy_controller
from .simulate import SimulationResult, simulate, tracking_errors
from .mpc import MPCController, MPCProblem, MPCStepInfo, StateConstraint, disk, state_box

__version__ = "0.1.0"

__all__ = [
    # errors
    "PikempcError",
    "ValidationError",
    "ShapeError",
    "NonFiniteError",
    "NotFittedError",
    "SingularGramError",
    "SolverError",
    # blocks
    "Kernel",
    "GaussianKernel",
    "ProductKernel",
    "ContinuousModel",
    "Signature",
    "InputBox",
    "ActionSet",
    # tools
    "DiscreteModel",
    "discretize",
    "TransitionData",
    "sample_transitions",
    "uniform_box",
    # embedding
    "KernelEmbedding",
    "EmbeddedCost",
    "symbolic_features",
    "symbolic_mean",
    "LeaveOneOutResult",
    "loo_errors",
    "select_by_loo",
    # control
    "ActionSetController",
    "ContinuousController",
    "ExpectationConstraint",
    "chance_constraint",
    "greedy_controller",
    "TrackingCost",
    "StepInfo",
    "ControlStep",
    # simulate
    "SimulationResult",
    "simulate",
    "tracking_errors",
    # mpc
    "MPCProblem",
    "MPCController",
    "MPCStepInfo",
    "StateConstraint",
    "ChanceConstraint",
    "state_box",
    "disk",
]
