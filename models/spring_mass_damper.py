"""Spring-mass-damper of PAPER.md section 5.1: ``m qdd = -b qd - k q``, state ``[q, qd]``.

The true system is damped (``b = 0.5``); the prior is the same model without damping
(``b = 0``). One step is the exact flow over ``dt`` (matrix exponential).
"""

from __future__ import annotations

import casadi as ca
import numpy as np
import scipy.linalg

import pikempc as pk

__all__ = [
    "PARAMETERS",
    "DT",
    "PARTIAL_REGION",
    "FULL_REGION",
    "INITIAL_STATE_REGION",
    "continuous_model",
    "exact_step",
    "true_model",
    "prior_model",
    "sample_data",
]

PARAMETERS = {"m": 1.0, "k": 1.0, "b": 0.5}
DT = 0.1
PARTIAL_REGION = ([0.0, 0.0], [0.15, 0.15])
FULL_REGION = ([-0.15, -0.15], [0.15, 0.15])
INITIAL_STATE_REGION = ([-0.1, -0.1], [0.1, 0.1])
NOISE_STD = 1e-5


def _rhs(t, x, u, p):
    return ca.vertcat(x[1], (-p["b"] * x[1] - p["k"] * x[0]) / p["m"])


def continuous_model(**parameters: float) -> pk.ContinuousModel:
    """The continuous-time model with PAPER.md's parameters, overridden by ``parameters``."""
    model = pk.ContinuousModel(_rhs, states=["q", "qd"], parameters=PARAMETERS, name="spring_mass_damper")
    return model.with_parameters(**parameters)


def exact_step(dt: float = DT, **parameters: float) -> pk.DiscreteModel:
    """The exact flow over ``dt``: ``x_next = expm(A dt) x`` with ``A = [[0, 1], [-k/m, -b/m]]``."""
    p = continuous_model(**parameters).parameters
    a = np.array([[0.0, 1.0], [-p["k"] / p["m"], -p["b"] / p["m"]]])
    flow = ca.DM(scipy.linalg.expm(a * dt))
    return pk.DiscreteModel.from_function(
        lambda x, u, _: ca.mtimes(flow, x), states=["q", "qd"], dt=dt, name="spring_mass_damper"
    )


def true_model(dt: float = DT) -> pk.DiscreteModel:
    """The damped system (b = 0.5)."""
    return exact_step(dt)


def prior_model(dt: float = DT) -> pk.DiscreteModel:
    """The prior: the undamped system (b = 0)."""
    return exact_step(dt, b=0.0)


def sample_data(region: tuple, n: int, rng: int | np.random.Generator | None = None, noise_std: float = NOISE_STD) -> pk.TransitionData:
    """``n`` transitions of the true system from states uniform in ``region``, with observation noise."""
    gen = np.random.default_rng(rng)
    X = pk.uniform_box(region[0], region[1], n, gen)
    return pk.sample_transitions(true_model(), X, noise_std=noise_std, rng=gen)
