"""Finding the white marks in a grey frame, with sub-pixel centroids.

Two steps, both OpenCV plus a little linear algebra:

* :func:`find_blobs`: threshold the frame and take the outer contours (cv2.findContours) to
  get rough centres: the whole-frame search, needed only to acquire robots;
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


def find_blobs(image: UInt8Array, threshold: int) -> FloatArray:
    """Rough centres ``(k, 2)`` (pixels) of the bright blobs of ``image``."""
    cv2 = _cv2()
    _, binary = cv2.threshold(image, threshold, 255, cv2.THRESH_BINARY)
    contours, _ = cv2.findContours(binary, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
    if not contours:
        return np.zeros((0, 2))
    rects = np.array([cv2.boundingRect(c) for c in contours], dtype=np.float64)
    return rects[:, :2] + (rects[:, 2:] - 1) / 2


@cache
def _basis(size: int) -> Any:
    """``(size^2, 4)`` float32 columns: 1, u, v and the window's border ring."""
    v, u = np.mgrid[0:size, 0:size].astype(np.float32)
    ring = np.zeros((size, size), np.float32)
    ring[[0, -1], :] = 1
    ring[:, [0, -1]] = 1
    return np.stack([np.ones_like(u), u, v, ring], axis=-1).reshape(-1, 4)


def measure(image: UInt8Array, centres: FloatArray, half: int, low: int) -> Measured:
    """Measure the marks in windows of side ``2 half + 1`` around ``centres (k, 2)``.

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
    corner = np.rint(centres).astype(np.intp) - half
    u0 = np.clip(corner[:, 0], 0, w - size)
    v0 = np.clip(corner[:, 1], 0, h - size)
    s0, s1 = image.strides
    view = np.lib.stride_tricks.as_strided(
        image, (h - size + 1, w - size + 1, size, size), (s0, s1, s0, s1), writeable=False
    )
    weights = view[v0, u0].reshape(k, size * size).astype(np.float32)
    weights -= np.float32(low)
    np.maximum(weights, 0, out=weights)
    moments = (weights @ _basis(size)).astype(np.float64)
    mass = moments[:, 0]
    peak = weights.max(axis=1).astype(np.float64)
    safe = np.maximum(mass, 1e-9)
    uv = np.column_stack([u0 + moments[:, 1] / safe, v0 + moments[:, 2] / safe])
    area = mass / np.maximum(peak, 1e-9)
    ok = (mass > 0) & (moments[:, 3] <= 1e-3 * safe)
    return Measured(uv, area, ok)
