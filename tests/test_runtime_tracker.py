"""The synthetic camera and the mark tracker: accuracy, identities, missing robots, calibration.

Targets of the issue, at about 2.5 mm per pixel: <= 1 mm position and <= 0.5 degree heading
error. The synthetic frames have perspective (a tilted camera), lens distortion, blur and
noise; measured errors are about a tenth of the targets (docs/live.md), asserted here with a
margin.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest
import yaml

from formtrack.errors import ScenarioError
from formtrack.runtime.camera.calibration import Calibration
from formtrack.runtime.camera.marks import find_blobs, measure, sample
from formtrack.runtime.camera.offline import calibrate_image, track_recording
from formtrack.runtime.camera.sources import FolderCamera
from formtrack.runtime.camera.tracker import Tracker, TrackerParams, _match
from formtrack.runtime.clock import VirtualClock
from formtrack.runtime.emulation.synthetic import CameraGeometry, SyntheticCamera
from formtrack.runtime.emulation.world import World
from formtrack.scenario import load_calibration

VIEW = [[-0.13, -0.21], [2.43, 1.71]]  # 2.56 m x 1.92 m on 1024 x 768: 2.5 mm per pixel
L = 0.15


def _camera(
    tilt: float, dist: list[float] | None, blur: float, noise: float, seed: int = 5, **marks: float
):  # type: ignore[no-untyped-def]
    geo = CameraGeometry.overhead(VIEW, (1024, 768), 2.5, tilt, dist)
    world = World(np.zeros((3, 3)), 0.25)
    return SyntheticCamera(
        world, VirtualClock(), geo, 117.0, offset=L, blur=blur, noise=noise, seed=seed, **marks
    )


def _random_poses(rng: np.random.Generator, n: int = 3) -> np.ndarray:
    x = np.linspace(0.2, 2.0, n) + rng.uniform(-0.1, 0.1, n)
    y = rng.uniform(0.1, 1.4, n)
    return np.column_stack([x, y, rng.uniform(-np.pi, np.pi, n)])


@pytest.mark.parametrize(
    ("tilt", "dist", "blur", "noise"),
    [(0.0, None, 0.0, 0.0), (0.0, None, 0.8, 2.0), (12.0, [-0.08, 0.02, 0, 0, 0], 1.2, 3.0)],
    ids=["clean", "blur+noise", "perspective+distortion+blur+noise"],
)
def test_tracker_accuracy_on_synthetic_frames(
    tilt: float, dist: list[float] | None, blur: float, noise: float
) -> None:
    cam = _camera(tilt, dist, blur, noise)
    size = float(cam.calibration.pixel_size([[512, 384]])[0])
    assert 0.0024 < size < 0.0027
    tracker = Tracker(cam.calibration, TrackerParams(L), 3)
    rng = np.random.default_rng(11)
    pos, head = [], []
    for _ in range(150):
        truth = _random_poses(rng)
        state = tracker.initial_state(truth + np.array([0.05, -0.04, 0.0]))
        _, result = tracker.step(state, cam.render(truth), 0.0)
        assert result.seen.all()
        pos.append(np.hypot(*(result.poses[:, :2] - truth[:, :2]).T))
        head.append(np.abs(np.angle(np.exp(1j * (result.poses[:, 2] - truth[:, 2])))))
    p99_mm = np.quantile(np.concatenate(pos), 0.99) * 1e3
    p99_deg = np.degrees(np.quantile(np.concatenate(head), 0.99))
    assert p99_mm < 0.5  # target 1 mm (measured 0.03-0.15 mm)
    assert p99_deg < 0.25  # target 0.5 degree (measured 0.02-0.05)


def test_identities_follow_moving_robots_and_a_hidden_one_is_missing() -> None:
    cam = _camera(8.0, None, 0.7, 1.5)
    tracker = Tracker(cam.calibration, TrackerParams(L), 3)
    start = np.array([[0.4, 0.5, 0.3], [1.0, 0.5, 2.0], [1.6, 0.5, -1.0]])
    state = tracker.initial_state(start + 0.05)
    vel = np.array([[0.4, 0.1, 0.5], [-0.1, 0.4, -0.8], [0.3, -0.3, 1.1]])  # m/s, rad/s
    dt = 1 / 117
    for k in range(60):
        truth = start + k * dt * vel
        hidden = k in range(20, 30)
        visible = np.array([True, not hidden, True])
        state, result = tracker.step(state, cam.render(truth, visible), k * dt)
        np.testing.assert_array_equal(result.seen, visible)
        assert np.isnan(result.poses[1]).all() == hidden  # never invented
        d = np.hypot(*(result.poses[visible, :2] - truth[visible, :2]).T)
        assert d.max() < 1e-3
        assert result.searched == (k == 0 or hidden or k == 30)


def test_the_coarse_search_finds_the_same_blobs_as_the_full_frame() -> None:
    cam = _camera(12.0, [-0.08, 0.02, 0, 0, 0], 1.2, 3.0)
    image = cam.render(_random_poses(np.random.default_rng(2), 5))
    full = find_blobs(image, 100)
    assert full.shape == (10, 2)
    for step, labels in [(1, True), (4, False), (4, True)]:
        rough = find_blobs(image, 100, step, labels)
        assert rough.shape == full.shape
        gap = np.hypot(*(rough[:, None] - full[None]).transpose(2, 0, 1)).min(axis=1)
        assert gap.max() <= step  # good to the sampling step, for measure() to refine


@pytest.mark.parametrize("shape", [(768, 1024), (37, 50), (9, 8)])
def test_sampling_reads_every_step_th_pixel(shape: tuple[int, int]) -> None:
    image = np.random.default_rng(1).integers(0, 256, shape, dtype=np.uint8)
    for step in (1, 2, 3, 4, 8):
        np.testing.assert_array_equal(sample(image, step), image[::step, ::step])
        # a view whose rows are not contiguous takes the strided copy
        np.testing.assert_array_equal(sample(image[:, ::2], step), image[:, ::2][::step, ::step])


def test_the_search_finds_every_robot_of_a_tilted_blurred_noisy_fleet() -> None:
    # 30 robots (the search labels components) and 12 (it traces contours), 0.4 m apart at
    # random headings, on the hardest frames of the accuracy benchmark: every robot found,
    # sub-millimetre, in the first frame
    x, y = np.meshgrid(0.1 + 0.4 * np.arange(6), 0.05 + 0.36 * np.arange(5))
    rng = np.random.default_rng(4)
    cam = _camera(12.0, [-0.08, 0.02, 0, 0, 0], 1.2, 3.0)
    for n in (30, 12):
        truth = np.column_stack(
            [x.ravel()[:n], y.ravel()[:n], rng.uniform(-np.pi, np.pi, n)]
        ) + np.column_stack([rng.uniform(-0.02, 0.02, (n, 2)), np.zeros(n)])
        tracker = Tracker(cam.calibration, TrackerParams(L), n)
        assert tracker.search_step == 4
        _, result = tracker.step(tracker.initial_state(truth + 0.02), cam.render(truth), 0.0)
        assert result.searched and result.seen.all()
        assert np.hypot(*(result.poses[:, :2] - truth[:, :2]).T).max() < 1e-3
        assert np.degrees(np.abs(result.poses[:, 2] - truth[:, 2]).max()) < 0.5


def test_small_marks_make_the_search_sample_finer() -> None:
    # A front mark must hold samples with room to spare: 16 pixels across (0.04 m at 2.5 mm
    # per pixel) allows every 4th pixel, 8 pixels (0.02 m) every 2nd, 4 pixels every pixel.
    truth = np.array([[0.5, 0.5, 0.4], [1.3, 1.1, -2.0], [2.0, 0.4, 1.2]])
    for front, rear, step in [(0.04, 0.06, 4), (0.02, 0.035, 2), (0.01, 0.03, 1)]:
        params = TrackerParams(L, rear_diameter=rear, front_diameter=front)
        cam = _camera(0.0, None, 0.8, 2.0, rear_diameter=rear, front_diameter=front)
        tracker = Tracker(cam.calibration, params, 3)
        assert tracker.search_step == step
        _, result = tracker.step(tracker.initial_state(truth), cam.render(truth), 0.0)
        assert result.searched and result.seen.all()
        assert np.hypot(*(result.poses[:, :2] - truth[:, :2]).T).max() < 1e-3


def test_measuring_few_or_many_windows_gives_the_same_marks() -> None:
    # numpy weighs a few windows, OpenCV many: the same numbers
    cam = _camera(12.0, [-0.08, 0.02, 0, 0, 0], 1.2, 3.0)
    image = cam.render(_random_poses(np.random.default_rng(8), 3))
    centres = find_blobs(image, 100, 4)
    few = measure(image, centres, 20, 50)
    many = measure(image, np.tile(centres, (30, 1)), 20, 50)
    assert centres.shape[0] * 41 * 41 < 32768 < many.uv.shape[0] * 41 * 41
    k = centres.shape[0]
    np.testing.assert_allclose(many.uv[:k], few.uv, rtol=0, atol=1e-9)
    np.testing.assert_allclose(many.area[:k], few.area, rtol=1e-12)
    np.testing.assert_array_equal(many.ok[:k], few.ok)
    assert few.ok.all()


def test_matching_takes_the_admissible_pairs_and_solves_only_when_they_compete() -> None:
    from scipy.optimize import linear_sum_assignment

    rng = np.random.default_rng(6)
    for _ in range(300):
        r, c = rng.integers(1, 7, 2)
        cost = rng.uniform(0, 1, (r, c))
        cost[rng.uniform(size=(r, c)) < 0.15] = np.nan  # never a match
        limit = rng.uniform(0.05, 0.6)
        i, j = _match(cost, limit)
        big = np.where(cost <= limit, cost, 1e9)
        ri, ci = linear_sum_assignment(big)
        keep = big[ri, ci] < 1e9
        np.testing.assert_array_equal(i, ri[keep])
        np.testing.assert_array_equal(j, ci[keep])
    # a row limit per row (the gate grows with the time a robot was missing)
    i, j = _match(np.array([[0.1, 0.2], [0.15, 0.5]]), np.array([[0.12], [0.3]]))
    assert i.tolist() == [0] and j.tolist() == [0]  # both want column 0: the cheaper wins


def test_a_large_fleet_is_acquired_in_one_frame() -> None:
    n = 24  # enough for the search to label components instead of tracing contours
    x, y = np.meshgrid(0.05 + 0.3 * np.arange(8), 0.1 + 0.45 * np.arange(3))
    heading = np.where(np.arange(n) % 2 == 0, np.pi / 2, -np.pi / 2) + 0.3
    truth = np.column_stack([x.ravel(), y.ravel(), heading])
    cam = _camera(0.0, None, 0.8, 2.0)
    tracker = Tracker(cam.calibration, TrackerParams(L), n)
    state, result = tracker.step(tracker.initial_state(truth + 0.02), cam.render(truth), 0.0)
    assert result.searched and result.seen.all()
    assert np.hypot(*(result.poses[:, :2] - truth[:, :2]).T).max() < 1e-3
    _, again = tracker.step(state, cam.render(truth), 0.01)
    assert not again.searched and again.seen.all()


def test_marks_too_close_or_of_one_size_are_not_a_robot() -> None:
    cam = _camera(0.0, None, 0.7, 1.5)
    tracker = Tracker(cam.calibration, TrackerParams(L, rear_diameter=0.06), 1)
    truth = np.array([[1.0, 0.8, 0.5]])
    image = cam.render(truth)
    wrong = Tracker(cam.calibration, TrackerParams(0.25), 1)  # marks are 0.15 apart, not 0.25
    _, result = wrong.step(wrong.initial_state(truth), image, 0.0)
    assert not result.seen.any()
    _, result = tracker.step(tracker.initial_state(truth), image, 0.0)
    assert result.seen.all()


def test_calibration_from_an_image_of_floor_marks(tmp_path: Path) -> None:
    cam = _camera(10.0, None, 0.8, 2.0)
    world_points = np.array([[0.0, 0.0], [2.0, 0.1], [2.2, 1.5], [0.1, 1.4], [1.1, 0.7]])
    pts = np.column_stack([world_points, np.zeros(len(world_points))])
    image = cam.render(pts, None)  # rear marks on the points; front marks are smaller
    cal, pixels, residuals = calibrate_image(image, world_points)
    assert residuals.max() < 1e-3
    probe = np.array([[0.7, 0.3], [1.9, 1.2]])
    np.testing.assert_allclose(cal.to_world(cam.calibration.to_image(probe)), probe, atol=1e-3)
    path = tmp_path / "calib.yaml"
    path.write_text(yaml.safe_dump(cal.to_dict(pixels, world_points)))
    again = Calibration.load(path)
    np.testing.assert_allclose(again.to_world(pixels), world_points, atol=1e-3)


def test_track_recording_writes_poses_csv(tmp_path: Path) -> None:
    cam = _camera(0.0, None, 0.7, 1.5)
    frames = tmp_path / "frames"
    frames.mkdir()
    truth = np.array([[0.5, 0.6, 0.2], [1.5, 0.9, 1.7]])
    for k in range(5):
        p = truth + k * np.array([0.004, 0.002, 0.01])
        cv2.imwrite(str(frames / f"f{k:03d}.png"), cam.render(p, np.array([True, k != 3])))
    tracker = Tracker(cam.calibration, TrackerParams(L), 2)
    summary = track_recording(FolderCamera(frames, fps=50), tracker, tmp_path / "out", truth)
    assert summary.frames == 5
    assert summary.seen_fraction == [1.0, 0.8]
    table = np.genfromtxt(summary.path, delimiter=",", names=True)
    assert table.dtype.names == ("t", "x1", "y1", "theta1", "seen1", "x2", "y2", "theta2", "seen2")
    np.testing.assert_allclose(table["t"], np.arange(5) / 50)
    assert np.isnan(table["x2"][3]) and table["seen2"][3] == 0
    np.testing.assert_allclose(table["x1"], 0.5 + 0.004 * np.arange(5), atol=5e-4)


@pytest.mark.parametrize(
    ("data", "message"),
    [
        (
            {"image_points": [[0, 0]] * 3, "world_points": [[0, 0]] * 3},
            "calibration.image_points must have at least 4 entries",
        ),
        (
            {
                "image_points": [[0, 0], [1, 0], [1, 1], [0, 1]],
                "world_points": [[0, 0], [1, 0], [1, 1], [0, 1], [2, 2]],
            },
            "calibration.image_points has 4 entries but calibration.world_points has 5; they must match",
        ),
        (
            {
                "image_points": [[0, 0], [1, 0], [2, 0], [3, 0]],
                "world_points": [[0, 0], [1, 0], [1, 1], [0, 1]],
            },
            "calibration.image_points must not all lie on one line",
        ),
        (
            {
                "image_points": [[0, 0], [1, 0], [1, 1], [0, 1]],
                "world_points": [[0, 0], [1, 0], [1, 1], [0, 1]],
                "distortion": [0.1, 0, 0, 0],
            },
            "calibration.distortion needs calibration.camera_matrix",
        ),
        (
            {"image_point": [[0, 0]], "world_points": [[0, 0]]},
            "unknown key 'image_point' in calibration; did you mean 'image_points'?",
        ),
        (
            {
                "image_points": [[0, 0], [1, 0], [1, 1], [0, "a"]],
                "world_points": [[0, 0], [1, 0], [1, 1], [0, 1]],
            },
            "calibration.image_points[3][1] must be a number, got 'a'",
        ),
    ],
)
def test_bad_calibration_files(tmp_path: Path, data: dict, message: str) -> None:  # type: ignore[type-arg]
    path = tmp_path / "c.yaml"
    path.write_text(yaml.safe_dump(data))
    with pytest.raises(ScenarioError) as info:
        load_calibration(path)
    assert str(info.value).startswith(f"{path}: {message}")
    assert "\n" not in str(info.value)


def test_a_missing_calibration_file() -> None:
    with pytest.raises(ScenarioError, match=r"^calibration file 'nope\.yaml' not found"):
        load_calibration("nope.yaml")
