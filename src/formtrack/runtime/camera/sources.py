"""Camera frame sources: OpenCV ``VideoCapture``, GenICam/GigE Vision through ``harvesters``,
and a folder of images. Each gives grey ``Frame`` objects; times come from the device's own
timestamps where it has them, else from the frame count and the nominal rate.

Sources are chosen by name from :data:`SOURCES` (``live.camera.source``).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from formtrack.errors import FormtrackError
from formtrack.runtime.camera.calibration import cv2_module
from formtrack.runtime.camera.quiet import captured_stderr
from formtrack.runtime.interfaces import Frame, FrameSource, UInt8Array

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".pgm")
#: Smallest image (pixels a side) that can hold a robot's two marks.
MIN_IMAGE_SIDE = 16


class UnusableImage(FormtrackError):
    """One image of a folder cannot be a frame (unreadable, empty, float pixels, too small, or
    another size than the first). :func:`~formtrack.runtime.camera.offline.track_recording`
    skips and counts such images; the folder's next image is read on the next call."""


def _grey(image: Any) -> UInt8Array:
    cv2 = cv2_module()
    if image.ndim == 3:
        code = cv2.COLOR_BGRA2GRAY if image.shape[2] == 4 else cv2.COLOR_BGR2GRAY
        image = cv2.cvtColor(image, code)
    if image.dtype != np.uint8:  # 12/16-bit sensors: keep the top 8 bits
        image = (
            (image >> (8 * (image.itemsize - 1))).astype(np.uint8) if image.itemsize > 1 else image
        )
    return np.ascontiguousarray(image, dtype=np.uint8)


class OpenCVCamera:
    """A USB/UVC camera (an index), a video file or a stream URL, through ``cv2.VideoCapture``.

    Parameters
    ----------
    device : camera index, or a file path / URL
    fps : the nominal rate (default: what the device reports, else 30)
    resolution : ask the camera for ``(width, height)``
    exposure_us : ask the camera for this exposure (microseconds; not every driver obeys)
    """

    def __init__(
        self,
        device: int | str,
        fps: float | None = None,
        resolution: tuple[int, int] | None = None,
        exposure_us: float | None = None,
    ) -> None:
        cv2 = cv2_module()
        self.device = device
        with captured_stderr() as said:  # FFmpeg and V4L2 complain on fd 2
            self._cap = cv2.VideoCapture(device)
        if not self._cap.isOpened():
            why = f" ({said.line()})" if said.line() else ""
            raise FormtrackError(f"camera {device!r} cannot be opened (not found, or busy){why}")
        self.is_file = isinstance(device, str) and Path(device).is_file()
        if resolution is not None:
            self._cap.set(cv2.CAP_PROP_FRAME_WIDTH, resolution[0])
            self._cap.set(cv2.CAP_PROP_FRAME_HEIGHT, resolution[1])
        if fps is not None and not self.is_file:
            self._cap.set(cv2.CAP_PROP_FPS, fps)
        if exposure_us is not None:
            self._cap.set(cv2.CAP_PROP_EXPOSURE, exposure_us / 1000.0)
        reported = float(self._cap.get(cv2.CAP_PROP_FPS) or 0.0)
        self.fps = float(fps) if fps is not None else (reported if reported > 0 else 30.0)
        self._index = -1
        self._t0: float | None = None

    def read(self) -> Frame:
        """The next frame (a file's end raises ``EOFError``)."""
        cv2 = cv2_module()
        ok, image = self._cap.read()
        now = time.monotonic()
        if not ok:
            if self.is_file:
                raise EOFError(f"end of {self.device}")
            raise FormtrackError(f"camera {self.device!r} stopped delivering frames")
        self._index += 1
        if self.is_file:
            ms = float(self._cap.get(cv2.CAP_PROP_POS_MSEC))
            t = ms / 1000.0 if ms > 0 or self._index == 0 else self._index / self.fps
        else:
            self._t0 = now if self._t0 is None else self._t0
            t = now
        return Frame(t, _grey(image), self._index, now)

    def close(self) -> None:
        """Release the device."""
        self._cap.release()


class FolderCamera:
    """The images of a folder in name order, one every ``1 / fps`` seconds (no waiting)."""

    def __init__(self, folder: str | Path, fps: float | None = None) -> None:
        self.folder = Path(folder)
        if not self.folder.is_dir():
            raise FormtrackError(f"image folder {folder} not found")
        self.files = sorted(p for p in self.folder.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES)
        if not self.files:
            raise FormtrackError(
                f"image folder {folder} holds no images ({', '.join(IMAGE_SUFFIXES)})"
            )
        self.fps = 30.0 if fps is None else float(fps)
        self._index = -1
        self.size: tuple[int, int] | None = None  # (width, height) of the first image

    def read(self) -> Frame:
        """The next image (the last one raises ``EOFError`` after it).

        Raises
        ------
        UnusableImage
            This image cannot be a frame (the reason in one line; OpenCV's and libpng's own
            messages are kept off stderr). Its time slot is kept: the next image has the
            next index.
        """
        self._index += 1
        if self._index >= len(self.files):
            raise EOFError(f"end of {self.folder}")
        path = self.files[self._index]
        image = _grey(self._checked(path, read_image(path)))
        if self.size is None:
            self.size = (image.shape[1], image.shape[0])
        elif (image.shape[1], image.shape[0]) != self.size:
            raise UnusableImage(
                f"{_shown(path)}: {image.shape[1]}x{image.shape[0]} pixels but the first image "
                f"is {self.size[0]}x{self.size[1]}"
            )
        return Frame(self._index / self.fps, image, self._index, time.monotonic())

    @staticmethod
    def _checked(path: Path, image: Any) -> Any:
        if image.dtype.kind != "u" or image.itemsize > 2:
            raise UnusableImage(
                f"{_shown(path)}: {image.dtype} pixels; expected 8- or 16-bit grey or colour"
            )
        if image.ndim not in (2, 3) or (image.ndim == 3 and image.shape[2] not in (1, 3, 4)):
            raise UnusableImage(f"{_shown(path)}: {image.shape} is not a grey or colour image")
        if image.ndim == 3 and image.shape[2] == 1:
            image = image[:, :, 0]
        if min(image.shape[:2]) < MIN_IMAGE_SIDE:
            raise UnusableImage(
                f"{_shown(path)}: {image.shape[1]}x{image.shape[0]} pixels; at least "
                f"{MIN_IMAGE_SIDE}x{MIN_IMAGE_SIDE} are needed to hold a robot's marks"
            )
        return image

    def close(self) -> None:
        """Nothing to release."""


