"""Figures of a formation-tracking run, in the style of the paper's Fig. 3 and Fig. 5.

This is the only module of formtrack that imports matplotlib. It never touches pyplot: every
figure is a :class:`matplotlib.figure.Figure` built directly, so nothing needs a display, no
backend is switched on and no state leaks between calls. Robot ``R_i`` (row ``i - 1``) keeps
the same colour in every panel; the marching path m(t) is dashed black.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import matplotlib as mpl
import numpy as np
import numpy.typing as npt
from matplotlib.axes import Axes
from matplotlib.figure import Figure

from formtrack._types import FloatArray, Trajectory

_SINGLE_SIZE = (6.4, 4.8)
_RUN_SIZE = (11.0, 8.0)
_PAPER_SIZE = (11.0, 4.6)
_PATH_STYLE: dict[str, Any] = {"color": "black", "linestyle": "--", "linewidth": 1.2}
_LEGEND_STYLE: dict[str, Any] = {"fontsize": "small", "framealpha": 0.85}
_START_STYLE: dict[str, Any] = {
    "marker": "o", "markersize": 7, "markerfacecolor": "white", "markeredgewidth": 1.5,
    "linestyle": "none", "zorder": 4,
}  # fmt: skip
_END_STYLE: dict[str, Any] = {
    "marker": "s", "markersize": 6.5, "markeredgecolor": "black", "markeredgewidth": 0.6,
    "linestyle": "none", "zorder": 4,
}  # fmt: skip
_NO_DELTAS = "exact velocities: no estimates"
#: A log-scale panel shows at most 12 decades below its largest value.
_LOG_DECADES_FLOOR = 1e-12


def robot_label(i: int, n: int) -> str:
    """Legend label of row ``i``: ``R{i+1}``, the leader (last row) marked as such."""
    return f"R{i + 1} (leader)" if i == n - 1 else f"R{i + 1}"


def robot_colors(n: int) -> list[tuple[float, float, float, float]]:
    """One colour per robot, identical across panels (tab10; viridis beyond ten robots)."""
    cmap = mpl.colormaps["tab10" if n <= 10 else "viridis"]
    return [cmap(i if n <= 10 else i / max(n - 1, 1)) for i in range(n)]


#: Robots drawn one by one; a larger fleet shows :data:`SHOWN_OF_MANY` of them (R1, the leader,
#: and the robot whose error norm peaks highest in each equal stretch of the chain between
#: them) and says so in the legend.
MAX_SHOWN = 10
SHOWN_OF_MANY = 8


def shown_robots(n: int, errors: FloatArray | None = None) -> list[int]:
    """Rows of the robots the figures draw one by one, in chain order.

    All of them up to :data:`MAX_SHOWN` robots; else :data:`SHOWN_OF_MANY`: R1 (row 0), the
    leader (row n - 1), and from each of ``SHOWN_OF_MANY - 2`` equal stretches of the rows
    between them the one whose ``max_t ||e_i||`` in ``errors`` ``(T, n, 2)`` is largest (the
    middle of each stretch when no errors are given).
    """
    if n <= MAX_SHOWN:
        return list(range(n))
    stretches = np.array_split(np.arange(1, n - 1), SHOWN_OF_MANY - 2)
    if errors is None:
        picks = [int(rows[len(rows) // 2]) for rows in stretches]
    else:
        peak = np.nan_to_num(np.linalg.norm(errors, axis=2).max(axis=0), nan=-1.0)
        picks = [int(rows[np.argmax(peak[rows])]) for rows in stretches]
    return [0, *picks, n - 1]


def drawn_robots(traj: Trajectory) -> list[tuple[int, tuple[float, float, float, float]]]:
    """(row, colour) of every robot drawn: :func:`robot_colors` for a small fleet, tab10 in
    chain order for the robots drawn of a large one."""
    n = traj.n_robots
    if n <= MAX_SHOWN:
        return list(enumerate(robot_colors(n)))
    cmap = mpl.colormaps["tab10"]
    return [(i, cmap(k)) for k, i in enumerate(shown_robots(n, traj.errors))]


def _note_subset(ax: Axes, n: int) -> None:
    """A legend entry saying which of the ``n`` robots are drawn (none when all are)."""
    if n > MAX_SHOWN:
        text = f"({SHOWN_OF_MANY} of {n} robots: R1, leader, the worst of each stretch between)"
        ax.plot([], [], " ", label=text)


def _axes(ax: Axes | None) -> Axes:
    """Return ``ax``, or the single axes of a new stand-alone figure."""
    if ax is not None:
        return ax
    return Figure(figsize=_SINGLE_SIZE, layout="constrained").add_subplot()


def _time_axes(traj: Trajectory, ax: Axes, ylabel: str, log: bool = False, ncols: int = 1) -> Axes:
    """Dress a time-series panel: labels, time limits, grid, log scale, upper-right legend."""
    ax.set_xlabel("t (s)")
    ax.set_ylabel(ylabel)
    ax.set_xlim(traj.t[0], traj.t[-1])
    ax.grid(True, alpha=0.3)
    if log:
        ax.set_yscale("log", nonpositive="mask")
        y = [np.asarray(ln.get_ydata(), dtype=float) for ln in ax.get_lines()]
        y = [v[np.isfinite(v) & (v > 0)] for v in y]
        top = max((float(v.max()) for v in y if v.size), default=0.0)
        low = min((float(v.min()) for v in y if v.size), default=0.0)
        if top > 0 and low < top * _LOG_DECADES_FLOOR:  # round-off, or a wave yet to arrive
            ax.set_ylim(bottom=top * _LOG_DECADES_FLOOR)
    if ax.get_legend_handles_labels()[0]:
        ax.legend(ncols=ncols, loc="upper right", **_LEGEND_STYLE)
    return ax


def _plot_components(
    ax: Axes, traj: Trajectory, data: FloatArray, names: Sequence[tuple[str, str]], ylabel: str
) -> Axes:
    """Plot ``data[:, i, c]`` against time: colour = robot i, line style = component c.

    ``names[c]`` is (symbol, subscript): ``("e", "x")`` labels ``$e_{x1}$``. Lines go robot by
    robot, so the legend (one column per robot) reads like a table.
    """
    n = traj.n_robots
    styles = ("-", "--", ":", "-.")
    shown = drawn_robots(traj)
    for i, color in shown:
        for c, (symbol, sub) in enumerate(names):
            label = f"${symbol}_{{{sub}{i + 1}}}$"
            ax.plot(traj.t, data[:, i, c], styles[c % 4], color=color, lw=1.3, label=label)
    _note_subset(ax, n)
    ax.axhline(0.0, color="black", linewidth=0.8, zorder=0)
    return _time_axes(traj, ax, ylabel, ncols=min(len(shown), 5))


def _formation_links(ax: Axes, points: FloatArray, label: str, style: str, color: str) -> None:
    """Draw the chain links R_i -- R_(i+1) of one snapshot ``points`` (n, 2) as one line."""
    n = points.shape[0]
    if n < 2:
        return
    segs = np.full((3 * (n - 1), 2), np.nan)
    segs[0::3] = points[:-1]
    segs[1::3] = points[1:]
    ax.plot(segs[:, 0], segs[:, 1], style, color=color, linewidth=0.9, label=label, zorder=1)


def plot_workspace(traj: Trajectory, ax: Axes | None = None) -> Axes:
    """Draw the paths of the controlled points z_i in the plane, with m(t) and the formation.

    One colour per robot (legend ``R1 .. Rn``, leader marked), a hollow circle at the start and
    a square at the end; m(t) dashed black; the chain R_i -- R_(i+1) (each robot and the one it
    follows) at the final time in dark grey and at the start time dotted light grey.

    Parameters
    ----------
    traj : Trajectory
        The run to draw.
    ax : matplotlib.axes.Axes, optional
        Axes to draw into; a new stand-alone figure is made if omitted.

    Returns
    -------
    matplotlib.axes.Axes
        The axes drawn into (equal aspect, metres on both axes).
    """
    ax = _axes(ax)
    n = traj.n_robots
    z = traj.outputs
    ax.plot(traj.reference[:, 0], traj.reference[:, 1], label="$m(t)$", zorder=3, **_PATH_STYLE)
    for i, color in drawn_robots(traj):
        ax.plot(z[:, i, 0], z[:, i, 1], color=color, linewidth=1.5, label=robot_label(i, n))
        ax.plot(*z[0, i], markeredgecolor=color, **_START_STYLE)
        ax.plot(*z[-1, i], color=color, **_END_STYLE)
    _note_subset(ax, n)
    _formation_links(ax, z[0], f"formation, t = {traj.t[0]:g} s", ":", "0.55")
    _formation_links(ax, z[-1], f"formation, t = {traj.t[-1]:g} s", "-", "0.2")
    ax.plot([], [], markeredgecolor="black", label="start", **_START_STYLE)
    ax.plot([], [], color="black", label="end", **_END_STYLE)
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="upper left", bbox_to_anchor=(1.02, 1.0), borderaxespad=0.0, **_LEGEND_STYLE)
    return ax


def plot_errors(traj: Trajectory, ax: Axes | None = None) -> Axes:
    """Plot the error components e_xi (solid) and e_yi (dashed) of every robot against time.

    Parameters
    ----------
    traj : Trajectory
        The run to draw; ``traj.errors`` holds e_i = z_i - z_i* of eq. (8).
    ax : matplotlib.axes.Axes, optional
        Axes to draw into; a new stand-alone figure is made if omitted.

    Returns
    -------
    matplotlib.axes.Axes
        The axes drawn into, with a zero line and a legend ``e_x1, e_y1, ...``.
    """
    return _plot_components(_axes(ax), traj, traj.errors, (("e", "x"), ("e", "y")), "error (m)")


def plot_error_norms(traj: Trajectory, ax: Axes | None = None, log: bool = False) -> Axes:
    """Plot ||e_i(t)|| for every robot against time.

    Parameters
    ----------
    traj : Trajectory
        The run to draw.
    ax : matplotlib.axes.Axes, optional
        Axes to draw into; a new stand-alone figure is made if omitted.
    log : bool, default False
        Logarithmic y axis (exponential convergence shows as a straight line; zeros are masked).

    Returns
    -------
    matplotlib.axes.Axes
        The axes drawn into, one line per robot labelled ``||e_i||``.
    """
    ax = _axes(ax)
    norms = np.linalg.norm(traj.errors, axis=2)
    n = traj.n_robots
    for i, color in drawn_robots(traj):
        ax.plot(traj.t, norms[:, i], color=color, lw=1.4, label=rf"$\|e_{{{i + 1}}}\|$")
    if n > MAX_SHOWN:  # the robots not drawn still count: the worst of all of them
        label = rf"$\max_i \|e_i\|$ (all {n})"
        ax.plot(traj.t, norms.max(axis=1), color="0.45", lw=2.4, alpha=0.6, label=label, zorder=1)
    _note_subset(ax, n)
    return _time_axes(traj, ax, "error norm (m)", log)


def plot_deltas(traj: Trajectory, ax: Axes | None = None, log: bool = False) -> Axes:
    """Plot ||delta_j(t)|| (Section 4) for each estimated j; all-NaN columns are skipped.

    delta_j (j <= n) takes robot R_j's colour; delta_(n+1) = phi_m - dm/dt is black like m(t).

    Parameters
    ----------
    traj : Trajectory
        The run to draw; for ``traj.deltas is None`` (exact velocities) a note is drawn instead.
    ax : matplotlib.axes.Axes, optional
        Axes to draw into; a new stand-alone figure is made if omitted.
    log : bool, default False
        Logarithmic y axis.

    Returns
    -------
    matplotlib.axes.Axes
        The axes drawn into, one line per estimated delta labelled with the paper's index j.
    """
    ax = _axes(ax)
    ylabel = "velocity-estimate error (m/s)"
    if traj.deltas is None:
        ax.text(0.5, 0.5, _NO_DELTAS, transform=ax.transAxes, ha="center", va="center")
        return _time_axes(traj, ax, ylabel)
    norms = np.linalg.norm(traj.deltas, axis=2)
    n = traj.n_robots
    for row, color in [*drawn_robots(traj), (n, (0.0, 0.0, 0.0, 1.0))]:
        if not np.all(np.isnan(norms[:, row])):
            j = row + 1
            ax.plot(traj.t, norms[:, row], color=color, lw=1.4, label=rf"$\|\delta_{{{j}}}\|$")
    _note_subset(ax, n)
    return _time_axes(traj, ax, ylabel, log)


def plot_commands(traj: Trajectory, ax: Axes | None = None) -> Axes:
    """Plot the command components of every robot against time.

    Point robots show u_xi (solid) and u_yi (dashed) in m/s; unicycles (3-component states)
    show v_i (m/s, solid) and w_i (rad/s, dashed).

    Parameters
    ----------
    traj : Trajectory
        The run to draw.
    ax : matplotlib.axes.Axes, optional
        Axes to draw into; a new stand-alone figure is made if omitted.

    Returns
    -------
    matplotlib.axes.Axes
        The axes drawn into.
    """
    c = traj.commands.shape[2]
    if traj.states.shape[2] == 3 and c == 2:
        names: Sequence[tuple[str, str]] = (("v", ""), (r"\omega", ""))
        ylabel = "command (m/s, rad/s)"
    else:
        subs = ("x", "y") if c == 2 else tuple(f"{k + 1}," for k in range(c))
        names = tuple(("u", sub) for sub in subs)
        ylabel = "command (m/s)"
    return _plot_components(_axes(ax), traj, traj.commands, names, ylabel)


def _lift_legend(fig: Figure, ax: Axes) -> None:
    """Move the legend of ``ax`` to one row below all panels of ``fig`` (so it hides no data)."""
    legend = ax.get_legend()
    if legend is None:
        return
    handles, labels = ax.get_legend_handles_labels()
    legend.remove()
    ncols = min(len(handles), 6)  # a fleet's legend wraps onto more rows
    fig.legend(handles, labels, loc="outside lower center", ncols=ncols, **_LEGEND_STYLE)


def _title(traj: Trajectory, title: str | None = None) -> str:
    """``title`` if given, else "scenario — law" from the metadata (or an empty string)."""
    if title is not None:
        return title
    return " — ".join(str(traj.metadata[k]) for k in ("scenario", "law") if traj.metadata.get(k))


def _figure(
    traj: Trajectory, title: str | None, size: tuple[float, float], rows: int
) -> tuple[Figure, npt.NDArray[Any]]:
    """A new titled figure with a ``rows`` x 2 grid of axes (always a 2-D array)."""
    fig = Figure(figsize=size, layout="constrained")
    fig.suptitle(_title(traj, title))
    return fig, fig.subplots(rows, 2, squeeze=False)


def figure_run(traj: Trajectory, title: str | None = None) -> Figure:
    """Build the 2 x 2 summary figure of a run.

    Panels: workspace, error components, error norms (log scale), and the velocity-estimate
    errors (or, for exact velocities, the commands).

    Parameters
    ----------
    traj : Trajectory
        The run to draw.
    title : str, optional
        Figure title; defaults to the scenario name and law from ``traj.metadata``.

    Returns
    -------
    matplotlib.figure.Figure
        The figure, about 11 x 8 inches.
    """
    fig, axs = _figure(traj, title, _RUN_SIZE, 2)
    _lift_legend(fig, plot_workspace(traj, axs[0, 0]))
    plot_errors(traj, axs[0, 1])
    plot_error_norms(traj, axs[1, 0], log=True)
    if traj.deltas is not None and not np.all(np.isnan(traj.deltas)):
        plot_deltas(traj, axs[1, 1], log=True)
    else:
        plot_commands(traj, axs[1, 1])
    for ax, name in zip(axs.flat, "abcd", strict=True):
        ax.set_title(f"({name})", loc="left", fontsize="medium")
    if traj.n_robots > MAX_SHOWN:  # the legend below names the robots drawn, once
        for ax in axs.flat[1:]:
            handles, labels = ax.get_legend_handles_labels()
            keep = [(h, lb) for h, lb in zip(handles, labels, strict=True) if "max" in lb]
            if ax.get_legend() is not None:
                ax.get_legend().remove()
            if keep:
                ax.legend(*zip(*keep, strict=True), loc="upper right", **_LEGEND_STYLE)
    return fig


def figure_paper(traj: Trajectory, title: str | None = None) -> Figure:
    """Build the 1 x 2 figure workspace | error components, as the paper's Fig. 3 and Fig. 5.

    Parameters
    ----------
    traj : Trajectory
        The run to draw.
    title : str, optional
        Figure title; defaults to the scenario name and law from ``traj.metadata``.

    Returns
    -------
    matplotlib.figure.Figure
        The figure.
    """
    fig, axs = _figure(traj, title, _PAPER_SIZE, 1)
    _lift_legend(fig, plot_workspace(traj, axs[0, 0]))
    plot_errors(traj, axs[0, 1])
    return fig


def save_figure(
    fig: Figure,
    path_without_suffix: str | Path,
    formats: Sequence[str] = ("png", "svg"),
    dpi: int = 130,
) -> list[Path]:
    """Write ``fig`` once per format as ``<path_without_suffix>.<format>``.

    Parameters
    ----------
    fig : matplotlib.figure.Figure
        The figure to write.
    path_without_suffix : str or pathlib.Path
        Target path without extension; the format is appended (``run.v1`` -> ``run.v1.png``).
        Missing parent folders are created.
    formats : sequence of str, default ("png", "svg")
        Any format matplotlib can write.
    dpi : int, default 130
        Resolution of raster formats.

    Returns
    -------
    list of pathlib.Path
        The written files, in the order of ``formats``.
    """
    base = Path(path_without_suffix)
    base.parent.mkdir(parents=True, exist_ok=True)
    paths = [base.parent / f"{base.name}.{fmt}" for fmt in formats]
    for path, fmt in zip(paths, formats, strict=True):
        fig.savefig(path, format=fmt, dpi=dpi)
    return paths


def save_run_figures(traj: Trajectory, folder: str | Path) -> list[Path]:
    """Write ``workspace.png``, ``errors.png`` and ``summary.png`` of a run into ``folder``.

    Parameters
    ----------
    traj : Trajectory
        The run to draw.
    folder : str or pathlib.Path
        Target folder, created if missing.

    Returns
    -------
    list of pathlib.Path
        The three PNG files.
    """
    folder = Path(folder)
    figures = {
        "workspace": plot_workspace(traj).get_figure(root=True),
        "errors": plot_errors(traj).get_figure(root=True),
        "summary": figure_run(traj),
    }
    paths: list[Path] = []
    for name, fig in figures.items():
        if not isinstance(fig, Figure):  # get_figure() is typed Figure | SubFigure | None
            raise TypeError(f"expected a Figure for {name}, got {type(fig).__name__}")
        if not fig.get_suptitle():
            fig.suptitle(_title(traj), fontsize="medium")
        paths += save_figure(fig, folder / name, formats=("png",))
    return paths
