"""F-16 data: load the shipped JSON and build the lookup tables as CasADi interpolants.

Every table is piecewise-(bi)linear on a uniform grid and is extrapolated linearly from
its outermost cell (spec section 5.1: the cell index is clamped, the value is not). CasADi's
``interpolant(..., 'linear', ...)`` follows exactly that rule; :func:`edge_rule_interp` is an
independent numpy implementation of the rule used by the tests to check it.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from functools import lru_cache
from importlib import resources
from typing import Any

import casadi as ca
import numpy as np

from pikempc import ShapeError, ValidationError

__all__ = ["load_data", "Tables", "build_tables", "edge_rule_interp", "STATE_NAMES", "INPUT_NAMES"]

STATE_NAMES: tuple[str, ...] = (
    "vt", "alpha", "beta", "phi", "theta", "psi", "p", "q", "r", "pn", "pe", "h", "pow",
)
INPUT_NAMES: tuple[str, ...] = ("throttle", "elevator", "aileron", "rudder")


@lru_cache(maxsize=1)
def _load_cached() -> str:
    return resources.files("pikempc.models.f16").joinpath("data", "f16_tables.json").read_text()


def load_data() -> dict[str, Any]:
    """Return a fresh copy of the F-16 data file (``models/f16/data/f16_tables.json``).

    Returns
    -------
    dict
        The parsed JSON: constants, tables, controller gains, autopilot parameters,
        initial conditions and the prior-model readings.
    """
    return json.loads(_load_cached())


def edge_rule_interp(grids: list[np.ndarray], values: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Evaluate a 1-D or 2-D table with the spec's edge rule, in plain numpy.

    Parameters
    ----------
    grids : list of array of shape (n_k,)
        Uniform breakpoints per axis (one or two axes).
    values : array of shape (n_0,) or (n_0, n_1)
        Table values, ``values[i][j]`` with ``i`` indexing the first axis.
    points : array of shape (n_points, n_axes)
        Query points.

    Returns
    -------
    array of shape (n_points,)
        ``(1-w) v_i + w v_{i+1}`` per axis, with ``i`` clamped to ``[0, n-2]`` and ``w``
        unclamped (linear extrapolation from the outermost cell).
    """
    pts = np.asarray(points, dtype=float)
    vals = np.asarray(values, dtype=float)
    if pts.ndim != 2 or pts.shape[1] != len(grids) or vals.ndim != len(grids):
        raise ShapeError(
            f"points, values: expected points of shape (n, {len(grids)}) and a {len(grids)}-D table (one axis "
            f"per grid), got points of shape {pts.shape} and values of shape {vals.shape}"
        )
    idx, wts = [], []
    for k, grid in enumerate(grids):
        grid = np.asarray(grid, dtype=float)
        step = grid[1] - grid[0]
        i = np.clip(np.floor((pts[:, k] - grid[0]) / step).astype(int), 0, grid.size - 2)
        idx.append(i)
        wts.append((pts[:, k] - grid[i]) / step)
    if len(grids) == 1:
        (i,), (w,) = idx, wts
        return (1 - w) * vals[i] + w * vals[i + 1]
    (i, j), (w, v) = idx, wts
    return (
        (1 - w) * (1 - v) * vals[i, j]
        + w * (1 - v) * vals[i + 1, j]
        + (1 - w) * v * vals[i, j + 1]
        + w * v * vals[i + 1, j + 1]
    )


@dataclass(frozen=True)
class Tables:
    """CasADi interpolants of every F-16 table (angles and deflections in degrees).

    Attributes
    ----------
    cx, cm : casadi.Function
        ``[alpha_deg; elevator_deg] -> coefficient``, the two elevator tables. Every 2-D
        table takes its two arguments stacked in one (2, 1) vector, CasADi's convention.
    cz0 : casadi.Function
        ``alpha_deg -> CZ0``.
    cl_beta, cn_beta : casadi.Function
        ``[alpha_deg; beta_deg] -> coefficient``, odd in beta: the ``|beta|`` tables
        reflected onto a signed grid of 13 points.
    dlda, dldr, dnda, dndr : casadi.Function
        ``[alpha_deg; beta_deg] -> coefficient`` over signed beta.
    damping : casadi.Function
        ``alpha_deg -> (9,)`` column of ``CXq, CYr, CYp, CZq, Clr, Clp, Cmq, Cnr, Cnp``.
    thrust_idle, thrust_mil, thrust_max : casadi.Function
        ``[altitude_ft; mach] -> thrust_lbf``.
    """

    cx: ca.Function
    cm: ca.Function
    cz0: ca.Function
    cl_beta: ca.Function
    cn_beta: ca.Function
    dlda: ca.Function
    dldr: ca.Function
    dnda: ca.Function
    dndr: ca.Function
    damping: ca.Function
    thrust_idle: ca.Function
    thrust_mil: ca.Function
    thrust_max: ca.Function


