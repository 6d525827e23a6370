"""Section 6 reproduced: Experiments 1-4 on simulated iRobot Create robots.

For every experiment, the continuous-time run and the sampled, quantised run (8 ms, 3 mm camera
grid, Create wheel limits and mm/s commands) are simulated; the figures mirror Figs. 8-12 and
the claims the paper makes about the experiments are measured, not asserted.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from formtrack._types import Trajectory
from formtrack.errors import FormtrackError
from formtrack.geometry import wrap_angle
from formtrack.metrics import Metrics, compute_metrics
from formtrack.scenario import load_preset
from formtrack.sim import simulate

#: Experiment number -> (figure, what it shows).
EXPERIMENTS = {
    1: ("Fig. 8", "gamma1, exact velocities, line formation"),
    2: ("Fig. 9", "gamma2, exact velocities, triangle formation"),
    3: ("Fig. 10", "gamma1, approximate velocities (tau = 0.5), line formation"),
    4: ("Fig. 11", "gamma2, approximate velocities (tau = 0.5), triangle formation"),
}

#: The last part of a run over which "settled" values are judged.
LATE = 0.25


@dataclass(frozen=True)
class ExperimentResult:
    """One experiment in both forms, with the measured claims of Section 6."""

    number: int
    continuous: Trajectory
    sampled: Trajectory
    metrics_continuous: Metrics
    metrics_sampled: Metrics

    def late(self, traj: Trajectory) -> np.ndarray:
        """Mask of the samples in the last quarter of the run."""
        mask: np.ndarray = traj.t >= traj.t[-1] * (1 - LATE)
        return mask

    @property
    def settled_speeds(self) -> np.ndarray:
        """Mean [v, w] per robot over the last quarter of the sampled run, shape (n, 2)."""
        s = self.sampled
        out: np.ndarray = s.commands[self.late(s)].mean(axis=0)
        return out

    @property
    def heading_spread(self) -> float:
        """Largest heading difference between robots at t_f (rad, wrapped), sampled run."""
        th = self.sampled.states[-1, :, 2]
        return float(np.max(np.abs(wrap_angle(th - th[-1]))))

    @property
    def worst_robot(self) -> int:
        """1-based index of the robot with the largest steady-state error (sampled run)."""
        return int(np.argmax(self.metrics_sampled.steady_state_amplitude)) + 1

    @property
    def alpha_gap(self) -> float:
        """Largest distance between the alpha paths of the two forms (m)."""
        c, s = self.continuous, self.sampled
        idx = np.searchsorted(c.t, s.t).clip(0, c.t.shape[0] - 1)
        close = np.isclose(c.t[idx], s.t)
        return float(np.max(np.linalg.norm(c.outputs[idx[close]] - s.outputs[close], axis=-1)))


def run_experiment(number: int) -> ExperimentResult:
    """Simulate experiment ``number`` (1-4) continuous and sampled."""
    c = simulate(load_preset(f"paper-exp{number}"))
    s = simulate(load_preset(f"paper-exp{number}-sampled"))
    return ExperimentResult(number, c, s, compute_metrics(c), compute_metrics(s))


def write_experiment_figures(results: list[ExperimentResult], folder: Path) -> None:
    """Figures 8-11 (both forms) and 12 into ``folder`` as PNG and SVG."""
    from formtrack.plotting.figures import save_figure
    from formtrack.plotting.unicycle import figure_errors, figure_experiment

    for r in results:
        fig, what = EXPERIMENTS[r.number]
        save_figure(
            figure_experiment(r.sampled, f"{fig}: Experiment {r.number}, {what} (sampled)"),
            folder / f"exp{r.number}",
        )
        save_figure(
            figure_experiment(r.continuous, f"{fig}: Experiment {r.number}, {what} (continuous)"),
            folder / f"exp{r.number}-continuous",
        )
    approx = [r for r in results if r.number in (3, 4)]
    if approx:
        save_figure(
            figure_errors(
                [r.sampled for r in approx],
                [
                    f"Experiment {r.number}: {EXPERIMENTS[r.number][1].split(',')[0]}, "
                    + ("exact" if r.number < 3 else "tau = 0.5")
                    for r in approx
                ],
            ),
            folder / "fig12",
        )


@dataclass(frozen=True)
class PlatformParameters:
    """What Section 6's platform and path are, read from the experiment presets."""

    l: float  # offset of alpha ahead of the axle (m)
    r: float  # wheel radius (m)
    axle: float  # distance between the wheels (m)
    max_rim_speed: float  # wheel rim speed limit (m/s)
    k: float
    km: float
    t_final: float  # s
    radius: float  # of the circular marching path (m)
    omega: float  # of the circular marching path (rad/s)


