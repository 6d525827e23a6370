"""``formtrack live`` at its edges: a path that stops being finite mid-run, stop signals while
the run is still starting, a log that cannot be written, a test bed that cannot start.

Every case ends as a stop does: every robot stopped, the reason in ``events.jsonl``, the
metrics written (when the loop ran), one line on stderr, exit status 2 (130 for a signal);
no shared memory, child process or half-made run folder is left behind. Signals are real
(``os.kill`` on a real ``formtrack`` process), the full disk is a real (small) tmpfs.
"""

from __future__ import annotations

import json
import os
import pty
import re
import select
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from conftest import patient_live_scenario
from formtrack.errors import FormtrackError, OutputError, SafetyStop
from formtrack.runtime.clock import VirtualClock
from formtrack.runtime.emulation.world import World
from formtrack.runtime.loop import LoopSettings, not_finite_reason, run_live
from formtrack.runtime.rig import controller_config, loop_settings
from formtrack.runtime.robots.sim_link import SimulatedLink
from formtrack.runtime.source import WorldPoseSource
from formtrack.scenario import Scenario, load_scenario, parse_scenario

FPS = 125.0  # paper-exp1-sampled's camera: 8 ms frames


def _scenario(path: dict[str, Any] | None = None, t_final: float = 1.0, **live: Any) -> Scenario:
    """paper-exp1-sampled with another path and ``live`` section (collisions allowed down to
    5 cm: these runs are about what stops them, not about the formation)."""
    data = load_scenario("paper-exp1-sampled").to_dict()
    if path is not None:
        data["path"] = path
    data["simulation"]["t_final"] = t_final
    data["live"] = {"safety": {"min_distance": 0.05}, **live}
    return parse_scenario(data)


def _lockstep(s: Scenario, folder: Path, duration: float) -> tuple[Any, SimulatedLink, World]:
    """A live run with ideal timing (virtual clock, perfect poses, software link)."""
    cfg = controller_config(s)
    clock = VirtualClock()
    world = World(s.initial_states(), cfg.model.axle_length, clock.now())
    link = SimulatedLink(world, clock)
    source = WorldPoseSource(world, clock, FPS, cfg.model.l)
    # the stall watchdog on a clock of its own that never moves: a loaded machine pausing
    # this process is not a stall of a lock-step run
    result = run_live(
        cfg, source, link, folder, loop_settings(s, duration), watch_clock=VirtualClock()
    )
    return result, link, world


def _events(folder: Path) -> list[dict[str, Any]]:
    return [json.loads(x) for x in (folder / "events.jsonl").read_text().splitlines()]


# ------------------------------------------------------------ a path that stops being finite

# Each path is finite over the scenario's t_final (1 s: it loads and passes the checks of the
# scenario) and stops being finite later in the live run's 3 s.
NOT_FINITE = [
    pytest.param({"type": "expression", "x": "sqrt(1.5 - t)", "y": "0.5"}, id="sqrt-at-1.5s"),
    pytest.param({"type": "expression", "x": "1.2", "y": "log(2 - t)"}, id="log-at-2s"),
    pytest.param({"type": "expression", "x": "acos(t - 0.25)", "y": "0.5"}, id="acos-at-1.25s"),
    pytest.param(
        {"type": "expression", "x": "1 + 0.1 * t", "y": "sqrt(1.7 - t) * 0.4"}, id="y-at-1.7s"
    ),
]


