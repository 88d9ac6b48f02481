"""Figures that compare several tracking methods over seeds (matplotlib is imported inside the functions)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

__all__ = ["plot_tracking_comparison"]


def plot_tracking_comparison(
    runs: Mapping[str, Any],
    target: np.ndarray,
    errors: Mapping[str, Sequence[float]],
    *,
    data: np.ndarray | None = None,
    region: Sequence[float] | None = None,
    title: str | None = None,
) -> Any:
    """Trajectories of each method against the target, and the tracking error E per method over seeds.

    Parameters
    ----------
    runs : mapping label -> SimulationResult
        One run per method (e.g. the first seed), drawn in the (x1, x2) plane; the first two
        states are plane positions.
    target : ndarray of shape (n_steps, 2)
        The target waypoints.
    errors : mapping label -> sequence of float
        Tracking errors E of each method, one per seed: drawn as the median (marker), the
        seed range (bar) and each seed (dots), on a log scale. Labels need not match ``runs``.
    data : ndarray of shape (M, >= 2), optional
        Sampled states (first two columns drawn faintly).
    region : (x_low, x_high, y_low, y_high), optional
        The data region, drawn as a dotted rectangle.
    title : str, optional

    Returns
    -------
    matplotlib.figure.Figure
    """
    import matplotlib.pyplot as plt
    from matplotlib.patches import Rectangle

    fig, (ax, ax_e) = plt.subplots(1, 2, figsize=(14, 5.2), constrained_layout=True, gridspec_kw={"width_ratios": [1.4, 1]})
    if data is not None:
        ax.scatter(data[:, 0], data[:, 1], s=2, c="0.82", label="sampled states")
    if region is not None:
        x0, x1, y0, y1 = region
        ax.add_patch(Rectangle((x0, y0), x1 - x0, y1 - y0, fill=False, ls=":", ec="0.4", label="data region"))
    target = np.asarray(target, dtype=np.float64)
    ax.plot(target[:, 0], target[:, 1], "k--", marker=".", ms=3, lw=1, label="target")
    names = list(dict.fromkeys([*runs, *errors]))
    cmap = plt.get_cmap("tab10" if len(names) <= 10 else "tab20")
    colors = {name: cmap(k % cmap.N) for k, name in enumerate(names)}
    for name, result in runs.items():
        ax.plot(result.states[:, 0], result.states[:, 1], lw=1.3, color=colors[name], label=name)
    ax.set(xlabel="x1", ylabel="x2", title="trajectories (first seed)")
    ax.set_aspect("equal", adjustable="datalim")
    ax.legend(fontsize="x-small", loc="best", ncol=2)

    names = list(errors)
    for k, name in enumerate(names):
        E = np.maximum(np.asarray(errors[name], dtype=np.float64), 1e-12)
        med = float(np.median(E))
        color = colors[name]
        ax_e.errorbar([med], [k], xerr=[[med - E.min()], [E.max() - med]], fmt="o", color=color, capsize=3)
        ax_e.plot(E, np.full(E.shape, k), "|", color=color, ms=8, alpha=0.6)
    ax_e.set_xscale("log")
    ax_e.set_yticks(range(len(names)), names, fontsize="small")
    ax_e.invert_yaxis()
    ax_e.grid(axis="x", which="both", alpha=0.3)
    ax_e.set(xlabel=r"tracking error $E=\sum_t \|(x_{1,t+1}, x_{2,t+1}) - z_t\|^2$", title="E per method: median, seed range, seeds")
    if title:
        fig.suptitle(title)
    return fig
