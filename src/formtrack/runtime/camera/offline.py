"""Offline tools: track a recording into ``poses.csv``, and calibrate from an image.

* :func:`track_recording`: every frame of a source (video file, image folder, camera)
  through the tracker; ``poses.csv`` has ``t, x{i}, y{i}, theta{i}, seen{i}`` per robot, with
  times from the source's timestamps or its frame rate. Identities come from the scenario's
  initial poses when given, else robots are numbered left to right in the first frame where
  they are seen;
* :func:`calibrate_image`: find the bright floor marks of an image, match them to known floor
  points (by their order around their centre, trying every rotation and both handednesses,
  keeping the match with the smallest residual) and fit the homography.
"""

from __future__ import annotations

from contextlib import suppress
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import numpy.typing as npt

from formtrack._types import FloatArray
from formtrack.errors import FormtrackError, OutputError
from formtrack.files import atomic_output, os_error_line
from formtrack.runtime.camera.calibration import Calibration
from formtrack.runtime.camera.marks import find_blobs, measure
from formtrack.runtime.camera.sources import MIN_IMAGE_SIDE, UnusableImage
from formtrack.runtime.camera.tracker import Tracker
from formtrack.runtime.interfaces import FrameSource, UInt8Array
from formtrack.runtime.lines import LineWriter
from formtrack.runtime.runlog import pose_columns
from formtrack.scenario.checks import check_calibration_points


@dataclass(frozen=True)
class TrackSummary:
    """What :func:`track_recording` did: frames tracked, the fraction each robot was seen,
    and the images skipped (one reason each, e.g. ``f002.png: not a readable image``)."""

    frames: int
    seen_fraction: list[float]
    path: Path
    skipped: tuple[str, ...] = ()


def track_recording(
    camera: FrameSource,
    tracker: Tracker,
    out: Path,
    initial: FloatArray | None = None,
    max_frames: int | None = None,
) -> TrackSummary:
    """Track every frame of ``camera`` and write ``out / poses.csv`` (atomically: a failure
    leaves no file, or the one that was there).

    An image of a folder that cannot be a frame (unreadable, empty, float pixels, too small,
    another size: :class:`~formtrack.runtime.camera.sources.UnusableImage`) is skipped and
    counted: its time slot stays empty (no row) and :attr:`TrackSummary.skipped` names it.
    A failed run leaves neither ``poses.csv`` nor the ``out`` folder if it made it.

    Raises
    ------
    FormtrackError
        No usable frame at all (naming the first reason), frames of another size than the
        calibration's ``resolution``, or ``poses.csv`` cannot be written.
    """
    made = not out.exists()
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        camera.close()
        raise OutputError(f"--out {os_error_line(out, exc)}") from None
    try:
        return _track(camera, tracker, out, initial, max_frames)
    except BaseException:
        if made:  # a failed run leaves no empty folder behind
            with suppress(OSError):
                out.rmdir()
        raise


def _track(
    camera: FrameSource,
    tracker: Tracker,
    out: Path,
    initial: FloatArray | None,
    max_frames: int | None,
) -> TrackSummary:
    n = tracker.n
    state = tracker.initial_state(initial)
    frames = 0
    seen_count = np.zeros(n)
    t0: float | None = None
    skipped: list[str] = []
    size = tracker.calibration.resolution
    try:
        with atomic_output(out / "poses.csv") as tmp:
            writer = LineWriter(tmp, pose_columns(n), 1.0)
            try:
                while max_frames is None or frames < max_frames:
                    try:
                        frame = camera.read()
                    except EOFError:
                        break
                    except UnusableImage as exc:
                        skipped.append(str(exc))
                        continue
                    image = frame.image
                    if size is not None and (image.shape[1], image.shape[0]) != tuple(size):
                        raise FormtrackError(
                            f"frame {frame.index} is {image.shape[1]}x{image.shape[0]} pixels "
                            f"but the calibration is for {size[0]}x{size[1]}"
                        )
                    t0 = frame.t if t0 is None else t0
                    state, result = tracker.step(state, image, frame.t)
                    row = np.column_stack([result.poses, result.seen.astype(float)]).ravel()
                    values = ",".join("nan" if v != v else f"{v:.6f}" for v in row.tolist())
                    writer.write(f"{frame.t - t0:.6f},{values}")
                    seen_count += result.seen
                    frames += 1
            finally:
                writer.close()
            if frames == 0 and skipped:
                raise FormtrackError(
                    f"no usable frame ({len(skipped)} image(s) skipped; the first: {skipped[0]})"
                )
            if frames == 0:
                raise FormtrackError("the source gave no frame")
    finally:
        camera.close()
    return TrackSummary(frames, (seen_count / frames).tolist(), out / "poses.csv", tuple(skipped))


def detect_floor_marks(image: UInt8Array, threshold: int, count: int) -> FloatArray:
    """Sub-pixel centres ``(count, 2)`` of the ``count`` largest bright marks of ``image``."""
    centres = find_blobs(image, threshold)
    if centres.shape[0] < count:
        raise FormtrackError(
            f"found {centres.shape[0]} bright marks in the image but {count} world points were "
            "given (try another --threshold)"
        )
    half = 8
    best = measure(image, centres, half, max(1, threshold // 2))
    while half < 64 and not best.ok.all():  # grow the windows until every mark fits
        half *= 2
        best = measure(image, centres, half, max(1, threshold // 2))
    order = np.argsort(-best.area)[:count]
    return best.uv[order]


def _angular_order(points: FloatArray, flip: bool) -> npt.NDArray[np.intp]:
    c = points - points.mean(axis=0)
    return np.argsort(np.arctan2(-c[:, 1] if flip else c[:, 1], c[:, 0]), kind="stable")


def calibrate_image(
    image: UInt8Array, world_points: npt.ArrayLike, threshold: int = 100
) -> tuple[Calibration, FloatArray, FloatArray]:
    """Calibrate from an image of floor marks at known ``world_points (k, 2)`` (m), k >= 4.

    Returns
    -------
    calibration, image_points (k, 2) matched to the world points, residuals (k,) (m)
    """
    world = np.asarray(world_points, dtype=np.float64).reshape(-1, 2)
    k = world.shape[0]
    if k < 4:
        raise FormtrackError(f"calibration needs at least 4 world points, got {k}")
    check_calibration_points(world, "world_points")  # the check track makes, before any image work
    if image.ndim != 2 or min(image.shape) < MIN_IMAGE_SIDE:
        raise FormtrackError(
            f"the image is {'x'.join(map(str, image.shape[::-1]))} pixels; a grey image of at "
            f"least {MIN_IMAGE_SIDE}x{MIN_IMAGE_SIDE} is needed"
        )
    pixels = detect_floor_marks(image, threshold, k)
    h, w = image.shape
    w_order = _angular_order(world, flip=False)
    best: tuple[float, Calibration, FloatArray, FloatArray] | None = None
    for flip in (True, False):
        p_order = _angular_order(pixels, flip=flip)
        for shift in range(k):
            matched = np.empty_like(pixels)
            matched[w_order] = pixels[np.roll(p_order, shift)]
            try:
                cal = Calibration.from_points(matched, world, resolution=(w, h))
                res = cal.check_fit(matched, world)
            except FormtrackError:
                continue
            if best is None or res.max() < best[0]:
                best = (float(res.max()), cal, matched, res)
    if best is None:
        raise FormtrackError("the marks found give no homography")
    return best[1], best[2], best[3]
