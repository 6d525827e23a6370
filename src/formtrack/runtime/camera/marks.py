"""Finding the white marks in a grey frame, with sub-pixel centroids.

Two steps, both OpenCV plus a little linear algebra:

* :func:`find_blobs`: threshold the frame (or a sample of every 4th pixel of it) and take the
  outer contours (cv2.findContours) or the connected components to get rough centres: the
  whole-frame search, needed only to acquire robots;
* :func:`measure`: for windows of one size around rough centres, the intensity-weighted
  centroid (image moments of ``max(I - low, 0)``) and the mark's area in pixels
  (``sum / peak``, which blur and exposure leave nearly unchanged), all windows at once
  as one matrix product. A window whose border is not dark failed (the mark moved out, or
  another mark came in).

Anti-aliased edges carry the sub-pixel information: weighting by intensity instead of a
binary mask gives centroids good to a few hundredths of a pixel on clean frames.
"""

from __future__ import annotations

from functools import cache
from typing import Any, NamedTuple

import numpy as np

from formtrack._types import BoolArray, FloatArray
from formtrack.runtime.camera.calibration import cv2_module
from formtrack.runtime.interfaces import UInt8Array

#: Sampling steps done by reading each row as wider unsigned integers (see :func:`sample`).
_WORDS: dict[int, np.dtype[Any]] = {2: np.dtype("<u2"), 4: np.dtype("<u4"), 8: np.dtype("<u8")}
_OPENCV_FROM = 32768  # window pixels from which OpenCV computes the weights


class Measured(NamedTuple):
    """Marks measured in windows.

    Parameters
    ----------
    uv : (k, 2) centroids (pixels; u right, v down)
    area : (k,) areas (pixels)
    ok : (k,) True where the window held one whole mark
    """

    uv: FloatArray
    area: FloatArray
    ok: BoolArray


def sample(image: UInt8Array, step: int) -> UInt8Array:
    """Every ``step``-th pixel of every ``step``-th row of ``image``, contiguous:
    ``image[::step, ::step]``.

    A strided copy touches its bytes one at a time; for steps 2, 4 and 8 each sampled row is
    read instead as little-endian 16-, 32- or 64-bit words whose low byte is the sampled
    pixel, and the cast to uint8 keeps that byte (several times faster, the same pixels).
    """
    if step == 1:
        return image
    word = _WORDS.get(step)
    if word is None or image.shape[1] % step or image.strides[1] != 1:
        return np.ascontiguousarray(image[::step, ::step])
    return image.view(word)[::step].astype(np.uint8)  # the low bytes


