"""The F-16 plant and closed loop as :class:`pikempc.ContinuousModel` objects.

Both wrap the same CasADi expressions as :func:`pikempc.models.f16.plant_function` and
:func:`pikempc.models.f16.closed_loop_function`, so they can be discretised with
:func:`pikempc.discretize` and used like any other pikempc model.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

import pikempc as pk

from ._autopilot import PULL, ROLL, mode_code
from ._controller import LqrGains, closed_loop_function, closed_loop_parameters, reference_gains
from ._plant import PARAM_NAMES, plant_expressions, plant_parameters
from ._tables import INPUT_NAMES, STATE_NAMES

__all__ = ["plant_model", "closed_loop_model", "CLOSED_LOOP_STATE_NAMES", "CLOSED_LOOP_PARAM_NAMES"]

CLOSED_LOOP_STATE_NAMES: tuple[str, ...] = STATE_NAMES + ("int_e_Nz", "int_e_ps", "int_e_Ny_r")
"""The 13 plant states, then the three LQR integrator states."""

CLOSED_LOOP_PARAM_NAMES: tuple[str, ...] = (
    ("is_roll", "is_pull")
    + PARAM_NAMES
    + tuple(f"K_{i}_{j}" for i in range(3) for j in range(8))
    + ("alpha_eq",)
    + tuple(f"u_eq_{n}" for n in INPUT_NAMES)
)
"""Closed-loop parameters: the GCAS mode indicators, then the plant parameters and the
controller in the order of :func:`pikempc.models.f16.closed_loop_parameters` (K row-major)."""


def plant_model(reading: str = "true", table_mode: str | None = None) -> pk.ContinuousModel:
    """The 13-state F-16 plant as a ``pikempc.ContinuousModel`` (inputs: throttle, surfaces in deg).

    Parameters
    ----------
    reading : {"true", "tables", "gravity", "tables+gravity", "literal"}
        Parameter defaults: the true model or a prior reading (:func:`pikempc.models.f16.plant_parameters`).
    table_mode : {"whole", "increment"}, optional
        Override the reading's table mode.

    Returns
    -------
    pikempc.ContinuousModel
        States :data:`pikempc.models.f16.STATE_NAMES`, inputs :data:`pikempc.models.f16.INPUT_NAMES`, parameters
        :data:`pikempc.models.f16.PARAM_NAMES`; e.g. ``pikempc.discretize(plant_model(), 0.01)``.
    """
    defaults = dict(zip(PARAM_NAMES, plant_parameters(reading, table_mode).tolist()))

    def rhs(t, x, u, p):
        return plant_expressions(x, u, ca.vertcat(*(p[n] for n in PARAM_NAMES)))[0]

    return pk.ContinuousModel(rhs, states=STATE_NAMES, inputs=INPUT_NAMES, parameters=defaults, name="f16_plant")


def closed_loop_model(
    reading: str | np.ndarray = "true", gains: LqrGains | None = None, mode: str | int = "standby"
) -> pk.ContinuousModel:
    """The autonomous closed loop (plant + LQR + GCAS command law) as a ``pikempc.ContinuousModel``.

    The GCAS mode is a pair of parameters (``is_roll``, ``is_pull``), held over a step; the mode
    logic itself is discrete and runs outside the model (:func:`pikempc.models.f16.advance_modes`).

    Parameters
    ----------
    reading : str or array of shape (4,)
        Plant parameter defaults (a reading name or a plant parameter vector).
    gains : LqrGains, optional
        Controller defaults (reference gains when omitted).
    mode : str or int
        Default GCAS mode (one of :data:`pikempc.models.f16.MODES`).

    Returns
    -------
    pikempc.ContinuousModel
        16 states :data:`CLOSED_LOOP_STATE_NAMES`, no inputs, parameters
        :data:`CLOSED_LOOP_PARAM_NAMES`.
    """
    if gains is not None and not isinstance(gains, LqrGains):
        raise TypeError(f"gains: expected LqrGains or None, got {type(gains).__name__}")
    pp = plant_parameters(reading) if isinstance(reading, str) else np.asarray(reading, dtype=float)
    code = mode_code(mode)
    pc = closed_loop_parameters(pp, gains if gains is not None else reference_gains())
    values = [float(code == ROLL), float(code == PULL)] + pc.tolist()
    f = closed_loop_function()

    def rhs(t, x, u, p):
        pv = [p[n] for n in CLOSED_LOOP_PARAM_NAMES]
        return f(t, x, ca.vertcat(*pv[:2]), ca.vertcat(*pv[2:]))[0]

    return pk.ContinuousModel(rhs, states=CLOSED_LOOP_STATE_NAMES,
                              parameters=dict(zip(CLOSED_LOOP_PARAM_NAMES, values)), name="f16_closed_loop")
