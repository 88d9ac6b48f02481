"""Top layer: figures built from result objects (matplotlib is imported inside the functions)."""

from .closed_loop import plot_planar_tracking, plot_simulation
from .comparison import plot_tracking_comparison
from .mpc import plot_mpc_tracking, plot_obstacle_avoidance

__all__ = [
    # closed loop
    "plot_simulation",
    "plot_planar_tracking",
    # comparisons over seeds
    "plot_tracking_comparison",
    # MPC
    "plot_mpc_tracking",
    "plot_obstacle_avoidance",
]
