"""F-16 atmosphere, engine gearing, power lag and thrust (spec sections 3 and 4), symbolic."""

from __future__ import annotations

from typing import Any

import casadi as ca

from ._tables import Tables

__all__ = ["air_data", "commanded_power", "power_rate", "thrust"]

Sym = Any  # casadi SX/MX expression or float


def air_data(vt: Sym, h: Sym, atm: dict[str, float]) -> tuple[Sym, Sym]:
    """Mach number and dynamic pressure (spec section 3).

    Parameters
    ----------
    vt, h : casadi expression
        True airspeed (ft/s) and altitude (ft). Negative altitudes are not clamped.
    atm : dict
        The JSON ``atmosphere`` block.

    Returns
    -------
    (mach, qbar) : casadi expressions
    """
    tfac = 1.0 - atm["tfac_slope_per_ft"] * h
    temp = ca.if_else(h < atm["stratosphere_altitude_ft"], atm["T0_degR"] * tfac, atm["T_stratosphere_degR"])
    rho = atm["rho0_slug_per_ft3"] * tfac ** atm["density_exponent"]
    mach = vt / ca.sqrt(atm["gamma"] * atm["R_ft_lbf_per_slug_degR"] * temp)
    return mach, 0.5 * rho * vt**2


def commanded_power(throttle: Sym, eng: dict[str, Any]) -> Sym:
    """Commanded power ``P_c`` (percent) from the throttle fraction (spec 4.1)."""
    tg = eng["tgear_throttle_to_commanded_power"]
    return ca.if_else(
        throttle <= tg["break_throttle"],
        tg["low_slope"] * throttle,
        tg["high_slope"] * throttle + tg["high_offset"],
    )


def _rtau(dp: Sym, eng: dict[str, Any]) -> Sym:
    rt = eng["rtau_inverse_time_constant"]
    mid = rt["intercept"] + rt["slope"] * dp
    return ca.if_else(dp <= rt["dp_low"], rt["value_low"], ca.if_else(dp >= rt["dp_high"], rt["value_high"], mid))


def power_rate(power: Sym, cpow: Sym, eng: dict[str, Any]) -> Sym:
    """Power-lag derivative ``dP/dt`` with the afterburner logic of spec 4.2 (four cases)."""
    pd = eng["pdot"]
    thr = pd["afterburner_threshold_percent"]
    k_ab = pd["afterburner_inverse_time_constant"]
    on, off = pd["target_when_entering_afterburner"], pd["target_when_leaving_afterburner"]
    cmd_hi = cpow >= thr
    pow_hi = power >= thr
    both_hi = k_ab * (cpow - power)
    entering = _rtau(on - power, eng) * (on - power)
    leaving = k_ab * (off - power)
    both_lo = _rtau(cpow - power, eng) * (cpow - power)
    return ca.if_else(cmd_hi, ca.if_else(pow_hi, both_hi, entering), ca.if_else(pow_hi, leaving, both_lo))


def thrust(power: Sym, h: Sym, mach: Sym, tables: Tables, eng: dict[str, Any]) -> Sym:
    """Engine thrust (lbf) along body x (spec 4.3): altitude floor, bilinear tables, blend."""
    alt = ca.if_else(h < 0, 0.01, h)
    hm = ca.vertcat(alt, mach)
    t_idle, t_mil, t_max = tables.thrust_idle(hm), tables.thrust_mil(hm), tables.thrust_max(hm)
    return ca.if_else(
        power < 50.0,
        t_idle + (t_mil - t_idle) * power / 50.0,
        t_mil + (t_max - t_mil) * (power - 50.0) / 50.0,
    )
