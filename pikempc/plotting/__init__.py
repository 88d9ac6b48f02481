"""Top layer: figures built from result objects (matplotlib is imported inside the functions)."""

from .closed_loop import plot_planar_tracking, plot_simulation
from .mpc import plot_mpc_tracking, plot_obstacle_avoidance

__all__ = [
    # closed loop
    "plot_simulation",
    "plot_planar_tracking",
    # MPC
    "plot_mpc_tracking",
    "plot_obstacle_avoidance",
]
