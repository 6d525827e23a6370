"""Tests of formtrack.plotting.figures on a hand-built Trajectory (no simulation engine involved)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from matplotlib.axes import Axes
from matplotlib.figure import Figure
from matplotlib.lines import Line2D

from formtrack._types import Trajectory
from formtrack.plotting import figures as plotting

N = 3
OFFSETS = np.array([[0.0, -4.0], [-3.0, 2.0]])  # c_21, c_32 of the paper's Fig. 3


def make_trajectory(deltas: bool = True, unicycle: bool = False, samples: int = 300) -> Trajectory:
    """A consistent n = 3 run: exponentially decaying errors around a circular m(t)."""
    t = np.linspace(0.0, 20.0, samples)
    ref = np.stack([3 + np.cos(0.2 * t), 3 + np.sin(0.2 * t)], axis=1)
    ref_vel = 0.2 * np.stack([-np.sin(0.2 * t), np.cos(0.2 * t)], axis=1)
    e0 = np.array([[-3.0, 5.0], [3.0, -5.0], [-2.0, 2.0]])
    errors = e0[None] * np.exp(-t)[:, None, None]
    z = np.empty((samples, N, 2))
    z[:, 2] = ref + errors[:, 2]
    z[:, 1] = z[:, 2] + OFFSETS[1] + errors[:, 1]
    z[:, 0] = z[:, 1] + OFFSETS[0] + errors[:, 0]
    commands = -errors + ref_vel[:, None, :]
    states = z
    if unicycle:
        states = np.concatenate([z, np.zeros((samples, N, 1))], axis=2)
        commands = np.stack([np.full((samples, N), 0.2), np.full((samples, N), 0.2)], axis=2)
    d = None
    if deltas:
        d = np.full((samples, N + 1, 2), np.nan)
        d[:, 2] = 0.5 * np.exp(-2 * t)[:, None]  # delta_3
        d[:, 3] = 0.02 + np.exp(-t)[:, None]  # delta_4
    return Trajectory(
        t=t,
        reference=ref,
        reference_velocity=ref_vel,
        states=states,
        outputs=z,
        commands=commands,
        errors=errors,
        deltas=d,
        metadata={"scenario": "hand-made", "law": "gamma2-approximate (tau=0.5)", "engine": "x"},
    )


@pytest.fixture
def traj() -> Trajectory:
    return make_trajectory()


def legend_texts(ax: Axes) -> list[str]:
    legend = ax.get_legend()
    assert legend is not None
    return [text.get_text() for text in legend.get_texts()]


def labelled(ax: Axes, prefix: str) -> list[Line2D]:
    return [line for line in ax.get_lines() if line.get_label().startswith(prefix)]


def test_workspace_paths_markers_and_legend(traj: Trajectory) -> None:
    ax = plotting.plot_workspace(traj)
    assert isinstance(ax, Axes)
    texts = legend_texts(ax)
    assert texts[:4] == ["$m(t)$", "R1", "R2", "R3 (leader)"]
    assert {"start", "end", "formation, t = 0 s", "formation, t = 20 s"} <= set(texts)
    paths = labelled(ax, "R")
    assert len(paths) == N
    np.testing.assert_allclose(paths[0].get_xydata(), traj.outputs[:, 0])
    reference = labelled(ax, "$m(t)$")[0]
    assert reference.get_linestyle() == "--"
    assert reference.get_color() == "black"
    starts = [ln for ln in ax.get_lines() if ln.get_marker() == "o" and len(ln.get_xdata()) == 1]
    ends = [ln for ln in ax.get_lines() if ln.get_marker() == "s" and len(ln.get_xdata()) == 1]
    np.testing.assert_allclose([ln.get_xydata()[0] for ln in starts], traj.outputs[0])
    np.testing.assert_allclose([ln.get_xydata()[0] for ln in ends], traj.outputs[-1])
    assert ax.get_aspect() == 1.0
    assert "(m)" in ax.get_xlabel() and "(m)" in ax.get_ylabel()


def test_workspace_formation_links_follow_the_chain(traj: Trajectory) -> None:
    ax = plotting.plot_workspace(traj)
    for k, label in ((0, "formation, t = 0 s"), (-1, "formation, t = 20 s")):
        xy = labelled(ax, label)[0].get_xydata()
        segments = np.split(xy, np.flatnonzero(np.isnan(xy[:, 0])))
        pairs = [s[~np.isnan(s[:, 0])] for s in segments if np.isfinite(s).any()]
        assert len(pairs) == N - 1  # R1--R2 and R2--R3
        for i, pair in enumerate(pairs):
            np.testing.assert_allclose(pair, traj.outputs[k, i : i + 2])


def test_errors_one_line_per_component_and_robot(traj: Trajectory) -> None:
    ax = plotting.plot_errors(traj)
    expected = [f"$e_{{{c}{i}}}$" for i in range(1, N + 1) for c in "xy"]
    assert legend_texts(ax) == expected
    lines = labelled(ax, "$e_")
    assert len(lines) == 2 * N
    np.testing.assert_allclose(lines[3].get_ydata(), traj.errors[:, 1, 1])  # e_y2
    zero = [ln for ln in ax.get_lines() if np.all(np.asarray(ln.get_ydata()) == 0)]
    assert zero, "a zero line is drawn"
    assert ax.get_xlabel() == "t (s)"


def test_error_norms_linear_and_log(traj: Trajectory) -> None:
    ax = plotting.plot_error_norms(traj)
    assert ax.get_yscale() == "linear"
    lines = labelled(ax, "$\\|e_")
    assert len(lines) == N
    np.testing.assert_allclose(lines[2].get_ydata(), np.linalg.norm(traj.errors[:, 2], axis=1))
    assert plotting.plot_error_norms(traj, log=True).get_yscale() == "log"


def test_deltas_skip_all_nan_columns(traj: Trajectory) -> None:
    ax = plotting.plot_deltas(traj)
    assert legend_texts(ax) == ["$\\|\\delta_{3}\\|$", "$\\|\\delta_{4}\\|$"]
    assert len(ax.get_lines()) == 2
    assert traj.deltas is not None
    np.testing.assert_allclose(
        ax.get_lines()[1].get_ydata(), np.linalg.norm(traj.deltas[:, 3], axis=1)
    )
    assert plotting.plot_deltas(traj, log=True).get_yscale() == "log"


def test_deltas_none_draws_a_note() -> None:
    ax = plotting.plot_deltas(make_trajectory(deltas=False))
    assert not ax.get_lines()
    assert [t.get_text() for t in ax.texts] == ["exact velocities: no estimates"]


def test_commands_point_and_unicycle(traj: Trajectory) -> None:
    ax = plotting.plot_commands(traj)
    assert legend_texts(ax)[:2] == ["$u_{x1}$", "$u_{y1}$"]
    assert len(labelled(ax, "$u_")) == 2 * N
    uni = plotting.plot_commands(make_trajectory(unicycle=True))
    assert legend_texts(uni)[:2] == ["$v_{1}$", "$\\omega_{1}$"]
    assert "rad/s" in uni.get_ylabel()


def test_robot_colours_agree_across_panels(traj: Trajectory) -> None:
    work = labelled(plotting.plot_workspace(traj), "R")
    errs = labelled(plotting.plot_errors(traj), "$e_{x")
    norms = labelled(plotting.plot_error_norms(traj), "$\\|e_")
    deltas = plotting.plot_deltas(traj).get_lines()
    for i in range(N):
        assert work[i].get_color() == errs[i].get_color() == norms[i].get_color()
    assert deltas[0].get_color() == work[2].get_color()  # delta_3 shares R3's colour
    assert len({tuple(np.ravel(w.get_color())) for w in work}) == N


def test_given_axes_are_used_and_new_figures_are_independent(traj: Trajectory) -> None:
    fig = Figure()
    ax = fig.add_subplot()
    assert plotting.plot_errors(traj, ax) is ax
    first, second = plotting.plot_errors(traj), plotting.plot_errors(traj)
    assert first.get_figure() is not second.get_figure()
    assert len(first.get_lines()) == len(second.get_lines())


def test_figure_run_layout_and_title(traj: Trajectory) -> None:
    fig = plotting.figure_run(traj)
    assert isinstance(fig, Figure)
    assert len(fig.axes) == 4
    assert tuple(fig.get_size_inches()) == pytest.approx((11, 8))
    suptitle = fig.get_suptitle()
    assert "hand-made" in suptitle and "gamma2-approximate (tau=0.5)" in suptitle
    workspace, _, norms, last = fig.axes
    assert workspace.get_legend() is None and len(fig.legends) == 1
    assert "R3 (leader)" in [t.get_text() for t in fig.legends[0].get_texts()]
    assert norms.get_yscale() == "log"
    assert [ln.get_label() for ln in last.get_lines()] == [
        "$\\|\\delta_{3}\\|$",
        "$\\|\\delta_{4}\\|$",
    ]
    exact = plotting.figure_run(make_trajectory(deltas=False), title="custom")
    assert exact.get_suptitle() == "custom"
    assert labelled(exact.axes[3], "$u_")  # commands replace the absent deltas


def test_figure_paper_layout(traj: Trajectory) -> None:
    fig = plotting.figure_paper(traj)
    assert len(fig.axes) == 2
    left, right = fig.axes
    assert len(labelled(left, "R")) == N
    assert len(labelled(right, "$e_")) == 2 * N
    assert "hand-made" in fig.get_suptitle()


def test_save_figure_writes_png_and_svg(tmp_path: Path, traj: Trajectory) -> None:
    paths = plotting.save_figure(plotting.figure_paper(traj), tmp_path / "deep" / "run.v1")
    assert paths == [tmp_path / "deep" / "run.v1.png", tmp_path / "deep" / "run.v1.svg"]
    assert paths[0].read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "<svg" in paths[1].read_text(encoding="utf-8")


def test_save_run_figures(tmp_path: Path, traj: Trajectory) -> None:
    paths = plotting.save_run_figures(traj, tmp_path / "figures")
    assert [p.name for p in paths] == ["workspace.png", "errors.png", "summary.png"]
    for path in paths:
        assert path.parent == tmp_path / "figures"
        assert path.stat().st_size > 1000
        assert path.read_bytes()[:4] == b"\x89PNG"


def fleet_trajectory(n: int, worst: int, samples: int = 40) -> Trajectory:
    """n point robots with known error norms: row i (i + 1) e^(-t) / n, except row ``worst``
    2 e^(-t)."""
    t = np.linspace(0.0, 4.0, samples)
    rng = np.random.default_rng(3)
    z = rng.normal(size=(samples, n, 2))
    scale = (np.arange(n) + 1.0) / n
    scale[worst] = 2.0
    errors = np.zeros((samples, n, 2))
    errors[:, :, 0] = scale[None] * np.exp(-t)[:, None]
    d = np.full((samples, n + 1, 2), 0.1)
    zeros = np.zeros((samples, 2))
    return Trajectory(t, zeros, zeros, z, z, np.zeros((samples, n, 2)), errors, d)


@pytest.mark.parametrize("n", [10, 11, 2500])
def test_a_large_fleet_draws_r1_the_leader_and_the_worst_robots_and_says_so(n: int) -> None:
    traj = fleet_trajectory(n, worst=1)  # row i: (i + 1) e^-t / n, row 1: 2 e^-t
    rows = plotting.shown_robots(n, traj.errors)
    if n <= plotting.MAX_SHOWN:
        assert rows == list(range(n))
    elif n == 11:  # rows 1-9 in 6 stretches [1, 2] [3, 4] [5, 6] [7] [8] [9]: their worst
        assert rows == [0, 1, 4, 6, 7, 8, 9, 10]
        assert plotting.shown_robots(n) == [0, 2, 4, 6, 7, 8, 9, 10]  # no errors: the middles
    else:  # stretches of 417, 417, 416, ... rows from row 1: row 1, then each one's last row
        assert rows == [0, 1, 834, 1250, 1666, 2082, 2498, 2499]
    note = f"(8 of {n} robots: R1, leader, the worst of each stretch between)"
    ws = plotting.plot_workspace(traj)
    assert [ln.get_label() for ln in ws.get_lines() if ln.get_label().startswith("R")] == [
        plotting.robot_label(i, n) for i in rows
    ]
    norms = plotting.plot_error_norms(traj)
    drawn = labelled(norms, "$\\|e_{")
    assert [ln.get_label() for ln in drawn] == [f"$\\|e_{{{i + 1}}}\\|$" for i in rows]
    np.testing.assert_allclose(drawn[-1].get_ydata(), np.exp(-traj.t))  # the leader: (n/n) e^-t
    errs = plotting.plot_errors(traj)
    deltas = plotting.plot_deltas(traj)
    if n <= plotting.MAX_SHOWN:
        assert not any(note in legend_texts(ax) for ax in (ws, norms, errs, deltas))
        assert len(legend_texts(errs)) == 2 * n
        return
    for ax in (ws, norms, errs, deltas):
        assert note in legend_texts(ax)
    assert len(legend_texts(errs)) == 2 * len(rows) + 1
    (worst,) = labelled(norms, "$\\max_i")
    np.testing.assert_allclose(worst.get_ydata(), 2 * np.exp(-traj.t))
    assert len(labelled(deltas, "$\\|\\delta")) == len(rows) + 1  # + delta_(n+1)


def test_import_and_render_need_no_pyplot_or_backend(tmp_path: Path) -> None:
    code = f"""
