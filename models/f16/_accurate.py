"""Accurate (adaptive, tight-tolerance) closed-loop simulation of one trajectory, for validation.

This reproduces how the reference trajectories were generated (spec sections 11 and 14):
samples every 1/30 s with accumulated sample times, the GCAS mode logic at each sample, and an
adaptive integrator (scipy ``solve_ivp``, DOP853 by default) restarted at every sample with the
mode held over the interval. It shares the closed-loop right-hand side and the mode logic with
the batched RK4 simulator, and its validity reasons (:data:`pikempc.models.f16.INVALID_REASONS`); a
non-finite derivative and a wall-clock budget (``time_budget_s``) stop the integrator with a
flagged result instead of letting it hang (e.g. at vt = 0, where alpha_dot is 0/0).
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np
from scipy.integrate import solve_ivp

from pikempc import ShapeError, ValidationError

from ._autopilot import MODES, advance_modes, mode_code, mode_indicators
from ._compile import compiled
from ._controller import LqrGains, closed_loop_function, closed_loop_parameters, reference_gains
from ._plant import plant_parameters
from ._simulate import VALIDITY_LIMITS, ClosedLoopResult, validity_bits

__all__ = ["simulate_accurate"]


class _Stop(Exception):
    """Raised from the right-hand side to stop ``solve_ivp``; carries an :data:`INVALID_REASONS` bit."""

    def __init__(self, bit: int, t: float) -> None:
        super().__init__(bit, t)
        self.bit, self.t = bit, t


_MARGIN_BITS = np.array([4, 4, 8, 8, 16, 32, 32, 64, 64, 64])


def _margins(y: np.ndarray, vt_range: tuple[float, float]) -> np.ndarray:
    """Distances of state ``y`` to the validity limits, in the order of ``_MARGIN_BITS``: all
    positive inside the model's validity, one crosses zero where the state leaves it."""
    lim = VALIDITY_LIMITS
    a_deg, b_deg = np.degrees(y[1]), np.degrees(y[2])
    tol = lim["power_tol"]
    return np.array([
        y[0] - vt_range[0], vt_range[1] - y[0],
        np.pi / 2 - abs(y[1]), np.pi / 2 - abs(y[2]),
        np.cos(y[4]) - lim["cos_theta_min"],
        y[12] - (lim["power"][0] - tol), (lim["power"][1] + tol) - y[12],
        a_deg - lim["alpha_deg"][0], lim["alpha_deg"][1] - a_deg, lim["beta_abs_deg"] - abs(b_deg),
    ])