@pytest.mark.parametrize("path", NOT_FINITE)
def test_a_path_that_becomes_non_finite_stops_the_run_like_any_stop(
    path: dict[str, Any], tmp_path: Path
) -> None:
    from formtrack.cli.live import write_live_run

    s = _scenario(path)
    cfg = controller_config(s)
    frames = np.arange(3 * int(FPS) + 1) / FPS
    with np.errstate(all="ignore"):
        m, dm, _ = cfg.path.jet(frames)
    bad = ~(np.isfinite(m).all(axis=-1) & np.isfinite(dm).all(axis=-1))
    t_bad = frames[int(np.argmax(bad))]  # the first frame whose reference is not finite
    result, link, world = _lockstep(s, tmp_path, 3.0)
    assert isinstance(result.error, SafetyStop)
    assert result.stop_reason.startswith(
        f"non-finite command: robot 1's wheel speeds at t = {t_bad:.3f} s are not finite: "
        "the desired path is not finite there (m = ("
    )
    assert link.halted  # nobody moves any more:
    np.testing.assert_array_equal(world.poses_at(t_bad + 1.0), world.poses_at(t_bad + 2.0))
    traj = result.trajectory
    assert traj is not None and traj.t[-1] == pytest.approx(t_bad - 1 / FPS, abs=1e-9)
    assert np.isfinite(traj.commands).all() and np.isfinite(traj.states).all()
    stop = _events(tmp_path)[-1]
    assert stop["event"] == "stop" and stop["reason"] == result.stop_reason
    metrics = write_live_run(result)
    assert metrics["stop_reason"] == result.stop_reason
    assert json.loads((tmp_path / "metrics.json").read_text())["timing"]["frames"] == traj.t.size


def test_a_controller_that_diverges_is_named_as_such() -> None:
    cfg = controller_config(_scenario())
    wheels = np.array([[0.1, 0.2], [np.inf, 0.0], [0.3, np.nan]])
    assert not_finite_reason(cfg, 0.5, wheels) == (
        "non-finite command: robot 2's wheel speeds at t = 0.500 s are not finite: the "
        "controller diverged (gains too high for the frame period 0.008 s?)"
    )


def test_preflight_names_the_time_the_planned_run_stops_being_finite() -> None:
    from formtrack.workflows.preflight import preflight

    try:
        report = preflight(_scenario(NOT_FINITE[0].values[0]), 3.0)
    except FormtrackError as exc:  # an engine that refuses a non-finite run outright
        assert "finite" in str(exc)
        return
    assert report.issues[0].startswith("predicted non-finite run from t = 1.5")
    assert report.issues[0].endswith("the desired path is not finite")
    assert np.isfinite(report.extent).all()  # the emulated camera's view is still framed


def test_live_cli_with_a_path_that_becomes_non_finite_is_one_line_and_exit_2(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    pytest.importorskip("cv2")
    from formtrack.cli.live import main

    path = tmp_path / "s.yaml"
    path.write_text(_scenario(NOT_FINITE[0].values[0]).to_yaml())
    out = tmp_path / "run"
    before = _shm_segments()
    code = main(["live", str(path), "--emulate", "--force", "--duration", "3", "--out", str(out)])
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1 and "not finite" in err, err
    assert _shm_segments() == before
    if out.exists():  # the run started: it ended as a stop
        metrics = json.loads((out / "metrics.json").read_text())
        assert metrics["stop_reason"].startswith("non-finite command: robot 1's wheel speeds")
        assert _events(out)[-1]["event"] == "stop"
        links = [r.split(",") for r in (out / "link.log").read_text().splitlines()[1:]]
        for robot in ("1", "2", "3"):
            assert [r[4] for r in links if r[1] == robot and r[3] == "drive_direct"][-1] == "0 0"


class _BrokenSource(WorldPoseSource):
    """A pose source whose driver fails (a bug, not a user error) after ``frames`` frames."""

    def __init__(self, *args: object, frames: int, exc: Exception) -> None:
        super().__init__(*args)  # type: ignore[arg-type]
        self.frames, self.exc, self.reads = frames, exc, 0

    def read(self) -> tuple[float, np.ndarray]:
        self.reads += 1
        if self.reads > self.frames:
            raise self.exc
        return super().read()


@pytest.mark.parametrize(
    ("exc", "what"),
    [
        (ValueError("cannot convert float NaN to integer"), "ValueError: cannot convert float NaN"),
        (OSError(5, "Input/output error"), "OSError: [Errno 5] Input/output error"),
        (ZeroDivisionError("division by zero"), "ZeroDivisionError: division by zero"),
        (RuntimeError("two\nlines"), "RuntimeError: two lines"),
    ],
    ids=["ValueError", "OSError", "ZeroDivisionError", "multi-line-message"],
)
def test_an_internal_error_in_the_loop_ends_as_a_stop(
    tmp_path: Path, exc: Exception, what: str
) -> None:
    from formtrack.cli.live import write_live_run

    s = _scenario()
    cfg = controller_config(s)
    clock = VirtualClock()
    world = World(s.initial_states(), cfg.model.axle_length, clock.now())
    link = SimulatedLink(world, clock)
    source = _BrokenSource(world, clock, FPS, cfg.model.l, frames=40, exc=exc)
    result = run_live(
        cfg, source, link, tmp_path, loop_settings(s, 1.0), watch_clock=VirtualClock()
    )
    assert result.stop_reason.startswith(f"internal error after t = 0.312 s: {what}")
    assert isinstance(result.error, FormtrackError) and "\n" not in str(result.error)
    assert str(result.error).startswith("the live loop stopped on an internal error after t = ")
    assert str(result.error).endswith("every robot was stopped (traceback in events.jsonl)")
    assert link.halted
    events = _events(tmp_path)
    crash, stop = events[-2], events[-1]
    assert crash["event"] == "crash" and "Traceback (most recent call last)" in crash["traceback"]
    assert stop["event"] == "stop" and stop["reason"] == result.stop_reason
    assert write_live_run(result)["timing"]["frames"] == 40


# --------------------------------------------------------------- stop signals while starting


def _shm_segments() -> set[str]:
    shm = Path("/dev/shm")
    return {p.name for p in shm.glob("formtrack-frames-*")} if shm.is_dir() else set()


def _children(pid: int) -> list[int]:
    path = Path(f"/proc/{pid}/task/{pid}/children")
    return [int(p) for p in path.read_text().split()] if path.is_file() else []


def _gone(pid: int) -> bool:
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] == "Z"
    except (FileNotFoundError, IndexError):
        return True


