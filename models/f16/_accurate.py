"""Accurate (adaptive, tight-tolerance) closed-loop simulation of one trajectory, for validation.

This reproduces how the reference trajectories were generated (spec sections 11 and 14):
samples every 1/30 s with accumulated sample times, the GCAS mode logic at each sample, and an
adaptive integrator (scipy ``solve_ivp``, DOP853 by default) restarted at every sample with the
mode held over the interval. It shares the closed-loop right-hand side and the mode logic with
the batched RK4 simulator.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np
from scipy.integrate import solve_ivp

from pikempc import ShapeError

from ._autopilot import MODES, advance_modes, mode_code, mode_indicators
from ._compile import compiled
from ._controller import LqrGains, closed_loop_function, closed_loop_parameters, reference_gains
from ._plant import plant_parameters
from ._simulate import ClosedLoopResult

__all__ = ["simulate_accurate"]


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
) -> ClosedLoopResult:
    """Simulate one closed-loop trajectory with an adaptive integrator at tight tolerances.

    Parameters
    ----------
    x0 : array of shape (13,) or (16,)
        Initial plant state (integrator states 0 unless given).
    t_final : float
        Final time, s; the last sample is the largest accumulated sample time ``<= t_final``.
    params : str or array of shape (4,)
        Plant parameters or a reading name (see :func:`models.f16.plant_parameters`).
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
        Airspeed band; leaving it, ``|alpha|`` or ``|beta|`` above 90 deg, or going below ground
        sets the status bits of :data:`models.f16.INVALID_REASONS` (the run is not frozen).

    Returns
    -------
    ClosedLoopResult
        One trajectory, recorded at the sample instants.
    """
    t_start = time.perf_counter()
    x = np.asarray(x0, dtype=float).reshape(-1)
    if x.shape not in ((13,), (16,)):
        raise ShapeError(f"x0: expected shape (13,) or (16,), got {np.shape(x0)}")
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
    for k, tk in enumerate(times):
        new_modes, t_pull = advance_modes(modes, t_pull, tk, x[None])
        if new_modes[0] != modes[0]:
            switches.append((tk, MODES[modes[0]], MODES[new_modes[0]]))
        modes = new_modes
        rec_m.append(int(modes[0]))
        if k == len(times) - 1:
            break
        ind = mode_indicators(modes)[:, 0]

        def rhs(_t: float, y: np.ndarray) -> np.ndarray:
            return np.asarray(f(0.0, y, ind, pc)[0]).ravel()

        sol = solve_ivp(rhs, (tk, times[k + 1]), x, method=method, rtol=rtol, atol=atol)
        if not sol.success or not np.all(np.isfinite(sol.y[:, -1])):
            status |= 1
            first_bad = tk if np.isnan(first_bad) else first_bad
            rec_x.extend([x.copy()] * (len(times) - 1 - k))
            rec_m.extend([rec_m[-1]] * (len(times) - 1 - k))
            break
        x = sol.y[:, -1]
        rec_x.append(x.copy())
    states = np.asarray(rec_x)[None]
    xs = states[0]
    for bit, mask in ((2, xs[:, 11] < 0), (4, (xs[:, 0] < vt_range[0]) | (xs[:, 0] > vt_range[1])),
                      (8, (np.abs(xs[:, 1]) > np.pi / 2) | (np.abs(xs[:, 2]) > np.pi / 2))):
        hit = np.flatnonzero(mask)
        if hit.size:
            status |= bit
            first_bad = float(np.nanmin([first_bad, times[hit[0]]]))
    return ClosedLoopResult(
        t=np.asarray(times), states=states, modes=np.asarray(rec_m)[None], status=np.array([status]),
        first_invalid_time=np.array([first_bad]), mode_switches=[switches],
        wall_time_s=time.perf_counter() - t_start,
    )
