"""The MPC controller's first input over a finite action set (its ``actions`` argument)."""

from __future__ import annotations

from typing import Any

import numpy as np

from ..control.action_values import make_action_values
from ..control.seeding import ActionSeeder
from .problem import MPCProblem
from .transcription import Transcription

__all__ = ["ActionStarts"]


class ActionStarts:
    """Best first input over a finite action set, by the first-step expected cost.

    The state part of the stage cost is evaluated over the actions by the embedding's own
    evaluator (or along the model), the input part exactly: the same split as the NLP, ranked
    by the seeder the continuous-u controller uses.
    """

    def __init__(self, problem: MPCProblem, actions: Any) -> None:
        self.problem = pb = problem
        self.transcription: Transcription | None = None
        values = make_action_values(
            pb.model, actions=actions, cost=pb.stage_cost.state_part, n_reference=pb.n_reference, box=pb.input_box
        )
        self.seeder = ActionSeeder(values, pb.stage_cost.input_part)
        self.actions = values.actions

    def improve(
        self, x: np.ndarray, reference: np.ndarray, weights: np.ndarray | None, U: np.ndarray, X: np.ndarray,
        S: np.ndarray, p: np.ndarray, cold: bool,
    ) -> tuple[np.ndarray, np.ndarray]:
        """The guess (U, X) with its first input replaced by the best action where that helps."""
        if not cold and self.problem.horizon > 1:
            return U, X
        best, J = self.seeder.best(x, reference[0], weights)
        if best.size == 0:  # no action has a finite cost here: keep the guess
            return U, X
        j = int(best[0])
        if not cold:
            tr = self.transcription
            if tr.first_step_cost(tr.pack(U, X, S), p) <= J[j]:
                return U, X
        U = U.copy()
        U[0] = self.actions[j]
        return U, self.problem.prediction.rollout(x, U)[1:]