def _formtrack(*args: str, cwd: Path) -> subprocess.Popen[str]:
    src = str(Path(__file__).resolve().parents[1] / "src")
    env = {**os.environ, "PYTHONPATH": src + os.pathsep + os.environ.get("PYTHONPATH", "")}
    return subprocess.Popen(
        [sys.executable, "-m", "formtrack", *args],
        cwd=cwd,
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
    )


def _hardware_scenario(tmp_path: Path, ports: list[str]) -> Path:
    """A hardware run whose robots are ptys held by the test (nothing answers on them)."""
    import cv2

    calib = tmp_path / "calib.yaml"
    calib.write_text(
        "image_points: [[0, 0], [100, 0], [100, 100], [0, 100]]\n"
        "world_points: [[0, 0], [1, 0], [1, 1], [0, 1]]\n"
    )
    frames = tmp_path / "frames"
    frames.mkdir()
    cv2.imwrite(str(frames / "f0.png"), np.zeros((48, 64), np.uint8))
    s = _scenario(
        t_final=2.0,
        robots={"ports": ports, "reply_timeout": 60.0},
        calibration=str(calib),
        camera={"source": "folder", "device": str(frames)},
    )
    path = tmp_path / "hardware.yaml"
    path.write_text(s.to_yaml())
    return path


def _still_waiting(proc: subprocess.Popen[str], deadline: float, what: str) -> None:
    """Fail if ``proc`` ended, or if ``what`` did not come before a safety-net ``deadline``
    (a hung build, not a measurement: no assertion here is about how long anything took)."""
    if proc.poll() is not None:
        pytest.fail(f"formtrack ended before {what}: {proc.communicate()}")
    if time.monotonic() > deadline:
        proc.kill()
        pytest.fail(f"no {what} within the safety net")


def _read_until(master: int, wanted: bytes, proc: subprocess.Popen[str]) -> None:
    """Read what the driver writes to a robot's port until ``wanted`` came (event ordering:
    the process is then waiting for the robot's answer)."""
    got = b""
    deadline = time.monotonic() + 120  # a safety net only
    while wanted not in got:
        _still_waiting(proc, deadline, f"{wanted!r} on the robot's port")
        ready, _, _ = select.select([master], [], [], 0.1)
        if ready:
            got += os.read(master, 64)


