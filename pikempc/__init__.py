"""pikempc: model predictive control with physics-informed kernel embeddings.

A conditional kernel embedding of the dynamics, learned from transition samples and biased
towards an approximate (physics) prior model, gives the expected value of any cost of the next
state in closed form; controllers optimise it over a finite action set or over continuous inputs.

Glossary (the names the API uses, each for one thing)
------------------------------------------------------
plant
    The system being controlled or simulated (a :class:`DiscreteModel` in :func:`simulate`).
prior
    The approximate physics model ``f~(x, u)`` the embedding is biased towards (the
    ``prior=`` of :class:`KernelEmbedding`); no prior gives the data-driven embedding.
model
    A :class:`ContinuousModel` or :class:`DiscreteModel`: named states, inputs and parameters
    around a CasADi function. The prediction model of an :class:`MPCProblem` is its ``model``.
source
    What a controller predicts with: a fitted :class:`KernelEmbedding`, or a :class:`DiscreteModel`
    for the prior-only and oracle baselines.
cost
    A :class:`Cost` ``c(y, reference)`` of the next state, written once as a CasADi expression
    (:class:`TrackingCost` is the quadratic one); ``embedding.embed(cost)`` gives its
    :class:`EmbeddedCost`, the one place every expectation is computed.
reference
    The target a cost compares the next state with (e.g. a waypoint); one row per step.
box
    An :class:`InputBox` of input bounds; an :class:`ActionSet` is a finite set of inputs inside one.
solver
    A numerical backend (``"ipopt"``, ``"sqpmethod"``, the MPC's ``"rti"`` and ``"fatrop"``, the
    LP's ``"highs"``), looked up in the one
    registry :mod:`pikempc.control.solvers`.
"""

from .base import (
    NonFiniteError,
    NotFittedError,
    PikempcError,
    SelectionAtGridEdgeWarning,
    ShapeError,
    SingularGramError,
    SolverError,
    FileFormatError,
    ValidationError,
)
from .base.version import __version__
from .blocks import ActionSet, ContinuousModel, GaussianKernel, InputBox, Kernel, ProductKernel, Signature
from .embedding import load, save
from .embedding import EmbeddedCost, HyperparameterSelection, KernelEmbedding, LeaveOneOutResult, loo_errors, select_by_loo, symbolic_features, symbolic_mean
from .tools import Cost, DiscreteModel, NumericCost, TrackingCost, TransitionData, discretize, sample_transitions, uniform_box
from .control import ActionSetController, ChanceConstraint, ContinuousController, ExpectationConstraint, StepInfo, ControlStep, chance_constraint, greedy_controller
from .simulate import SimulationResult, simulate, tracking_errors
from .experiments import Study, StudyError, StudyTable, grid, seed_of
from .mpc import Linearization, MPCController, MPCProblem, MPCStepInfo, StateConstraint, disk, linearize, state_box

__all__ = [
    # errors
    "PikempcError",
    "ValidationError",
    "ShapeError",
    "NonFiniteError",
    "NotFittedError",
    "SingularGramError",
    "SolverError",
    "FileFormatError",
    "SelectionAtGridEdgeWarning",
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
    # costs
    "Cost",
    "NumericCost",
    # embedding
    "KernelEmbedding",
    "EmbeddedCost",
    "symbolic_features",
    "symbolic_mean",
    "LeaveOneOutResult",
    "HyperparameterSelection",
    "loo_errors",
    "select_by_loo",
    # saving and loading
    "save",
    "load",
    # control
    "ActionSetController",
    "ContinuousController",
    "ExpectationConstraint",
    "ChanceConstraint",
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
    "state_box",
    "disk",
    "linearize",
    "Linearization",
    # experiments
    "Study",
    "StudyTable",
    "StudyError",
    "grid",
    "seed_of",
]
