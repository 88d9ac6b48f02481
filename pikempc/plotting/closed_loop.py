"""Figures of closed-loop runs (matplotlib is imported inside the functions)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

__all__ = ["plot_simulation", "plot_planar_tracking"]


def plot_simulation(result: Any, axes: Any = None, label: str | None = None) -> Any:
    """States, inputs, per-step cost, step time and data support of one :class:`~pikempc.simulate.SimulationResult`.

    Parameters
    ----------
    result : SimulationResult
    axes : array of 4 or 5 matplotlib Axes, optional
        Drawn into when given (to overlay several runs); a new figure otherwise (with a fifth,
        thin panel of the data support ``result.support`` when it was recorded). The support is
        drawn into a fifth Axes only.
    label : str, optional
        Legend label of this run.

    Returns
    -------
    matplotlib.figure.Figure
    """
    import matplotlib.pyplot as plt

    support = getattr(result, "support", None)
    if axes is None:
        if support is None:
            fig, axes = plt.subplots(4, 1, figsize=(7, 9), sharex=True, constrained_layout=True)
        else:
            fig, axes = plt.subplots(
                5, 1, figsize=(7, 10), sharex=True, constrained_layout=True, gridspec_kw={"height_ratios": [3, 3, 3, 3, 1.5]}
            )
    else:
        axes = np.asarray(axes).ravel()
        fig = axes[0].figure
    t = result.time
    for j in range(result.states.shape[1]):
        axes[0].plot(t, result.states[:, j], label=f"{label + ': ' if label else ''}x{j + 1}")
    for j in range(result.references.shape[1]):
        axes[0].step(t[:-1], result.references[:, j], where="post", ls="--", lw=0.8, label=f"reference {j + 1}")
    for j in range(result.inputs.shape[1]):
        axes[1].step(t[:-1], result.inputs[:, j], where="post", label=f"{label + ': ' if label else ''}u{j + 1}")
    axes[2].plot(t[:-1], result.costs, label=label or "controller cost")
    if result.stage_costs is not None:
        axes[2].plot(t[:-1], result.stage_costs, ls=":", label="realised stage cost")
    if np.any(result.fallback):
        axes[2].plot(t[:-1][result.fallback], result.costs[result.fallback], "rx", label="fallback")
    axes[3].semilogy(t[:-1], np.maximum(result.step_times, 1e-9) * 1e3, label=label or "step time")
    names = ["states", "inputs", "cost", "step time [ms]"]
    if support is not None and len(axes) > 4:
        axes[4].step(t[:-1], support, where="post", label=label or "data support")
        axes[4].set_ylim(-0.05, 1.05)
        names.append("support")
    for ax, name in zip(axes, names):
        ax.set_ylabel(name)
        ax.legend(fontsize="small", loc="best")
    axes[len(names) - 1].set_xlabel("time")
    return fig


def plot_planar_tracking(
    runs: Mapping[str, Any],
    target: np.ndarray,
    data: np.ndarray | None = None,
    region: Sequence[float] | None = None,
    title: str | None = None,
) -> Any:
    """The paper's layout: sampled data, target and trajectories in the plane, plus the tracking error per step.

    Parameters
    ----------
    runs : mapping label -> SimulationResult
        Runs whose first two states are plane positions and whose references are targets.
    target : ndarray of shape (n_steps, 2)
    data : ndarray of shape (M, >= 2), optional
        Sampled states (first two columns drawn).
    region : (x_low, x_high, y_low, y_high), optional
        The data region, drawn as a rectangle.
    title : str, optional

    Returns
    -------
    matplotlib.figure.Figure
    """
    import matplotlib.pyplot as plt
    from matplotlib.patches import Rectangle

    fig, (ax, ax_err) = plt.subplots(1, 2, figsize=(12, 5), constrained_layout=True)
    if data is not None:
        ax.scatter(data[:, 0], data[:, 1], s=3, c="0.75", label="sampled states")
    if region is not None:
        x0, x1, y0, y1 = region
        ax.add_patch(Rectangle((x0, y0), x1 - x0, y1 - y0, fill=False, ls=":", ec="0.4", label="data region"))
    ax.plot(target[:, 0], target[:, 1], "k--", marker=".", ms=3, lw=1, label="target")
    for name, result in runs.items():
        ax.plot(result.states[:, 0], result.states[:, 1], lw=1.5, label=name)
        ax_err.semilogy(np.arange(result.n_steps), np.maximum(result.tracking_errors(), 1e-12), label=name)
    ax.set_xlabel("x1")
    ax.set_ylabel("x2")
    ax.set_aspect("equal", adjustable="datalim")
    ax.legend(fontsize="x-small", loc="upper left", ncol=2)
    ax_err.set_xlabel("step t")
    ax_err.set_ylabel(r"$\|(x_{1,t+1}, x_{2,t+1}) - z_t\|^2$")
    ax_err.legend(fontsize="x-small", loc="best", ncol=2)
    if title:
        fig.suptitle(title)
    return fig