import sys
import matplotlib
from formtrack.plotting import figures as plotting
sys.path.insert(0, {str(Path(__file__).parent)!r})
from test_plotting import make_trajectory
plotting.save_figure(plotting.figure_run(make_trajectory()), {str(tmp_path / "x")!r})
assert "matplotlib.pyplot" not in sys.modules, "pyplot was imported"
print(matplotlib.rcParams._get_backend_or_none())
"""
    src = str(Path(__file__).resolve().parents[1] / "src")
    env = {**os.environ, "PYTHONPATH": src, "MPLBACKEND": ""}
    env.pop("MPLBACKEND")
    result = subprocess.run(
        [sys.executable, "-c", code], env=env, capture_output=True, text=True, check=False
    )
    assert result.returncode == 0, result.stderr
    assert result.stdout.strip() == "None"  # backend never resolved
    assert (tmp_path / "x.png").stat().st_size > 0


def test_a_log_panel_shows_at_most_12_decades() -> None:
    traj = fleet_trajectory(3, worst=0)
    traj.errors[:, 1, 0] = np.geomspace(1.0, 1e-90, traj.t.size)  # a wave yet to arrive
    top = np.linalg.norm(traj.errors, axis=2).max()
    ax = plotting.plot_error_norms(traj, log=True)
    assert ax.get_ylim()[0] == pytest.approx(1e-12 * top)
    traj.errors[:, 1, 0] = np.geomspace(1.0, 1e-3, traj.t.size)  # within: matplotlib's limits
    assert plotting.plot_error_norms(traj, log=True).get_ylim()[0] < 1e-3
