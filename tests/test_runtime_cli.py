"""``formtrack calibrate`` and ``formtrack track`` end to end, as a user runs them: the main
command in a subprocess (once per command; the video and the errors in this process), on
images and a video rendered by the synthetic camera, through the real tracker; and the loop's
real-time priority option."""

from __future__ import annotations

import gc
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

pytest.importorskip("cv2")
import cv2

from formtrack.cli import main as cli
from formtrack.cli.live import main
from formtrack.runtime.camera.calibration import Calibration
from formtrack.runtime.clock import VirtualClock
from formtrack.runtime.emulation.synthetic import CameraGeometry, SyntheticCamera
from formtrack.runtime.emulation.world import World
from formtrack.runtime.loop import LoopSettings, run_live
from formtrack.runtime.rig import controller_config
from formtrack.runtime.robots.sim_link import SimulatedLink
from formtrack.runtime.source import WorldPoseSource
from formtrack.scenario import load_scenario

VIEW = [[-0.13, -0.21], [2.43, 1.71]]  # 2.5 mm per pixel on 1024 x 768
L = 0.15


def _formtrack(*args: str, cwd: Path) -> subprocess.CompletedProcess[str]:
    cmd = [sys.executable, "-m", "formtrack", *args]
    return subprocess.run(cmd, capture_output=True, text=True, cwd=cwd, timeout=60)


def _camera(tilt: float, n: int) -> SyntheticCamera:
    geo = CameraGeometry.overhead(VIEW, (1024, 768), 2.5, tilt)
    world = World(np.zeros((n, 3)), 0.25)
    return SyntheticCamera(world, VirtualClock(), geo, 50.0, offset=L, blur=0.8, noise=2.0, seed=3)