def _lut(name: str, grids: list[list[float]], values: Any) -> ca.Function:
    """A linear CasADi interpolant; ``values[i][j]`` is passed in Fortran order."""
    arr = np.asarray(values, dtype=float)
    expected = tuple(len(g) for g in grids)
    if arr.shape != expected:
        raise ShapeError(f"table {name}: expected shape {expected}, got {arr.shape}")
    return ca.interpolant(name, "linear", [list(map(float, g)) for g in grids], arr.ravel(order="F"))


def _odd_reflection(abs_grid: list[float], values: Any) -> tuple[list[float], np.ndarray]:
    """Signed grid and values of ``sign(beta) T(alpha, |beta|)`` (beta = 0 column must be 0)."""
    vals = np.asarray(values, dtype=float)
    if abs_grid[0] != 0.0 or np.any(vals[:, 0] != 0.0):
        raise ValidationError(f"odd reflection: expected a |beta| grid starting at 0 with a zero first column, got "
                              f"grid start {abs_grid[0]} and first column {vals[:, 0].tolist()}")
    grid = [-b for b in abs_grid[:0:-1]] + list(abs_grid)
    signed = np.hstack([-vals[:, :0:-1], vals])
    return grid, signed


@lru_cache(maxsize=1)
def build_tables() -> Tables:
    """Build (once) the CasADi interpolants of all F-16 tables from the shipped JSON.

    Returns
    -------
    Tables
        The interpolants; see :class:`Tables`.
    """
    data = load_data()
    aero, bp = data["aero"], data["aero"]["breakpoints"]
    alpha, elev = bp["alpha_deg"], bp["elevator_deg"]
    beta_abs, beta = bp["beta_abs_deg"], bp["beta_deg"]
    cl_grid, cl_vals = _odd_reflection(beta_abs, aero["cl"]["values"])
    cn_grid, cn_vals = _odd_reflection(beta_abs, aero["cn"]["values"])
    damp = np.asarray(aero["damping"]["values"], dtype=float)  # (12, 9)
    if damp.shape != (len(alpha), 9):
        raise ShapeError(f"damping table: expected shape ({len(alpha)}, 9), got {damp.shape}")
    # A vector-valued 1-D interpolant: value index fastest, then the grid point.
    damping = ca.interpolant("f16_damping", "linear", [list(map(float, alpha))], damp.ravel(order="C"))
    th = data["engine"]["thrust"]
    th_grid = [th["altitude_ft"], th["mach"]]
    return Tables(
        cx=_lut("f16_cx", [alpha, elev], aero["cx"]["values"]),
        cm=_lut("f16_cm", [alpha, elev], aero["cm"]["values"]),
        cz0=_lut("f16_cz0", [alpha], aero["cz"]["cz0_values"]),
        cl_beta=_lut("f16_cl", [alpha, cl_grid], cl_vals),
        cn_beta=_lut("f16_cn", [alpha, cn_grid], cn_vals),
        dlda=_lut("f16_dlda", [alpha, beta], aero["dlda"]["values"]),
        dldr=_lut("f16_dldr", [alpha, beta], aero["dldr"]["values"]),
        dnda=_lut("f16_dnda", [alpha, beta], aero["dnda"]["values"]),
        dndr=_lut("f16_dndr", [alpha, beta], aero["dndr"]["values"]),
        damping=damping,
        thrust_idle=_lut("f16_thrust_idle", th_grid, th["idle_lbf"]),
        thrust_mil=_lut("f16_thrust_mil", th_grid, th["military_lbf"]),
        thrust_max=_lut("f16_thrust_max", th_grid, th["maximum_lbf"]),
    )
