"""Batched closed-loop simulation of the F-16 (plant + LQR + GCAS) with a fixed-step RK4.

Many trajectories are stepped together. The GCAS mode logic runs in numpy at the autopilot's own
30 Hz clock (spec section 10 and PAPER.md 5.2) and the mode is held in between: the steps between
two evaluations (a segment of :func:`tick_schedule`) are integrated in one call of a compiled
CasADi chain of RK4 steps (:class:`Chunk` of :func:`scaled_step`, i.e. ``pikempc.discretize`` of
the closed loop), ``map``-ped over the batch. With ``mode_ticks="step"`` the logic runs at the first
step at or after each 1/30 s tick; with ``"exact"`` the step is split at the tick.
"""

from __future__ import annotations

import sys
import time
from dataclasses import dataclass, field
from typing import Any

import casadi as ca
import numpy as np

from pikempc import NonFiniteError, ShapeError, ValidationError

from ._autopilot import MODES, PULL, ROLL, advance_modes, mode_code, mode_indicators
from ._chunk import Chunk, scaled_step
from ._compile import compiled
from ._controller import LqrGains, closed_loop_function, closed_loop_parameters, reference_gains
from ._plant import PARAM_NAMES, plant_parameters
from ._ticks import MODE_TICKS, Segment, tick_schedule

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
        GCAS mode in force from each record on (indices into ``MODES``): to the next record, unless
        (``mode_ticks="exact"``) the mode logic switches at a tick inside a step.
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
        RK4 sub-steps per simulation step (or per part of a step split at a tick).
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
    mode_ticks : {"step", "exact"}
        When the mode logic runs (:func:`tick_schedule`). ``"step"`` (default): at the first step
        boundary at or after each tick (at dt = 0.01 the ticks 1/30, 2/30 s land on 0.04, 0.07
        s). ``"exact"``: at the tick itself, as in the references and
        :func:`pikempc.models.f16.simulate_accurate`; a step containing a tick is split there
        into two RK4 steps (at dt = 0.01, 12 RK4 steps per 0.1 s instead of 10).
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
        mode_ticks: str = "step",
    ) -> None:
        if not (isinstance(dt, (int, float)) and dt > 0):
            raise ValidationError(f"dt: expected a positive number, got {dt!r}")
        if not (isinstance(substeps, int) and substeps >= 1):
            raise ValidationError(f"substeps: expected a positive int, got {substeps!r}")
        if gains is not None and not isinstance(gains, LqrGains):
            raise TypeError(f"gains: expected LqrGains or None, got {type(gains).__name__}")
        if mode_ticks not in MODE_TICKS:
            raise ValidationError(f"mode_ticks: expected one of {MODE_TICKS}, got {mode_ticks!r}")
        if not (isinstance(mode_period, (int, float)) and mode_period > 0):
            raise ValidationError(f"mode_period: expected a positive number, got {mode_period!r}")
        self.dt, self.substeps, self.mode_period = float(dt), substeps, float(mode_period)
        self.mode_ticks = mode_ticks
        self.gains = gains if gains is not None else reference_gains()
        self.compile, self.n_threads, self.vt_range = compile, int(n_threads), tuple(vt_range)
        self._step = self._build_step()
        self._chunks: dict[tuple[int, int], Chunk] = {}
        self._schedules: dict[int, list[Segment]] = {}

    def _build_step(self) -> ca.Function:
        """``x_next = step(x, u, p)`` of :func:`scaled_step` (RK4 over a step of length ``p[0]``).

        ``u`` is empty (the closed loop is autonomous) and ``p`` stacks the step length, the mode
        indicators and the closed-loop parameters; compiled to C when asked.
        """
        step = scaled_step(self.substeps)
        return compiled(step) if self.compile else step

    def _chunk(self, n: int, m: int) -> Chunk:
        if (n, m) not in self._chunks:
            self._chunks[(n, m)] = Chunk(self._step, n, m, self.n_threads)
        return self._chunks[(n, m)]

    def schedule(self, n_steps: int) -> list[Segment]:
        """The segments of a run of ``n_steps`` steps (:func:`tick_schedule`, cached)."""
        if n_steps not in self._schedules:
            self._schedules[n_steps] = tick_schedule(self.dt, n_steps, self.mode_period, self.mode_ticks)
        return self._schedules[n_steps]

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
        x = np.ascontiguousarray(x)  # (n, 16): rows are trajectories
        pmodes = self.parameters(params, n)
        p = np.zeros((n, 2 + pmodes.shape[0]))  # mode indicators, then the closed-loop parameters
        p[:, 2:] = pmodes.T

        modes = np.full(n, mode_code(init_mode), dtype=int)
        t_pull = np.full(n, np.nan)
        switches: list[list[tuple[float, str, str]]] = [[] for _ in range(n)]
        first_bad = np.full(n, np.nan)
        status = validity_bits(x.T, self.vt_range)
        frozen = status != 0
        first_bad[frozen] = 0.0

        n_rec = n_steps // record_every + 1
        rec_x = np.empty((n, n_rec, 16))
        rec_m = np.empty((n, n_rec), dtype=int)
        rec_t = np.empty(n_rec)
        bar = ProgressBar(n_steps, progress if isinstance(progress, str) else "f16 closed loop", bool(progress))
        t_node, j_node = 0.0, 0
        for seg in self.schedule(int(n_steps)):
            for t_logic in seg.events:
                new_modes, t_pull = advance_modes(modes, t_pull, t_logic, x)
                for i in np.flatnonzero(new_modes != modes):
                    switches[i].append((t_logic, MODES[modes[i]], MODES[new_modes[i]]))
                modes = new_modes
            m = seg.h.size
            if m:
                p[:, 0], p[:, 1] = modes == ROLL, modes == PULL
                nodes = np.concatenate([x[None], self._chunk(n, m)(x, p, seg.h)])  # (m + 1, n, 16)
            else:
                nodes = x[None]
            times, grid = np.append(t_node, seg.t_end), np.append(j_node, seg.grid)
            self._settle(nodes, times, status, first_bad, frozen)
            at = np.flatnonzero((grid[:max(m, 1)] >= 0) & (grid[:max(m, 1)] % record_every == 0))
            if at.size:
                k = grid[at] // record_every
                rec_x[:, k], rec_m[:, k], rec_t[k] = nodes[at].transpose(1, 0, 2), modes[:, None], grid[at] * self.dt
            x, t_node, j_node = nodes[-1], times[-1], grid[-1]
            bar.update(max(int(j_node), 0))
        return ClosedLoopResult(
            t=rec_t, states=rec_x, modes=rec_m, status=status, first_invalid_time=first_bad,
            mode_switches=switches, wall_time_s=time.perf_counter() - t_start,
        )

    def _settle(self, nodes: np.ndarray, times: np.ndarray, status: np.ndarray, first_bad: np.ndarray,
                frozen: np.ndarray) -> None:
        """Flag and freeze (in place) the states ``nodes`` (m + 1, n, 16) of a segment at ``times``.

        The end nodes ``nodes[1:]`` are checked against the model's validity: a trajectory that
        leaves it (or had left it before, ``frozen``) repeats its last valid state from there on.
        Then the altitude (below zero: flagged, not frozen) is checked at the nodes but the last,
        which starts the next segment (at all nodes if there is only one, the final node).
        """
        m = nodes.shape[0] - 1
        n = nodes.shape[1]
        cand = np.full(n, np.inf)
        if m:
            nodes[1:, frozen] = nodes[0, frozen]
            bits = validity_bits(nodes[1:].reshape(m * n, -1).T, self.vt_range).reshape(m, n)
            bits[:, frozen] = 0
            new = np.flatnonzero(np.any(bits != 0, axis=0))
            if new.size:
                first = np.argmax(bits[:, new] != 0, axis=0)  # first bad end node, index into nodes[1:]
                status[new] |= bits[first, new]
                for i, k in zip(new, first):
                    nodes[k + 1:, i] = nodes[k, i]
                frozen[new] = True
                cand[new] = times[first + 1]
        low = nodes[:max(m, 1), :, 11] < 0
        hit = np.any(low, axis=0) & ((status & 2) == 0)
        if np.any(hit):
            status[hit] |= 2
            cand[hit] = np.minimum(cand[hit], times[np.argmax(low[:, hit], axis=0)])
        set_now = np.isnan(first_bad) & np.isfinite(cand)
        first_bad[set_now] = cand[set_now]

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
