"""Camera calibration: the homography between the floor (metres) and the image (pixels).

A calibration file (validated by :func:`formtrack.scenario.load_calibration`) lists
``image_points`` (pixels) and ``world_points`` (metres) of at least 4 floor marks, and may add
OpenCV's ``camera_matrix`` and ``distortion`` coefficients (``[k1, k2, p1, p2[, k3[, k4, k5,
k6]]]``) for a lens that bends straight lines. Image points are then first undistorted, and
the homography maps the floor to the *ideal* (undistorted) image.

The plane of the homography is the plane of the calibration points: measure them at the
height of the robots' marks (or a mark at height h seen from a camera at height H lands
``h / (H - h)`` of its distance from the camera's foot too far out).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cache, cached_property
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from formtrack._types import FloatArray
from formtrack.errors import FormtrackError, ScenarioError


@cache
def cv2_module() -> Any:
    try:
        import cv2
    except ImportError:
        raise FormtrackError(
            "the camera and tracker need OpenCV: pip install 'formtrack[live]'"
        ) from None
    cv2.utils.logging.setLogLevel(cv2.utils.logging.LOG_LEVEL_ERROR)  # errors come as ours
    return cv2


def apply_homography(H: FloatArray, points: npt.ArrayLike) -> FloatArray:
    """``H`` applied to ``points (k, 2)`` (homogeneous divide included)."""
    p = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    q = p @ H[:, :2].T + H[:, 2]
    return q[:, :2] / q[:, 2:3]


def distort(K: FloatArray, dist: FloatArray, ideal: FloatArray) -> FloatArray:
    """OpenCV's lens model: ideal pixels ``(k, 2)`` to the pixels the sensor records."""
    d = np.zeros(8)
    d[: dist.shape[0]] = dist
    k1, k2, p1, p2, k3, k4, k5, k6 = d
    x = (ideal[:, 0] - K[0, 2]) / K[0, 0]
    y = (ideal[:, 1] - K[1, 2]) / K[1, 1]
    r2 = x * x + y * y
    radial = (1 + r2 * (k1 + r2 * (k2 + r2 * k3))) / (1 + r2 * (k4 + r2 * (k5 + r2 * k6)))
    xd = x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
    yd = y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
    return np.stack([K[0, 0] * xd + K[0, 2], K[1, 1] * yd + K[1, 2]], axis=-1)


