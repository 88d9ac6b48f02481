"""H-step model predictive control with a kernel embedding (or a model) as prediction model.

>>> problem = MPCProblem(embedding, horizon=10, stage_cost=TrackingCost([0, 1]),
...                      input_box=box, reference=target)          # doctest: +SKIP
>>> controller = MPCController(problem)                               # doctest: +SKIP
>>> step = controller.step(x, t)                                      # doctest: +SKIP
>>> step.u, step.info.predicted_states, step.info.status              # doctest: +SKIP
"""

from .constraints import ChanceConstraint, StateConstraint, disk, state_box
from .controller import MPCController
from .prediction import PredictionModel
from .problem import MPCProblem
from .result import MPCStepInfo
from .transcription import NLP_SOLVERS, Transcription

__all__ = [
    "MPCProblem",
    "MPCController",
    "MPCStepInfo",
    "PredictionModel",
    "Transcription",
    "NLP_SOLVERS",
    "StateConstraint",
    "ChanceConstraint",
    "state_box",
    "disk",
]
