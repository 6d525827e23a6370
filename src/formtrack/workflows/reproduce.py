"""``formtrack reproduce``: the paper's simulations regenerated, with a report beside them.

Writes Fig. 3 (a, b), Fig. 5/6 (a, b) and the Remark 2 case as PNG and SVG, Table 1 for
tau = 0.5 and 0.005 computed beside the printed values, the counterparts of Figs. 8-12
(Experiments 1-4 on simulated Create robots, :mod:`formtrack.workflows.experiments`), and ``report.md``
explaining what the paper leaves ambiguous or gets wrong and what formtrack does instead.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from formtrack.analysis import prediction_table, simulated_quantities
from formtrack.errors import FormtrackError
from formtrack.files import atomic_write_text, claim_folder
from formtrack.metrics import Metrics, compute_metrics
from formtrack.scenario import Scenario, load_preset
from formtrack.sim import simulate, simulate_exact
from formtrack.workflows.experiments import (
    EXPERIMENTS,
    experiments_report,
    run_experiment,
    write_experiment_figures,
)
from formtrack.workflows.records import write_json

#: Table 1 as printed (its garbled layout read as tau | gamma1 e, delta | gamma2 e, delta).
TABLE1_PAPER: dict[tuple[float, str], tuple[float, float]] = {
    (0.5, "gamma1"): (0.32, 0.38),
    (0.5, "gamma2"): (0.31, 0.32),
    (0.005, "gamma1"): (0.28, 0.12),
    (0.005, "gamma2"): (0.25, 0.10),
}

FIGURES = {
    "fig3a": ("paper-fig3a", "Fig. 3(a): gamma1, exact velocities"),
    "fig3b": ("paper-fig3b", "Fig. 3(b): gamma2, exact velocities"),
    "fig5a": ("paper-fig5a", "Fig. 5(a)/6(a): gamma1, approximate velocities, tau = 0.5"),
    "fig5b": ("paper-fig5b", "Fig. 5(b)/6(b): gamma2, approximate velocities, tau = 0.5"),
    "remark2": ("paper-remark2", "Remark 2: no feed-forward for the followers"),
}

TABLE1_PRESETS = {
    (0.5, "gamma1"): "paper-fig5a",
    (0.5, "gamma2"): "paper-fig5b",
    (0.005, "gamma1"): "paper-table1-gamma1-tau0.005",
    (0.005, "gamma2"): "paper-table1-gamma2-tau0.005",
}


@dataclass(frozen=True)
class TableCell:
    """One (tau, law) cell of Table 1: computed with both filter starts, and the paper's."""

    tau: float
    law: str
    zero: Metrics
    measured: Metrics
    paper: tuple[float, float]


def _with_filter_init(s: Scenario, init: str) -> Scenario:
    return s.model_copy(update={"control": s.control.model_copy(update={"filter_init": init})})


def table1() -> list[TableCell]:
    """Compute Table 1 with ``filter_init`` zero and measured."""
    cells = []
    for (tau, law), preset in TABLE1_PRESETS.items():
        s = load_preset(preset)
        zero = compute_metrics(simulate(_with_filter_init(s, "zero")))
        measured = compute_metrics(simulate(_with_filter_init(s, "measured")))
        cells.append(TableCell(tau, law, zero, measured, TABLE1_PAPER[(tau, law)]))
    return cells


def _engine_agreement() -> float:
    """Largest difference between the continuous engine and the exact solution (Fig. 5a)."""
    s = load_preset("paper-fig5a")
    a = simulate(s)
    b = simulate_exact(
        s.build_formation(),
        s.build_path(),
        s.build_law(),
        s.initial_positions(),
        s.time_grid(),
        integrals=False,
    )
    return float(np.max(np.abs(a.outputs - b.outputs)))


def reproduce(folder: Path, progress: bool = True, *, force: bool = True) -> Path:
    """Write the reproduction into ``folder`` and return the path of ``report.md``.

    ``folder`` is claimed for the whole run (:func:`formtrack.files.claim_folder`): written in
    a hidden sibling and swapped in at the end; a non-empty ``folder`` is replaced as a whole
    if ``force`` (the CLI refuses one without ``--force`` before calling this).
    """
    from tqdm import tqdm

    from formtrack.plotting.figures import figure_paper, save_figure

    steps = tqdm(
        total=len(FIGURES) + 2, desc="reproduce", disable=None if progress else True, leave=False
    )
    try:
        with claim_folder(folder, force) as staging:
            _write_reproduction(staging, steps, figure_paper, save_figure)
    finally:
        steps.close()
    return folder / "report.md"


