"""Pictures of runs and of the theory: the only package that imports matplotlib.

* :mod:`~formtrack.plotting.figures`: a run's workspace, errors, estimates and commands
  (:func:`figure_run`, :func:`figure_paper`, :func:`save_run_figures`);
* :mod:`~formtrack.plotting.unicycle`: the paper's Figs. 8-11 panels for unicycles;
* :mod:`~formtrack.plotting.analysis`: Bode, string-stability and stability-map figures;
* :mod:`~formtrack.plotting.sweep`: a sweep's heatmaps and curves;
* :mod:`~formtrack.plotting.animation`: a trajectory as a GIF or MP4.

Every function takes a :class:`formtrack.Trajectory` (or an analysis result) and returns a
matplotlib ``Figure`` or ``Axes``; none reads or writes run folders except ``save_*``.
"""

from formtrack.plotting.figures import (
    figure_paper,
    figure_run,
    plot_commands,
    plot_deltas,
    plot_error_norms,
    plot_errors,
    plot_workspace,
    save_figure,
    save_run_figures,
    shown_robots,
)

__all__ = [
    "figure_paper",
    "figure_run",
    "plot_commands",
    "plot_deltas",
    "plot_error_norms",
    "plot_errors",
    "plot_workspace",
    "save_figure",
    "save_run_figures",
    "shown_robots",
]
