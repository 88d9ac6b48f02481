"""Controllers: the protocol, the action-set (argmin / LP) controller, the continuous-u NLP controller
and the solver registry (:mod:`pikempc.control.solvers`) they all ask."""

from .action_set import ActionSetController, greedy_controller
from .constraints import ChanceConstraint, ExpectationConstraint, chance_constraint
from .action_values import (
    ActionValues,
    EmbeddedActionValues,
    ModelActionValues,
    QuadraticActionValues,
    make_action_values,
    as_actions,
)
from .continuous import ContinuousController
from ..tools.costs import TrackingCost, evaluate_cost
from .lp import ActionLP, LPSolution
from .protocol import (
    INFEASIBLE,
    NONFINITE,
    OPTIMAL,
    SOLVER_FAILED,
    WORSE_THAN_ACTION,
    ControlStep,
    Controller,
    ControllerBase,
    StepInfo,
)
from .solvers import LP_BACKENDS, NLP_SOLVERS, LPOutcome, NLPBackend, SolverOutcome, lp_backend, nlp_backend

__all__ = [
    "Controller",
    "ControllerBase",
    "ControlStep",
    "StepInfo",
    "OPTIMAL",
    "INFEASIBLE",
    "SOLVER_FAILED",
    "WORSE_THAN_ACTION",
    "NONFINITE",
    "TrackingCost",
    "evaluate_cost",
    "ActionValues",
    "EmbeddedActionValues",
    "QuadraticActionValues",
    "ModelActionValues",
    "make_action_values",
    "as_actions",
    "ActionLP",
    "LPSolution",
    "ActionSetController",
    "ExpectationConstraint",
    "chance_constraint",
    "ChanceConstraint",
    "greedy_controller",
    "ContinuousController",
    "NLP_SOLVERS",
    "LP_BACKENDS",
    "NLPBackend",
    "SolverOutcome",
    "LPOutcome",
    "nlp_backend",
    "lp_backend",
]
