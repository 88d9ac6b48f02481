"""When the GCAS mode logic runs inside a fixed-step simulation: the schedule of integration segments.

The autopilot's mode logic runs at its own clock, every ``period`` (1/30 s) from t = 0, the tick
times accumulated as ``t_k = t_{k-1} + period`` (spec section 11). A fixed-step simulator with
step ``dt`` either evaluates it at the first step at or after each tick (``"step"``) or splits
the step at the tick and evaluates it there (``"exact"``). Either way the integration between two
evaluations is a *segment* of sub-steps over which the mode is held, integrated in one call.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pikempc import ValidationError

__all__ = ["MODE_TICKS", "Segment", "tick_schedule"]

MODE_TICKS: tuple[str, ...] = ("step", "exact")
"""The tick modes of :func:`tick_schedule` and of :class:`pikempc.models.f16.ClosedLoopSimulator`."""

_EPS = 1e-9  # a tick within this of a step boundary is taken to be on it


@dataclass(frozen=True)
class Segment:
    """Sub-steps between two evaluations of the mode logic.

    Attributes
    ----------
    events : tuple of float
        Times passed to the mode logic at the segment's start node, evaluated in order (several
        if ``dt > period`` in ``"step"`` mode); empty only for the last segment when no tick
        falls on the final node.
    h : array of shape (m,)
        Lengths of the sub-steps, s (``dt`` exactly between two step boundaries); m = 0 for the
        last segment, which only holds the final node.
    t_end : array of shape (m,)
        Time of the node ending each sub-step.
    grid : int array of shape (m,)
        Step index ``j`` (time ``j dt``) of each end node, or -1 for a tick inside a step.
    """

    events: tuple[float, ...]
    h: np.ndarray
    t_end: np.ndarray
    grid: np.ndarray


def tick_schedule(dt: float, n_steps: int, period: float, mode_ticks: str = "step") -> list[Segment]:
    """Segments of a run of ``n_steps`` steps of ``dt`` with the mode logic every ``period``.

    Parameters
    ----------
    dt : float
        Simulation step, s.
    n_steps : int
        Number of steps; the run covers ``[0, n_steps dt]``.
    period : float
        Period of the mode logic, s.
    mode_ticks : {"step", "exact"}
        ``"step"``: a tick is evaluated at the first step boundary at or after it, with the
        tick's time if the boundary is within 1e-9 s of it and the boundary's time otherwise.
        ``"exact"``: at the tick itself; a step that contains a tick is split there.

    Returns
    -------
    list of Segment
        In time order; the first starts at t = 0, the last has no sub-steps and starts at
        ``n_steps dt``. Ticks up to ``n_steps dt`` (+1e-9) are included.
    """
    if mode_ticks not in MODE_TICKS:
        raise ValidationError(f"mode_ticks: expected one of {MODE_TICKS}, got {mode_ticks!r}")
    if not (np.isfinite(period) and period > 0):
        raise ValidationError(f"mode_period: expected a positive number, got {period!r}")
    t_final = n_steps * dt
    # nodes: time -> (grid index or -1, list of logic times); grid nodes keyed by index
    grid_events: dict[int, list[float]] = {}
    inner: list[tuple[float, float]] = []  # (node time, logic time) of ticks inside a step
    tick = 0.0
    while tick <= t_final + _EPS:
        j = int(np.ceil((tick - _EPS) / dt))
        j += int(j * dt < tick - _EPS) - int(j > 0 and (j - 1) * dt >= tick - _EPS)  # round-off of ceil
        if mode_ticks == "step" or abs(j * dt - tick) < _EPS:
            grid_events.setdefault(j, []).append(tick if abs(j * dt - tick) < _EPS else j * dt)
        else:
            inner.append((tick, tick))
        tick = tick + period
    nodes = [(j * dt, j, tuple(grid_events.get(j, ()))) for j in range(n_steps + 1)]
    nodes += [(t, -1, (t_logic,)) for t, t_logic in inner]
    nodes.sort(key=lambda node: (node[0], node[1] < 0))
    last = len(nodes) - 1
    breaks = [0] + [k for k in range(1, last) if nodes[k][2]] + [last]
    segments = [_segment(nodes[a:b + 1], dt) for a, b in zip(breaks[:-1], breaks[1:])]
    segments.append(Segment(nodes[last][2], np.zeros(0), np.zeros(0), np.zeros(0, dtype=int)))
    return segments


def _segment(nodes: list[tuple[float, int, tuple[float, ...]]], dt: float) -> Segment:
    """The segment from ``nodes[0]`` (with its logic times) over the sub-steps to ``nodes[-1]``."""
    h = [dt if a[1] >= 0 and b[1] == a[1] + 1 else b[0] - a[0] for a, b in zip(nodes[:-1], nodes[1:])]
    return Segment(nodes[0][2], np.array(h), np.array([n[0] for n in nodes[1:]]),
                   np.array([n[1] for n in nodes[1:]], dtype=int))
