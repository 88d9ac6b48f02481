"""Batched closed-loop simulation of the F-16 (plant + LQR + GCAS) with a fixed-step RK4.

Many trajectories are stepped together: one compiled CasADi RK4 step (the ``DiscreteModel.function``
of ``pikempc.discretize(closed_loop_model(), dt, method="rk4", substeps=k)``), ``map``-ped over the
batch, is called once per time step; the GCAS mode logic runs in numpy between steps at the
autopilot's own 30 Hz clock (spec section 10 and PAPER.md 5.2: it is evaluated at the first
simulation step at or after each 1/30 s tick and the mode is held in between).
"""

from __future__ import annotations

import sys
import time
from dataclasses import dataclass, field
from typing import Any

import casadi as ca
import numpy as np

import pikempc as pk
from pikempc import NonFiniteError, ShapeError, ValidationError

from ._autopilot import MODES, advance_modes, mode_code, mode_indicators
from ._compile import compiled
from ._controller import LqrGains, closed_loop_function, closed_loop_parameters, reference_gains
from ._models import closed_loop_model
from ._plant import PARAM_NAMES, plant_parameters

N_PLANT_PARAMS = len(PARAM_NAMES)

__all__ = ["ClosedLoopResult", "ClosedLoopSimulator", "INVALID_REASONS", "VALIDITY_LIMITS", "ProgressBar"]

INVALID_REASONS: dict[int, str] = {
    1: "non-finite state", 2: "altitude below zero", 4: "airspeed out of range", 8: "alpha or beta beyond 90 deg",
    16: "theta near +-90 deg", 32: "engine power outside [0, 100]", 64: "alpha or beta beyond the aero tables",
    128: "wall-clock budget exceeded",
}
"""Bit flags of :attr:`ClosedLoopResult.status`. All but "altitude below zero" mean the run left
the model's validity and is frozen at its last valid state; below ground it is flagged and goes
on (the model has no ground).

- 1 "non-finite state": a NaN / inf state (or, in :func:`simulate_accurate`, a NaN / inf
  derivative, or an integrator failure).
- 4 "airspeed out of range": ``vt`` outside the simulator's ``vt_range``.
- 8 "alpha or beta beyond 90 deg": ``|alpha|`` or ``|beta| > pi/2``.
- 16 "theta near +-90 deg": ``cos(theta) < VALIDITY_LIMITS["cos_theta_min"]`` (1e-3, i.e.
  ``|theta|`` within 0.057 deg of 90 deg): the Euler-angle kinematics divide by ``cos(theta)``
  (``phi_dot``, ``psi_dot`` grow as ``1/cos(theta)``; at theta = pi/2 one step gives phi, psi ~ 1e13 rad).
- 32 "engine power outside [0, 100]": ``pow`` outside ``VALIDITY_LIMITS["power"]`` widened by
  ``VALIDITY_LIMITS["power_tol"]`` (1e-6, for rounding only).
- 64 "alpha or beta beyond the aero tables": ``alpha`` outside ``VALIDITY_LIMITS["alpha_deg"]``
  = [-10, 45] deg or ``|beta|`` above ``VALIDITY_LIMITS["beta_abs_deg"]`` = 30 deg, the
  breakpoint ranges of the aerodynamic tables (spec section 5; beyond them the tables are only
  extrapolated linearly).
- 128 "wall-clock budget exceeded": :func:`simulate_accurate` only, its ``time_budget_s`` ran out.
"""

VALIDITY_LIMITS: dict[str, Any] = {
    "cos_theta_min": 1e-3, "power": (0.0, 100.0), "power_tol": 1e-6,
    "alpha_deg": (-10.0, 45.0), "beta_abs_deg": 30.0,
}
"""Thresholds of the validity reasons 16, 32 and 64 of :data:`INVALID_REASONS`."""