def find_blobs(
    image: UInt8Array, threshold: int, step: int = 1, labels: bool = False
) -> FloatArray:
    """Rough centres ``(k, 2)`` (pixels) of the bright blobs of ``image``: their bounding
    boxes' centres.

    With ``step`` > 1 the frame is first sampled every ``step`` pixels (:func:`sample`; a
    blob of diameter ``d`` holds a sample when ``d > step * sqrt(2)``): ``step`` = 4 does a
    sixteenth of the work, and the centres, good to about ``step / 2`` pixels, are for
    :func:`measure` to refine at full resolution. Blobs closer than ``step`` pixels may merge.

    The blobs are the outer contours (``cv2.findContours``), or with ``labels`` the
    connected components (``cv2.connectedComponentsWithStats``): the same boxes, but one
    labelling pass costs more than a few contours and less than many (each contour is a
    Python object), so the tracker labels when it looks for many robots.
    """
    cv2 = cv2_module()
    _, binary = cv2.threshold(sample(image, step), threshold, 255, cv2.THRESH_BINARY)
    if labels:
        _, _, stats, _ = cv2.connectedComponentsWithStatsWithAlgorithm(
            binary, 8, cv2.CV_32S, cv2.CCL_BBDT
        )
        box = stats[1:, :4].astype(np.float64)  # x, y, width, height; row 0: the floor
        box[:, 2:] += 2 * box[:, :2] - 1  # twice the centre: lo + hi
        return np.asarray(box[:, 2:] * (step / 2), dtype=np.float64)
    contours, _ = cv2.findContours(binary, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
    if not contours:
        return np.zeros((0, 2))
    # Bounding boxes of all contours at once (a boundingRect per contour costs a call each).
    sizes = np.fromiter(map(len, contours), np.intp, len(contours))
    points = np.concatenate(contours).reshape(-1, 2)
    starts = np.zeros(sizes.shape[0], np.intp)
    np.add.accumulate(sizes[:-1], out=starts[1:])  # np.cumsum, without its wrapper
    twice = np.minimum.reduceat(points, starts) + np.maximum.reduceat(points, starts)
    return np.asarray(twice * (step / 2), dtype=np.float64)


@cache
def _basis(size: int) -> Any:
    """``(size^2, 4)`` float32 columns: 1, u, v and the window's border ring."""
    v, u = np.mgrid[0:size, 0:size].astype(np.float32)
    ring = np.zeros((size, size), np.float32)
    ring[[0, -1], :] = 1
    ring[:, [0, -1]] = 1
    return np.ascontiguousarray(np.stack([np.ones_like(u), u, v, ring]).reshape(4, -1).T)


def measure(image: UInt8Array, centres: FloatArray, half: int, low: int) -> Measured:
    """Measure the marks in windows of side ``2 half + 1`` around ``centres (k, 2)``.

    All windows at once, in a dozen calls whatever their number: one gather through a
    strided view of the frame, the weights ``max(I - low, 0)`` in one pass or three, one
    matrix product for the moments.

    Parameters
    ----------
    image : (h, w) uint8 frame
    centres : (k, 2) rough mark centres (pixels), finite
    half : half-side of the windows (pixels); a window must hold a whole mark and its blur
    low : grey level taken as black (weights are ``max(I - low, 0)``)
    """
    k = centres.shape[0]
    size = 2 * half + 1
    h, w = image.shape
    if k == 0 or h < size or w < size:
        return Measured(np.zeros((0, 2)), np.zeros(0), np.zeros(0, dtype=bool))
    corner = np.rint(centres).astype(np.intp)
    corner -= half
    np.maximum(corner, 0, out=corner)
    np.minimum(corner, _corner_limit(w - size, h - size), out=corner)
    image = np.ascontiguousarray(image)
    s0, s1 = image.strides
    view = np.ndarray(  # every window of the frame (a view: nothing copied)
        (h - size + 1, w - size + 1, size, size), np.uint8, image, 0, (s0, s1, s0, s1)
    )
    pixels = view[corner[:, 1], corner[:, 0]].reshape(k, size * size)
    # The weights max(I - low, 0): OpenCV's saturating uint8 subtraction is the fastest pass
    # over many windows; for a few (a live frame's, run with cold caches after the wait for
    # the camera) numpy's shorter call path costs less. The same numbers either way.
    if pixels.size > _OPENCV_FROM:
        levels = cv2_module().subtract(pixels, low).astype(np.float32)
    else:
        levels = pixels.astype(np.float32)
        levels -= low
        np.maximum(levels, 0, out=levels)
    # (k, 4): mass, sum u, sum v, ring; in float64 from here on
    moments = (levels @ _basis(size)).astype(np.float64)
    mass = moments[:, 0]
    uv = moments[:, 1:3] / np.maximum(mass, 1e-9)[:, None]
    uv += corner
    peak = np.maximum.reduce(pixels, axis=1) - float(low)  # the brightest pixel's level
    area = mass / np.maximum(peak, 1e-9)
    ok = moments[:, 3] < 1e-3 * mass  # a dark border (and some mass)
    return Measured(uv, area, ok)


@cache
def _corner_limit(u: int, v: int) -> Any:
    """``[u, v]``, the largest window corner, as a read-only array."""
    a = np.array([u, v], np.intp)
    a.setflags(write=False)
    return a
