"""Discretisation of a continuous-time model over a step ``dt``."""

from __future__ import annotations

from typing import Any

import casadi as ca

from ..base.errors import SolverError, ValidationError
from ..base.validation import as_int, check_kwargs_empty, check_positive
from ..blocks.models import ContinuousModel, symbols
from .discrete_model import DiscreteModel

__all__ = ["discretize", "METHODS"]

EXPLICIT = ("euler", "rk4")
INTEGRATORS = ("cvodes", "idas", "collocation")
METHODS = EXPLICIT + INTEGRATORS


def discretize(
    model: ContinuousModel,
    dt: float,
    method: str = "rk4",
    substeps: int = 1,
    integrator_options: dict[str, Any] | None = None,
    **kwargs: Any,
) -> DiscreteModel:
    """Discretise ``model`` over a step ``dt``.

    Parameters
    ----------
    model : ContinuousModel
    dt : float
        Step length (> 0). The right-hand side sees time measured from the start of the step.
    method : {"rk4", "euler", "cvodes", "idas", "collocation"}
        Explicit Runge-Kutta (classic RK4), forward Euler, or a CasADi integrator plugin.
    substeps : int
        Number of equal sub-steps of an explicit method (ignored by integrator plugins).
    integrator_options : dict, optional
        Options passed to ``casadi.integrator`` (e.g. ``{"abstol": 1e-12}``).

    Returns
    -------
    DiscreteModel
        With ``function(x, u, p) -> x_next``.
    """
    check_kwargs_empty(kwargs, "discretize()")
    if not isinstance(model, ContinuousModel):
        raise TypeError(f"model: expected a ContinuousModel, got {type(model).__name__}")
    dt = float(check_positive(dt, "dt"))
    if method not in METHODS:
        raise ValidationError(f"method: expected one of {list(METHODS)}, got {method!r}")
    substeps = as_int(substeps, "substeps", minimum=1)
    if method in EXPLICIT:
        x, u, p, _ = symbols(model.signature)
        x_next = _explicit(model.function, method, x, u, p, dt, int(substeps))
    else:
        # Integrator plugins are called on MX symbols (they cannot be expanded to SX).
        x, u, p, _ = symbols(model.signature, ca.MX)
        x_next = _plugin(model, method, x, u, p, dt, integrator_options or {})
    step = ca.Function(f"{model.name}_step", [x, u, p], [x_next], ["x", "u", "p"], ["x_next"])
    return DiscreteModel(step, signature=model.signature, dt=dt, name=model.name)


def _explicit(f: ca.Function, method: str, x, u, p, dt: float, substeps: int):
    h = dt / substeps
    t = 0.0
    for _ in range(substeps):
        if method == "euler":
            x = x + h * f(t, x, u, p)
        else:
            k1 = f(t, x, u, p)
            k2 = f(t + h / 2, x + h / 2 * k1, u, p)
            k3 = f(t + h / 2, x + h / 2 * k2, u, p)
            k4 = f(t + h, x + h * k3, u, p)
            x = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        t += h
    return x


def _plugin(model: ContinuousModel, plugin: str, x, u, p, dt: float, options: dict[str, Any]):
    xs, us, ps, _ = symbols(model.signature)
    t = ca.SX.sym("t")
    up = ca.vertcat(us, ps)
    dae = {"x": xs, "p": up, "t": t, "ode": model.function(t, xs, us, ps)}
    try:
        integrator = ca.integrator(f"{model.name}_{plugin}", plugin, dae, 0.0, dt, options)
    except RuntimeError as exc:
        raise SolverError(f"could not build the CasADi integrator {plugin!r} with options {options}: {exc}") from None
    return integrator(x0=x, p=ca.vertcat(u, p))["xf"]
