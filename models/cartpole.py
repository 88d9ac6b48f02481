"""A cart-pole: true model with a force disturbance, a prior with the wrong masses and friction, data.

State ``x = (p, v, theta, omega)``: cart position (m), cart velocity, pole angle from upright
(rad) and its rate; input ``u = F`` (N), the force on the cart, in ``INPUT_BOX``. With cart
mass ``M``, pole mass ``m`` (a point mass at distance ``l`` from the pivot), viscous cart
friction ``b`` and pivot friction ``c``:

.. math:: (M + m)\\ddot p + m l \\cos\\theta\\,\\ddot\\theta = F + w - b\\dot p + m l \\dot\\theta^2 \\sin\\theta,
          \\qquad m l \\cos\\theta\\,\\ddot p + m l^2 \\ddot\\theta = m g l \\sin\\theta - c\\dot\\theta

discretised by RK4 with ``DT = 0.05`` s. The disturbance ``w`` (N, a parameter held over each
step) is Gaussian with standard deviation ``DISTURBANCE_STD``. The prior is the same model
with the wrong cart and pole masses and no friction (:data:`PRIOR`, against :data:`TRUE`) and
``w = 0``; the oracle is the true model with ``w = 0`` (its mean, ``w`` entering linearly).

Examples
--------
>>> from pikempc.models import cartpole
>>> plant, prior = cartpole.true_model(), cartpole.prior_model()
>>> data = cartpole.sample_data(200, rng=0)
>>> data.X.shape, data.U.shape
((200, 4), (200, 1))
"""

from __future__ import annotations

import casadi as ca
import numpy as np

import pikempc as pk

__all__ = [
    "DT",
    "GRAVITY",
    "TRUE",
    "PRIOR",
    "DISTURBANCE_STD",
    "INPUT_BOX",
    "POSITION_LIMIT",
    "STATE_LOW",
    "STATE_HIGH",
    "continuous_model",
    "true_model",
    "prior_model",
    "mean_model",
    "disturbance",
    "sample_data",
    "initial_state",
]

DT = 0.05
GRAVITY = 9.81
#: The true physical parameters: cart mass M, pole mass m, pole length l, cart friction b, pivot friction c.
TRUE = {"M": 1.0, "m": 0.3, "l": 0.5, "b": 1.0, "c": 0.05}
#: The prior's: the cart half as heavy, the pole lighter, no friction (length and gravity right).
PRIOR = {"M": 0.5, "m": 0.2, "l": 0.5, "b": 0.0, "c": 0.0}
DISTURBANCE_STD = 0.2
INPUT_BOX = pk.InputBox([-10.0], [10.0])
#: The cart position limit |p| <= 0.5 of the example.
POSITION_LIMIT = 0.5
#: The data region around the upright: (p, v, theta, omega).
STATE_LOW = np.array([-0.8, -2.0, -0.6, -3.0])
STATE_HIGH = -STATE_LOW


def _rhs(params: dict[str, float]):
    M, m, l, b, c = (float(params[k]) for k in ("M", "m", "l", "b", "c"))

    def rhs(t, x, u, p):
        v, theta, omega = x[1], x[2], x[3]
        s, co = ca.sin(theta), ca.cos(theta)
        r1 = u[0] + p["w"] - b * v + m * l * omega**2 * s
        r2 = m * GRAVITY * l * s - c * omega
        det = m * l**2 * (M + m * s**2)
        acc = (m * l**2 * r1 - m * l * co * r2) / det
        alpha = ((M + m) * r2 - m * l * co * r1) / det
        return ca.vertcat(v, acc, omega, alpha)

    return rhs


def continuous_model(params: dict[str, float] | None = None) -> pk.ContinuousModel:
    """The cart-pole in continuous time with the force disturbance parameter ``w`` (default 0).

    ``params``: the physical parameters (keys of :data:`TRUE`), default :data:`TRUE`.
    """
    values = dict(TRUE if params is None else params)
    missing = sorted(set(TRUE) - set(values))
    if missing or not all(np.isfinite(float(values[k])) for k in TRUE) or min(values["M"], values["m"], values["l"]) <= 0:
        raise pk.ValidationError(f"params: expected finite {sorted(TRUE)} with M, m, l > 0, got {values}")
    return pk.ContinuousModel(_rhs(values), states=["p", "v", "theta", "omega"], inputs=["F"], parameters={"w": 0.0})


def true_model(method: str = "rk4") -> pk.DiscreteModel:
    """The discretised true cart-pole; the force disturbance ``w`` is its parameter, per step."""
    return pk.discretize(continuous_model(TRUE), DT, method=method)


def prior_model(method: str = "rk4") -> pk.DiscreteModel:
    """The prior: wrong masses, no friction (:data:`PRIOR`), ``w = 0``."""
    return pk.discretize(continuous_model(PRIOR), DT, method=method)


def mean_model(method: str = "rk4") -> pk.DiscreteModel:
    """The oracle's model: the true cart-pole at its mean disturbance ``w = 0``."""
    return true_model(method)


def disturbance(rng: np.random.Generator) -> np.ndarray:
    """One force disturbance ``w`` of shape (1,), Gaussian with standard deviation DISTURBANCE_STD."""
    return rng.normal(0.0, DISTURBANCE_STD, size=1)


def sample_data(M: int, rng: int | np.random.Generator | None = None) -> pk.TransitionData:
    """``M`` disturbed transitions of the true plant: states uniform in the data region, inputs uniform in the box."""
    gen = np.random.default_rng(rng)
    X = pk.uniform_box(STATE_LOW, STATE_HIGH, int(M), gen)
    U = INPUT_BOX.sample(int(M), gen)
    return pk.sample_transitions(true_model(), X, U, parameters=lambda g, n: g.normal(0.0, DISTURBANCE_STD, size=(n, 1)), rng=gen)


def initial_state(rng: int | np.random.Generator | None = None) -> np.ndarray:
    """A perturbed start near the position limit, the pole falling towards it (the cart must move
    towards the limit to catch it): with a random sign ``sigma``, ``p = sigma [0.2, 0.3]``,
    ``theta = sigma [0.1, 0.2]`` rad, ``omega = sigma [0, 0.3]`` rad/s, ``v = 0``."""
    gen = np.random.default_rng(rng)
    sign = gen.choice([-1.0, 1.0])
    return sign * np.array([gen.uniform(0.2, 0.3), 0.0, gen.uniform(0.1, 0.2), gen.uniform(0.0, 0.3)])