@dataclass(frozen=True, eq=False)
class Calibration:
    """Floor-to-image mapping.

    Parameters
    ----------
    H : (3, 3) homography from floor metres to ideal image pixels
    K : (3, 3) camera matrix, or None (no lens distortion)
    dist : OpenCV distortion coefficients, or None
    resolution : ``(width, height)`` of the images, or None
    """

    H: FloatArray
    K: FloatArray | None = None
    dist: FloatArray | None = None
    resolution: tuple[int, int] | None = None

    @cached_property
    def inverse(self) -> FloatArray:
        """(3, 3) ideal image pixels to floor metres."""
        return np.asarray(np.linalg.inv(self.H))

    @classmethod
    def from_points(
        cls,
        image_points: npt.ArrayLike,
        world_points: npt.ArrayLike,
        K: npt.ArrayLike | None = None,
        dist: npt.ArrayLike | None = None,
        resolution: tuple[int, int] | None = None,
    ) -> Calibration:
        """Least-squares homography of ``world_points (k, 2)`` onto ``image_points (k, 2)``."""
        cv2 = cv2_module()
        Km = None if K is None else np.asarray(K, dtype=np.float64)
        dm = None if dist is None else np.asarray(dist, dtype=np.float64)
        img = np.asarray(image_points, dtype=np.float64).reshape(-1, 2)
        if Km is not None and dm is not None:
            img = cv2.undistortPoints(img.reshape(-1, 1, 2), Km, dm, P=Km).reshape(-1, 2)
        world = np.asarray(world_points, dtype=np.float64).reshape(-1, 2)
        try:
            H, _ = cv2.findHomography(world, img, 0)
        except cv2.error:
            H = None  # OpenCV refuses some degenerate layouts outright
        if H is None:
            raise FormtrackError("the calibration points give no homography (degenerate layout)")
        return cls(np.asarray(H, dtype=np.float64), Km, dm, resolution)

    @classmethod
    def load(cls, path: str | Path) -> Calibration:
        """Read a calibration file (see the module docstring) and check it.

        This is the one check of a calibration: ``formtrack track`` runs it on the file it is
        given, and ``formtrack calibrate`` on the file it is about to write.

        Raises
        ------
        ScenarioError
            The file is not a valid calibration (:func:`formtrack.scenario.load_calibration`,
            whose points go through
            :func:`formtrack.scenario.checks.check_calibration_points`), or its points give
            no usable homography (not finite, singular, or residuals that are not finite);
            one line starting with ``path``.
        """
        from formtrack.scenario import load_calibration

        spec = load_calibration(path)  # with check_points on both sets of points
        try:
            res = None if spec.resolution is None else (spec.resolution[0], spec.resolution[1])
            cal = cls.from_points(
                spec.image_points, spec.world_points, spec.camera_matrix, spec.distortion, res
            )
            cal.check_fit(spec.image_points, spec.world_points)
        except FormtrackError as exc:
            raise ScenarioError(f"{path}: {exc}") from None
        return cal

    def check_fit(self, image_points: npt.ArrayLike, world_points: npt.ArrayLike) -> FloatArray:
        """``(k,)`` residuals (m) of the points, checked: the homography is finite and
        invertible and every residual is finite.

        Raises
        ------
        ScenarioError
            Naming what is wrong with the fit.
        """
        if not np.all(np.isfinite(self.H)):
            raise ScenarioError("calibration points give a homography that is not finite")
        with np.errstate(all="ignore"):
            cond = np.linalg.cond(self.H)
            res = self.residuals(image_points, world_points) if cond < 1e12 else None
        if res is None:
            raise ScenarioError(
                f"calibration points give a singular homography (condition number {cond:.3g})"
            )
        if not np.all(np.isfinite(res)):
            raise ScenarioError(
                "calibration residuals are not finite (points too far apart for a floor?)"
            )
        return res

    def undistort(self, pixels: npt.ArrayLike) -> FloatArray:
        """Recorded pixels ``(k, 2)`` to ideal pixels (identity without a lens model)."""
        p = np.asarray(pixels, dtype=np.float64).reshape(-1, 2)
        if self.K is None or self.dist is None or p.shape[0] == 0:
            return p
        cv2 = cv2_module()
        out = cv2.undistortPoints(p.reshape(-1, 1, 2), self.K, self.dist, P=self.K)
        return np.asarray(out, dtype=np.float64).reshape(-1, 2)

    @cached_property
    def _to_world_affine(self) -> tuple[FloatArray, FloatArray]:
        """:attr:`inverse` as ``q = p @ A + b`` on pixel rows (the tracker's hot path)."""
        return np.ascontiguousarray(self.inverse[:, :2].T), self.inverse[:, 2].copy()

    def to_world(self, pixels: npt.ArrayLike) -> FloatArray:
        """Recorded pixels ``(k, 2)`` (u right, v down) to floor points ``(k, 2)`` (m)."""
        A, b = self._to_world_affine
        p = pixels
        if not isinstance(p, np.ndarray) or p.ndim != 2 or p.shape[1] != 2 or self.K is not None:
            p = self.undistort(pixels)  # (the tracker's rows without a lens model skip this)
        q = p @ A
        q += b  # apply_homography(self.inverse, ...)
        return q[:, :2] / q[:, 2:3]

    def to_image(self, world: npt.ArrayLike) -> FloatArray:
        """Floor points ``(k, 2)`` (m) to recorded pixels ``(k, 2)``."""
        ideal = apply_homography(self.H, world)
        if self.K is None or self.dist is None:
            return ideal
        return distort(self.K, self.dist, ideal)

    def pixel_size(self, pixels: npt.ArrayLike) -> FloatArray:
        """``(k,)`` side (m) of the floor square one pixel covers at each of ``pixels``."""
        p = np.asarray(pixels, dtype=np.float64).reshape(-1, 2)
        a = self.to_world(p)
        du = self.to_world(p + np.array([1.0, 0.0])) - a
        dv = self.to_world(p + np.array([0.0, 1.0])) - a
        return np.sqrt(np.abs(du[:, 0] * dv[:, 1] - du[:, 1] * dv[:, 0]))

    def residuals(self, image_points: npt.ArrayLike, world_points: npt.ArrayLike) -> FloatArray:
        """``(k,)`` distances (m) between the world points and their image points mapped back."""
        w = np.asarray(world_points, dtype=np.float64).reshape(-1, 2)
        return np.asarray(np.hypot(*(self.to_world(image_points) - w).T))

    def to_dict(self, image_points: npt.ArrayLike, world_points: npt.ArrayLike) -> dict[str, Any]:
        """The calibration file's content (plain data for YAML)."""
        out: dict[str, Any] = {
            "image_points": np.round(np.asarray(image_points, dtype=float), 4).tolist(),
            "world_points": np.round(np.asarray(world_points, dtype=float), 6).tolist(),
        }
        if self.K is not None:
            out["camera_matrix"] = self.K.tolist()
        if self.dist is not None:
            out["distortion"] = self.dist.tolist()
        if self.resolution is not None:
            out["resolution"] = list(self.resolution)
        return out