def _delta_estimates(preset: str) -> tuple[float, float, float]:
    """The two parts of gamma1's delta_tilde the report explains, from the preset's path:
    the start-up kick |m(0)| / t_f and the steady state tau R w^2 / sqrt(1 + (tau w)^2)."""
    s = load_preset(preset)
    path, tau = s.path, s.control.tau
    if path.type != "circle" or tau is None:
        raise FormtrackError(f"{preset}: expected approximate velocities on a circle")
    m0 = float(np.linalg.norm(s.build_path()(0.0)))
    w, radius = path.omega, path.radius
    steady = tau * radius * w**2 / np.sqrt(1 + (tau * w) ** 2)
    return m0 / s.simulation.t_final, float(steady), tau


def _write_reproduction(staging: Path, steps: Any, figure_paper: Any, save_figure: Any) -> None:
    """Simulate every case and write the figures, table1.json and report.md into ``staging``."""
    fig_metrics: dict[str, Metrics] = {}
    cases = []
    for key, (preset, title) in FIGURES.items():
        scenario = load_preset(preset)
        traj = simulate(scenario)
        fig_metrics[key] = compute_metrics(traj)
        cases.append(
            (key, scenario, fig_metrics[key].to_dict() | simulated_quantities(traj, scenario))
        )
        save_figure(figure_paper(traj, title=title), staging / key)
        steps.update()
    cells = table1()
    steps.update()
    agreement = _engine_agreement()
    steps.update()
    results = [run_experiment(i) for i in EXPERIMENTS]
    write_experiment_figures(results, staging)
    steps.update()
    write_json(
        {
            f"{c.law}-tau{c.tau:g}": {
                "zero": c.zero.to_dict(),
                "measured": c.measured.to_dict(),
                "paper": {"e_tilde": c.paper[0], "delta_tilde": c.paper[1]},
            }
            for c in cells
        },
        staging / "table1.json",
    )
    theory = (
        "## Theory beside simulation\n\n"
        "Predictions of `formtrack.analysis` (closed-form spectrum, frequency response, bound"
        " (27); see docs/analysis.md) beside what the simulations above measured.\n\n"
        + prediction_table(cases)
    )
    report = "\n".join(
        [_report(cells, fig_metrics, agreement), theory, experiments_report(results)]
    )
    atomic_write_text(staging / "report.md", report)


def _fmt(x: float | None) -> str:
    return "-" if x is None else f"{x:.4f}"


