"""Closed-loop rollout of any plant under any controller (the one stateful shell)."""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..base.errors import NonFiniteError, ShapeError, ValidationError
from ..base.validation import Rng, as_int, as_point, as_samples, check_kwargs_empty
from ..control.protocol import ControlStep, Controller, StepInfo
from ..tools.discrete_model import DiscreteModel

__all__ = ["SimulationResult", "simulate", "tracking_errors"]


@dataclass(frozen=True)
class SimulationResult:
    """A closed-loop run of ``n_steps`` steps.

    Attributes
    ----------
    time : ndarray of shape (n_steps + 1,)
        ``t0 + k * dt`` (``dt`` of the plant, 1 when it has none).
    states : ndarray of shape (n_steps + 1, n_states)
        ``states[0]`` is x0, ``states[k + 1]`` the plant's answer to ``inputs[k]``.
    inputs : ndarray of shape (n_steps, n_inputs)
    references : ndarray of shape (n_steps, n_reference)
        The reference row given to the controller at each step (n_reference may be 0).
    costs : ndarray of shape (n_steps,)
        The controller's objective at each step (``StepInfo.cost``, e.g. an embedded cost).
    stage_costs : ndarray of shape (n_steps,) or None
        ``stage_cost(states[k + 1], references[k])`` when a stage cost was given.
    status : tuple of str, length n_steps
        Per-step solver status.
    fallback : ndarray of bool, shape (n_steps,)
        Per-step flag: the controller returned its documented fallback.
    step_times : ndarray of shape (n_steps,)
        Wall-clock seconds of each ``controller.step`` call, measured by the simulator.
    parameters : ndarray of shape (n_steps, n_parameters)
        The plant parameters (e.g. the sampled disturbance) used at each step.
    infos : tuple of StepInfo
    support : ndarray of shape (n_steps,) or None
        The data support ``embedding.support(states[k], inputs[k])`` in [0, 1] of each step
        when the controller exposes an ``embedding`` (computed once after the run, outside the
        step timing), else None.
    update_times : ndarray of shape (n_steps,) or None
        With ``simulate(..., learn=True)``: the seconds of each embedding update after a step.
    """

    time: np.ndarray
    states: np.ndarray
    inputs: np.ndarray
    references: np.ndarray
    costs: np.ndarray
    stage_costs: np.ndarray | None
    status: tuple[str, ...]
    fallback: np.ndarray
    step_times: np.ndarray
    parameters: np.ndarray
    infos: tuple[StepInfo, ...]
    support: np.ndarray | None = None
    update_times: np.ndarray | None = None

    @property
    def n_steps(self) -> int:
        return self.inputs.shape[0]

    @property
    def state_violation(self) -> np.ndarray:
        """Per-step largest state-constraint violation of the controller's plan, shape (n_steps,):
        ``infos[k].details["state_violation"]`` (an MPC step's ``max(h(x_j), 0)`` over its predicted
        states), 0 for a step whose controller reports none."""
        return np.array([float(i.details.get("state_violation", 0.0)) for i in self.infos])

    @property
    def control_time(self) -> float:
        """Total seconds spent in the controller over the run."""
        return float(np.sum(self.step_times))

    def tracking_errors(self, indices: tuple[int, ...] | None = None) -> np.ndarray:
        """Per-step squared error ``||states[k + 1][indices] - references[k]||^2``; see :func:`pikempc.tracking_errors`.

        Parameters
        ----------
        indices : sequence of int, optional
            The n_reference state coordinates compared; default the first n_reference.

        Returns
        -------
        ndarray of shape (n_steps,)
            Its sum is the run's tracking error E.
        """
        if self.references.shape[1] == 0:
            raise ValidationError("tracking_errors: the run has no reference")
        return tracking_errors(self.states, self.references, indices)

    def plot(self, **kwargs: Any) -> Any:
        """Figure of states, inputs, costs, step times and the data support (if recorded).

        Parameters
        ----------
        **kwargs
            ``axes`` (to overlay several runs) and ``label``, passed on to
            :func:`pikempc.plotting.closed_loop.plot_simulation`.

        Returns
        -------
        matplotlib.figure.Figure
        """
        from ..plotting.closed_loop import plot_simulation

        return plot_simulation(self, **kwargs)


