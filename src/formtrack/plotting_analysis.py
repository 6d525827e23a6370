"""Figures of the analysis: Bode plots, string stability and sampled-data stability maps.

Like :mod:`formtrack.plotting`, every figure is a :class:`matplotlib.figure.Figure` built
without pyplot (no display, no global state). The numbers come from
:mod:`formtrack.analysis`; this module only draws them.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import matplotlib as mpl
import numpy as np
from matplotlib.figure import Figure

from formtrack.analysis.discrete import max_stable_dt, stability_map
from formtrack.analysis.frequency import frequency_response
from formtrack.analysis.report import frequency_grid
from formtrack.analysis.string_stability import chain_gains
from formtrack.formation import Formation
from formtrack.laws import Law
from formtrack.paths import Circle
from formtrack.scenario import Scenario

_SIZE = (10.0, 4.6)
_DPI = 130


def _colors(n: int) -> list[tuple[float, float, float, float]]:
    cmap = mpl.colormaps["tab10" if n <= 10 else "viridis"]
    return [cmap(i if n <= 10 else i / max(n - 1, 1)) for i in range(n)]


def figure_bode(formation: Formation, law: Law, omega_path: float | None = None) -> Figure:
    """Magnitude and phase of the gains from the path (one axis) to every e_i and delta_j.

    Parameters
    ----------
    formation, law : the system
    omega_path : a path frequency (rad/s) to mark, e.g. a circle's omega
    """
    w = frequency_grid(law)
    fr = frequency_response(formation, law, w)
    fig = Figure(figsize=_SIZE, layout="constrained")
    mag, ph = fig.subplots(1, 2)
    n = formation.n
    colors = _colors(n)
    drawn = False
    for j, label in enumerate(fr.labels):
        g = fr.gains[j]
        if not np.any(np.abs(g) > 0):
            continue
        drawn = True
        robot = int(label.removeprefix("e").removeprefix("delta")) - 1
        style = "-" if label.startswith("e") else "--"
        color = colors[min(robot, n - 1)] if label.startswith("e") or robot < n else "black"
        mag.loglog(w, np.abs(g), style, color=color, label=label.replace("delta", "δ"))
        ph.semilogx(w, np.degrees(np.unwrap(np.angle(g))), style, color=color)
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
        mag.legend(fontsize="small", ncols=2)
    fig.suptitle(f"Path-to-error frequency response, {law.label}, n = {n}")
    return fig


def figure_string_stability(
    formation: Formation, k: float, km: float, tau: float, circle: Circle | None = None
) -> Figure:
    """Gamma1 versus gamma2, exact versus approximate: error ratios down the chain.

    Left: ``|e_i / e_(i+1)|`` between followers over frequency (excitation at the leader's
    end); right: steady-state ``||e_i||`` per robot on ``circle`` (if given).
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
            r = gains.ratios[inner[0]]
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

        idx = np.arange(1, formation.n + 1)
        for law in [*laws[1::2], Law("none", "exact", k, km)]:
            a = circle_amplitudes(formation, law, circle).errors
            a = np.where(a > 0, a, np.nan)  # a zero error (the leader of 'none') has no log
            color = styles.get(law.name, "tab:grey")
            right.plot(idx, a, "o-", color=color, label=law.label)
        right.set_xlabel("robot i (leader last)")
        right.set_ylabel("steady-state ||e_i|| (m)")
        right.set_yscale("log")
        right.set_xticks(idx)
        right.set_title(f"circle R = {circle.radius:g} m, ω = {circle.omega:g} rad/s")
        right.grid(True, which="both", alpha=0.3)
        right.legend(fontsize="small")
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
        fig.savefig(target, dpi=_DPI)
        written.append(target)
    return written
