"""The per-step result of the MPC controller (a StepInfo with the plan attached)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..control.protocol import StepInfo

__all__ = ["MPCStepInfo"]


def _empty() -> np.ndarray:
    return np.zeros((0, 0))


@dataclass(frozen=True)
class MPCStepInfo(StepInfo):
    """What one MPC step did: a :class:`~pikempc.control.StepInfo` plus the plan.

    Attributes
    ----------
    status, cost, solve_time, fallback, details
        As in StepInfo. ``cost`` is the NLP objective of the returned plan (the solver's plan,
        or on failure the shifted previous plan with its own slacks); ``inf`` when the
        first-step weights were not finite (see :class:`~pikempc.mpc.MPCController`). ``details`` repeats ``iterations`` and
        ``solver_status`` for generic consumers, and has ``state_violation``, the plan's largest
        state-constraint violation ``max(h(x_k), 0)`` over x_1..x_H.
    predicted_states : ndarray of shape (H + 1, n_states)
        ``x_0`` (the measured state) and the predicted ``x_1..x_H`` of the returned plan.
    predicted_inputs : ndarray of shape (H, n_inputs)
        The plan; its first row is the applied input.
    iterations : int
        Solver iterations of this step.
    solver_status : str
        The solver's own return status (e.g. ``"Solve_Succeeded"``), or the exception text.
    embedded_probability : ndarray of shape (n_chance,)
        Per chance constraint, the embedded probability of the **exact** indicator of the set
        at the applied input (for a model prediction: 0 or 1 at the predicted next state).
    smoothed_probability : ndarray of shape (n_chance,)
        The same for the smoothed indicator (what the NLP constrained at the first step).
    max_slack : float
        Largest slack of the soft constraints of the returned plan (0 without soft constraints).
    """

    predicted_states: np.ndarray = field(default_factory=_empty)
    predicted_inputs: np.ndarray = field(default_factory=_empty)
    iterations: int = 0
    solver_status: str = ""
    embedded_probability: np.ndarray = field(default_factory=lambda: np.zeros(0))
    smoothed_probability: np.ndarray = field(default_factory=lambda: np.zeros(0))
    max_slack: float = 0.0

    def summary(self) -> dict[str, Any]:
        """A JSON-friendly summary of the step.

        Returns
        -------
        dict
            Status, cost, solve time, fallback flag, iterations, solver status, the embedded
            probabilities (a list of floats), largest slack and state violation: plain Python values only.
        """
        return {
            "status": self.status,
            "cost": float(self.cost),
            "solve_time_s": float(self.solve_time),
            "fallback": bool(self.fallback),
            "iterations": int(self.iterations),
            "solver_status": self.solver_status,
            "embedded_probability": [float(v) for v in self.embedded_probability],
            "max_slack": float(self.max_slack),
            "state_violation": float(self.details.get("state_violation", 0.0)),
        }