def test_formtrack_calibrate_matches_floor_marks_and_writes_a_calibration(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    cam = _camera(10.0, 6)
    world = np.array([[0.0, 0.0], [2.2, 0.1], [2.3, 1.5], [0.1, 1.45], [1.1, 0.7], [0.6, 1.1]])
    marks = np.column_stack([world, np.zeros(len(world))])  # rear marks on the points
    cv2.imwrite(str(tmp_path / "floor.png"), cam.render(marks))
    points = [f"{x:g},{y:g}" for x, y in world]

    done = _formtrack("calibrate", "floor.png", "--world", *points, "--out", "c.yaml", cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    assert done.stdout.startswith("matched 6 marks; largest residual ")
    assert done.stdout.rstrip().endswith("wrote c.yaml")
    residual_mm = float(done.stdout.split("largest residual ")[1].split(" mm")[0])
    assert residual_mm < 1.0
    text = (tmp_path / "c.yaml").read_text()
    assert text.startswith("# formtrack calibrate: floor marks matched to world points\n")
    assert yaml.safe_load(text)["resolution"] == [1024, 768]
    cal = Calibration.load(tmp_path / "c.yaml")
    probe = np.array([[0.4, 0.3], [1.9, 1.2], [1.2, 0.9]])
    np.testing.assert_allclose(cal.to_world(cam.calibration.to_image(probe)), probe, atol=1e-3)

    # The errors, in this process (the same command, without an interpreter's start-up).
    monkeypatch.chdir(tmp_path)
    assert cli(["calibrate", "floor.png", "--world", *points, "--out", "c.yaml"]) == 2
    assert capsys.readouterr().err == (
        "formtrack: error: --out c.yaml: exists; pass --force to replace it\n"
    )
    assert cli(["calibrate", "floor.png", "--world", *points, "--out", "c.yaml", "--force"]) == 0
    assert capsys.readouterr().out.startswith("matched 6 marks")
    (tmp_path / "junk.png").write_bytes(b"not an image")
    assert cli(["calibrate", "junk.png", "--world", *points[:4]]) == 2
    assert capsys.readouterr().err == "formtrack: error: junk.png: not a readable image\n"
    assert cli(["calibrate", "floor.png", "--world", *points[:3]]) == 2
    assert capsys.readouterr().err == (
        "formtrack: error: calibration needs at least 4 world points, got 3\n"
    )


def _recording(tmp_path: Path) -> tuple[SyntheticCamera, np.ndarray, list[np.ndarray]]:
    """Six frames of two moving robots, robot 2 hidden in frame 3; the exact calibration."""
    cam = _camera(0.0, 2)
    start = np.array([[0.5, 0.6, 0.2], [1.5, 0.9, 1.7]])
    truth = [start + k * np.array([0.004, 0.002, 0.01]) for k in range(6)]
    frames = [cam.render(p, np.array([True, k != 3])) for k, p in enumerate(truth)]
    geometry = cam.geometry
    calib = cam.calibration.to_dict(*geometry.calibration_points())
    (tmp_path / "calib.yaml").write_text(yaml.safe_dump(calib))
    return cam, np.stack(truth), frames


def _check_poses(path: Path, truth: np.ndarray, fps: float) -> None:
    table = np.genfromtxt(path, delimiter=",", names=True)
    assert table.dtype.names == ("t", "x1", "y1", "theta1", "seen1", "x2", "y2", "theta2", "seen2")
    np.testing.assert_allclose(table["t"], np.arange(6) / fps, atol=1e-6)
    np.testing.assert_array_equal(table["seen2"], [1, 1, 1, 0, 1, 1])
    assert np.isnan(table["x2"][3])
    for i in (1, 2):
        ok = table[f"seen{i}"] > 0
        xy = np.column_stack([table[f"x{i}"], table[f"y{i}"]])[ok]
        assert np.hypot(*(xy - truth[ok, i - 1, :2]).T).max() < 1e-3  # under a millimetre
        np.testing.assert_allclose(table[f"theta{i}"][ok], truth[ok, i - 1, 2], atol=2e-3)


def test_formtrack_track_an_image_folder_and_a_video(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    _, truth, frames = _recording(tmp_path)
    folder = tmp_path / "frames"
    folder.mkdir()
    for k, image in enumerate(frames):
        cv2.imwrite(str(folder / f"f{k:03d}.png"), image)
    args = ["--calib", "calib.yaml", "--robots", "2", "--fps", "50"]
    done = _formtrack("track", "frames", *args, "--out", "from-folder", cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    assert done.stdout == "tracked 6 frames; seen R1 100%  R2 83%; wrote from-folder/poses.csv\n"
    _check_poses(tmp_path / "from-folder" / "poses.csv", truth, 50.0)

    # The errors, in this process.
    monkeypatch.chdir(tmp_path)
    assert cli(["track", "frames", *args, "--scenario", "paper-exp1-sampled"]) == 2
    err = capsys.readouterr().err
    assert err == "formtrack: error: --robots 2 but the scenario has 3 robots\n"
    assert cli(["track", "nope.avi", *args]) == 2
    err = capsys.readouterr().err
    assert err == "formtrack: error: nope.avi: no such video file or image folder\n"
    assert cli(["track", "frames", *args, "--out", "from-folder"]) == 2
    err = capsys.readouterr().err
    assert "--out from-folder: exists and is not an empty folder" in err and err.count("\n") == 1

    video = cv2.VideoWriter(
        str(tmp_path / "run.avi"), cv2.VideoWriter_fourcc(*"FFV1"), 25.0, (1024, 768), False
    )
    if not video.isOpened():
        pytest.skip("this OpenCV build cannot write a lossless (FFV1) video")
    for image in frames:
        video.write(image)
    video.release()
    assert cli(["track", "run.avi", *args[:4], "--out", "from-video"]) == 0, capsys.readouterr()
    _check_poses(tmp_path / "from-video" / "poses.csv", truth, 25.0)  # the file's own rate


def test_the_priority_option_is_checked(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as info:
        main(["live", "paper-exp1-sampled", "--emulate", "--priority", "0"])
    assert info.value.code == 2
    err = capsys.readouterr().err
    assert "--priority: must be 1-99 (SCHED_FIFO priorities), got 0" in err
    assert err.count("\n") == 1


def test_the_loop_runs_at_real_time_priority_without_automatic_gc(tmp_path: Path) -> None:
    if not hasattr(os, "sched_setscheduler"):
        pytest.skip("real-time scheduling is Linux-only")
    try:  # allowed here? (root, CAP_SYS_NICE or an rtprio limit)
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(1))
    except PermissionError:
        pytest.skip("real-time priority not permitted for this user")
    os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
    s = load_scenario("paper-exp1-sampled")
    cfg = controller_config(s)
    clock = VirtualClock()
    world = World(s.initial_states(), cfg.model.axle_length, clock.now())
    source = WorldPoseSource(world, clock, 125.0, cfg.model.l)
    during: list[tuple[int, bool]] = []
    result = run_live(
        cfg,
        source,
        SimulatedLink(world, clock),
        tmp_path,
        LoopSettings(duration=0.2, priority=3),
        on_frame=lambda k, t: during.append((os.sched_getscheduler(0), gc.isenabled())),
        # the stall watchdog on a clock that never moves: this test is about the scheduling
        # policy and the collector, and a loaded machine may pause the process at any time
        watch_clock=VirtualClock(),
    )
    assert result.stop_reason == "completed" and len(during) == 26
    assert set(during) == {(os.SCHED_FIFO, False)}
    assert os.sched_getscheduler(0) == os.SCHED_OTHER and gc.isenabled()
