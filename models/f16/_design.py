"""Trim, linearisation and LQR design of the F-16 inner loop (spec section 17).

The trim solver is our own (CasADi ``rootfinder`` on the CasADi plant); the linearisation uses
CasADi Jacobians; the gains come from ``control.lqr`` on the augmented longitudinal and lateral
systems.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import control
import numpy as np

from pikempc import SolverError

from ._controller import LqrGains
from ._plant import plant_expressions, plant_parameters
from ._tables import load_data

__all__ = ["TrimPoint", "trim_wings_level", "linearize", "design_gains", "Linearization", "Q_LONG", "Q_LAT_SPEC", "Q_LAT_MASTER"]

Q_LONG: tuple[float, ...] = (1000.0, 0.0, 1500.0)
"""Longitudinal weights on ``[alpha, q, xi_Nz]`` (spec section 17); reproduce ``K_long``."""
Q_LAT_SPEC: tuple[float, ...] = (0.0, 0.0, 0.0, 1200.0, 3000.0)
"""Lateral weights of spec section 17 (AeroBench's Python design script). With them LQR gives
the *v1-branch* lateral gains of the JSON (``v1_branch_K_lat_for_information``), not the master
``K_lat`` used by the reference trajectories (differences of 19 to 90 %)."""
Q_LAT_MASTER: tuple[float, ...] = (0.0, 0.0, 0.0, 1.15e5, 8.12e3)
"""Lateral weights found by us (least squares on the weights, R = I) for which LQR on the same
linearisation reproduces the master ``K_lat`` to 0.3 %; the default, so designed gains behave
like the reference controller."""

I_ALPHA, I_BETA, I_THETA, I_P, I_Q, I_R, I_H, I_POW = 1, 2, 4, 6, 7, 8, 11, 12


@dataclass(frozen=True)
class TrimPoint:
    """A trim point: state (13,), input (4,) and the residual state derivative (13,)."""

    x: np.ndarray
    u: np.ndarray
    residual: np.ndarray


@dataclass(frozen=True)
class Linearization:
    """``xdot = A dx + B du``, ``[Nz, Ny] = C dx + D du`` at a trim point (inputs in degrees).

    ``A`` (13, 13), ``B`` (13, 4), ``C`` (2, 13), ``D`` (2, 4).
    """

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray


def trim_wings_level(vt: float = 502.0, h: float = 1000.0, params: np.ndarray | None = None) -> TrimPoint:
    """Steady, wings-level, straight and level flight (``theta = alpha``, zero rates).

    Unknowns are ``alpha``, throttle and elevator; the power state equals the commanded power
    of the throttle (its steady state below the afterburner threshold). Solved with CasADi's
    Newton ``rootfinder`` on ``vt_dot = alpha_dot = q_dot = 0``.

    Parameters
    ----------
    vt : float
        Airspeed, ft/s.
    h : float
        Altitude, ft.
    params : array of shape (4,), optional
        Plant parameters (true model by default).

    Returns
    -------
    TrimPoint
    """
    pp = plant_parameters() if params is None else np.asarray(params, dtype=float)
    tg = load_data()["engine"]["tgear_throttle_to_commanded_power"]
    z = ca.SX.sym("z", 3)  # alpha, throttle, elevator
    alpha, thr, el = z[0], z[1], z[2]
    x = ca.vertcat(vt, alpha, 0, 0, alpha, 0, 0, 0, 0, 0, 0, h, tg["low_slope"] * thr)
    u = ca.vertcat(thr, el, 0, 0)
    xdot, _, _ = plant_expressions(x, u, ca.DM(pp))
    g = ca.Function("trim_residual", [z], [ca.vertcat(xdot[0], xdot[I_ALPHA], xdot[I_Q])])
    solver = ca.rootfinder("trim", "newton", g, {"abstol": 1e-13, "max_iter": 100})
    sol = np.asarray(solver(ca.DM([0.04, 0.14, -0.75])).full()).ravel()
    if sol[1] > tg["break_throttle"]:
        raise SolverError(f"trim: expected a throttle below the afterburner break, got {sol[1]:.4f}")
    f = ca.Function("f", [z], [xdot, x, u])
    res, xs, us = (np.asarray(v.full()).ravel() for v in f(ca.DM(sol)))
    return TrimPoint(x=xs, u=us, residual=res)


def linearize(x: np.ndarray, u: np.ndarray, params: np.ndarray | None = None) -> Linearization:
    """Jacobians of the plant and of ``[Nz, Ny]`` at ``(x, u)`` (CasADi automatic differentiation).

    Parameters
    ----------
    x : array of shape (13,)
    u : array of shape (4,)
    params : array of shape (4,), optional

    Returns
    -------
    Linearization
    """
    pp = plant_parameters() if params is None else np.asarray(params, dtype=float)
    xs, us = ca.SX.sym("x", 13), ca.SX.sym("u", 4)
    xdot, nz, ny = plant_expressions(xs, us, ca.DM(pp))
    y = ca.vertcat(nz, ny)
    jac = ca.Function("f16_linearization", [xs, us], [ca.jacobian(xdot, xs), ca.jacobian(xdot, us), ca.jacobian(y, xs), ca.jacobian(y, us)])
    A, B, C, D = (np.asarray(m.full()) for m in jac(np.asarray(x, float), np.asarray(u, float)))
    return Linearization(A=A, B=B, C=C, D=D)


def design_gains(
    trim: TrimPoint | None = None,
    q_long: tuple[float, ...] = Q_LONG,
    q_lat: tuple[float, ...] = Q_LAT_MASTER,
) -> LqrGains:
    """Design the LQR inner loop on the augmented systems of spec section 17.

    Longitudinal: states ``[alpha, q, xi_Nz]``, input elevator. Lateral: states
    ``[beta, p, r, xi_ps, xi_Ny_r]`` with ``ps = p + alpha_eq r`` and ``Ny_r = Ny + r``, inputs
    aileron and rudder. ``R`` is the identity.

    Parameters
    ----------
    trim : TrimPoint, optional
        Design point; :func:`trim_wings_level` at 502 ft/s and 1000 ft by default.
    q_long, q_lat : tuple of float
        Diagonals of the state weights. ``q_lat`` defaults to :data:`Q_LAT_MASTER`; pass
        :data:`Q_LAT_SPEC` for the spec's weights (which give the v1-branch lateral gains).

    Returns
    -------
    LqrGains
        ``source == "designed"``, with the trim's ``alpha`` and input as ``alpha_eq`` and ``u_eq``.
    """
    trim = trim_wings_level() if trim is None else trim
    lin = linearize(trim.x, trim.u)
    A, B, C, D = lin.A, lin.B, lin.C, lin.D
    lon = [I_ALPHA, I_Q]
    a_long = np.block([[A[np.ix_(lon, lon)], np.zeros((2, 1))], [C[[0]][:, lon], np.zeros((1, 1))]])
    b_long = np.vstack([B[lon, 1:2], D[0:1, 1:2]])
    k_long, _, _ = control.lqr(a_long, b_long, np.diag(q_long), np.eye(1))

    lat = [I_BETA, I_P, I_R]
    alpha_eq = float(trim.x[I_ALPHA])
    c_ps = np.array([[0.0, 1.0, alpha_eq]])
    c_nyr = C[[1]][:, lat] + np.array([[0.0, 0.0, 1.0]])
    d_out = np.vstack([np.zeros((1, 2)), D[1:2, 2:4]])
    a_lat = np.block([[A[np.ix_(lat, lat)], np.zeros((3, 2))], [np.vstack([c_ps, c_nyr]), np.zeros((2, 2))]])
    b_lat = np.vstack([B[lat, 2:4], d_out])
    k_lat, _, _ = control.lqr(a_lat, b_lat, np.diag(q_lat), np.eye(2))

    K = np.zeros((3, 8))
    K[0, :3] = np.asarray(k_long).ravel()
    K[1:, 3:] = np.asarray(k_lat)
    return LqrGains(K=K, alpha_eq=alpha_eq, u_eq=trim.u.copy(), source="designed")
