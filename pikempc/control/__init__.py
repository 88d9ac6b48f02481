"""Controllers: the protocol, the action-set (argmin / LP) controller and the continuous-u NLP controller."""

from .protocol import (
    INFEASIBLE,
    OPTIMAL,
    SOLVER_FAILED,
    WORSE_THAN_ACTION,
    ControlStep,
    Controller,
    ControllerBase,
    StepInfo,
)

__all__ = [
    "Controller",
    "ControllerBase",
    "ControlStep",
    "StepInfo",
    "OPTIMAL",
    "INFEASIBLE",
    "SOLVER_FAILED",
    "WORSE_THAN_ACTION",
]
