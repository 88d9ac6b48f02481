"""F-16 13-state plant: equations of motion, Nz/Ny outputs and model parameters (spec 6, 7, 18).

The plant is a continuous-time CasADi right-hand side ``(t, x, u, p) -> xdot`` with

- ``x`` (13,): ``vt, alpha, beta, phi, theta, psi, p, q, r, pn, pe, h, pow`` (ft/s, rad, rad/s,
  ft, percent),
- ``u`` (4,): throttle (0..1), elevator, aileron, rudder (degrees),
- ``p`` (4,): :data:`PARAM_NAMES`. The true model and the four prior readings of spec section 18
  are this one model evaluated at different parameter values (:func:`plant_parameters`).
"""

from __future__ import annotations

from functools import lru_cache
from typing import Any

import casadi as ca
import numpy as np

from pikempc import ValidationError

from ._aero import aero_coefficients
from ._engine import air_data, commanded_power, power_rate, thrust
from ._tables import build_tables, load_data

__all__ = [
    "PARAM_NAMES",
    "READINGS",
    "plant_parameters",
    "plant_expressions",
    "plant_function",
    "outputs_function",
]

PARAM_NAMES: tuple[str, ...] = ("g_gravity", "g_load", "el_table_factor", "el_table_increment")
"""Plant parameters: g in the force equations (ft/s^2); g in the Nz/Ny normalisation (ft/s^2);
the elevator-table factor; the table mode (0 whole table, 1 elevator increment only)."""

READINGS: tuple[str, ...] = ("true", "tables", "gravity", "tables+gravity", "literal")
"""``"true"`` is the nominal model; the other four are the prior readings of spec section 18."""


def plant_parameters(reading: str = "true", table_mode: str | None = None) -> np.ndarray:
    """Parameter vector of the true model or of one prior reading.

    Parameters
    ----------
    reading : {"true", "tables", "gravity", "tables+gravity", "literal"}
        ``"true"`` is the nominal AeroBench model; the others are read from the JSON's
        ``prior_model_modifications.readings``.
    table_mode : {"whole", "increment"}, optional
        Override the reading's table mode (the spec's alternative reading of "halved").

    Returns
    -------
    array of shape (4,)
        Values for :data:`PARAM_NAMES`.
    """
    data = load_data()
    g = data["constants"]["g_ft_per_s2"]
    if reading == "true":
        factor, mode, g_grav, g_load = 1.0, "whole", g, g
    else:
        readings = data["prior_model_modifications"]["readings"]
        if reading not in readings:
            raise ValidationError(f"reading: expected one of {READINGS}, got {reading!r}")
        rd = readings[reading]
        factor = float(rd["elevator_table_factor"])
        mode = rd.get("table_mode", "whole")
        g_grav, g_load = float(rd["g_gravity_ft_per_s2"]), float(rd["g_load_factor_ft_per_s2"])
    if table_mode is not None:
        mode = table_mode
    if mode not in ("whole", "increment"):
        raise ValidationError(f"table_mode: expected 'whole' or 'increment', got {mode!r}")
    return np.array([g_grav, g_load, factor, 1.0 if mode == "increment" else 0.0])