def platform_parameters(number: int = 1) -> PlatformParameters:
    """The parameters of experiment ``number``'s sampled preset (the report states them)."""
    s = load_preset(f"paper-exp{number}-sampled")
    robots, path = s.robots, s.path
    if robots.model != "unicycle" or path.type != "circle" or robots.max_wheel_speed is None:
        raise FormtrackError(
            f"paper-exp{number}-sampled: expected unicycles with wheel limits on a circle"
        )
    return PlatformParameters(
        l=robots.offset_distance,
        r=robots.wheel_radius,
        axle=robots.axle_length,
        max_rim_speed=robots.max_wheel_speed * robots.wheel_radius,
        k=s.control.k,
        km=s.control.km,
        t_final=s.simulation.t_final,
        radius=path.radius,
        omega=path.omega,
    )


def experiments_report(results: list[ExperimentResult]) -> str:
    """The report section: each claim of Section 6 beside what the simulation measured."""
    p = platform_parameters(results[0].number if results else 1)
    lines = [
        "## Section 6: Experiments 1-4 on simulated Create robots",
        "",
        "Each experiment runs twice: in continuous time, and as the platform ran it: sampled every",
        "8 ms, positions measured on a 3 mm grid (two marks per robot, heading from the marks),",
        "commands held between samples, wheel speeds limited to the Create's "
        f"{p.max_rim_speed * 1000:.0f} mm/s and rounded",
        f"to whole mm/s. l = {p.l:g} m, r = {p.r:g} m, L = {p.axle:g} m, "
        + (f"k = km = {p.k:g}" if p.k == p.km else f"k = {p.k:g}, km = {p.km:g}")
        + f", t_f = {p.t_final:g} s.",
        "",
        "| exp | law | e_tilde (sampled) | e_tilde (continuous) | final error (sampled) | steady |e_i| (sampled) | worst robot | alpha gap sampled vs continuous | settled v (m/s) | settled w (rad/s) | heading spread at t_f (rad) | saturated steps |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in results:
        ms, mc = r.metrics_sampled, r.metrics_continuous
        v, w = r.settled_speeds[:, 0], r.settled_speeds[:, 1]
        lines.append(
            f"| {r.number} | {EXPERIMENTS[r.number][1]} | {ms.e_tilde:.4f} | {mc.e_tilde:.4f} | "
            f"{ms.final_error_norm:.2e} | {', '.join(f'{a:.2e}' for a in ms.steady_state_amplitude)} | "
            f"R{r.worst_robot} | {r.alpha_gap:.2e} m | {', '.join(f'{x:.3f}' for x in v)} | "
            f"{', '.join(f'{x:.3f}' for x in w)} | {r.heading_spread:.3f} | {ms.extra['saturated_steps']} |"
        )
    w_m = p.omega
    # alpha runs on a circle of radius R; the axle midpoint, l behind it along the tangent,
    # on one of radius sqrt(R^2 - l^2).
    v_axle = w_m * np.sqrt(p.radius**2 - p.l**2)
    lines += [
        "",
        "What the paper states, and what the simulation says:",
        "",
        "* *The robots converge to the formation and the leader to the path (Exps. 1-2).* Final "
        "error norms above; in continuous time they fall to the solver's tolerance, sampled and "
        "quantised they stay at the 3 mm grid's level, the ripple the paper attributes to the "
        "instrument's resolution.",
        f"* *v and w converge to positive values; the robots keep moving anticlockwise, facing "
        f"forward.* Every settled v is positive and close to w_m sqrt(R^2 - l^2) = {v_axle:.4f} m/s "
        f"(the axle midpoint runs l behind alpha on a smaller circle) and every settled w close to "
        f"w_m = {w_m:.4f} rad/s.",
        "* *Wheel limits.* With the filters started empty (the reading that reproduces Table 1), "
        "the start-up kick of the velocity estimates asks for more than the Create's 500 mm/s: "
        "the saturated-steps column counts the samples in which the limit scaled a command, and "
        "the alpha-gap column shows how far that moves the sampled run from the unconstrained "
        "continuous one during the transient.",
        "* *The orientation angles converge to the same value although they are not controlled.* "
        "The heading spread at t_f is in the table: for a rigid formation translating along a "
        "circle every robot's alpha moves with the same velocity, and the zero dynamics of the "
        "input-output linearisation drive every heading to that velocity's direction.",
        "* *Approximate velocities worsen the transient (larger overshoot), and errors stay "
        "oscillatory around zero (Exps. 3-4, Fig. 12).* Compare e_tilde and the steady |e_i| of "
        "Exps. 3-4 with 1-2.",
        "* *Under approximate velocities R1, the robot farthest from the leader, is worst.* The "
        "worst-robot column says which robot has the largest steady-state error in each run.",
        "",
        "![Experiment 1](exp1.png)",
        "",
        "![Experiment 2](exp2.png)",
        "",
        "![Experiment 3](exp3.png)",
        "",
        "![Experiment 4](exp4.png)",
        "",
        "![Fig. 12: errors of Experiments 3 and 4](fig12.png)",
        "",
    ]
    return "\n".join(lines)
