"""``formtrack track`` and ``formtrack calibrate`` at the edges, on real OpenCV images.

track: an image that cannot be a frame is skipped and counted (its time slot stays empty);
a recording with no usable frame, bad options, or an output that exists or cannot be written
is one line and exit status 2, with no ``poses.csv`` (or the old one untouched). calibrate:
world points and the file to be written go through the one check ``track`` makes when it
reads a calibration. OpenCV's and libpng's messages never reach stderr.
"""

from __future__ import annotations

import os
import shutil
from collections.abc import Callable
from pathlib import Path

import cv2
import numpy as np
import pytest
import yaml

from formtrack.cli import main
from formtrack.errors import ScenarioError
from formtrack.runtime.camera.calibration import Calibration
from formtrack.runtime.camera.quiet import captured_stderr
from formtrack.runtime.clock import VirtualClock
from formtrack.runtime.emulation.synthetic import CameraGeometry, SyntheticCamera
from formtrack.runtime.emulation.world import World
from formtrack.scenario.checks import check_calibration_points

VIEW = [[-0.13, -0.21], [2.43, 1.71]]
L = 0.15
WORLD = [[0.0, 0.0], [2.0, 0.1], [2.2, 1.5], [0.1, 1.4], [1.1, 0.7]]
TRUTH = np.array([[0.5, 0.6, 0.2], [1.5, 0.9, 1.7]])


def camera(tilt: float = 0.0) -> SyntheticCamera:
    geo = CameraGeometry.overhead(VIEW, (1024, 768), 2.5, tilt, None)
    return SyntheticCamera(World(np.zeros((3, 3)), 0.25), VirtualClock(), geo, 117.0, offset=L,
                           blur=0.7, noise=1.5, seed=11)  # fmt: skip