def simulate_accurate(
    x0: Any,
    t_final: float,
    params: Any = "true",
    gains: LqrGains | None = None,
    init_mode: str | int = "roll",
    sample_period: float = 1.0 / 30.0,
    rtol: float = 1e-11,
    atol: float = 1e-11,
    method: str = "DOP853",
    vt_range: tuple[float, float] = (50.0, 2500.0),
    time_budget_s: float | None = 30.0,
) -> ClosedLoopResult:
    """Simulate one closed-loop trajectory with an adaptive integrator at tight tolerances.

    Parameters
    ----------
    x0 : array of shape (13,) or (16,)
        Initial plant state (integrator states 0 unless given).
    t_final : float
        Final time, s; the last sample is the largest accumulated sample time ``<= t_final``.
    params : str or array of shape (4,)
        Plant parameters or a reading name (see :func:`pikempc.models.f16.plant_parameters`).
    gains : LqrGains, optional
        Controller (reference gains by default).
    init_mode : str or int
        Initial GCAS mode.
    sample_period : float
        Output and mode-logic period, s.
    rtol, atol : float
        Tolerances of ``scipy.integrate.solve_ivp``.
    method : str
        ``solve_ivp`` method.
    vt_range : (float, float)
        Airspeed band (ft/s) of the validity reason "airspeed out of range".
    time_budget_s : float or None
        Wall-clock budget of the whole call, s (default 30; None for no budget). When it runs
        out, the integration stops and the result is flagged "wall-clock budget exceeded"
        (bit 128) instead of running on.

    Returns
    -------
    ClosedLoopResult
        One trajectory, recorded at the sample instants. Its state is checked at every sample
        (and at t = 0) against the reasons of :data:`pikempc.models.f16.INVALID_REASONS` with the
        thresholds of :data:`pikempc.models.f16.VALIDITY_LIMITS`. Every reason but "altitude below
        zero" stops the run, which is frozen at its last valid sample (the remaining records
        repeat it) and flagged, with ``first_invalid_time`` the first sample outside. A
        non-finite derivative, an integrator failure (both "non-finite state", bit 1) or the
        exhausted wall-clock budget (bit 128) stop the integration the same way, with
        ``first_invalid_time`` the start of the interval that failed. Below ground the run is
        flagged and goes on.
    """
    t_start = time.perf_counter()
    x = np.asarray(x0, dtype=float).reshape(-1)
    if x.shape not in ((13,), (16,)):
        raise ShapeError(f"x0: expected shape (13,) or (16,), got {np.shape(x0)}")
    if time_budget_s is not None and not (isinstance(time_budget_s, (int, float)) and time_budget_s > 0):
        raise ValidationError(f"time_budget_s: expected a positive number or None, got {time_budget_s!r}")
    budget = np.inf if time_budget_s is None else float(time_budget_s)
    if x.size == 13:
        x = np.concatenate([x, np.zeros(3)])
    gains = gains if gains is not None else reference_gains()
    pp = plant_parameters(params) if isinstance(params, str) else np.asarray(params, dtype=float)
    pc = closed_loop_parameters(pp, gains)
    f = compiled(closed_loop_function())

    times = [0.0]
    while times[-1] + sample_period <= t_final + 1e-12:
        times.append(times[-1] + sample_period)
    modes = np.array([mode_code(init_mode)])
    t_pull = np.array([np.nan])
    switches: list[tuple[float, str, str]] = []
    rec_x, rec_m = [x.copy()], []
    status, first_bad = 0, np.nan

    def flag_sample(xk: np.ndarray, tk: float) -> bool:
        """Set the status bits of the sample state ``xk``; True if it left the model's validity."""
        nonlocal status, first_bad
        bits = int(validity_bits(xk[:, None], vt_range)[0])
        if np.isfinite(xk[11]) and xk[11] < 0:
            bits |= 2
        if bits:
            status |= bits
            first_bad = tk if np.isnan(first_bad) else first_bad
        return (bits & ~2) != 0

    stopped = flag_sample(x, 0.0)
    for k, tk in enumerate(times):
        new_modes, t_pull = advance_modes(modes, t_pull, tk, x[None])
        if new_modes[0] != modes[0]:
            switches.append((tk, MODES[modes[0]], MODES[new_modes[0]]))
        modes = new_modes
        rec_m.append(int(modes[0]))
        if k == len(times) - 1:
            break
        if not stopped:
            ind = mode_indicators(modes)[:, 0]

            def rhs(t: float, y: np.ndarray) -> np.ndarray:
                dy = np.asarray(f(0.0, y, ind, pc)[0]).ravel()
                if not np.all(np.isfinite(dy)):
                    raise _Stop(1, t)
                if time.perf_counter() - t_start > budget:
                    raise _Stop(128, t)
                return dy

            def leaves(_t: float, y: np.ndarray) -> float:
                return float(np.min(_margins(y, vt_range)))

            leaves.terminal = True
            leaves.direction = -1
            try:
                sol = solve_ivp(rhs, (tk, times[k + 1]), x, method=method, rtol=rtol, atol=atol, events=leaves)
                bit = 0 if sol.success and np.all(np.isfinite(sol.y[:, -1])) else 1
                if sol.status == 1:  # a validity limit was crossed inside the interval (event)
                    bit = int(_MARGIN_BITS[np.argmin(_margins(sol.y_events[0][0], vt_range))])
            except _Stop as stop:
                bit = stop.bit
            if bit:
                status |= bit
                first_bad = (tk if bit in (1, 128) else times[k + 1]) if np.isnan(first_bad) else first_bad
                stopped = True
            else:
                stopped = flag_sample(sol.y[:, -1], times[k + 1])
            if not stopped:
                x = sol.y[:, -1]
                rec_x.append(x.copy())
                continue
        # frozen at the last valid sample: the remaining records repeat it, with its mode
        rec_x.extend([x.copy()] * (len(times) - 1 - k))
        rec_m.extend([rec_m[-1]] * (len(times) - 1 - k))
        break
    return ClosedLoopResult(
        t=np.asarray(times), states=np.asarray(rec_x)[None], modes=np.asarray(rec_m)[None], status=np.array([status]),
        first_invalid_time=np.array([first_bad]), mode_switches=[switches],
        wall_time_s=time.perf_counter() - t_start,
    )