def _shown(path: Path) -> str:
    return str(path).encode("unicode_escape").decode("ascii")  # a newline in a name stays one line


def read_image(path: Path, flags: int | None = None) -> Any:
    """``cv2.imread`` of ``path`` (``IMREAD_UNCHANGED`` unless ``flags``), OpenCV's messages
    kept off stderr.

    Raises
    ------
    UnusableImage
        Not a regular file, empty, or not an image OpenCV can decode (with its reason, if it
        gave one).
    """
    cv2 = cv2_module()
    if not path.is_file():
        raise UnusableImage(f"{_shown(path)}: not a file")
    try:
        size = path.stat().st_size
    except OSError as exc:
        raise UnusableImage(f"{_shown(path)}: {exc.strerror or type(exc).__name__}") from None
    if size == 0:
        raise UnusableImage(f"{_shown(path)}: an empty file, not an image")
    with captured_stderr() as said:
        image = cv2.imread(str(path), cv2.IMREAD_UNCHANGED if flags is None else flags)
    if image is None or image.size == 0:
        why = said.line()
        raise UnusableImage(f"{_shown(path)}: not a readable image" + (f" ({why})" if why else ""))
    return image


class GenICamCamera:
    """A GenICam camera (GigE Vision, USB3 Vision: the paper's Genie HM-1024) via harvesters.

    Parameters
    ----------
    producer : path of the GenTL producer (``.cti``) of the camera's vendor
    serial : the camera's serial number (default: the first camera found)
    fps : the rate to ask for (``AcquisitionFrameRate``), if given
    exposure_us : exposure to ask for (``ExposureTime``), if given
    """

    def __init__(
        self,
        producer: str,
        serial: str | None = None,
        fps: float | None = None,
        exposure_us: float | None = None,
    ) -> None:
        try:
            from harvesters.core import Harvester  # type: ignore[import-not-found, unused-ignore]
        except ImportError:
            raise FormtrackError(
                "GenICam cameras need harvesters: pip install 'formtrack[all]' (or harvesters)"
            ) from None
        if not Path(producer).is_file():
            raise FormtrackError(f"GenTL producer {producer} not found (the vendor's .cti file)")
        self._h = Harvester()
        self._h.add_file(producer)
        self._h.update()
        if not self._h.device_info_list:
            raise FormtrackError(f"no GenICam camera found through {producer}")
        key = {"serial_number": serial} if serial else 0
        try:
            self._ia = self._h.create(key)
        except (ValueError, IndexError):
            raise FormtrackError(f"GenICam camera {serial} not found") from None
        nodes = self._ia.remote_device.node_map
        if fps is not None and hasattr(nodes, "AcquisitionFrameRate"):
            nodes.AcquisitionFrameRate.value = float(fps)
        if exposure_us is not None and hasattr(nodes, "ExposureTime"):
            nodes.ExposureTime.value = float(exposure_us)
        self.fps = float(fps) if fps is not None else 117.0
        self._ia.start()
        self._index = -1
        self._clock_hz = 1e9  # GigE Vision timestamps count nanoseconds on most cameras

    def read(self) -> Frame:
        """The next buffer from the camera."""
        with self._ia.fetch(timeout=1.0) as buffer:
            component = buffer.payload.components[0]
            image = component.data.reshape(component.height, component.width).copy()
            stamp = float(buffer.timestamp_ns) / self._clock_hz
        self._index += 1
        return Frame(stamp, _grey(image), self._index, time.monotonic())

    def close(self) -> None:
        """Stop acquiring and release the camera."""
        self._ia.stop()
        self._ia.destroy()
        self._h.reset()


def _opencv(device: int | str, **kw: Any) -> FrameSource:
    return OpenCVCamera(device, kw.get("fps"), kw.get("resolution"), kw.get("exposure_us"))


def _folder(device: int | str, **kw: Any) -> FrameSource:
    return FolderCamera(str(device), kw.get("fps"))


def _genicam(device: int | str, **kw: Any) -> FrameSource:
    return GenICamCamera(str(device), kw.get("serial"), kw.get("fps"), kw.get("exposure_us"))


#: Frame sources by ``live.camera.source``.
SOURCES: dict[str, Callable[..., FrameSource]] = {
    "opencv": _opencv,
    "folder": _folder,
    "genicam": _genicam,
}


def open_camera(source: str, device: int | str, **options: Any) -> FrameSource:
    """Open the frame source ``source`` (one of :data:`SOURCES`) on ``device``."""
    if source not in SOURCES:
        raise FormtrackError(f"camera source must be one of {', '.join(SOURCES)}, got {source!r}")
    return SOURCES[source](device, **options)