def plant_expressions(x: Any, u: Any, p: Any) -> tuple[Any, Any, Any]:
    """Symbolic state derivative and accelerometer outputs.

    Parameters
    ----------
    x : casadi SX/MX of shape (13, 1)
    u : casadi SX/MX of shape (4, 1)
        Applied (already saturated) inputs; surfaces in degrees.
    p : casadi SX/MX of shape (4, 1)
        Parameters, see :data:`PARAM_NAMES`.

    Returns
    -------
    (xdot, nz, ny)
        ``xdot`` of shape (13, 1); ``nz`` (load factor minus one) and ``ny`` (g) at the pilot
        station, computed from the derivatives just formed (spec section 7).
    """
    data = load_data()
    const, tables = data["constants"], build_tables()
    ic = const["inertia_coefficients_used"]
    c1, c2, c3, c4, c5, c6, c7, c8, c9 = (ic[f"c{k}"] for k in range(1, 10))
    rtod, rm, he = const["rtod_deg_per_rad"], const["rm_inverse_mass_per_slug"], const["he_engine_angular_momentum_slug_ft2_per_s"]
    s, b, cbar, xa = const["S_wing_area_ft2"], const["b_span_ft"], const["cbar_mean_chord_ft"], const["xa_accelerometer_ahead_of_cg_ft"]
    g_grav, g_load, el_factor, el_inc = p[0], p[1], p[2], p[3]

    vt, alpha, beta, phi, theta, psi, pr, qr, rr, _pn, _pe, h, power = (x[k] for k in range(13))
    throttle, el, ail, rdr = u[0], u[1], u[2], u[3]

    mach, qbar = air_data(vt, h, data["atmosphere"])
    eng = data["engine"]
    pdot = power_rate(power, commanded_power(throttle, eng), eng)
    thr = thrust(power, h, mach, tables, eng)
    co = aero_coefficients(vt, alpha * rtod, beta * rtod, pr, qr, rr, el, ail, rdr, tables, data, el_factor, el_inc)

    ca_, sa, cb, sb = ca.cos(alpha), ca.sin(alpha), ca.cos(beta), ca.sin(beta)
    cph, sph, cth, sth, cps, sps = ca.cos(phi), ca.sin(phi), ca.cos(theta), ca.sin(theta), ca.cos(psi), ca.sin(psi)
    ub, vb, wb = vt * ca_ * cb, vt * sb, vt * sa * cb
    qs = qbar * s
    ax, ay, az = rm * qs * co.cx, rm * qs * co.cy, rm * qs * co.cz
    udot = rr * vb - qr * wb - g_grav * sth + ax + rm * thr
    vdot = pr * wb - rr * ub + g_grav * cth * sph + ay
    wdot = qr * ub - pr * vb + g_grav * cth * cph + az
    dum = ub**2 + wb**2
    vt_dot = (ub * udot + vb * vdot + wb * wdot) / vt
    alpha_dot = (ub * wdot - wb * udot) / dum
    beta_dot = (vt * vdot - vb * vt_dot) * cb / dum

    t1 = sph * qr + cph * rr
    phi_dot = pr + sth / cth * t1
    theta_dot = qr * cph - rr * sph
    psi_dot = t1 / cth

    roll, yaw = qs * b * co.cl, qs * b * co.cn
    p_dot = (c2 * pr + c1 * rr + c4 * he) * qr + c3 * roll + c4 * yaw
    q_dot = (c5 * pr - c7 * he) * rr + c6 * (rr**2 - pr**2) + qs * cbar * c7 * co.cm
    r_dot = (c8 * pr - c2 * rr + c9 * he) * qr + c4 * roll + c9 * yaw

    pn_dot = ub * cth * cps + vb * (sph * sth * cps - cph * sps) + wb * (cph * sth * cps + sph * sps)
    pe_dot = ub * cth * sps + vb * (sph * sth * sps + cph * cps) + wb * (cph * sth * sps - sph * cps)
    h_dot = ub * sth - vb * sph * cth - wb * cph * cth

    xdot = ca.vertcat(vt_dot, alpha_dot, beta_dot, phi_dot, theta_dot, psi_dot, p_dot, q_dot, r_dot,
                      pn_dot, pe_dot, h_dot, pdot)
    nz = -(az - xa * q_dot) / g_load - 1.0
    ny = (ay + xa * r_dot) / g_load
    return xdot, nz, ny


@lru_cache(maxsize=1)
def _symbols() -> tuple[ca.SX, ca.SX, ca.SX, ca.SX]:
    return ca.SX.sym("t"), ca.SX.sym("x", 13), ca.SX.sym("u", 4), ca.SX.sym("p", len(PARAM_NAMES))


@lru_cache(maxsize=1)
def plant_function() -> ca.Function:
    """The plant right-hand side as ``casadi.Function('f16_plant', [t, x, u, p], [xdot])``.

    Shapes: ``t`` scalar, ``x`` (13, 1), ``u`` (4, 1), ``p`` (4, 1); ``xdot`` (13, 1). Time does
    not enter (autonomous plant); it is kept for the project's ``(t, x, u, p)`` signature.
    """
    t, x, u, p = _symbols()
    xdot, _, _ = plant_expressions(x, u, p)
    return ca.Function("f16_plant", [t, x, u, p], [xdot], ["t", "x", "u", "p"], ["xdot"])


@lru_cache(maxsize=1)
def outputs_function() -> ca.Function:
    """Accelerometer outputs ``casadi.Function('f16_outputs', [t, x, u, p], [nz, ny])``."""
    t, x, u, p = _symbols()
    _, nz, ny = plant_expressions(x, u, p)
    return ca.Function("f16_outputs", [t, x, u, p], [nz, ny], ["t", "x", "u", "p"], ["nz", "ny"])