def tracking_errors(states: Any, references: Any, indices: tuple[int, ...] | None = None) -> np.ndarray:
    """Per-step squared error ``||states[k + 1][indices] - references[k]||^2``, shape (n_steps,).

    The one implementation of the tracking error (:meth:`SimulationResult.tracking_errors`
    uses it); its sum over the steps is the tracking error E of a run.

    Parameters
    ----------
    states : array_like of shape (n_steps + 1, n_states)
        ``states[0]`` is x0.
    references : array_like of shape (n_steps, n_reference)
        The reference of each step, compared with the state it leads to.
    indices : sequence of int, optional
        The n_reference state coordinates compared; default the first n_reference.

    Returns
    -------
    ndarray of shape (n_steps,)
    """
    states = np.asarray(states, dtype=np.float64)
    references = np.asarray(references, dtype=np.float64)
    if states.ndim != 2 or references.ndim != 2 or states.shape[0] != references.shape[0] + 1 or references.shape[1] == 0:
        raise ShapeError(
            f"states, references: expected shapes (n_steps + 1, n_states) and (n_steps, n_reference) with "
            f"n_reference >= 1, got {states.shape} and {references.shape}"
        )
    n_ref = references.shape[1]
    idx = tuple(range(n_ref)) if indices is None else tuple(int(i) for i in indices)
    if len(idx) != n_ref:
        raise ShapeError(f"indices: expected {n_ref} state indices (one per reference column), got {len(idx)}")
    if any(i < 0 or i >= states.shape[1] for i in idx):
        raise ShapeError(f"indices: expected state indices in [0, {states.shape[1]}), got {list(idx)}")
    diff = states[1:, list(idx)] - references
    return np.sum(diff**2, axis=1)


def simulate(
    plant: DiscreteModel,
    controller: Controller,
    x0: Any,
    n_steps: int,
    reference: Any = None,
    disturbance: Callable[[np.random.Generator], Any] | Any = None,
    rng: Rng = None,
    stage_cost: Callable[[np.ndarray, np.ndarray], float] | None = None,
    t0: float = 0.0,
    learn: bool = False,
    **kwargs: Any,
) -> SimulationResult:
    """Run ``controller`` on ``plant`` for ``n_steps`` steps from ``x0``.

    Parameters
    ----------
    plant : DiscreteModel
        The true system ``x_next = F(x, u, p)``.
    controller : Controller
        Anything with ``step(x, t, reference) -> ControlStep`` (see :mod:`pikempc.control.protocol`).
    x0 : array_like of shape (n_states,)
    n_steps : int
    reference : array_like or callable, optional
        Array of shape (n_rows, n_reference) with n_rows >= n_steps (row k is the reference
        of step k), or a callable ``reference(k) -> (n_reference,)``. Controllers with
        ``reference_horizon = H`` receive rows k..k+H-1 (the last row repeated past the end).
    disturbance : callable or array_like, optional
        ``disturbance(rng) -> (n_parameters,)`` sampled once per step (held over the step),
        or an array of shape (n_steps, n_parameters). None: the plant's default parameters.
    rng : int, Generator or None
        Randomness of the disturbance (and nothing else).
    stage_cost : callable, optional
        ``stage_cost(x_next, reference_row) -> float`` recorded in ``stage_costs``.
    t0 : float
    learn : bool, default False
        Feed every observed transition ``(x_k, u_k, x_{k+1})`` to the controller's embedding
        (:meth:`~pikempc.KernelEmbedding.update`) after the step, so that it learns while it
        runs; the seconds of each update are in ``update_times``. The embedding is changed in
        place. The recorded support is that of the final embedding.

    Returns
    -------
    SimulationResult
    """
    check_kwargs_empty(kwargs, "simulate()")
    if not isinstance(plant, DiscreteModel):
        raise TypeError(f"plant: expected a pikempc DiscreteModel, got {type(plant).__name__}")
    if not callable(getattr(controller, "step", None)):
        raise TypeError(f"controller: expected an object with step(x, t, reference), got {type(controller).__name__}")
    n_steps = as_int(n_steps, "n_steps")
    n_u = int(getattr(controller, "n_inputs", plant.n_inputs))
    if n_u != plant.n_inputs:
        raise ShapeError(f"controller: expected {plant.n_inputs} inputs (the plant's), got a controller with {n_u}")
    x = as_point(x0, "x0", plant.n_states)
    n_ref = int(getattr(controller, "n_reference", 0))
    horizon = getattr(controller, "reference_horizon", None)
    refs = _reference_rows(reference, n_steps, n_ref, 1 if horizon is None else int(horizon))
    gen = np.random.default_rng(rng)
    params = _parameters(disturbance, plant, n_steps)
    learner = getattr(controller, "embedding", None) if learn else None
    if learn and learner is None:
        raise TypeError(f"learn=True: expected a controller on a KernelEmbedding (with an .embedding), got {type(controller).__name__}")
    if hasattr(controller, "reset"):
        controller.reset()

    states = np.empty((n_steps + 1, plant.n_states))
    states[0] = x
    inputs = np.empty((n_steps, plant.n_inputs))
    step_times = np.empty(n_steps)
    update_times = np.zeros(n_steps) if learner is not None else None
    costs = np.empty(n_steps)
    used_params = np.empty((n_steps, plant.n_parameters))
    stage = None if stage_cost is None else np.empty(n_steps)
    infos: list[StepInfo] = []
    for k in range(n_steps):
        ref = refs[k] if horizon is None else refs[k : k + int(horizon)]
        if n_ref == 0:
            ref = None
        start = time.perf_counter()
        out = controller.step(states[k], k, ref)
        step_times[k] = time.perf_counter() - start
        if not isinstance(out, ControlStep):
            raise TypeError(f"controller.step: expected a ControlStep, got {type(out).__name__}")
        u = np.asarray(out.u, dtype=np.float64)
        if u.shape != (plant.n_inputs,):
            raise ShapeError(f"controller.step: expected an input of shape ({plant.n_inputs},), got shape {u.shape}")
        if not np.all(np.isfinite(u)):
            raise NonFiniteError(f"controller.step: returned a non-finite input {u.tolist()} at step {k}")
        p = params(gen, k)
        used_params[k] = p
        states[k + 1] = plant(states[k], u, p[None, :])[0]
        inputs[k] = u
        costs[k] = out.info.cost
        infos.append(out.info)
        if stage is not None:
            stage[k] = float(stage_cost(states[k + 1], refs[k]))
        if update_times is not None:
            start = time.perf_counter()
            learner.update(states[k], u if u.size else None, states[k + 1])
            update_times[k] = time.perf_counter() - start
    embedding = getattr(controller, "embedding", None)
    support = None if embedding is None else _support(embedding, states[:-1], inputs)
    dt = 1.0 if plant.dt is None else plant.dt
    return SimulationResult(
        time=float(t0) + dt * np.arange(n_steps + 1),
        states=states,
        inputs=inputs,
        references=refs[:n_steps].copy(),
        costs=costs,
        stage_costs=stage,
        status=tuple(info.status for info in infos),
        fallback=np.array([info.fallback for info in infos], dtype=bool),
        step_times=step_times,
        parameters=used_params,
        infos=tuple(infos),
        support=support,
        update_times=update_times,
    )


