"""The controller protocol shared by every controller and by the closed-loop simulator.

A controller maps the current state ``x`` (shape (n_states,)), the step index ``t`` and the
current reference (shape (n_reference,), or (H, n_reference) for controllers that look H
steps ahead) to an input of shape (n_inputs,):

>>> step = controller.step(x, t, reference)     # doctest: +SKIP
>>> step.u, step.info.status, step.info.cost   # doctest: +SKIP
>>> u = controller(x, t, reference)            # the input only  # doctest: +SKIP

The simulator relies only on :class:`Controller`: ``n_inputs``, ``n_reference``,
``reference_horizon`` (``None`` for one reference row per step), ``step`` and ``reset``.
Optionally, ``embedding``: the fitted :class:`~pikempc.KernelEmbedding` the controller's costs
come from, or None; the simulator reads it with ``getattr(controller, "embedding", None)`` and
records its data support ``embedding.support(x_k, u_k)`` at every step, after the run.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Protocol, runtime_checkable

import numpy as np

from ..base.errors import ShapeError
from ..base.validation import as_point, as_samples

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
]

#: The step was solved to optimality (argmin, LP or NLP).
OPTIMAL = "optimal"
#: The constrained LP has no feasible point; the documented fallback was applied.
INFEASIBLE = "infeasible"
#: A numerical solver failed (or raised); the documented fallback was applied.
SOLVER_FAILED = "solver_failed"
#: The NLP converged to a point worse than the warm start; the warm start was returned.
WORSE_THAN_ACTION = "worse_than_action"
#: No action had a finite expected cost (e.g. the prior is undefined at the state); the
#: controller's documented fallback input was returned and the reported cost is NaN.
NONFINITE = "nonfinite"


@dataclass(frozen=True)
class StepInfo:
    """What one control step did.

    Attributes
    ----------
    status : str
        ``"optimal"``, ``"infeasible"``, ``"solver_failed"``, ``"worse_than_action"``,
        ``"nonfinite"``, or a
        solver's own return status (e.g. IPOPT's ``"Maximum_Iterations_Exceeded"``).
    cost : float
        The controller's objective at the returned input (e.g. the embedded expected cost).
    solve_time : float
        Wall-clock seconds spent inside the controller for this step.
    fallback : bool
        True when the returned input is the documented fallback, not the solver's answer.
    details : dict
        Controller-specific extras (e.g. ``"gamma"``, ``"action_index"``, ``"iterations"``).
    """

    status: str
    cost: float
    solve_time: float
    fallback: bool = False
    details: dict[str, Any] = field(default_factory=dict)

    @property
    def success(self) -> bool:
        """True when the step was solved (status ``"optimal"``) without a fallback."""
        return self.status == OPTIMAL and not self.fallback


@dataclass(frozen=True)
class ControlStep:
    """An input and what it took to compute it.

    Attributes
    ----------
    u : ndarray of shape (n_inputs,)
    info : StepInfo
    """

    u: np.ndarray
    info: StepInfo


@runtime_checkable
class Controller(Protocol):
    """Anything the simulator can run.

    Attributes
    ----------
    n_inputs : int
    n_reference : int
        Width of one reference row (0 when the controller takes no reference).
    reference_horizon : int or None
        None: ``step`` receives one reference row of shape (n_reference,). An integer H:
        ``step`` receives the next H rows, shape (H, n_reference) (MPC-style controllers).
    embedding : KernelEmbedding or None, optional
        Not part of the protocol's required members: a controller built on a fitted embedding
        may expose it (the library's controllers do; None for a model-only controller), and
        :func:`~pikempc.simulate` then records ``SimulationResult.support``.
    """

    n_inputs: int
    n_reference: int
    reference_horizon: int | None

    def step(self, x: Any, t: int = 0, reference: Any = None) -> ControlStep:
        """The input for state ``x`` at step index ``t`` with the given reference."""
        ...

    def reset(self) -> None:
        """Forget any warm-start state before a new closed-loop run."""
        ...


class ControllerBase:
    """Shared plumbing: argument checks, ``__call__`` and ``last_info``.

    Subclasses set ``n_states``, ``n_inputs``, ``n_reference`` and implement
    :meth:`_step` taking validated ``x`` (n_states,) and reference (n_reference,) or
    (H, n_reference).
    """

    n_states: int
    n_inputs: int
    n_reference: int = 0
    reference_horizon: int | None = None
    last_info: StepInfo | None = None

    def step(self, x: Any, t: int = 0, reference: Any = None) -> ControlStep:
        """Compute the input for state ``x`` (shape (n_states,)) at step ``t``.

        Parameters
        ----------
        x : array_like of shape (n_states,)
        t : int
            Step index (informative for time-invariant controllers).
        reference : array_like of shape (n_reference,), optional
            Required when ``n_reference > 0``; (H, n_reference) if ``reference_horizon`` is H.

        Returns
        -------
        ControlStep
        """
        x = as_point(x, "x", self.n_states)
        ref = self._check_reference(reference)
        out = self._step(x, int(t), ref)
        self.last_info = out.info
        return out

    def __call__(self, x: Any, t: int = 0, reference: Any = None) -> np.ndarray:
        """The input only, array of shape (n_inputs,); see :meth:`step`."""
        return self.step(x, t, reference).u

    def reset(self) -> None:
        """Forget the last step's information (stateless controllers keep nothing else)."""
        self.last_info = None

    def _check_reference(self, reference: Any) -> np.ndarray:
        if self.n_reference == 0:
            if reference is not None and np.size(reference) != 0:
                raise ShapeError(f"reference: this controller takes no reference, got shape {np.shape(reference)}")
            return np.zeros(0)
        if reference is None:
            raise ShapeError(f"reference: expected an array of shape ({self.n_reference},), got None")
        if self.reference_horizon is None:
            if np.ndim(reference) != 1:
                raise ShapeError(f"reference: expected an array of shape ({self.n_reference},), got shape {np.shape(reference)}")
            return as_point(reference, "reference", self.n_reference)
        H = self.reference_horizon
        return as_samples(reference, "reference", n_dim=self.n_reference, n_samples=H)

    def _step(self, x: np.ndarray, t: int, reference: np.ndarray) -> ControlStep:  # pragma: no cover
        raise NotImplementedError
