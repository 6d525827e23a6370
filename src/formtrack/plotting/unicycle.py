"""Figures of unicycle runs in the layout of the paper's Figs. 8-12.

Each experiment figure has (a) the controlled points alpha_i in the workspace, (b) x_i, y_i
and theta_i against time, (c) the commands v_i and w_i, and (d) the wheel speeds; Fig. 12's
counterpart is :func:`plotting.plot_errors`. Uses the helpers of :mod:`formtrack.plotting.figures`
so robots keep their colours across every figure.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure

from formtrack._types import Trajectory
from formtrack.plotting.figures import (
    _axes,
    _figure,
    _lift_legend,
    _plot_components,
    plot_commands,
    plot_errors,
    plot_workspace,
)


def plot_poses(traj: Trajectory, ax: Axes | None = None) -> Axes:
    """x_i (solid), y_i (dashed) in m and theta_i (dotted) in rad against time (Fig. 8(b))."""
    names: Sequence[tuple[str, str]] = (("x", ""), ("y", ""), (r"\theta", ""))
    return _plot_components(_axes(ax), traj, traj.states[..., :3], names, "x, y (m); θ (rad)")


def plot_wheel_speeds(traj: Trajectory, ax: Axes | None = None) -> Axes:
    """Wheel speeds w_r (solid) and w_l (dashed) in rad/s against time."""
    wheels = traj.extras.get("wheels")
    if wheels is None:
        wheels = np.full((traj.t.shape[0], traj.n_robots, 2), np.nan)
    names: Sequence[tuple[str, str]] = ((r"\omega", "r"), (r"\omega", "l"))
    return _plot_components(_axes(ax), traj, wheels, names, "wheel speed (rad/s)")


def figure_experiment(traj: Trajectory, title: str | None = None) -> Figure:
    """The 2 x 2 figure of an experiment: alpha paths, poses, commands, wheel speeds."""
    fig, axs = _figure(traj, title, (11.0, 8.0), 2)
    _lift_legend(fig, plot_workspace(traj, axs[0, 0]))
    plot_poses(traj, axs[0, 1])
    plot_commands(traj, axs[1, 0])
    plot_wheel_speeds(traj, axs[1, 1])
    captions = ("(a) controlled points α", "(b) x, y, θ", "(c) v, ω", "(d) wheel speeds")
    for ax, text in zip(axs.flat, captions, strict=True):
        ax.set_title(text, loc="left", fontsize="medium")
    return fig


def figure_errors(trajs: Sequence[Trajectory], titles: Sequence[str]) -> Figure:
    """Error components of several runs side by side (Fig. 12: Experiments 3 and 4)."""
    fig = Figure(figsize=(5.5 * len(trajs), 4.2), layout="constrained")
    axs = fig.subplots(1, len(trajs), squeeze=False)[0]
    for ax, traj, text in zip(axs, trajs, titles, strict=True):
        plot_errors(traj, ax)
        ax.set_title(text, fontsize="medium")
    return fig
