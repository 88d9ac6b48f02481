"""The nonholonomic vehicle of PAPER.md 5.3: true model with exponential disturbance, prior, data, target.

Dynamics ``x1' = u1 sin x3 + w1``, ``x2' = u1 cos x3 + w2``, ``x3' = u2 + w3`` with the
disturbance ``w`` added to the time derivative and held over each step of ``DT = 0.1`` s (it is
a parameter of the discrete model, sampled per step: each component exponential with scale 0.1,
mean 0.1). The prior is the same discretised model with ``w = 0``: it does not know the
disturbance.

``current`` (m/s, default 0) adds a uniform current to ``x1'`` of the true plant
(``x1' = u1 sin x3 + current + w1``), a term the prior does not know: ``true_model(current=-0.5)``,
``mean_model(current=-0.5)`` and ``sample_data(M, rng, current=-0.5)`` are the plant, oracle and
data of ``examples/unicycle_current.py``. With the default every model is the PAPER.md 5.3 one.

Examples
--------
>>> from pikempc.models import unicycle
>>> plant, prior = unicycle.true_model(), unicycle.prior_model()
>>> data = unicycle.sample_data(500, rng=0)
>>> data.X.shape, data.U.shape, data.Y.shape
((500, 3), (500, 2), (500, 3))
"""

from __future__ import annotations

import casadi as ca
import numpy as np

import pikempc as pk

__all__ = [
    "DT",
    "DISTURBANCE_SCALE",
    "STATE_LOW",
    "STATE_HIGH",
    "INPUT_BOX",
    "X0",
    "N_STEPS",
    "CURRENT",
    "CURRENT_X0",
    "continuous_model",
    "true_model",
    "prior_model",
    "mean_model",
    "disturbance",
    "sample_disturbances",
    "sample_data",
    "action_set",
    "tri",
    "target",
    "current_target",
    "tracking_error",
]

DT = 0.1
DISTURBANCE_SCALE = 0.1
#: The data region: states uniform in [-1.2, 1.2]^2 x [-pi, pi].
STATE_LOW = np.array([-1.2, -1.2, -np.pi])
STATE_HIGH = np.array([1.2, 1.2, np.pi])
#: The input box u = (v, omega) in [0.2, 1.5] x [-10.1, 10.1].
INPUT_BOX = pk.InputBox([0.2, -10.1], [1.5, 10.1])
X0 = np.array([-1.0, 0.0, np.pi / 2])
N_STEPS = 60
#: The head current of ``examples/unicycle_current.py`` (m/s, along x1), unknown to the prior.
CURRENT = -0.5
#: The start of the path in the current (``examples/unicycle_current.py``, ``online_learning.py``).
CURRENT_X0 = np.array([-1.0, 0.5, 3.0 * np.pi / 4.0])
#: How far the target of :func:`current_target` moves along x1 per step (5.3: 0.1).
CURRENT_SPEED = 0.035


def _rhs(current: float):
    def rhs(t, x, u, p):
        return ca.vertcat(u[0] * ca.sin(x[2]) + current + p["w1"], u[0] * ca.cos(x[2]) + p["w2"], u[1] + p["w3"])

    return rhs


def continuous_model(current: float = 0.0) -> pk.ContinuousModel:
    """The vehicle as a continuous-time model with disturbance parameters ``w1, w2, w3`` (default 0).

    ``current`` is a constant added to ``x1'`` (a uniform current along x1, m/s); it is part of
    the dynamics, not a parameter of the step, so the parameters stay ``(w1, w2, w3)``.
    """
    current = float(current)
    if not np.isfinite(current):
        raise pk.ValidationError(f"current: expected a finite speed (m/s), got {current!r}")
    return pk.ContinuousModel(_rhs(current), states=["x1", "x2", "x3"], inputs=["v", "omega"], parameters={"w1": 0.0, "w2": 0.0, "w3": 0.0})


def true_model(method: str = "rk4", *, current: float = 0.0) -> pk.DiscreteModel:
    """The discretised vehicle; the disturbance enters as parameters ``(w1, w2, w3)`` per step.

    ``current`` (default 0, the PAPER.md 5.3 plant) adds a uniform current to ``x1'``.
    """
    return pk.discretize(continuous_model(current), DT, method=method)


def prior_model(method: str = "rk4") -> pk.DiscreteModel:
    """The deterministic prior: the same discretised model with ``w = 0``."""
    return true_model(method).with_parameters(w1=0.0, w2=0.0, w3=0.0)


