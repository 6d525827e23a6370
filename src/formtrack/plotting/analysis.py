"""Figures of the analysis: Bode plots, string stability and sampled-data stability maps.

Like :mod:`formtrack.plotting.figures`, every figure is a :class:`matplotlib.figure.Figure` built
without pyplot (no display, no global state). The numbers come from
:mod:`formtrack.analysis`; this module only draws them.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import matplotlib as mpl
import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure

from formtrack._types import FloatArray, IntArray
from formtrack.analysis.discrete import max_stable_dt, stability_map
from formtrack.analysis.links import chain_response
from formtrack.analysis.report import frequency_grid
from formtrack.analysis.string_stability import chain_gains
from formtrack.files import atomic_output
from formtrack.formation import Formation
from formtrack.laws import Law
from formtrack.paths import Circle
from formtrack.paths.base import ComplexArray
from formtrack.plotting.figures import MAX_SHOWN, robot_colors, shown_robots
from formtrack.scenario import Scenario

_SIZE = (10.0, 4.6)
#: A magnitude panel shows at most 12 decades below its smallest peak.
_LOG_DECADES_FLOOR = 1e-12
_DPI = 130


#: Robots drawn along the right panel of :func:`figure_string_stability` for a large chain.
MAX_CURVE_POINTS = 2000


def _drawn(n: int) -> list[tuple[int, tuple[float, float, float, float]]]:
    """(row, colour) of each robot drawn one by one: all of a small fleet (its colours of
    :mod:`formtrack.plotting.figures`), else
    :func:`~formtrack.plotting.figures.shown_robots` in tab10."""
    if n <= MAX_SHOWN:
        return list(enumerate(robot_colors(n)))
    cmap = mpl.colormaps["tab10"]
    return [(i, cmap(j)) for j, i in enumerate(shown_robots(n))]


#: Magnitudes drawn on a log axis: matplotlib's decade ticks of a span much wider than this
#: leave the float range (an OverflowError while drawing).
_DRAWABLE = (1e-200, 1e200)


def _finite(a: FloatArray) -> FloatArray:
    """NaN where ``|a|`` is outside :data:`_DRAWABLE` (zero, tiny, huge, beyond the float
    range): such values are not drawn."""
    with np.errstate(invalid="ignore"):
        size = np.abs(a)
        out: FloatArray = np.where((size > _DRAWABLE[0]) & (size < _DRAWABLE[1]), a, np.nan)
    return out


def figure_bode(formation: Formation, law: Law, omega_path: float | None = None) -> Figure:
    """Magnitude and phase of the gains from the path (one axis) to every e_i and delta_j.

    A chain of more than :data:`~formtrack.plotting.figures.MAX_SHOWN` robots shows the robots of
    :func:`~formtrack.plotting.figures.shown_robots` and delta_(n+1); the responses come from
    :func:`formtrack.analysis.links.chain_response`, ``O(W)`` per robot drawn.

    Parameters
    ----------
    formation, law : the system
    omega_path : a path frequency (rad/s) to mark, e.g. a circle's omega
    """
    w = frequency_grid(law)
    chain = chain_response(formation, law, w, "path")
    n = formation.n
    drawn_rows = _drawn(n)
    rows = [i for i, _ in drawn_rows]
    errors, deltas = chain.errors(rows), chain.deltas(rows)
    phase_e, phase_d = chain.phases(rows), chain.phases(rows, deltas=True)
    Line = tuple[str, ComplexArray, FloatArray, str, tuple[float, float, float, float]]
    lines: list[Line] = []
    for j, (i, color) in enumerate(drawn_rows):
        lines.append((f"e{i + 1}", errors[j], phase_e[j], "-", color))
    for j, (i, color) in enumerate(drawn_rows):
        if chain.estimated[i]:
            lines.append((f"δ{i + 1}", deltas[j], phase_d[j], "--", color))
    if chain.path_delta is not None:
        g = chain.path_delta
        lines.append((f"δ{n + 1}", g, np.unwrap(np.angle(g)), "--", (0.0, 0.0, 0.0, 1.0)))
    lines = [line for line in lines if np.isfinite(_finite(np.abs(line[1]))).any()]
    # a long chain's deep robots span hundreds of decades: show down to 1e-12 of the
    # smallest peak, and phases only where the magnitude is shown
    peaks = [float(np.nanmax(_finite(np.abs(line[1])))) for line in lines]
    floor = _LOG_DECADES_FLOOR * min(peaks, default=1.0) if n > MAX_SHOWN else 0.0
    fig = Figure(figsize=_SIZE, layout="constrained")
    mag, ph = fig.subplots(1, 2)
    drawn = bool(lines)
    for label, g, phase, style, color in lines:
        shown = np.abs(g) >= floor
        mag.loglog(w, np.where(shown, _finite(np.abs(g)), np.nan), style, color=color, label=label)
        ph.semilogx(w, np.where(shown, np.degrees(phase), np.nan), style, color=color)
    if n > MAX_SHOWN and drawn:
        _log_limits(mag, floor, max(peaks))
    if not drawn:
        mag.text(
            0.5,
            0.5,
            "the path excites no error\n(exact velocities)",
            ha="center",
            va="center",
            transform=mag.transAxes,
        )
        mag.set_xscale("log")
        ph.set_xscale("log")
    if omega_path:
        for ax in (mag, ph):
            ax.axvline(omega_path, color="grey", linestyle=":", linewidth=1.0)
    mag.set_xlabel("ω (rad/s)")
    mag.set_ylabel("|H(iω)| (e: m/m, δ: m/s per m)")
    ph.set_xlabel("ω (rad/s)")
    ph.set_ylabel("phase (deg)")
    for ax in (mag, ph):
        ax.grid(True, which="both", alpha=0.3)
    if drawn:
        if n > MAX_SHOWN:
            mag.plot([], [], " ", label=f"({len(rows)} of {n} robots)")
        mag.legend(fontsize="small", ncols=2, loc="best" if n <= MAX_SHOWN else "lower left")
    fig.suptitle(f"Path-to-error frequency response, {law.label}, n = {n}")
    return fig


def _log_limits(ax: Axes, low: float, high: float) -> None:
    """Log-axis limits a decade around ``[low, high]``, within :data:`_DRAWABLE` (matplotlib's
    own margins of a span of hundreds of decades leave the float range)."""
    ax.set_ylim(max(low / 10.0, _DRAWABLE[0]), min(high * 10.0, _DRAWABLE[1]))


def _curve_rows(n: int) -> IntArray:
    """Robots along the per-robot curve: all, or about :data:`MAX_CURVE_POINTS` evenly spread
    with the drawn robots among them."""
    if n <= MAX_CURVE_POINTS:
        return np.arange(n)
    spread = np.linspace(0, n - 1, MAX_CURVE_POINTS).round().astype(np.int64)
    return np.union1d(spread, shown_robots(n))


def figure_string_stability(
    formation: Formation, k: float, km: float, tau: float, circle: Circle | None = None
) -> Figure:
    """Gamma1 versus gamma2, exact versus approximate: error ratios down the chain.

    Left: ``|e_i / e_(i+1)|`` between followers over frequency (excitation at the leader's
    end); right: steady-state ``||e_i||`` per robot on ``circle`` (if given), markers at the
    robots drawn one by one for a large chain.
    """
    laws = [
        Law("gamma1", "exact", k, km),
        Law("gamma1", "approximate", k, km, tau),
        Law("gamma2", "exact", k, km),
        Law("gamma2", "approximate", k, km, tau),
    ]
    styles = {"gamma1": "tab:blue", "gamma2": "tab:red"}
    fig = Figure(figsize=_SIZE, layout="constrained")
    left, right = fig.subplots(1, 2)
    w = frequency_grid(laws[1])
    f = formation.followers
    inner = f[formation.parents[f] != formation.leader]
    for law in laws:
        gains = chain_gains(formation, law, w)
        ls = "-" if law.approximate else "--"
        if inner.size:
            r = gains.chain.ratios(inner[:1])[0]
            left.semilogx(
                w,
                np.nan_to_num(r),
                ls,
                color=styles[law.name],
                label=f"{law.name} {law.velocities} ({gains.excitation})",
            )
    left.axhline(1.0, color="black", linewidth=0.8)
    left.set_xlabel("ω (rad/s)")
    left.set_ylabel("|e_i(iω) / e_(i+1)(iω)| between followers")
    left.set_title("propagation per link")
    left.grid(True, which="both", alpha=0.3)
    left.legend(fontsize="small")
    if circle is not None:
        from formtrack.analysis.frequency import circle_amplitudes

        n = formation.n
        small = n <= MAX_SHOWN
        rows = _curve_rows(n)
        marks = np.asarray(shown_robots(n), dtype=np.int64)
        drawn_values: list[FloatArray] = []
        for law in [*laws[1::2], Law("none", "exact", k, km)]:
            a = _finite(circle_amplitudes(formation, law, circle).errors)
            a = np.where(a > 0, a, np.nan)  # a zero error (the leader of 'none') has no log
            color = styles.get(law.name, "tab:grey")
            right.plot(rows + 1, a[rows], "o-" if small else "-", color=color, label=law.label)
            if not small:
                right.plot(marks + 1, a[marks], "o", color=color)
            drawn_values.append(a[rows])
        right.set_xlabel("robot i (leader last)")
        right.set_ylabel("steady-state ||e_i|| (m)")
        right.set_yscale("log")
        values = np.concatenate(drawn_values)
        if not small and np.isfinite(values).any():
            _log_limits(right, float(np.nanmin(values)), float(np.nanmax(values)))
        if small:
            right.set_xticks(np.arange(1, n + 1))
        right.set_title(f"circle R = {circle.radius:g} m, ω = {circle.omega:g} rad/s")
        right.grid(True, which="both", alpha=0.3)
        right.legend(fontsize="small", loc="best" if small else "upper right")
    else:
        right.set_axis_off()
    fig.suptitle(f"String stability, n = {formation.n}, k = {k:g}, km = {km:g}, tau = {tau:g}")
    return fig


def figure_stability_maps(formation: Formation, law: Law, points: int = 60) -> Figure:
    """Spectral radius of the sampled loop over (k, dt) and (tau, dt), with ``rho = 1`` and
    the closed-form limit ``dt = 2 / max(k, km)``."""
    k, km = float(law.k), float(law.km)
    tau = float(law.tau) if law.tau is not None else 0.3
    lw = law if law.approximate else replace(law, velocities="approximate", tau=tau)
    dt_top = 1.6 * max_stable_dt(formation, law)
    dts = np.linspace(dt_top / points, dt_top, points)
    ks = np.linspace(0.1 * k, 3.0 * k, points)
    taus = np.geomspace(tau / 30.0, tau * 30.0, points)
    fig = Figure(figsize=_SIZE, layout="constrained")
    axes = fig.subplots(1, 2)
    panels = ((axes[0], law, "k", ks), (axes[1], lw, "tau", taus))
    for ax, lv, name, vals in panels:
        rho = stability_map(formation, lv, name, vals, dts, method="closed-form")  # type: ignore[arg-type]
        mesh = ax.pcolormesh(dts, vals, np.minimum(rho, 2.0), shading="auto", cmap="viridis")
        ax.contour(dts, vals, rho, levels=[1.0], colors="white", linewidths=1.5)
        if name == "k":
            limit = 2.0 / np.maximum(vals, km) if formation.n > 1 else np.full_like(vals, 2 / km)
            ax.plot(limit, vals, "r--", linewidth=1.2, label="2 / max(k, km)")
        else:
            ax.axvline(
                max_stable_dt(formation, lv),
                color="r",
                linestyle="--",
                linewidth=1.2,
                label="2 / max(k, km)",
            )
            ax.set_yscale("log")
        ax.set_xlabel("dt (s)")
        ax.set_ylabel(name)
        ax.legend(fontsize="small", loc="upper right")
        fig.colorbar(mesh, ax=ax, label="spectral radius (clipped at 2)")
    axes[0].set_title(f"{law.label}: k vs dt (km = {km:g})")
    axes[1].set_title(f"{lw.name}-approximate: tau vs dt (k = {k:g}, km = {km:g})")
    return fig


def write_analysis_plots(scenario: Scenario, folder: Path) -> list[Path]:
    """Write ``bode.png``, ``string_stability.png`` and ``stability_map.png`` into ``folder``.

    Returns the paths written (the folder is created if missing).
    """
    formation, law, path = scenario.build_formation(), scenario.build_law(), scenario.build_path()
    folder.mkdir(parents=True, exist_ok=True)
    circle = path if isinstance(path, Circle) and path.omega != 0.0 else None
    tau = float(law.tau) if law.tau is not None else 0.3
    figures = {
        "bode": figure_bode(formation, law, None if circle is None else abs(circle.omega)),
        "string_stability": figure_string_stability(formation, law.k, law.km, tau, circle),
        "stability_map": figure_stability_maps(formation, law),
    }
    written = []
    for name, fig in figures.items():
        target = folder / f"{name}.png"
        with atomic_output(target) as tmp:  # never a half-written figure
            fig.savefig(tmp, dpi=_DPI, format="png")
        written.append(target)
    return written
