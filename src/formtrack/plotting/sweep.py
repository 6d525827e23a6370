"""Figures of parameter sweeps: a line per metric for one parameter, a heatmap for two.

Matplotlib only here (never pyplot): :class:`matplotlib.figure.Figure` objects built directly,
saved by the caller or by :func:`save_sweep_figure`.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np
import numpy.typing as npt
from matplotlib.figure import Figure

from formtrack._types import FloatArray


def _numeric(values: Sequence[object]) -> FloatArray | None:
    try:
        out = np.array([float(v) for v in values], dtype=np.float64)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        return None
    return out


def _label(v: object) -> str:
    return f"{v:.3g}" if isinstance(v, float) else str(v)


#: Most tick labels on an axis of swept values; a longer axis labels every k-th value
#: (3000 labels took a 3000 x 3000 heatmap 80 s to draw).
MAX_TICKS = 30


def _tick_rows(n: int) -> npt.NDArray[np.intp]:
    """Indices of the values labelled on an axis of ``n``: all up to :data:`MAX_TICKS`."""
    if n <= MAX_TICKS:
        return np.arange(n)
    return np.unique(np.linspace(0, n - 1, 11).round().astype(np.intp))


def _log_spaced(x: FloatArray) -> bool:
    if x.size < 3 or np.any(x <= 0):
        return False
    r = x[1:] / x[:-1]
    return bool(np.allclose(r, r[0], rtol=1e-6) and not np.isclose(r[0], 1.0))


def figure_sweep(
    names: Sequence[str],
    values: Sequence[Sequence[object]],
    metrics: dict[str, FloatArray],
) -> Figure:
    """The sweep's metrics against its one or two parameters.

    Parameters
    ----------
    names : the swept dotted keys (one or two)
    values : each key's values, in sweep order
    metrics : metric name -> values of every combination in sweep order (the last parameter
        varying fastest), e.g. ``{"e_tilde": ..., "delta_tilde": ...}`` (m, m/s)

    Returns
    -------
    matplotlib.figure.Figure
        One parameter: the metrics (NaN-free ones) against it, log axes where the values are
        log-spaced. Two parameters: a heatmap of ``e_tilde`` over the grid.
    """
    fig = Figure(figsize=(6.4, 4.2), layout="constrained")
    ax = fig.add_subplot()
    if len(names) == 1:
        x = _numeric(values[0])
        labels = [str(v) for v in values[0]]
        pos = x if x is not None else np.arange(len(labels), dtype=np.float64)
        marker = "o" if len(pos) <= MAX_TICKS * 100 else None  # a million markers take minutes
        for key, y in metrics.items():
            if np.all(np.isnan(y)):
                continue
            ax.plot(pos, y, marker=marker, ms=3, label=key)
        if x is None:
            shown = _tick_rows(len(labels))
            ax.set_xticks(pos[shown], [labels[i] for i in shown])
        elif _log_spaced(x):
            ax.set_xscale("log")
        ax.set_xlabel(names[0])
        ax.set_ylabel("metric value")
        ax.grid(True, alpha=0.3)
        ax.legend(loc="best" if len(pos) <= 10_000 else "upper right")  # "best" is O(points)
        ax.set_title(f"sweep over {names[0]}")
        return fig
    if len(names) != 2:
        raise ValueError(f"figure_sweep draws one or two parameters, got {len(names)}")
    rows, cols = len(values[0]), len(values[1])
    z = np.asarray(metrics["e_tilde"], dtype=np.float64).reshape(rows, cols)
    mesh = ax.imshow(z, origin="lower", aspect="auto", cmap="viridis", interpolation="nearest")
    ys, xs = _tick_rows(rows), _tick_rows(cols)
    ax.set_yticks(ys, [_label(values[0][i]) for i in ys])
    ax.set_xticks(xs, [_label(values[1][i]) for i in xs])
    ax.tick_params(axis="x", labelrotation=45)
    ax.set_ylabel(names[0])
    ax.set_xlabel(names[1])
    fig.colorbar(mesh, ax=ax, label="e_tilde (m)")
    ax.set_title("e_tilde over the sweep")
    return fig


def save_sweep_figure(
    names: Sequence[str],
    values: Sequence[Sequence[object]],
    metrics: dict[str, FloatArray],
    path: Path,
) -> Path:
    """Draw :func:`figure_sweep` and save it as a PNG at ``path``; returns ``path``."""
    figure_sweep(names, values, metrics).savefig(path, dpi=120, format="png")
    return path
