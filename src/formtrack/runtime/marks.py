"""Finding the white marks in a grey frame, with sub-pixel centroids.

Two steps, both OpenCV plus a little linear algebra:

* :func:`find_blobs`: threshold the frame (or a sample of every 4th pixel of it) and take the
  outer contours (cv2.findContours) to get rough centres: the whole-frame search, needed
  only to acquire robots;
* :func:`measure`: for windows of one size around rough centres, the intensity-weighted
  centroid (image moments of ``max(I - low, 0)``) and the mark's area in pixels
  (``sum / peak``, which blur and exposure leave nearly unchanged), all windows at once
  as one matrix product. A window whose border is not dark failed (the mark moved out, or
  another mark came in).

Anti-aliased edges carry the sub-pixel information: weighting by intensity instead of a
binary mask gives centroids good to a few hundredths of a pixel on clean frames.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cache
from typing import Any

import numpy as np

from formtrack._types import BoolArray, FloatArray
from formtrack.runtime.calibration import _cv2
from formtrack.runtime.interfaces import UInt8Array


@dataclass(frozen=True, eq=False)
class Measured:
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


def find_blobs(
    image: UInt8Array, threshold: int, step: int = 1, labels: bool = False
) -> FloatArray:
    """Rough centres ``(k, 2)`` (pixels) of the bright blobs of ``image``: their bounding
    boxes' centres.

    With ``step`` > 1 the frame is first sampled every ``step`` pixels (a blob of diameter
    ``d`` holds a sample when ``d > step * sqrt(2)``): ``step`` = 4 does a sixteenth of the
    work, and the centres, good to about ``step`` pixels, are for :func:`measure` to refine
    at full resolution. Blobs closer than ``step`` pixels may merge.

    The blobs are the outer contours (``cv2.findContours``), or with ``labels`` the
    connected components (``cv2.connectedComponentsWithStats``): the same boxes, but one
    labelling pass costs more than a few contours and less than many (each contour is a
    Python object), so the tracker labels when it looks for many robots.
    """
    cv2 = _cv2()
    small = image if step == 1 else np.ascontiguousarray(image[::step, ::step])
    _, binary = cv2.threshold(small, threshold, 255, cv2.THRESH_BINARY)
    if labels:
        _, _, stats, _ = cv2.connectedComponentsWithStatsWithAlgorithm(
            binary, 8, cv2.CV_32S, cv2.CCL_BBDT
        )
        box = np.asarray(stats[1:, :4], dtype=np.float64)  # x, y, width, height; 0: floor
        return (box[:, :2] + (box[:, 2:] - 1) / 2) * step
    contours, _ = cv2.findContours(binary, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
    if not contours:
        return np.zeros((0, 2))
    # Bounding boxes of all contours at once (a boundingRect per contour costs a call each).
    sizes = np.fromiter(map(len, contours), np.intp, len(contours))
    points = np.concatenate(contours).reshape(-1, 2)
    starts = np.zeros(sizes.shape[0], np.intp)
    np.cumsum(sizes[:-1], out=starts[1:])
    lo = np.minimum.reduceat(points, starts)
    hi = np.maximum.reduceat(points, starts)
    return np.asarray((lo + hi) * (step / 2), dtype=np.float64)


@cache
def _basis(size: int) -> Any:
    """``(4, size^2)`` float32 rows: 1, u, v and the window's border ring."""
    v, u = np.mgrid[0:size, 0:size].astype(np.float32)
    ring = np.zeros((size, size), np.float32)
    ring[[0, -1], :] = 1
    ring[:, [0, -1]] = 1
    return np.stack([np.ones_like(u), u, v, ring]).reshape(4, -1)


def measure(image: UInt8Array, centres: FloatArray, half: int, low: int) -> Measured:
    """Measure the marks in windows of side ``2 half + 1`` around ``centres (k, 2)``.

    All windows at once, in a dozen calls whatever their number: one gather through a
    strided view of the frame, one saturating subtraction for the weights, one matrix product
    for the moments.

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
    np.minimum(corner, (w - size, h - size), out=corner)
    image = np.ascontiguousarray(image)
    s0, s1 = image.strides
    view = np.ndarray(  # every window of the frame (a view: nothing copied)
        (h - size + 1, w - size + 1, size, size), np.uint8, image, 0, (s0, s1, s0, s1)
    )
    pixels = view[corner[:, 1], corner[:, 0]].reshape(k, size * size)
    levels = _cv2().subtract(pixels, low)  # max(I - low, 0): uint8 arithmetic saturates
    moments = _basis(size) @ levels.astype(np.float32).T  # (4, k): mass, sum u, sum v, ring
    mass = moments[0].astype(np.float64)
    safe = np.maximum(mass, 1e-9)
    uv = (moments[1:3] / safe).T + corner
    peak = np.maximum.reduce(levels, axis=1).astype(np.float64)  # the brightest pixel's
    area = mass / np.maximum(peak, 1e-9)
    ok = (mass > 0) & (moments[3] <= 1e-3 * safe)
    return Measured(uv, area, ok)