@pytest.fixture(scope="module")
def assets(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """marks.png (floor marks at WORLD), calib.yaml made from it, frames/ of two robots."""
    root = tmp_path_factory.mktemp("track")
    marks = camera(10.0).render(np.column_stack([WORLD, np.zeros(len(WORLD))]), None)
    cv2.imwrite(str(root / "marks.png"), marks)
    cal = camera().calibration
    image_points = cal.to_image(np.array(WORLD))
    (root / "calib.yaml").write_text(yaml.safe_dump(cal.to_dict(image_points, WORLD)))
    frames = root / "frames"
    frames.mkdir()
    cam = camera()
    for k in range(5):
        poses = TRUTH + k * np.array([0.004, 0.002, 0.01])
        cv2.imwrite(str(frames / f"f{k:03d}.png"), cam.render(poses, np.array([True, True])))
    return root


def track(assets: Path, source: Path, *extra: str) -> int:
    return main(["track", str(source), "--calib", str(assets / "calib.yaml"), "--robots", "2",
                 "--fps", "10", *extra])  # fmt: skip


def read_poses(path: Path) -> np.ndarray:
    return np.genfromtxt(path, delimiter=",", names=True)


# --- track: an unusable image mid-folder is skipped and counted -----------------------------


def _write(data: bytes) -> Callable[[Path], None]:
    return lambda p: p.write_bytes(data)


def _image(img: np.ndarray, suffix: str = ".png") -> Callable[[Path], None]:
    def put(p: Path) -> None:
        p.unlink()
        cv2.imwrite(str(p.with_suffix(suffix)), img)

    return put


def _truncate(p: Path) -> None:
    p.write_bytes(p.read_bytes()[:900])


def _folder(p: Path) -> None:
    p.unlink()
    p.mkdir()


BAD_FRAMES: list[tuple[str, Callable[[Path], None], str]] = [
    ("zero-byte", _write(b""), "f002.png: an empty file, not an image"),
    ("truncated", _truncate, "f002.png: not a readable image"),
    ("garbage", _write(b"\x89PNG\r\n\x1a\nnot really"), "f002.png: not a readable image"),
    ("text", _write(b"hello\n"), "f002.png: not a readable image"),
    ("1x1", _image(np.full((1, 1), 255, np.uint8)), "f002.png: 1x1 pixels; at least 16x16"),
    ("15x900", _image(np.zeros((15, 900), np.uint8)), "900x15 pixels; at least 16x16"),
    ("float32", _image(np.zeros((768, 1024), np.float32), ".tiff"),
     "f002.tiff: float32 pixels; expected 8- or 16-bit grey or colour"),
    ("other-size", _image(np.zeros((384, 512), np.uint8)),
     "f002.png: 512x384 pixels but the first image is 1024x768"),
    ("a-folder", _folder, "f002.png: not a file"),
]  # fmt: skip


@pytest.mark.parametrize(("kind", "damage", "reason"), BAD_FRAMES, ids=[b[0] for b in BAD_FRAMES])
def test_an_unusable_image_mid_folder_is_skipped_counted_and_named(
    kind: str, damage: Callable[[Path], None], reason: str, assets: Path, tmp_path: Path,
    capfd: pytest.CaptureFixture[str],
) -> None:  # fmt: skip
    frames = tmp_path / "frames"
    shutil.copytree(assets / "frames", frames)
    damage(frames / "f002.png")
    assert track(assets, frames, "--out", str(tmp_path / "out")) == 0
    out, err = capfd.readouterr()  # file descriptors: libpng's own messages would show here
    assert err == ""
    assert out.count("\n") == 1 and "skipped 1 unusable image(s), the first " in out
    assert reason in out, out
    table = read_poses(tmp_path / "out" / "poses.csv")
    np.testing.assert_allclose(table["t"], [0.0, 0.1, 0.3, 0.4])  # the slot of f002 stays empty
    np.testing.assert_allclose(table["x1"], 0.5 + 0.004 * np.array([0, 1, 3, 4]), atol=5e-4)


NO_FRAME: list[tuple[str, Callable[[Path], None], str]] = [
    ("all-empty", _write(b""), "no usable frame (5 image(s) skipped; the first: "),
    ("all-float", _image(np.zeros((768, 1024), np.float32), ".tiff"), "float32 pixels"),
    ("all-tiny", _image(np.zeros((4, 4), np.uint8)), "4x4 pixels; at least 16x16"),
]


@pytest.mark.parametrize(("kind", "damage", "message"), NO_FRAME, ids=[b[0] for b in NO_FRAME])
def test_a_folder_with_no_usable_image_is_one_line_and_no_poses(
    kind: str, damage: Callable[[Path], None], message: str, assets: Path, tmp_path: Path,
    capfd: pytest.CaptureFixture[str],
) -> None:  # fmt: skip
    frames = tmp_path / "frames"
    shutil.copytree(assets / "frames", frames)
    for p in sorted(frames.iterdir()):
        damage(p)
    assert track(assets, frames, "--out", str(tmp_path / "out")) == 2
    err = capfd.readouterr().err
    assert err.count("\n") == 1 and message in err, err
    assert not (tmp_path / "out").exists()  # not even the folder this run made


def test_frames_of_another_size_than_the_calibration_stop_with_no_poses(
    assets: Path, tmp_path: Path, capfd: pytest.CaptureFixture[str]
) -> None:
    frames = tmp_path / "small"
    frames.mkdir()
    for k in range(3):
        cv2.imwrite(str(frames / f"f{k}.png"), np.zeros((384, 512), np.uint8))
    assert track(assets, frames, "--out", str(tmp_path / "out")) == 2
    err = capfd.readouterr().err
    assert (
        err == "formtrack: error: frame 0 is 512x384 pixels but the calibration is for 1024x768\n"
    )
    assert not (tmp_path / "out" / "poses.csv").exists()


# --- track: options and outputs ---------------------------------------------------------------

OPTIONS: list[tuple[list[str], str]] = [
    (["--robots", "0"], "argument --robots: must be 1-10000, got 0"),
    (["--robots", "-2"], "argument --robots: must be 1-10000, got -2"),
    (["--robots", "2.5"], "argument --robots: must be a whole number, got '2.5'"),
    (["--robots", "1000000"], "argument --robots: must be 1-10000, got 1000000"),
    (["--threshold", "0"], "argument --threshold: must be 1-254, got 0"),
    (["--threshold", "300"], "argument --threshold: must be 1-254, got 300"),
    (["--max-frames", "0"], "argument --max-frames: must be 1-1000000000000, got 0"),
    (["--fps", "nan"], "argument --fps: must be > 0, got nan"),
]


@pytest.mark.parametrize(("args", "message"), OPTIONS, ids=[" ".join(a) for a, _ in OPTIONS])
def test_bad_track_options_are_one_line(
    args: list[str], message: str, assets: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    argv = ["track", str(assets / "frames"), "--calib", str(assets / "calib.yaml")]
    if "--robots" not in args:
        argv += ["--robots", "2"]
    with pytest.raises(SystemExit) as info:
        main([*argv, *args])
    assert info.value.code == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and message in err, err


def test_without_out_an_existing_poses_csv_is_kept_unless_force(
    assets: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
) -> None:  # fmt: skip
    monkeypatch.chdir(tmp_path)
    Path("poses.csv").write_text("mine\n")
    assert track(assets, assets / "frames") == 2
    err = capsys.readouterr().err
    assert err == "formtrack: error: poses.csv: exists; pass --force to replace it, or give --out\n"
    assert Path("poses.csv").read_text() == "mine\n"
    assert track(assets, assets / "frames", "--force", "--quiet") == 0
    assert read_poses(Path("poses.csv")).shape == (5,)


OUTS: list[tuple[Callable[[Path], Path], str]] = [
    (lambda d: (d / "f").write_text("x") and d / "f", "/f: exists and is not a folder"),
    (lambda d: (d / "f").write_text("x") and d / "f" / "o", "/f is not a folder"),
    (lambda d: Path("/proc/formtrack-track"), "/proc"),
    (lambda d: (d / "o" / "poses.csv").mkdir(parents=True) or d / "o",
     "exists and is not an empty folder"),
]  # fmt: skip


@pytest.mark.parametrize(("out", "message"), OUTS,
                         ids=["a-file", "under-file", "proc", "non-empty"])  # fmt: skip
def test_an_out_that_cannot_take_poses_is_one_line_before_any_frame(
    out: Callable[[Path], Path], message: str, assets: Path, tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str],
) -> None:  # fmt: skip
    monkeypatch.chdir(tmp_path)
    target = out(Path("."))
    assert track(assets, assets / "frames", "--out", str(target)) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and message in err, err


def test_poses_csv_as_a_folder_is_refused_even_with_force(
    assets: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    (tmp_path / "o" / "poses.csv").mkdir(parents=True)
    assert track(assets, assets / "frames", "--out", str(tmp_path / "o"), "--force") == 2
    assert "poses.csv: is a folder; give another --out" in capsys.readouterr().err


# --- calibrate: the check track makes, before anything is written ---------------------------

GOOD = [f"{x},{y}" for x, y in WORLD]
WORLD_ERRORS: list[tuple[list[str], str]] = [
    (["nan,0", *GOOD[1:]], "--world: calibration.world_points[0] must be finite and within "
                           "+-1e+06, got [nan, 0]"),
    (["inf,0", *GOOD[1:]], "world_points[0] must be finite"),
    ([*GOOD[:2], "0,-inf", *GOOD[3:]], "world_points[2] must be finite"),
    (["1e300,0", *GOOD[1:]], "world_points[0] must be finite and within +-1e+06, got [1e+300"),
    (["0,-2e6", *GOOD[1:]], "world_points[0] must be finite and within +-1e+06"),
    ([GOOD[0], GOOD[0], *GOOD[2:]], "calibration.world_points[1] repeats world_points[0] "
                                    "([0, 0]); each mark must be a different point"),
    ([*GOOD[:4], "0.0,1e-12"], "world_points[4] repeats world_points[0]"),
    (["0,0", "1,0", "2,0", "3.5,0"], "calibration.world_points must not all lie on one line"),
    (GOOD[:3], "calibration needs at least 4 world points, got 3"),
]  # fmt: skip


@pytest.mark.parametrize(("world", "message"), WORLD_ERRORS, ids=[str(i) for i in range(9)])
def test_bad_world_points_are_refused_before_any_file(
    world: list[str], message: str, assets: Path, tmp_path: Path,
    capfd: pytest.CaptureFixture[str],
) -> None:  # fmt: skip
    out = tmp_path / "c.yaml"
    assert main(["calibrate", str(assets / "marks.png"), "--world", *world,
                 "--out", str(out)]) == 2  # fmt: skip
    err = capfd.readouterr().err
    assert err.count("\n") == 1 and message in err, err
    assert not out.exists() and list(tmp_path.iterdir()) == []


def _bytes(data: bytes) -> Callable[[Path], Path]:
    def put(d: Path) -> Path:
        (d / "i.png").write_bytes(data)
        return d / "i.png"

    return put


def _tiny(d: Path) -> Path:
    cv2.imwrite(str(d / "t.png"), np.full((1, 1), 255, np.uint8))
    return d / "t.png"


def _black(d: Path) -> Path:
    cv2.imwrite(str(d / "b.png"), np.zeros((200, 300), np.uint8))
    return d / "b.png"


IMAGE_ERRORS: list[tuple[Callable[[Path], Path], str]] = [
    (_bytes(b""), "i.png: an empty file, not an image"),
    (_bytes(b"\x89PNG\r\n\x1a\n\x00\x00garbage"), "i.png: not a readable image"),
    (lambda d: d, ": not a file"),
    (lambda d: d / "missing.png", "missing.png: not a file"),
    (_tiny, "the image is 1x1 pixels; a grey image of at least 16x16 is needed"),
    (_black, "found 0 bright marks in the image but 5 world points were given"),
]


@pytest.mark.parametrize(("image", "message"), IMAGE_ERRORS,
                         ids=["empty", "garbage", "folder", "missing", "1x1", "no-marks"])  # fmt: skip
def test_an_unusable_image_is_one_line(
    image: Callable[[Path], Path], message: str, tmp_path: Path,
    capfd: pytest.CaptureFixture[str],
) -> None:  # fmt: skip
    src = tmp_path / "in"
    src.mkdir()
    out = tmp_path / "c.yaml"
    assert main(["calibrate", str(image(src)), "--world", *GOOD, "--out", str(out)]) == 2
    err = capfd.readouterr().err
    assert err.count("\n") == 1 and message in err, err
    assert not out.exists()


CAL_OUTS: list[tuple[Callable[[Path], Path], str]] = [
    (lambda d: d, "is a folder; give a file name"),
    (lambda d: (d / "c.yaml").write_text("old") and d / "c.yaml",
     "c.yaml: exists; pass --force to replace it"),
    (lambda d: (d / "f").write_text("x") and d / "f" / "c.yaml", "is not a folder"),
    (lambda d: Path("/proc/formtrack-calibration.yaml"), "/proc"),
]  # fmt: skip


@pytest.mark.parametrize(("out", "message"), CAL_OUTS,
                         ids=["folder", "exists", "under-file", "proc"])  # fmt: skip
def test_an_out_that_cannot_be_written_is_one_line_before_the_work(
    out: Callable[[Path], Path], message: str, assets: Path, tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
) -> None:  # fmt: skip
    target = out(tmp_path)
    before = target.read_text() if target.is_file() else None
    assert main(["calibrate", str(assets / "marks.png"), "--world", *GOOD,
                 "--out", str(target)]) == 2  # fmt: skip
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and message in err, err
    if before is not None:
        assert target.read_text() == before


def test_a_calibration_calibrate_writes_is_one_track_accepts(assets: Path, tmp_path: Path) -> None:
    out = tmp_path / "c.yaml"
    assert main(["calibrate", str(assets / "marks.png"), "--world", *GOOD, "--out", str(out),
                 "--quiet"]) == 0  # fmt: skip
    cal = Calibration.load(out)
    probe = np.array([[0.7, 0.3], [1.9, 1.2]])
    np.testing.assert_allclose(cal.to_world(camera(10.0).calibration.to_image(probe)), probe,
                               atol=1e-3)  # fmt: skip
    assert main(["calibrate", str(assets / "marks.png"), "--world", *GOOD, "--out", str(out),
                 "--force", "--quiet"]) == 0  # fmt: skip
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]


HAND_WRITTEN: list[tuple[dict[str, object], str]] = [
    ({"world_points": [[1e300, 0.0], *WORLD[1:]]},
     "calibration.world_points[0] must be finite and within +-1e+06, got [1e+300, 0]"),
    ({"world_points": [WORLD[0], WORLD[0], *WORLD[2:]]},
     "calibration.world_points[1] repeats world_points[0]"),
    ({"image_points": [[10.0, 10.0], [10.0, 10.0], [500.0, 20.0], [510.0, 400.0], [30.0, 380.0]]},
     "calibration.image_points[1] repeats image_points[0]"),
]  # fmt: skip


@pytest.mark.parametrize(("change", "message"), HAND_WRITTEN, ids=["huge", "dup-world", "dup-px"])
def test_track_refuses_a_hand_written_calibration_with_the_same_rule(
    change: dict[str, object], message: str, assets: Path, tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
) -> None:  # fmt: skip
    data = {**yaml.safe_load((assets / "calib.yaml").read_text()), **change}
    path = tmp_path / "hand.yaml"
    path.write_text(yaml.safe_dump(data))
    with pytest.raises(ScenarioError, match=rf"^{path}: ") as info:
        Calibration.load(path)
    assert message in str(info.value)
    out = tmp_path / "out"
    assert main(["track", str(assets / "frames"), "--calib", str(path), "--robots", "2",
                 "--out", str(out)]) == 2  # fmt: skip
    assert message in capsys.readouterr().err and not out.exists()


def test_a_singular_fit_is_named() -> None:
    cal = Calibration(np.array([[1.0, 2.0, 0.0], [2.0, 4.0, 0.0], [0.0, 0.0, 1.0]]))
    with pytest.raises(ScenarioError, match="singular homography"):
        cal.check_fit(np.array(WORLD), np.array(WORLD))
    with pytest.raises(ScenarioError, match=r"image_points\[3\] must be finite"):
        check_calibration_points([[0, 0], [1, 0], [1, 1], [np.nan, 1]], "image_points")


def test_opencv_messages_on_fd_2_are_captured_not_printed(
    capfd: pytest.CaptureFixture[str],
) -> None:
    with captured_stderr() as said:
        os.write(2, b"libpng error: Read Error\nsecond line\n")
    assert said.line() == "libpng error: Read Error"
    assert capfd.readouterr().err == ""


def test_a_video_file_opencv_cannot_open_is_one_line_on_fd_2(
    assets: Path, tmp_path: Path, capfd: pytest.CaptureFixture[str]
) -> None:
    video = tmp_path / "v.mp4"
    video.write_bytes(b"not a video at all")
    assert track(assets, video, "--out", str(tmp_path / "out")) == 2
    err = capfd.readouterr().err
    assert err.count("\n") == 1, err
    assert err.startswith(f"formtrack: error: camera '{video}' cannot be opened")
    assert not (tmp_path / "out" / "poses.csv").exists()


def test_a_full_disk_leaves_no_partial_poses_csv(
    assets: Path, tmp_path: Path, capfd: pytest.CaptureFixture[str]
) -> None:
    import subprocess

    mnt = tmp_path / "disk"
    mnt.mkdir()
    done = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=64k", "tmpfs", str(mnt)],
                          capture_output=True, check=False)  # fmt: skip
    if done.returncode != 0:
        pytest.skip("cannot mount a small tmpfs here (needs root and CAP_SYS_ADMIN)")
    try:
        with (mnt / "filler").open("wb", buffering=0) as fh:  # every block taken
            try:
                while True:
                    fh.write(b"\0" * 4096)
            except OSError:
                pass
        assert track(assets, assets / "frames", "--out", str(mnt / "out")) == 2
        err = capfd.readouterr().err
        assert err.count("\n") == 1 and "no space left on device" in err, err
        assert not (mnt / "out").exists()
    finally:
        subprocess.run(["umount", "-l", str(mnt)], check=False)