def _report(cells: list[TableCell], figs: dict[str, Metrics], agreement: float) -> str:
    lines = [
        "# formtrack reproduction of *Formation Tracking Based on Approximate Velocities*",
        "",
        "Every number below was computed by this run of `formtrack reproduce`; the paper's",
        "printed values stand beside them. Simulations: n = 3 point robots, k = km = 1,",
        "z1(0) = [-1, 3], z2(0) = [2, 2], z3(0) = [2, 5], c21 = [0, -4], c32 = [-3, 2],",
        "m(t) = [3 + cos 0.2t, 3 + sin 0.2t], t_f = 40 s (Sections 3-4).",
        "",
        "## Figures",
        "",
    ]
    for key, (_preset, title) in FIGURES.items():
        m = figs[key]
        lines += [
            f"### {title}",
            "",
            f"![{key}]({key}.png)",
            "",
            f"e_tilde = {m.e_tilde:.4f}, delta_tilde = {_fmt(m.delta_tilde)}, "
            f"final error norm = {m.final_error_norm:.3g}, steady-state amplitude per robot = "
            + ", ".join(f"{a:.3g}" for a in m.steady_state_amplitude),
            "",
        ]
    lines += [
        "## Table 1: error-performance indices",
        "",
        "`zero` starts the velocity filters empty (eta(0) = 0), `measured` starts them at the",
        "measured signal (eta(0) = z(0), m(0)). The paper does not say which it used.",
        "",
        "| tau | law | e_tilde paper | e_tilde zero | e_tilde measured | delta paper | delta zero | delta measured |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for c in cells:
        lines.append(
            f"| {c.tau:g} | {c.law} | {c.paper[0]:.2f} | **{c.zero.e_tilde:.4f}** | {c.measured.e_tilde:.4f} "
            f"| {c.paper[1]:.2f} | {_fmt(c.zero.delta_tilde)} | {_fmt(c.measured.delta_tilde)} |"
        )
    kick, steady, tau = _delta_estimates(TABLE1_PRESETS[(0.5, "gamma1")])
    rounded = [(c, round(c.zero.e_tilde, 2) == c.paper[0]) for c in cells]
    truncated = [(c, np.floor(c.zero.e_tilde * 100) / 100 == c.paper[0]) for c in cells]
    lines += [
        "",
        "### What the table shows",
        "",
        "* **The filters started at zero reproduce e_tilde**; started at the measured signal they",
        "  do not (every `measured` e_tilde is far below the printed value, because the start-up",
        "  kick of the empty filter, phi(0) = z(0)/tau, is a large part of the error). formtrack's",
        "  presets therefore use `filter_init: zero`.",
        "* Rounded to the printed two digits, the zero-start e_tilde matches "
        + ", ".join(f"{c.law} tau={c.tau:g}: {'yes' if ok else 'no'}" for c, ok in rounded)
        + ". Truncated instead, it matches "
        + ", ".join(f"{c.law} tau={c.tau:g}: {'yes' if ok else 'no'}" for c, ok in truncated)
        + ". Every zero-start value is within 0.01 of the paper's; the gamma2 values sit just",
        "  above the printed ones ("
        + ", ".join(
            f"{c.zero.e_tilde:.3f} for {c.paper[0]:.2f}" for c in cells if c.law == "gamma2"
        )
        + "), so the paper either truncated",
        "  them or its integration differed slightly (a fixed step would blur the millisecond",
        "  transient of tau = 0.005). We report this rather than tune anything to it.",
        "* **delta matches the printed value only for gamma1 at tau = 0.005.** For gamma1 the",
        "  theory pins delta_tilde down: with empty filters, delta_(n+1)(0) = m(0)/tau - dm/dt(0)",
        "  decays as e^(-t/tau), so the start-up kick contributes about |m(0)| / t_f = "
        f"{kick:.3f} for",
        "  any tau, and the steady state adds tau R w^2 / sqrt(1 + (tau w)^2) "
        f"({steady:.3f} for tau = {tau:g}).",
        f"  That gives {_fmt(cells[0].zero.delta_tilde)} for tau = 0.5 (printed 0.38) and "
        f"{_fmt(cells[2].zero.delta_tilde)} for tau = 0.005 (printed 0.12).",
        "  For gamma2 neither start reproduces the printed delta column. formtrack's delta is",
        "  the integral of Section 4's definition; the printed column is reported as it is.",
        "",
        "## Engine check",
        "",
        "Largest difference between the continuous engine and the closed-form solution of the",
        f"linear closed loop on the Fig. 5(a) run: {agreement:.2e} m.",
        "",
        "## Where the paper is ambiguous or wrong, and what formtrack does",
        "",
        "* **Eq. (3)** is garbled (`P z_i - z_i^* P^2`); it is gamma_i = ||z_i - z_i*||^2, so",
        "  -1/2 k d gamma_i / d z_i = -k (z_i - z_i*).",
        "* **Table 1** is garbled: its header and columns are shuffled. It is read as",
        "  tau | gamma1 (e_tilde, delta) | gamma2 (e_tilde, delta).",
        "* **Filter initial state** is not stated; see Table 1 above (zero reproduces e_tilde).",
        "* **Figure numbers**: the text calls the approximate-velocity simulation Fig. 5 and says",
        "  it uses 'the same parameters and initial conditions as in Fig. 2'; the captions call",
        "  it Fig. 6 and the parameters are those of Fig. 3.",
        "* **Eq. (16)** prints d phi/dt = (z - eta)/tau; phi = (z - eta)/tau is the filter's",
        "  output (not a state), and d eta/dt = phi.",
        "* **Eqs. (21)-(22)**: Lambda_11 prints km at (n-1, n) (it is k; km belongs to the error",
        "  matrix B1) and Lambda_12 = 0 (every robot's equation holds -eta_m/tau, so it is",
        "  -1/tau); Upsilon_12 is the diagonal -1/tau shifted one column (robot i uses eta_(i+1)).",
        "  formtrack builds the matrices from eqs. (19)-(20) (`formtrack.closedloop`).",
        "* **Proposition 2's characteristic polynomials** are wrong: for gamma1 the printed sum",
        "  (lambda+k)^(2(n-1)) (lambda+km)^2 + (lambda+1/tau)^2 is a product,",
        "  (lambda+k)^(2(n-1)) (lambda+km)^2 (lambda+1/tau)^2; for gamma2 the factor is",
        "  (lambda+1/tau)^(2n), not (lambda+1)^(2n): the spectrum does depend on tau.",
        "  See `docs/paper-deviations.md`.",
        "",
    ]
    return "\n".join(lines)
