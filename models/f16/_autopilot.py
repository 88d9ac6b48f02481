"""GCAS autopilot (spec section 10): the command law (symbolic) and the mode logic (numpy).

The mode logic is discrete and runs only at the autopilot's 30 Hz sample instants; it is
vectorised over trajectories. The commands inside a mode are continuous functions of the state
and are part of the closed-loop right-hand side (:func:`autopilot_commands`).
"""

from __future__ import annotations

from functools import lru_cache
from types import MappingProxyType
from typing import Any

import casadi as ca
import numpy as np

from pikempc import ValidationError

from ._tables import load_data

__all__ = ["MODES", "mode_code", "mode_indicators", "autopilot_commands", "advance_modes", "wrap_angle"]

MODES: tuple[str, ...] = ("standby", "roll", "pull", "waiting")
"""Mode names; a mode is stored as its index in this tuple."""
STANDBY, ROLL, PULL, WAITING = range(4)


@lru_cache(maxsize=1)
def _gcas() -> MappingProxyType:
    """The JSON ``gcas_autopilot`` parameters, parsed once (read-only): the mode logic runs at every tick."""
    return MappingProxyType(load_data()["gcas_autopilot"])


def mode_code(mode: str | int) -> int:
    """Index of a mode given by name or index; raises :class:`pikempc.ValidationError` for anything else."""
    if isinstance(mode, (int, np.integer)) and 0 <= int(mode) < len(MODES):
        return int(mode)
    if isinstance(mode, str) and mode in MODES:
        return MODES.index(mode)
    raise ValidationError(f"mode: expected one of {MODES} (or its index), got {mode!r}")


def mode_indicators(modes: np.ndarray) -> np.ndarray:
    """The (2, n) indicator input ``[is_roll; is_pull]`` of the closed-loop functions."""
    modes = np.asarray(modes)
    return np.vstack([(modes == ROLL), (modes == PULL)]).astype(float)


def wrap_angle(a: np.ndarray) -> np.ndarray:
    """``a - 2 pi round(a / 2 pi)`` with round-half-to-even (Python/numpy ``round``)."""
    return a - 2 * np.pi * np.round(a / (2 * np.pi))


def autopilot_commands(x: Any, indicators: Any) -> Any:
    """Symbolic autopilot output ``[Nz_ref, ps_ref, Ny_r_ref, throttle_ref]`` of shape (4, 1).

    Parameters
    ----------
    x : casadi SX/MX of shape (13, 1) or longer
        Plant state (only ``phi`` and ``p`` are used).
    indicators : casadi SX/MX of shape (2, 1)
        ``[is_roll, is_pull]``: 1 for the mode in force, else 0 (standby and waiting command 0).
    """
    ap = load_data()["gcas_autopilot"]
    phi, p = x[3], x[6]
    # atan2(sin, cos) equals phi - 2 pi round(phi / 2 pi) (up to round-off) and is smooth.
    ps_roll = -ap["k_prop"] * ca.atan2(ca.sin(phi), ca.cos(phi)) - ap["k_der"] * p
    return ca.vertcat(indicators[1] * ap["nz_des_g"], indicators[0] * ps_roll, 0.0, 0.0)


def advance_modes(
    modes: np.ndarray, t_pull: np.ndarray, t: float, x: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """One evaluation of the GCAS mode logic for a batch (at most one transition each).

    Parameters
    ----------
    modes : int array of shape (n,)
        Current modes (indices into :data:`MODES`).
    t_pull : array of shape (n,)
        Time at which each trajectory entered ``pull`` (NaN if never).
    t : float
        Time of this sample instant, s.
    x : array of shape (n, >=13)
        States at this instant.

    Returns
    -------
    (modes, t_pull) : new arrays of shapes (n,) and (n,)
    """
    ap = _gcas()
    modes = np.asarray(modes).copy()
    t_pull = np.asarray(t_pull, dtype=float).copy()
    x = np.asarray(x, dtype=float)
    alpha, phi, theta, p, h = x[:, 1], x[:, 3], x[:, 4], x[:, 6], x[:, 11]
    nose_high = wrap_angle(theta - alpha) > ap["path_goal_rad"]
    wings_level = (np.abs(p) < ap["eps_p_radps"]) & (np.abs(wrap_angle(phi)) < ap["eps_phi_rad"])
    to_roll_w = (modes == WAITING) & (t + 1e-6 >= ap["waiting_time_s"])
    to_roll_s = (modes == STANDBY) & ~nose_high & (h < ap["flight_deck_ft"])
    to_pull = (modes == ROLL) & wings_level
    to_standby = (modes == PULL) & nose_high & (t >= t_pull + ap["min_pull_time_s"])
    modes[to_roll_w | to_roll_s] = ROLL
    modes[to_pull] = PULL
    t_pull[to_pull] = t
    modes[to_standby] = STANDBY
    return modes, t_pull
