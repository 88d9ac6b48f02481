"""H-step model predictive control with a kernel embedding (or a model) as prediction model.

:class:`MPCProblem` states the problem (prediction model, horizon, costs of (x, u, reference),
input box and rate limits, state and chance constraints, a stored reference that shifts with
the step index); :class:`MPCController` transcribes it once into a multiple-shooting CasADi NLP
(solved by the real-time iteration, IPOPT, sqpmethod or fatrop; :data:`MPC_SOLVERS`) and implements the controller protocol of :mod:`pikempc.control`, so it runs
in :func:`pikempc.simulate`. The first predicted step uses the embedded expectation of the stage
cost exactly; later steps propagate the embedding's mean (an approximation, see
:mod:`pikempc.mpc.prediction`).

>>> problem = MPCProblem(embedding, horizon=10, stage_cost=TrackingCost([0, 1]),
...                      input_box=box, reference=target)          # doctest: +SKIP
>>> controller = MPCController(problem)                               # doctest: +SKIP
>>> step = controller.step(x, t)                                      # doctest: +SKIP
>>> step.u, step.info.predicted_states, step.info.status              # doctest: +SKIP
"""

from ..control.solvers import MPC_SOLVERS, NLP_SOLVERS, WARM_START_IPOPT
from .constraints import DEFAULT_EPS, DEFAULT_STATE_PENALTY, ChanceConstraint, StateConstraint, disk, state_box
from .controller import MPCController
from .linearize import Linearization, linearize, lqr_terminal_cost
from .prediction import PredictionModel
from .problem import MPCProblem
from .result import MPCStepInfo
from .transcription import Transcription

__all__ = [
    "MPCProblem",
    "MPCController",
    "WARM_START_IPOPT",
    "MPCStepInfo",
    "PredictionModel",
    "Transcription",
    "NLP_SOLVERS",
    "MPC_SOLVERS",
    "Linearization",
    "linearize",
    "lqr_terminal_cost",
    "StateConstraint",
    "ChanceConstraint",
    "state_box",
    "disk",
    "DEFAULT_EPS",
    "DEFAULT_STATE_PENALTY",
]
