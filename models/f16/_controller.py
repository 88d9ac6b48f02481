"""LQR inner loop (spec section 9) and the closed-loop right-hand side (plant + LQR + GCAS law).

The closed-loop functions take a parameter vector that stacks the plant parameters and the
controller (gains and trim), so the reference gains, designed gains and every prior reading
share one compiled function.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import casadi as ca
import numpy as np

from pikempc import ShapeError

from ._autopilot import autopilot_commands
from ._plant import PARAM_NAMES, plant_expressions
from ._tables import load_data

__all__ = ["LqrGains", "reference_gains", "closed_loop_parameters", "closed_loop_function", "N_CL_PARAMS"]

N_CL_PARAMS = len(PARAM_NAMES) + 24 + 1 + 4
"""Length of the closed-loop parameter vector: plant (4), K (3x8, row-major), alpha_eq, u_eq (4)."""


@dataclass(frozen=True)
class LqrGains:
    """Gains and trim of the LQR inner loop.

    Attributes
    ----------
    K : array of shape (3, 8)
        Maps ``[alpha-alpha_eq, q, xi_Nz, beta, p, r, xi_ps, xi_Ny_r]`` (rad, rad/s, integrator
        units) to ``[elevator, aileron, rudder]`` in degrees.
    alpha_eq : float
        Trim angle of attack, rad.
    u_eq : array of shape (4,)
        Trim input: throttle (fraction), elevator, aileron, rudder (degrees).
    source : str
        ``"reference"`` (JSON gains) or ``"designed"`` (:func:`pikempc.models.f16.design_gains`).
    """

    K: np.ndarray
    alpha_eq: float
    u_eq: np.ndarray
    source: str = "reference"

    def __post_init__(self) -> None:
        K = np.asarray(self.K, dtype=float)
        u_eq = np.asarray(self.u_eq, dtype=float)
        if K.shape != (3, 8):
            raise ShapeError(f"K: expected shape (3, 8), got {K.shape}")
        if u_eq.shape != (4,):
            raise ShapeError(f"u_eq: expected shape (4,), got {u_eq.shape}")
        object.__setattr__(self, "K", K)
        object.__setattr__(self, "u_eq", u_eq)
        object.__setattr__(self, "alpha_eq", float(self.alpha_eq))

    @property
    def K_long(self) -> np.ndarray:
        """Longitudinal block, shape (1, 3)."""
        return self.K[:1, :3]

    @property
    def K_lat(self) -> np.ndarray:
        """Lateral block, shape (2, 5)."""
        return self.K[1:, 3:]


def reference_gains() -> LqrGains:
    """The AeroBench gains and trim of the JSON (``low_level_controller``)."""
    llc = load_data()["low_level_controller"]
    return LqrGains(K=np.asarray(llc["K_lqr_3x8"]), alpha_eq=llc["xequil"][1], u_eq=np.asarray(llc["uequil"]))


def closed_loop_parameters(plant_params: np.ndarray, gains: LqrGains) -> np.ndarray:
    """Stack plant parameters (4,) and controller into the closed-loop vector (N_CL_PARAMS,)."""
    pp = np.asarray(plant_params, dtype=float).reshape(-1)
    if pp.shape != (len(PARAM_NAMES),):
        raise ShapeError(f"plant_params: expected shape ({len(PARAM_NAMES)},), got {pp.shape}")
    return np.concatenate([pp, gains.K.reshape(-1), [gains.alpha_eq], gains.u_eq])


def _closed_loop_expressions(x: ca.SX, ind: ca.SX, pc: ca.SX) -> tuple[ca.SX, ...]:
    data = load_data()
    lim = data["control_limits"]
    npp = len(PARAM_NAMES)
    pp = pc[:npp]
    K = ca.reshape(pc[npp:npp + 24], 8, 3).T  # row-major (3, 8)
    alpha_eq = pc[npp + 24]
    u_eq = pc[npp + 25:npp + 29]

    u_ref = autopilot_commands(x, ind)
    xs = x[:13]
    dalpha = xs[1] - alpha_eq
    xc = ca.vertcat(dalpha, xs[7], x[13], xs[2], xs[6], xs[8], x[14], x[15])
    surf = u_eq[1:] - K @ xc
    cmd = ca.vertcat(u_eq[0] + u_ref[3], surf)
    lo = [lim["throttle"][0], lim["elevator_deg"][0], lim["aileron_deg"][0], lim["rudder_deg"][0]]
    hi = [lim["throttle"][1], lim["elevator_deg"][1], lim["aileron_deg"][1], lim["rudder_deg"][1]]
    u = ca.vertcat(*[ca.fmin(ca.fmax(cmd[k], lo[k]), hi[k]) for k in range(4)])

    xdot, nz, ny = plant_expressions(xs, u, pp)
    ps = xs[6] * ca.cos(dalpha) + xs[8] * ca.sin(dalpha)
    ny_r = ny + xs[8]
    xi_dot = ca.vertcat(nz - u_ref[0], ps - u_ref[1], ny_r - u_ref[2])
    return ca.vertcat(xdot, xi_dot), u, u_ref, ca.vertcat(nz, ps, ny_r)


@lru_cache(maxsize=1)
def closed_loop_function() -> ca.Function:
    """Closed-loop right-hand side and signals.

    ``casadi.Function('f16_closed_loop', [t, x, mode, p], [xdot, u, u_ref, signals])`` with
    ``x`` (16, 1) (plant state then ``int_e_Nz, int_e_ps, int_e_Ny_r``), ``mode`` (2, 1) the
    indicators ``[is_roll, is_pull]`` of the GCAS mode in force, ``p`` (N_CL_PARAMS, 1) from
    :func:`closed_loop_parameters`; outputs ``xdot`` (16, 1), the applied saturated input ``u``
    (4, 1), the autopilot output ``u_ref`` (4, 1) and ``signals = [Nz, ps, Ny_r]`` (3, 1).
    """
    t = ca.SX.sym("t")
    x = ca.SX.sym("x", 16)
    ind = ca.SX.sym("mode", 2)
    pc = ca.SX.sym("p", N_CL_PARAMS)
    xdot, u, u_ref, sig = _closed_loop_expressions(x, ind, pc)
    return ca.Function(
        "f16_closed_loop", [t, x, ind, pc], [xdot, u, u_ref, sig],
        ["t", "x", "mode", "p"], ["xdot", "u", "u_ref", "signals"],
    )