def _support(embedding: Any, states: np.ndarray, inputs: np.ndarray) -> np.ndarray:
    """The data support of every visited (state, input) pair in one batched call, shape (n_steps,)."""
    if states.shape[0] == 0:
        return np.zeros(0)
    support = np.asarray(embedding.support(states, inputs if inputs.shape[1] else None), dtype=np.float64)
    if support.shape != (states.shape[0],):
        raise ShapeError(f"controller.embedding.support: expected an array of shape ({states.shape[0]},), got shape {support.shape}")
    return support


def _reference_rows(reference: Any, n_steps: int, n_ref: int, horizon: int) -> np.ndarray:
    """Reference rows of shape (n_steps + horizon - 1, n_ref), the last row repeated if needed."""
    n_rows = n_steps + horizon - 1
    if n_ref == 0:
        if reference is not None:
            raise ShapeError("reference: the controller takes no reference (n_reference = 0), got one")
        return np.zeros((n_rows, 0))
    if reference is None:
        raise ShapeError(f"reference: the controller needs a reference of shape ({n_steps}, {n_ref}), got None")
    if callable(reference):
        rows = [as_point(reference(k), f"reference({k})", n_ref) for k in range(n_rows)]
        return np.array(rows).reshape(n_rows, n_ref)
    arr = np.asarray(reference, dtype=np.float64)
    if arr.ndim != 2 or arr.shape[1] != n_ref or arr.shape[0] < n_steps:
        raise ShapeError(f"reference: expected an array of shape ({n_steps}, {n_ref}) (one row per step), got shape {arr.shape}")
    arr = as_samples(arr, "reference", n_dim=n_ref)
    if arr.shape[0] < n_rows:
        arr = np.vstack([arr, np.repeat(arr[-1:], n_rows - arr.shape[0], axis=0)])
    return arr


def _parameters(disturbance: Any, plant: DiscreteModel, n_steps: int) -> Callable[[np.random.Generator, int], np.ndarray]:
    n_p = plant.n_parameters
    default = plant.signature.parameter_vector()
    if disturbance is None:
        return lambda gen, k: default
    if callable(disturbance):

        def draw(gen: np.random.Generator, k: int) -> np.ndarray:
            value = np.asarray(disturbance(gen), dtype=np.float64)
            if value.shape != (n_p,):
                raise ShapeError(f"disturbance: expected an array of shape ({n_p},) (the plant's parameters), got shape {value.shape}")
            if not np.all(np.isfinite(value)):
                raise NonFiniteError(f"disturbance: returned non-finite values {value.tolist()} at step {k}")
            return value

        return draw
    table = as_samples(disturbance, "disturbance", n_dim=n_p, n_samples=n_steps)
    return lambda gen, k: table[k]