def validity_bits(x: np.ndarray, vt_range: tuple[float, float]) -> np.ndarray:
    """Status bits (an OR of :data:`INVALID_REASONS` bits except 2 and 128) of states ``x``.

    ``x`` has shape (n_states >= 13, n) (columns are states); returns an int array of shape (n,),
    0 where the state is inside the model's validity. A non-finite column gets bit 1 only.
    """
    x = np.asarray(x, dtype=float)
    bits = np.zeros(x.shape[1], dtype=int)
    with np.errstate(invalid="ignore"):
        nonfinite = ~np.all(np.isfinite(x), axis=0)
        ok = ~nonfinite
        alpha_deg, beta_deg = np.degrees(x[1]), np.degrees(x[2])
        lo_p, hi_p = VALIDITY_LIMITS["power"]
        tol = VALIDITY_LIMITS["power_tol"]
        a_lo, a_hi = VALIDITY_LIMITS["alpha_deg"]
        tests = (
            (1, nonfinite),
            (4, ok & ((x[0] < vt_range[0]) | (x[0] > vt_range[1]))),
            (8, ok & ((np.abs(x[1]) > np.pi / 2) | (np.abs(x[2]) > np.pi / 2))),
            (16, ok & (np.cos(x[4]) < VALIDITY_LIMITS["cos_theta_min"])),
            (32, ok & ((x[12] < lo_p - tol) | (x[12] > hi_p + tol))),
            (64, ok & ((alpha_deg < a_lo) | (alpha_deg > a_hi) | (np.abs(beta_deg) > VALIDITY_LIMITS["beta_abs_deg"]))),
        )
    for bit, mask in tests:
        bits[mask] |= bit
    return bits


class ProgressBar:
    """A minimal textual progress bar on stderr (no dependency); silent when disabled."""

    def __init__(self, total: int, label: str = "", enabled: bool = True, width: int = 30) -> None:
        self.total, self.label, self.enabled, self.width = max(int(total), 1), label, enabled, width
        self._t0 = time.perf_counter()
        self._last = -1
        self._last_draw = -1.0

    def update(self, done: int) -> None:
        """Redraw at ``done`` of ``total`` (only when the integer percentage changes)."""
        if not self.enabled:
            return
        pct = int(100 * done / self.total)
        now = time.perf_counter()
        if pct == self._last or (done < self.total and now - self._last_draw < 0.5):
            return
        self._last, self._last_draw = pct, now
        fill = int(self.width * done / self.total)
        el = time.perf_counter() - self._t0
        sys.stderr.write(f"\r{self.label} [{'#' * fill}{'.' * (self.width - fill)}] {pct:3d}% {el:6.1f}s")
        if done >= self.total:
            sys.stderr.write("\n")
        sys.stderr.flush()


@dataclass(frozen=True)
class ClosedLoopResult:
    """Recorded closed-loop trajectories of a batch.

    Attributes
    ----------
    t : array of shape (n_records,)
        Recording times, s (the first is 0).
    states : array of shape (n_traj, n_records, 16)
        Plant state and the three LQR integrator states.
    modes : int array of shape (n_traj, n_records)
        GCAS mode in force from each record to the next (indices into ``MODES``).
    status : int array of shape (n_traj,)
        0 if the trajectory stayed valid, else an OR of the bits of :data:`INVALID_REASONS`.
    first_invalid_time : array of shape (n_traj,)
        Time of the first step at which the trajectory left the valid set (NaN if never).
        A trajectory that leaves the model's validity (every reason of :data:`INVALID_REASONS`
        but "altitude below zero": non-finite state, airspeed outside ``vt_range``, ``|alpha|`` or
        ``|beta|`` above 90 deg, theta near +-90 deg, engine power outside [0, 100], alpha or beta
        beyond the aerodynamic tables) is frozen at its last valid state, so that its record stays
        finite and bounded; it is flagged, never dropped here. An initial state already outside
        the validity is flagged at t = 0 and the trajectory stays at it.
    mode_switches : list of list of (float, str, str)
        Per trajectory, the mode switches as ``(time, from, to)``.
    wall_time_s : float
        Wall-clock time of the simulation.
    """

    t: np.ndarray
    states: np.ndarray
    modes: np.ndarray
    status: np.ndarray
    first_invalid_time: np.ndarray
    mode_switches: list = field(repr=False)
    wall_time_s: float = 0.0

    @property
    def valid(self) -> np.ndarray:
        """Boolean mask of shape (n_traj,): trajectories that stayed valid throughout."""
        return self.status == 0

    def invalid_counts(self) -> dict[str, int]:
        """Number of trajectories per invalidity reason (a trajectory may have several)."""
        return {name: int(np.count_nonzero(self.status & bit)) for bit, name in INVALID_REASONS.items()}


