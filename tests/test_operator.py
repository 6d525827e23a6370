"""The operator path (shaper, dead man, record), its replay, and the console's simulated session
driven without a browser or a server (an injected clock: every run here is deterministic)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import formtrack as ft
from formtrack.console.run import replay_scenario, write_simulated_run
from formtrack.console.simulated import SimSession
from formtrack.errors import ConsoleInputError, ScenarioError
from formtrack.formation import Formation, shape_offsets
from formtrack.paths.operator import OperatorInput, OperatorPath, Recorded, shape_step
from formtrack.workflows.records import read_trajectory_csv

V_MAX, A_MAX, DT = 0.35, 0.9, 0.02


class FakeClock:
    def __init__(self) -> None:
        self.now = 100.0

    def __call__(self) -> float:
        return self.now


finite = st.floats(-50, 50, allow_nan=False)


@settings(max_examples=30, deadline=None)
@given(
    st.lists(
        st.tuples(
            st.sampled_from(["hold", "velocity", "target"]), finite, finite, st.integers(1, 40)
        ),
        min_size=1,
        max_size=6,
    ),
    st.floats(0.005, 0.2),
)
def test_the_shaper_keeps_speed_and_acceleration_within_their_limits(script, h) -> None:
    m, v = np.array([0.3, -0.2]), np.zeros(2)
    for kind, a, b, steps in script:
        cmd = OperatorInput(kind, (a, b), 0.0)
        for _ in range(steps):
            m2, v2, acc = shape_step(m, v, cmd, h, V_MAX, A_MAX)
            assert np.hypot(*v2) <= V_MAX * (1 + 1e-12)
            assert np.hypot(*acc) <= A_MAX * (1 + 1e-9)
            # constant acceleration over the period: position and velocity agree
            np.testing.assert_allclose(m2, m + v * h + 0.5 * acc * h * h, atol=1e-12)
            m, v = m2, v2


@settings(max_examples=25, deadline=None)
@given(
    st.floats(0.05, 2.0),
    st.floats(0.05, 5.0),
    st.integers(8, 400),
    st.floats(1e-4, 3.0),
    st.floats(0, 2 * math.pi),
)
def test_a_target_is_reached_at_rest_overshooting_at_most_an_eighth_of_a_h2(
    vmax, amax, periods, d, angle
) -> None:
    # The period h: the time-optimal move (d / vmax + vmax / amax at most) in ``periods`` steps.
    h = (d / vmax + vmax / amax) / periods
    u = np.array([math.cos(angle), math.sin(angle)])
    goal = np.array([0.4, -0.3]) + d * u
    m, v = np.array([0.4, -0.3]), np.zeros(2)
    cmd = OperatorInput("target", (float(goal[0]), float(goal[1])), 0.0)
    past = 0.0
    for _ in range(3 * periods + 50):
        m, v, _ = shape_step(m, v, cmd, h, vmax, amax)
        past = max(past, float((m - goal) @ u))
    np.testing.assert_allclose(m, goal, rtol=0, atol=1e-9 * (1 + d))
    assert np.hypot(*v) < 1e-9
    assert past <= amax * h * h / 8 * (1 + 1e-6) + 1e-12


def test_a_target_is_reached_at_rest_and_a_velocity_at_its_speed() -> None:
    m, v = np.zeros(2), np.zeros(2)
    go = OperatorInput("target", (1.2, -0.5), 0.0)
    for _ in range(2000):
        m, v, _ = shape_step(m, v, go, DT, V_MAX, A_MAX)
    np.testing.assert_allclose(m, [1.2, -0.5], atol=1e-9)
    assert np.hypot(*v) < 1e-9
    run = OperatorInput("velocity", (3.0, 4.0), 0.0)  # 5 m/s asked: clipped to V_MAX
    for _ in range(100):
        m, v, _ = shape_step(m, v, run, DT, V_MAX, A_MAX)
    np.testing.assert_allclose(v, V_MAX * np.array([0.6, 0.8]), rtol=1e-12)


def test_the_dead_man_holds_the_reference_half_a_second_after_the_last_velocity() -> None:
    clock = FakeClock()
    path = OperatorPath([0, 0], V_MAX, A_MAX, clock=clock)
    path.steer_at(V_MAX, 0.0)
    for k in range(1, 101):  # 2 s of samples, 0.02 s of input clock each
        clock.now += DT
        path.advance(k * DT)
    # the input lapsed at 0.5 s of the input clock: then the reference brakes at A_MAX
    _, dm, _ = path.jet(np.array([0.4, 0.48, 2.0]))
    assert dm[0, 0] == pytest.approx(V_MAX)  # still driving (reached V_MAX at ~0.39 s)
    assert dm[2, 0] == 0.0  # held still
    assert path.jet(2.0)[0][0] < V_MAX * 0.5 + V_MAX**2 / (2 * A_MAX) + 1e-9


def test_without_input_the_reference_holds_still() -> None:
    path = OperatorPath([1.5, -2.0], V_MAX, A_MAX, clock=FakeClock())
    for k in range(1, 50):
        path.advance(k * DT)
    m, dm, ddm = path.jet(np.arange(50) * DT)
    assert np.all(m == [1.5, -2.0]) and np.all(dm == 0) and np.all(ddm == 0)


def test_the_record_is_exact_at_the_samples_and_between_them() -> None:
    clock = FakeClock()
    path = OperatorPath([0, 0], V_MAX, A_MAX, clock=clock)
    path.steer_to(0.7, 0.4)
    for k in range(1, 120):
        clock.now += DT
        if k == 60:
            path.steer_at(-0.2, 0.1)
        path.advance(k * DT)
    rec = path.recorded()
    t = np.linspace(0, 119 * DT, 997)
    for a, b in zip(path.jet(t), rec.jet(t), strict=True):
        np.testing.assert_allclose(a, b, atol=1e-12)
    knots = np.arange(120) * DT
    np.testing.assert_array_equal(rec.jet(knots)[0], path.jet(knots)[0])


def test_recorded_without_velocities_is_piecewise_linear_and_holds_its_ends() -> None:
    rec = Recorded(np.array([1.0, 3.0]), np.array([[0.0, 0.0], [4.0, -2.0]]))
    m, dm, _ = rec.jet(np.array([0.0, 2.0, 5.0]))
    np.testing.assert_allclose(m, [[0, 0], [2, -1], [4, -2]])
    np.testing.assert_allclose(dm, [[0, 0], [2, -1], [0, 0]])


@pytest.mark.parametrize(
    ("path", "match"),
    [
        ({"type": "operator", "max_speed": -1}, r"path.max_speed must be > 0, got -1"),
        (
            {"type": "recorded", "times": [0, 1], "points": [[0, 0]]},
            r"path.times has 2 entries but path.points has 1",
        ),
        (
            {"type": "recorded", "times": [0, 0], "points": [[0, 0], [1, 1]]},
            r"path.times must be strictly increasing",
        ),
    ],
)
def test_bad_operator_and_recorded_paths_name_the_field(path, match) -> None:
    base = {
        "robots": {"initial": [[0, 0], [1, 0]]},
        "formation": {"offsets": [[1, 0]]},
        "path": path,
    }
    with pytest.raises(ScenarioError, match=match):
        ft.load_scenario(base)


def test_shapes_put_every_robot_at_its_place() -> None:
    f = Formation.chain(np.tile([0.5, 0.0], (4, 1)))
    c = shape_offsets(f, "wedge", 0.7)
    # places relative to the leader (row 4): ranks 1..4 are rows 3, 2, 1, 0
    place = f.accumulate(c) if hasattr(f, "accumulate") else None
    assert place is not None
    expected = 0.7 * np.array([[-2, -2], [-2, 2], [-1, -1], [-1, 1], [0, 0]])
    np.testing.assert_allclose(place - place[4], expected, atol=1e-12)


# The console's simulated session, driven by a script through its injected sleep.

SCENARIO = {
    "name": "op",
    "robots": {"initial": [[-1.3, 0.4], [-0.7, -0.3], [0.1, 0.2]]},
    "formation": {"offsets": [[-0.6, 0.1], [-0.6, -0.1]]},
    "path": {"type": "operator", "start": [0.0, 0.0], "max_speed": V_MAX, "max_accel": A_MAX},
    "control": {"law": "gamma2", "velocities": "approximate", "k": 1.7, "km": 2.3, "tau": 0.15},
    "simulation": {"mode": "sampled", "dt": DT, "t_final": 10},
}


def drive(tmp_path: Path, script, duration: float = 12.0, scenario=None) -> SimSession:
    """Run a SimSession whose sleep calls ``script(session, k)`` before each sample k."""
    clock = FakeClock()
    box: list[SimSession] = []

    def sleep(dt: float) -> None:
        clock.now += dt
        s = box[0]
        script(s, s.run.k)

    s = SimSession(ft.load_scenario(scenario or SCENARIO), tmp_path, duration, 1.0, clock, sleep)
    box.append(s)
    s.path._clock = clock  # type: ignore[attr-defined]  # the dead man on the same clock
    s.start()
    s.run_loop()
    return s


def l_shape(s: SimSession, k: int) -> None:
    if k == 1:
        s.target(1.0, 0.0)
    if k == 250:
        s.target(1.0, 1.0)


def test_an_operator_run_replays_offline_to_1e_9(tmp_path: Path) -> None:
    s = drive(tmp_path / "console", l_shape)
    assert s.state == "finished" and s.end_reason == "completed"
    out = tmp_path / "console"
    out.mkdir(exist_ok=True)
    write_simulated_run(s, out, figures=False)
    live = read_trajectory_csv(out / "trajectory.csv")
    replay = ft.run_scenario(
        ft.load_scenario(out / "scenario.yaml"), tmp_path / "replay", figures=False
    )
    assert replay.trajectory.t.shape == live.t.shape
    np.testing.assert_allclose(replay.trajectory.states, s.trajectory.states, rtol=0, atol=1e-9)
    np.testing.assert_allclose(replay.trajectory.reference, s.trajectory.reference, atol=1e-9)
    # the CSV (9 significant digits) against the replay
    np.testing.assert_allclose(live.states, replay.trajectory.states, atol=1e-6)


def test_the_recorded_reference_follows_the_l_within_the_limits_and_the_followers_converge(
    tmp_path,
) -> None:
    s = drive(tmp_path, l_shape)
    traj = s.trajectory
    assert traj is not None
    m, dm = traj.reference, traj.reference_velocity
    assert np.hypot(dm[:, 0], dm[:, 1]).max() <= V_MAX * (1 + 1e-12)
    acc = np.diff(dm, axis=0) / DT
    assert np.hypot(acc[:, 0], acc[:, 1]).max() <= A_MAX * (1 + 1e-9)
    at = {round(t, 6): i for i, t in enumerate(traj.t)}
    np.testing.assert_allclose(m[at[4.9]], [1.0, 0.0], atol=1e-9)  # the first leg ends at rest
    np.testing.assert_allclose(m[-1], [1.0, 1.0], atol=1e-9)
    assert np.all(np.abs(m[: at[4.9], 1]) < 1e-12)  # along x only, then up
    err = np.hypot(traj.errors[..., 0], traj.errors[..., 1])
    assert err[-1].max() < 1e-3 * err[0].max()  # the formation is reached once input stops


def test_stop_halts_every_robot_at_once(tmp_path: Path) -> None:
    def script(s: SimSession, k: int) -> None:
        if k == 1:
            s.velocity(V_MAX, 0)
        if k == 100:
            s.stop()

    s = drive(tmp_path, script)
    assert s.state == "stopped" and s.end_reason == "operator stop (console)"
    assert s.trajectory is not None and s.trajectory.t[-1] == pytest.approx(99 * DT)
    assert s.events_since(0)[-1]["event"] == "end"


def test_pause_holds_the_reference_and_refuses_inputs(tmp_path: Path) -> None:
    seen: list[str] = []

    def script(s: SimSession, k: int) -> None:
        if k == 1:
            s.velocity(0.0, -V_MAX)  # re-sent below: the dead man stays happy
        if 1 < k < 100:
            s.velocity(0.0, -V_MAX)
        if k == 100:
            s.pause()
        if k == 150:
            try:
                s.velocity(0.0, -V_MAX)
            except ConsoleInputError as exc:
                seen.append(str(exc))
            s.start()

    s = drive(tmp_path, script, duration=4.0)
    traj = s.trajectory
    assert traj is not None
    after = traj.reference_velocity[round((100 * DT + V_MAX / A_MAX) / DT) + 2 : 150]
    assert np.all(after == 0.0)  # braked within the limit, then held
    assert seen == ["the run is paused: the reference holds still"]
    kinds = [e["event"] for e in s.events_since(0)]
    assert kinds[:3] == ["start", "pause", "resume"]


def test_changes_apply_at_the_next_sample_and_are_logged(tmp_path: Path) -> None:
    def script(s: SimSession, k: int) -> None:
        if k == 50:
            s.set("formation.shape", "wedge")
            s.set("control.tau", 0.3)

    s = drive(tmp_path, script, duration=15.0)
    sets = [e for e in s.events_since(0) if e["event"] == "set"]
    assert [(e["path"], e["value"], e["t"]) for e in sets] == [
        ("formation.shape", "wedge", pytest.approx(50 * DT)),
        ("control.tau", 0.3, pytest.approx(50 * DT)),
    ]
    assert s.config.law.tau == 0.3
    spacing = np.mean([math.hypot(0.6, 0.1)] * 2)
    np.testing.assert_allclose(
        s.config.formation.offsets, shape_offsets(s.config.formation, "wedge", spacing)
    )
    final = s.latest()
    assert final is not None and np.abs(final.errors).max() < 1e-3  # the wedge is reached
    with pytest.raises(ConsoleInputError, match=r"set: control.tau must be > 0, got -1"):
        s.set("control.tau", -1.0)
    with pytest.raises(ConsoleInputError, match=r"formation.shape must be one of scenario, line"):
        s.set("formation.shape", "circle")


def test_a_scenario_path_cannot_be_driven(tmp_path: Path) -> None:
    data = {**SCENARIO, "path": {"type": "line", "start": [0, 0], "velocity": [0.1, 0]}}
    s = SimSession(ft.load_scenario(data), tmp_path, 1.0)
    with pytest.raises(ConsoleInputError, match=r"path.type is 'line', not 'operator'"):
        s.target(1.0, 2.0)
    with pytest.raises(ConsoleInputError, match=r"target.x must be a finite number"):
        SimSession(ft.load_scenario(SCENARIO), tmp_path, 1.0).target(math.nan, 0.0)


def test_replay_scenario_is_the_sampled_reference_engine(tmp_path: Path) -> None:
    s = drive(tmp_path, l_shape, duration=1.0)
    r = replay_scenario(s, 1.0)
    assert (r.simulation.mode, r.simulation.engine, r.path.type) == (
        "sampled",
        "reference",
        "recorded",
    )


def test_pausing_a_scenario_path_holds_it_and_the_run_still_replays(tmp_path: Path) -> None:
    data = {
        **SCENARIO,
        "path": {"type": "circle", "center": [0.2, -0.1], "radius": 0.7, "omega": 0.4},
    }

    def script(s: SimSession, k: int) -> None:
        if k == 60:
            s.pause()
        if k == 110:
            s.start()

    s = drive(tmp_path / "c", script, duration=4.0, scenario=data)
    traj = s.trajectory
    assert traj is not None
    m, dm = traj.reference, traj.reference_velocity
    held = slice(60, 110)
    assert np.all(dm[held] == 0.0) and np.all(m[held] == m[60])
    # Own time stops during the pause: after it, the circle goes on from where it was.
    circle = ft.load_scenario(data).build_path()
    np.testing.assert_allclose(m[150], circle.jet(150 * DT - 50 * DT)[0], atol=1e-12)
    out = tmp_path / "c"
    out.mkdir(exist_ok=True)
    write_simulated_run(s, out, figures=False)
    replay = ft.run_scenario(ft.load_scenario(out / "scenario.yaml"), tmp_path / "r", figures=False)
    np.testing.assert_allclose(replay.trajectory.states, traj.states, rtol=0, atol=1e-9)
