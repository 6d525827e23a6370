"""Figures of parameter sweeps: a line per metric for one parameter, a heatmap for two.

Matplotlib only here (never pyplot): :class:`matplotlib.figure.Figure` objects built directly,
saved by the caller or by :func:`save_sweep_figure`.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np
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
        for key, y in metrics.items():
            if np.all(np.isnan(y)):
                continue
            ax.plot(pos, y, marker="o", ms=3, label=key)
        if x is None:
            ax.set_xticks(pos, labels)
        elif _log_spaced(x):
            ax.set_xscale("log")
        ax.set_xlabel(names[0])
        ax.set_ylabel("metric value")
        ax.grid(True, alpha=0.3)
        ax.legend()
        ax.set_title(f"sweep over {names[0]}")
        return fig
    if len(names) != 2:
        raise ValueError(f"figure_sweep draws one or two parameters, got {len(names)}")
    rows, cols = len(values[0]), len(values[1])
    z = np.asarray(metrics["e_tilde"], dtype=np.float64).reshape(rows, cols)
    mesh = ax.imshow(z, origin="lower", aspect="auto", cmap="viridis", interpolation="nearest")
    ax.set_yticks(np.arange(rows), [_label(v) for v in values[0]])
    ax.set_xticks(np.arange(cols), [_label(v) for v in values[1]])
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
