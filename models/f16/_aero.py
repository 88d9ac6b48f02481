"""F-16 aerodynamic coefficients from the Stevens & Lewis tables (spec section 5), symbolic."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import casadi as ca

from ._tables import Tables

__all__ = ["AeroCoefficients", "aero_coefficients", "scaled_elevator_table"]

Sym = Any


@dataclass(frozen=True)
class AeroCoefficients:
    """Total (damped) body-axis coefficients ``CX, CY, CZ, Cl, Cm, Cn`` of spec 5.7."""

    cx: Sym
    cy: Sym
    cz: Sym
    cl: Sym
    cm: Sym
    cn: Sym


def scaled_elevator_table(table: ca.Function, alpha_deg: Sym, el_deg: Sym, factor: Sym, increment: Sym) -> Sym:
    """An elevator table as modified by a prior reading (spec sections 13 and 18).

    ``increment = 0`` gives the whole-table reading ``f T(a, e)``; ``increment = 1`` the
    elevator-increment reading ``T(a, 0) + f [T(a, e) - T(a, 0)]``. ``factor = 1`` leaves the
    table unchanged for either value of ``increment``.
    """
    full = table(ca.vertcat(alpha_deg, el_deg))
    zero = table(ca.vertcat(alpha_deg, 0.0))
    return (1 - increment) * factor * full + increment * (zero + factor * (full - zero))


def aero_coefficients(
    vt: Sym,
    alpha_deg: Sym,
    beta_deg: Sym,
    p: Sym,
    q: Sym,
    r: Sym,
    el: Sym,
    ail: Sym,
    rdr: Sym,
    tables: Tables,
    data: dict[str, Any],
    el_factor: Sym = 1.0,
    el_increment: Sym = 0.0,
) -> AeroCoefficients:
    """Total aerodynamic coefficients (spec 5.2 to 5.7).

    Parameters
    ----------
    vt : expression
        True airspeed, ft/s.
    alpha_deg, beta_deg : expression
        Angle of attack and sideslip in **degrees** (converted with ``rtod``).
    p, q, r : expression
        Body rates, rad/s.
    el, ail, rdr : expression
        Elevator, aileron and rudder deflections, degrees (already saturated).
    tables : Tables
        The interpolants.
    data : dict
        The F-16 data file.
    el_factor, el_increment : expression
        Elevator-table modification (see :func:`scaled_elevator_table`).
    """
    aero, const = data["aero"], data["constants"]
    cz_d, cy_d = aero["cz"], aero["cy"]
    b, cbar = const["b_span_ft"], const["cbar_mean_chord_ft"]
    dxcg = const["xcgr_reference_fraction_of_cbar"] - const["xcg_fraction_of_cbar"]

    cx0 = scaled_elevator_table(tables.cx, alpha_deg, el, el_factor, el_increment)
    cm0 = scaled_elevator_table(tables.cm, alpha_deg, el, el_factor, el_increment)
    bs = cz_d["beta_scale_deg"]  # the literal 57.3 of CZ, not rtod
    cz0 = tables.cz0(alpha_deg) * (1 - (beta_deg / bs) ** 2) + cz_d["elevator_coeff"] * el / cz_d["elevator_norm_deg"]
    da, dr = ail / cy_d["aileron_norm_deg"], rdr / cy_d["rudder_norm_deg"]
    cy0 = cy_d["beta_coeff_per_deg"] * beta_deg + cy_d["aileron_coeff"] * da + cy_d["rudder_coeff"] * dr
    ab = ca.vertcat(alpha_deg, beta_deg)
    cl0 = tables.cl_beta(ab) + tables.dlda(ab) * da + tables.dldr(ab) * dr
    cn0 = tables.cn_beta(ab) + tables.dnda(ab) * da + tables.dndr(ab) * dr

    d = tables.damping(alpha_deg)
    cxq, cyr, cyp, czq, clr, clp, cmq, cnr, cnp = (d[k] for k in range(9))
    qhat = cbar * q / (2 * vt)
    kb = b / (2 * vt)
    cx = cx0 + qhat * cxq
    cy = cy0 + kb * (cyr * r + cyp * p)
    cz = cz0 + qhat * czq
    cl = cl0 + kb * (clr * r + clp * p)
    cm = cm0 + qhat * cmq + cz * dxcg
    cn = cn0 + kb * (cnr * r + cnp * p) - cy * dxcg * cbar / b
    return AeroCoefficients(cx=cx, cy=cy, cz=cz, cl=cl, cm=cm, cn=cn)