def mean_model(method: str = "rk4", *, current: float = 0.0) -> pk.DiscreteModel:
    """The true model (with its ``current``) at its mean disturbance ``w = (0.1, 0.1, 0.1)`` (the oracle's model).

    Exact for the mean of ``x1, x2`` in ``w1, w2`` (they enter linearly); ``w3`` enters through
    ``sin``/``cos``, where plugging in the mean differs from the true mean next state by
    O(Var(w3) dt^2) = O(1e-4).
    """
    m = DISTURBANCE_SCALE
    return true_model(method, current=current).with_parameters(w1=m, w2=m, w3=m)


def disturbance(rng: np.random.Generator) -> np.ndarray:
    """One disturbance ``w`` of shape (3,), each component exponential with scale 0.1."""
    return rng.exponential(DISTURBANCE_SCALE, size=3)


def sample_disturbances(rng: np.random.Generator, n: int) -> np.ndarray:
    """``n`` disturbances, shape (n, 3)."""
    return rng.exponential(DISTURBANCE_SCALE, size=(int(n), 3))


def sample_data(
    M: int,
    rng: int | np.random.Generator | None = None,
    *,
    current: float = 0.0,
    low: np.ndarray | None = None,
    high: np.ndarray | None = None,
) -> pk.TransitionData:
    """``M`` noisy transitions: states uniform in the data region, inputs uniform in the box, one disturbed step each.

    ``current`` is the true plant's (see :func:`true_model`); ``low`` and ``high`` (shape (3,))
    replace the data region ``[STATE_LOW, STATE_HIGH]``. With the defaults the draws are the
    PAPER.md 5.3 ones (same stream for the same ``rng``).
    """
    gen = np.random.default_rng(rng)
    low = STATE_LOW if low is None else np.asarray(low, dtype=np.float64)
    high = STATE_HIGH if high is None else np.asarray(high, dtype=np.float64)
    if low.shape != (3,) or high.shape != (3,) or not np.all(high > low):
        raise pk.ValidationError(f"low, high: expected two arrays of shape (3,) with high > low, got {low.tolist()} and {high.tolist()}")
    X = pk.uniform_box(low, high, M, gen)
    U = INPUT_BOX.sample(M, gen)
    return pk.sample_transitions(true_model(current=current), X, U, parameters=sample_disturbances, rng=gen)


def action_set(counts: tuple[int, int] = (10, 21)) -> pk.ActionSet:
    """The paper's 10 x 21 grid of P = 210 actions over [0.2, 1.2] x [-10.1, 10.1]."""
    return INPUT_BOX.grid(list(counts), low=[0.2, -10.1], high=[1.2, 10.1])


def tri(s: np.ndarray) -> np.ndarray:
    """Triangle wave of amplitude 0.5 and period 2: +0.5 at odd s, -0.5 at even s."""
    s = np.asarray(s, dtype=np.float64)
    return np.abs(np.mod(s + 1.0, 2.0) - 1.0) - 0.5


def target(n_steps: int = N_STEPS) -> np.ndarray:
    """The waypoints ``z_t = (0.1 t - 1, tri(0.1 t - 1))``, t = 0..n_steps-1, shape (n_steps, 2)."""
    s = 0.1 * np.arange(int(n_steps)) - 1.0
    return np.column_stack([s, tri(s)])


def current_target(n_steps: int = N_STEPS) -> np.ndarray:
    """The 5.3 path slowed to stay in the data region: ``z_t = (s_t, tri(s_t))``, ``s_t = -1 + 0.035 (t + 1)``, shape (n_steps, 2)."""
    s = -1.0 + CURRENT_SPEED * (np.arange(int(n_steps)) + 1.0)
    return np.column_stack([s, tri(s)])


def tracking_error(states: np.ndarray | pk.SimulationResult, reference: np.ndarray | None = None) -> float:
    """``E = sum_t ||(x1, x2)_{t+1} - z_t||^2`` of a run: a SimulationResult, or states (N + 1, 3) and reference (N, 2).

    The sum of :meth:`pikempc.SimulationResult.tracking_errors` (the library's one
    implementation, :func:`pikempc.tracking_errors`).
    """
    if isinstance(states, pk.SimulationResult):
        if reference is not None:
            raise TypeError("tracking_error: a SimulationResult carries its own references; pass no reference")
        return float(np.sum(states.tracking_errors((0, 1))))
    states, reference = np.asarray(states), np.asarray(reference)
    if states.ndim != 2 or reference.ndim != 2 or states.shape[0] != reference.shape[0] + 1:
        raise pk.ShapeError(f"states, reference: expected shapes (N + 1, 3) and (N, 2), got {states.shape} and {reference.shape}")
    return float(np.sum(pk.tracking_errors(states, reference, (0, 1))))
