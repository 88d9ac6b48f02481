"""Figures of MPC runs: planar trajectories with targets or obstacles, and per-step diagnostics.

matplotlib is imported inside the functions (the library itself never needs it).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

__all__ = ["plot_mpc_tracking", "plot_obstacle_avoidance"]


def _box(ax: Any, low: Sequence[float], high: Sequence[float], label: str) -> None:
    from matplotlib.patches import Rectangle

    ax.add_patch(Rectangle((low[0], low[1]), high[0] - low[0], high[1] - low[1], fill=False, ls=":", color="0.5", label=label))


def plot_mpc_tracking(
    runs: Mapping[str, Any],
    reference: np.ndarray,
    data_region: tuple[Sequence[float], Sequence[float]] | None = None,
    samples: np.ndarray | None = None,
) -> Any:
    """Trajectories in the (x1, x2) plane, the tracking error per step, and the step time per step.

    Parameters
    ----------
    runs : mapping of label -> SimulationResult
    reference : ndarray of shape (n_steps, 2)
        The target waypoints.
    data_region : (low, high), optional
        Corners of the data region, drawn as a dotted box.
    samples : ndarray of shape (M, >=2), optional
        Sampled states (drawn faintly).

    Returns
    -------
    matplotlib.figure.Figure
    """
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(16, 4.6), constrained_layout=True, gridspec_kw={"width_ratios": [2, 1, 1]})
    ax = axes[0]
    if samples is not None:
        ax.scatter(samples[:, 0], samples[:, 1], s=2, color="0.8", label="samples")
    if data_region is not None:
        _box(ax, data_region[0], data_region[1], "data region")
    ax.plot(reference[:, 0], reference[:, 1], "k--", lw=1, label="target")
    for label, res in runs.items():
        ax.plot(res.states[:, 0], res.states[:, 1], lw=1.4, label=label)
        err = res.tracking_errors()
        axes[1].semilogy(np.arange(1, err.shape[0] + 1), np.maximum(err, 1e-12), lw=1.2, label=label)
        axes[2].semilogy(np.arange(res.step_times.shape[0]), 1e3 * res.step_times, lw=1.0, label=label)
    ax.set(xlabel="x1", ylabel="x2", title="trajectories", aspect="equal")
    ax.legend(fontsize=7, loc="best")
    axes[1].set(xlabel="step", ylabel="||(x1, x2) - z||^2", title="tracking error per step")
    axes[2].set(xlabel="step", ylabel="ms", title="controller time per step")
    axes[2].legend(fontsize=7)
    return fig


def plot_obstacle_avoidance(
    runs: Mapping[str, Any],
    probabilities: Mapping[str, np.ndarray],
    center: Sequence[float],
    radius: float,
    goal: Sequence[float],
    delta: float,
    start: Sequence[float] | None = None,
) -> Any:
    """Trajectories around a circular obstacle and the embedded collision probability per step.

    Parameters
    ----------
    runs : mapping of label -> SimulationResult
    probabilities : mapping of label -> ndarray of shape (n_steps,)
        The embedded collision probability of the applied input at each step.
    center, radius : the obstacle
    goal : the goal position (2,)
    delta : float
        The admissible probability (drawn as a line).
    start : the start position (2,), optional

    Returns
    -------
    matplotlib.figure.Figure
    """
    import matplotlib.pyplot as plt
    from matplotlib.patches import Circle

    fig, axes = plt.subplots(1, 2, figsize=(12, 4.8), constrained_layout=True)
    ax = axes[0]
    ax.add_patch(Circle(tuple(center), radius, color="tab:red", alpha=0.3, label="obstacle"))
    ax.plot(*goal, "k*", ms=12, label="goal")
    if start is not None:
        ax.plot(*start, "ko", ms=5, label="start")
    # one colour per label in both panels (probability curves without a run get the next ones)
    labels = list(runs) + [label for label in probabilities if label not in runs]
    colour = {label: f"C{i}" for i, label in enumerate(labels)}
    for label, res in runs.items():
        ax.plot(res.states[:, 0], res.states[:, 1], ".-", lw=1.2, ms=3, color=colour[label], label=label)
    ax.set(xlabel="x1", ylabel="x2", title="trajectories", aspect="equal")
    ax.legend(fontsize=8)
    for label, p in probabilities.items():
        axes[1].plot(np.arange(len(p)), p, ".-", lw=1.0, color=colour[label], label=label)
    axes[1].axhline(delta, color="k", ls="--", lw=1, label=f"delta = {delta:g}")
    axes[1].set(xlabel="step", ylabel="P(y in obstacle | x, u) (embedded)", title="embedded collision probability")
    axes[1].legend(fontsize=8)
    return fig