@pytest.mark.parametrize(
    ("signum", "reason"),
    [(signal.SIGTERM, "terminated (SIGTERM)"), (signal.SIGINT, "interrupted (SIGINT)")],
    ids=["SIGTERM", "SIGINT"],
)
def test_a_signal_while_the_robots_ports_open_ends_in_one_line_and_leaves_nothing(
    tmp_path: Path, signum: int, reason: str
) -> None:
    pytest.importorskip("cv2")
    pytest.importorskip("serial")
    ptys = [pty.openpty() for _ in range(3)]
    try:
        scenario = _hardware_scenario(tmp_path, [os.ttyname(s) for _, s in ptys])
        out = tmp_path / "run"
        proc = _formtrack("live", str(scenario), "--out", str(out), cwd=tmp_path)
        try:
            # Start, Safe, then the OI-mode query (142 35): the driver now waits for a reply.
            _read_until(ptys[0][0], bytes([142, 35]), proc)
            os.kill(proc.pid, signum)
            _, err = proc.communicate(timeout=60)
        finally:
            proc.kill()
    finally:
        for master, slave in ptys:
            os.close(master)
            os.close(slave)
    assert proc.returncode == 130
    assert err == f"formtrack: {reason} while starting; no robot moved\n"
    assert not out.exists()  # no half-made run folder


@pytest.mark.parametrize("group", [False, True], ids=["to-formtrack", "to-its-process-group"])
def test_sigterm_while_the_test_bed_starts_leaks_no_shared_memory_or_folder(
    tmp_path: Path, group: bool
) -> None:
    pytest.importorskip("cv2")
    before = _shm_segments()
    out = tmp_path / "run"
    proc = _formtrack(
        "live",
        str(patient_live_scenario(tmp_path, "paper-exp1-sampled")),  # a pause is no stall
        "--emulate",
        "--duration",
        "5",
        "--out",
        str(out),
        cwd=tmp_path,
    )
    try:
        deadline = time.monotonic() + 120  # a safety net: the child comes within seconds
        while not _children(proc.pid):
            _still_waiting(proc, deadline, "the test bed's child process")
            time.sleep(0.005)
        testbed = _children(proc.pid)
        if group:  # as a service manager stops a unit: the test bed gets it too
            os.killpg(proc.pid, signal.SIGTERM)
        else:
            os.kill(proc.pid, signal.SIGTERM)
        _, err = proc.communicate(timeout=60)
    finally:
        proc.kill()
    assert proc.returncode == 130
    assert err.count("\n") <= 1, err
    if err:  # stopped while starting (else the loop had started, and stopped first)
        assert err == "formtrack: terminated (SIGTERM) while starting; no robot moved\n"
        assert not out.exists()
    else:
        metrics = json.loads((out / "metrics.json").read_text())
        assert metrics["stop_reason"] == "terminated (SIGTERM)"
        assert _events(out)[-1]["event"] == "stop"
    assert _shm_segments() == before
    deadline = time.monotonic() + 10
    while not all(_gone(pid) for pid in testbed) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert all(_gone(pid) for pid in testbed)


@pytest.mark.parametrize("emulate", [True, False], ids=["emulated", "hardware"])
def test_an_out_folder_under_a_file_is_refused_before_anything_starts(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], emulate: bool
) -> None:
    from formtrack.cli.live import main

    (tmp_path / "file").write_text("not a folder")
    path = tmp_path / "s.yaml"
    path.write_text(_scenario(t_final=2.0).to_yaml())
    before = _shm_segments()
    args = ["live", str(path), "--out", str(tmp_path / "file" / "run")]
    code = main(args + (["--emulate"] if emulate else []))
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1, err
    assert err.startswith("formtrack: error: ") and "file is not a folder" in err, err
    assert (tmp_path / "file").read_text() == "not a folder"
    assert _shm_segments() == before