class ClosedLoopSimulator:
    """Fixed-step RK4 simulator of the F-16 closed loop, batched over trajectories.

    Parameters
    ----------
    dt : float
        Simulation step, s (default 0.01). RK4 with ``substeps`` sub-steps per step.
    substeps : int
        RK4 sub-steps per simulation step (the mode is held over the whole step).
    gains : LqrGains, optional
        Controller; the JSON reference gains when omitted.
    mode_period : float
        Period of the GCAS mode logic, s (1/30).
    compile : bool
        Generate C code for the step and compile it with the system C compiler (falls back
        to CasADi's virtual machine if no compiler is found).
    n_threads : int
        Threads of the mapped step (CasADi ``map(..., "thread", n_threads)``). The default 1 is
        the fastest on 2 cores: CasADi starts threads on every call, which costs more than it saves.
    vt_range : (float, float)
        Airspeed band (ft/s) outside which a trajectory is flagged as invalid and frozen.
    """

    def __init__(
        self,
        dt: float = 0.01,
        substeps: int = 1,
        gains: LqrGains | None = None,
        mode_period: float = 1.0 / 30.0,
        compile: bool = True,
        n_threads: int = 1,
        vt_range: tuple[float, float] = (50.0, 2500.0),
    ) -> None:
        if not (isinstance(dt, (int, float)) and dt > 0):
            raise ValidationError(f"dt: expected a positive number, got {dt!r}")
        if not (isinstance(substeps, int) and substeps >= 1):
            raise ValidationError(f"substeps: expected a positive int, got {substeps!r}")
        if gains is not None and not isinstance(gains, LqrGains):
            raise TypeError(f"gains: expected LqrGains or None, got {type(gains).__name__}")
        self.dt, self.substeps, self.mode_period = float(dt), substeps, float(mode_period)
        self.gains = gains if gains is not None else reference_gains()
        self.compile, self.n_threads, self.vt_range = compile, int(n_threads), tuple(vt_range)
        self._step = self._build_step()
        self._mapped: dict[int, ca.Function] = {}

    def _build_step(self) -> ca.Function:
        """``x_next = step(x, u, p)`` of ``pikempc.discretize(closed_loop_model(), dt, "rk4", substeps)``.

        ``u`` is empty (the closed loop is autonomous) and ``p`` stacks the mode indicators and
        the closed-loop parameters (:data:`CLOSED_LOOP_PARAM_NAMES`); compiled to C when asked.
        """
        model = pk.discretize(closed_loop_model(), self.dt, method="rk4", substeps=self.substeps)
        return compiled(model.function) if self.compile else model.function

    def _mapped_step(self, n: int) -> ca.Function:
        if n not in self._mapped:
            self._mapped[n] = self._step.map(n, "thread", self.n_threads) if self.n_threads > 1 else self._step.map(n)
        return self._mapped[n]

    def parameters(self, params: Any, n: int) -> np.ndarray:
        """Closed-loop parameter matrix of shape (N_CL_PARAMS, n).

        ``params`` is a reading name (``"true"``, ``"tables"``, ...), a plant vector (4,), or
        per-trajectory plant vectors (n, 4).
        """
        if isinstance(params, str):
            params = plant_parameters(params)
        pp = np.asarray(params, dtype=float)
        if pp.ndim == 1:
            pp = np.broadcast_to(pp, (n, pp.size))
        if pp.shape != (n, N_PLANT_PARAMS):
            raise ShapeError(f"params: expected shape ({N_PLANT_PARAMS},) or ({n}, {N_PLANT_PARAMS}), got {np.shape(params)}")
        return np.stack([closed_loop_parameters(row, self.gains) for row in pp], axis=1)

    def simulate(
        self,
        x0: Any,
        n_steps: int,
        params: Any = "true",
        init_mode: str | int = "roll",
        record_every: int = 1,
        progress: bool | str = False,
    ) -> ClosedLoopResult:
        """Simulate a batch of closed-loop trajectories.

        Parameters
        ----------
        x0 : array of shape (n_traj, 13) or (n_traj, 16)
            Initial plant states (integrators start at 0 unless given).
        n_steps : int
            Number of simulation steps of ``dt``.
        params : str or array of shape (4,) or (n_traj, 4)
            Plant parameters (see :meth:`parameters`).
        init_mode : str or int
            Initial GCAS mode; the mode logic is also evaluated at t = 0 before stepping.
        record_every : int
            Record every ``record_every``-th step (and the initial state).
        progress : bool or str
            Show a progress bar on stderr (a string is used as its label).

        Returns
        -------
        ClosedLoopResult
        """
        t_start = time.perf_counter()
        x = np.array(x0, dtype=float, ndmin=2)
        if x.ndim != 2 or x.shape[1] not in (13, 16):
            raise ShapeError(f"x0: expected shape (n_traj, 13) or (n_traj, 16), got {np.shape(x0)}")
        if not np.all(np.isfinite(x)):
            raise NonFiniteError("x0: expected finite initial states, got NaN or inf")
        if not (isinstance(n_steps, (int, np.integer)) and n_steps >= 1):
            raise ValidationError(f"n_steps: expected a positive int, got {n_steps!r}")
        if not (isinstance(record_every, (int, np.integer)) and record_every >= 1):
            raise ValidationError(f"record_every: expected a positive int, got {record_every!r}")
        n = x.shape[0]
        if x.shape[1] == 13:
            x = np.hstack([x, np.zeros((n, 3))])
        xt = np.ascontiguousarray(x.T)  # (16, n): CasADi columns are trajectories
        pmat = self.parameters(params, n)
        step = self._mapped_step(n)
        no_input = np.zeros((0, n))

        modes = np.full(n, mode_code(init_mode), dtype=int)
        t_pull = np.full(n, np.nan)
        switches: list[list[tuple[float, str, str]]] = [[] for _ in range(n)]
        status = np.zeros(n, dtype=int)
        first_bad = np.full(n, np.nan)
        frozen = self._leaves_validity(xt, status)
        first_bad[frozen] = 0.0

        n_rec = n_steps // record_every + 1
        rec_x = np.empty((n, n_rec, 16))
        rec_m = np.empty((n, n_rec), dtype=int)
        rec_t = np.empty(n_rec)
        tick_next = 0.0
        bar = ProgressBar(n_steps, progress if isinstance(progress, str) else "f16 closed loop", bool(progress))

        for j in range(n_steps + 1):
            tj = j * self.dt
            while tj >= tick_next - 1e-9:  # GCAS logic at the first step at/after each tick
                t_logic = tick_next if abs(tj - tick_next) < 1e-9 else tj
                new_modes, t_pull = advance_modes(modes, t_pull, t_logic, xt.T)
                for i in np.flatnonzero(new_modes != modes):
                    switches[i].append((t_logic, MODES[modes[i]], MODES[new_modes[i]]))
                modes = new_modes
                tick_next = tick_next + self.mode_period
            self._check(xt, status, first_bad, tj)
            if j % record_every == 0:
                k = j // record_every
                rec_x[:, k, :], rec_m[:, k], rec_t[k] = xt.T, modes, tj
            if j == n_steps:
                break
            x_new = step(xt, no_input, np.vstack([mode_indicators(modes), pmat])).full()
            bad = self._leaves_validity(x_new, status, frozen)
            if np.any(bad):
                first_bad[bad & np.isnan(first_bad)] = tj + self.dt
                frozen |= bad
            if np.any(frozen):
                x_new[:, frozen] = xt[:, frozen]
            xt = x_new
            bar.update(j + 1)
        return ClosedLoopResult(
            t=rec_t, states=rec_x, modes=rec_m, status=status, first_invalid_time=first_bad,
            mode_switches=switches, wall_time_s=time.perf_counter() - t_start,
        )

    def _leaves_validity(self, x: np.ndarray, status: np.ndarray, frozen: np.ndarray | None = None) -> np.ndarray:
        """Mark (in ``status``) and return the columns of ``x`` that newly leave the model's validity.

        Columns already ``frozen`` are skipped (their step result is discarded anyway).
        """
        bits = validity_bits(x, self.vt_range)
        if frozen is not None:
            bits[frozen] = 0
        status |= bits
        return bits != 0

    def _check(self, xt: np.ndarray, status: np.ndarray, first_bad: np.ndarray, t: float) -> None:
        low = xt[11] < 0
        hit = low & ((status & 2) == 0)
        if np.any(hit):
            status[hit] |= 2
            first_bad[hit & np.isnan(first_bad)] = t

    def signals(self, result: ClosedLoopResult, params: Any = "true") -> dict[str, np.ndarray]:
        """Applied inputs, autopilot outputs and controller signals along recorded trajectories.

        Returns
        -------
        dict
            ``"u"`` (n_traj, n_records, 4) saturated inputs (surfaces in degrees), ``"u_ref"``
            (n_traj, n_records, 4), ``"signals"`` (n_traj, n_records, 3) = ``Nz, ps, Ny_r``.
        """
        n, n_rec, _ = result.states.shape
        pmat = np.repeat(self.parameters(params, n), n_rec, axis=1)
        f = closed_loop_function().map(n * n_rec)
        xs = result.states.reshape(n * n_rec, 16).T
        out = f(0, xs, mode_indicators(result.modes.reshape(-1)), pmat)
        u, u_ref, sig = (np.asarray(o.full()).T.reshape(n, n_rec, -1) for o in out[1:])
        return {"u": u, "u_ref": u_ref, "signals": sig}