def test_the_test_bed_child_reports_a_start_failure_in_one_line(tmp_path: Path) -> None:
    pytest.importorskip("cv2")
    from formtrack.runtime.emulation.synthetic import CameraGeometry
    from formtrack.runtime.emulation.testbed import Testbed, TestbedSpec

    (tmp_path / "file").write_text("not a folder")
    s = _scenario()
    geometry = CameraGeometry.overhead(np.array([[0.0, 0.0], [3.0, 2.0]]), (320, 240), 2.5)
    spec = TestbedSpec(
        poses=s.initial_states(),
        axle_length=0.25,
        geometry=geometry,
        fps=FPS,
        offset=0.15,
        folder=tmp_path / "file",  # link.log cannot be made under a file
    )
    before = _shm_segments()
    with pytest.raises(
        FormtrackError,
        match=r"^the emulated test bed failed to start: OutputError: live log .*link\.log: "
        r"not a directory",
    ) as info:
        Testbed(spec)
    assert "\n" not in str(info.value)
    assert _shm_segments() == before


# ---------------------------------------------------------------------------- a full disk


@pytest.fixture
def small_disk(tmp_path: Path):  # type: ignore[no-untyped-def]
    """A 256 KiB tmpfs (root and a ``mount`` that allows it), else the test is skipped."""
    mount = tmp_path / "small"
    mount.mkdir()
    done = subprocess.run(
        ["mount", "-t", "tmpfs", "-o", "size=256k", "tmpfs", str(mount)],
        capture_output=True,
        text=True,
    )
    if done.returncode != 0:
        pytest.skip(f"cannot mount a small tmpfs here: {done.stderr.strip() or 'not root'}")
    try:
        yield mount
    finally:
        subprocess.run(["umount", "-l", str(mount)], capture_output=True)


def _no_partial_files(folder: Path) -> None:
    assert not [p.name for p in folder.iterdir() if p.name.endswith(".part")]


def test_a_full_disk_in_a_lockstep_run_stops_every_robot_then_says_so(small_disk: Path) -> None:
    s = _scenario(t_final=30.0)
    result, link, world = _lockstep(s, small_disk / "run", 30.0)
    assert isinstance(result.error, OutputError)
    message = str(result.error)
    assert re.fullmatch(
        r"live log .*/run/\w+\.csv: no space left on device; every robot was stopped after "
        r"t = \d+\.\d{3} s",
        message,
    ), message
    assert result.stop_reason.startswith("output: live log ")
    assert link.halted and 0 < result.trajectory.t[-1] < 30.0
    t = result.trajectory.t[-1]
    np.testing.assert_array_equal(world.poses_at(t + 1.0), world.poses_at(t + 2.0))


def test_a_full_disk_in_a_live_run_is_one_line_and_no_partial_file(small_disk: Path) -> None:
    pytest.importorskip("cv2")
    out = small_disk / "run"
    proc = _formtrack(
        "live",
        str(patient_live_scenario(small_disk.parent, "paper-exp1-sampled")),  # a pause is no stall
        "--emulate",
        "--duration",
        "30",
        "--out",
        str(out),
        "--quiet",
        cwd=small_disk.parent,
    )
    _, err = proc.communicate(timeout=300)
    assert proc.returncode == 2
    assert err.count("\n") == 1 and err.startswith("formtrack: error: live log "), err
    assert "no space left on device; every robot was stopped after t = " in err
    _no_partial_files(out)
    assert not (out / "metrics.json").exists() or json.loads((out / "metrics.json").read_text())
    stop = _events(out)[-1]
    assert stop["event"] == "stop" and stop["reason"].startswith("output: live log ")


def test_a_log_that_cannot_be_created_moves_no_robot(tmp_path: Path) -> None:
    (tmp_path / "file").write_text("not a folder")
    s = _scenario()
    cfg = controller_config(s)
    clock = VirtualClock()
    world = World(s.initial_states(), cfg.model.axle_length, clock.now())
    link = SimulatedLink(world, clock)
    source = WorldPoseSource(world, clock, FPS, cfg.model.l)
    with pytest.raises(OutputError, match=r"^live log .*file/run: (not a directory|file exists)"):
        run_live(cfg, source, link, tmp_path / "file" / "run", LoopSettings(duration=1.0))
    assert not link.halted and np.all(world.wheels() == 0)
