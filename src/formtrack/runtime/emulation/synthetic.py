"""The synthetic overhead camera: frames rendered from the emulated robots' true poses.

What the paper's camera sees: a black floor and, on each robot, two white discs, the rear one
(0.06 m) at the axle midpoint (x, y) and the front one (0.04 m) at alpha, l ahead. Frames are
rendered through a pinhole camera at a given height, optionally tilted (perspective) and with
OpenCV's lens distortion, at a given resolution and rate; discs are anti-aliased (each pixel's
coverage from its distance to the disc's edge on the floor), then optionally blurred, scaled by
an exposure gain (white saturates at 255) and given Gaussian sensor noise.

Every pixel's floor point is computed once, so a frame costs a copy of the background plus a
small patch per mark.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from formtrack._types import BoolArray, FloatArray
from formtrack.runtime.camera.calibration import Calibration, apply_homography, cv2_module, distort
from formtrack.runtime.clock import Clock, FramePacer
from formtrack.runtime.emulation.world import World
from formtrack.runtime.interfaces import Frame, UInt8Array

FLOOR, WHITE = 15.0, 230.0  # grey levels of the black floor and the white marks


@dataclass(frozen=True, eq=False)
class CameraGeometry:
    """A pinhole camera above the floor.

    Parameters
    ----------
    resolution : ``(width, height)`` in pixels
    K : (3, 3) camera matrix
    H : (3, 3) homography from the floor (m) to ideal image pixels
    dist : OpenCV distortion coefficients or None
    """

    resolution: tuple[int, int]
    K: FloatArray
    H: FloatArray
    dist: FloatArray | None = None

    @classmethod
    def overhead(
        cls,
        view: npt.ArrayLike,
        resolution: tuple[int, int] = (1024, 768),
        height: float = 2.5,
        tilt_deg: float = 0.0,
        distortion: npt.ArrayLike | None = None,
    ) -> CameraGeometry:
        """A camera ``height`` m above the centre of ``view`` ``[[xmin, ymin], [xmax, ymax]]``,
        zoomed so the view fills the image, its axis tilted by ``tilt_deg`` about the image's
        horizontal axis (the view then becomes a trapezoid)."""
        (x0, y0), (x1, y1) = np.asarray(view, dtype=np.float64)
        w, h = resolution
        f = height / max((x1 - x0) / w, (y1 - y0) / h)
        K = np.array([[f, 0.0, w / 2], [0.0, f, h / 2], [0.0, 0.0, 1.0]])
        a = math.radians(tilt_deg)
        tilt = np.array([[1, 0, 0], [0, math.cos(a), -math.sin(a)], [0, math.sin(a), math.cos(a)]])
        R = tilt @ np.diag([1.0, -1.0, -1.0])  # looking down: image v grows towards -y
        axis = R.T @ np.array([0.0, 0.0, 1.0])
        C = np.array([(x0 + x1) / 2, (y0 + y1) / 2, 0.0]) - height / -axis[2] * axis
        H = K @ np.column_stack([R[:, 0], R[:, 1], -R @ C])
        d = None if distortion is None else np.asarray(distortion, dtype=np.float64)
        return cls((w, h), K, H / H[2, 2], d)

    def calibration(self) -> Calibration:
        """The exact calibration of this camera."""
        return Calibration(
            self.H, self.K if self.dist is not None else None, self.dist, self.resolution
        )

    def calibration_points(self, per_side: int = 4) -> tuple[FloatArray, FloatArray]:
        """``(image_points, world_points)`` of a grid of floor marks inside the image."""
        w, h = self.resolution
        g = np.linspace(0.1, 0.9, per_side)
        ideal = np.array([[a * w, b * h] for b in g for a in g])
        world = apply_homography(np.asarray(np.linalg.inv(self.H), np.float64), ideal)
        return self.to_image(world), world

    def to_image(self, world: npt.ArrayLike) -> FloatArray:
        """Floor points ``(k, 2)`` to recorded pixels."""
        ideal = apply_homography(self.H, world)
        return ideal if self.dist is None else distort(self.K, self.dist, ideal)

    def floor_maps(self) -> tuple[FloatArray, FloatArray]:
        """Each pixel centre's floor point: two ``(h, w)`` float32 maps (m)."""
        w, h = self.resolution
        u, v = np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64))
        pix = np.stack([u.ravel(), v.ravel()], axis=-1)
        if self.dist is not None:
            cv2 = cv2_module()
            pix = cv2.undistortPoints(pix.reshape(-1, 1, 2), self.K, self.dist, P=self.K)
            pix = np.asarray(pix, dtype=np.float64).reshape(-1, 2)
        world = apply_homography(np.asarray(np.linalg.inv(self.H), np.float64), pix)
        return (
            world[:, 0].reshape(h, w).astype(np.float32),
            world[:, 1].reshape(h, w).astype(np.float32),
        )


class SyntheticCamera:
    """Frames of the world's robots at ``fps``, paced by clock deadlines.

    Parameters
    ----------
    world : the emulated robots (true poses)
    clock : the run's clock
    geometry : the camera's optics and placement
    fps : frame rate (Hz)
    offset : l, the distance of the front mark ahead of the rear one (m)
    rear_diameter, front_diameter : the marks (m)
    blur : Gaussian blur of the optics (pixels, standard deviation; 0 = sharp)
    noise : sensor noise (grey levels, standard deviation)
    exposure : gain on the light (1: marks at grey 230 on a floor at 15)
    seed : seed of the noise
    hidden : function of the run time (s) giving the ``(n,)`` mask of robots the camera
        cannot see (occlusions), or None
    events : ``(run time, action)`` pairs, each action called before the first frame at or
        after its time (emulated faults such as an unplugged link)
    t0 : clock time of frame 0 (default: the first frame's)

    Attributes
    ----------
    truth : (n, 3) the true poses filmed in the last frame read (NaN before the first)
    """

    def __init__(
        self,
        world: World,
        clock: Clock,
        geometry: CameraGeometry,
        fps: float,
        *,
        offset: float,
        rear_diameter: float = 0.06,
        front_diameter: float = 0.04,
        blur: float = 0.7,
        noise: float = 1.5,
        exposure: float = 1.0,
        seed: int = 0,
        hidden: Callable[[float], BoolArray] | None = None,
        events: list[tuple[float, Callable[[], None]]] | None = None,
        t0: float | None = None,
    ) -> None:
        self.world, self.clock, self.geometry, self.fps = world, clock, geometry, fps
        self.offset = offset
        self.radii = (rear_diameter / 2, front_diameter / 2)
        self.blur, self.noise, self.exposure = blur, noise, exposure
        self.hidden = hidden
        self.events = sorted(events or [], key=lambda e: e[0])
        self.pacer = FramePacer(clock, fps, t0)
        self._rng = np.random.default_rng(seed)
        self._X, self._Y = geometry.floor_maps()
        dXu, dXv = np.gradient(self._X, axis=1), np.gradient(self._X, axis=0)
        dYu, dYv = np.gradient(self._Y, axis=1), np.gradient(self._Y, axis=0)
        self._S = np.sqrt(np.abs(dXu * dYv - dXv * dYu)).astype(np.float32)
        self._invS = (1.0 / self._S).astype(np.float32)
        w, h = geometry.resolution
        self._pad = 32 if noise > 0 else 0
        shape = (2 if noise > 0 else 1, h + self._pad, w + self._pad)
        noise_bank = (
            self._rng.normal(0.0, noise, shape).astype(np.float32)
            if noise > 0
            else np.zeros(shape, np.float32)
        )
        self._noise = noise_bank
        self._base = np.clip(exposure * FLOOR + noise_bank, 0, 255).astype(np.uint8)
        self.truth: FloatArray = np.full((world.n_robots, 3), np.nan)

    @property
    def calibration(self) -> Calibration:
        """The camera's exact calibration."""
        return self.geometry.calibration()

    def read(self, out: UInt8Array | None = None) -> Frame:
        """Wait for the next frame time, then film the world as it is then (into ``out``,
        an ``(h, w)`` uint8 buffer, if given)."""
        k, t = self.pacer.wait()
        while self.events and self.events[0][0] <= t - self.pacer.t0:
            self.events.pop(0)[1]()
        poses = self.world.poses_at(t)
        self.truth = poses
        visible = np.ones(poses.shape[0], dtype=bool)
        if self.hidden is not None:
            visible = ~self.hidden(t - self.pacer.t0)
        return Frame(t, self.render(poses, visible, out), k, self.clock.now())

    def close(self) -> None:
        """Nothing to release."""

    def render(
        self, poses: FloatArray, visible: BoolArray | None = None, out: UInt8Array | None = None
    ) -> UInt8Array:
        """The ``(h, w)`` uint8 frame of robots at ``poses (n, 3)`` (written into ``out`` if
        given)."""
        w, h = self.geometry.resolution
        b = int(self._rng.integers(self._base.shape[0]))
        oy, ox = (int(x) for x in self._rng.integers(0, self._pad + 1, 2))
        background = self._base[b, oy : oy + h, ox : ox + w]
        img: UInt8Array = background.copy() if out is None else out
        if out is not None:
            np.copyto(img, background)
        noise = self._noise[b, oy : oy + h, ox : ox + w]
        show = np.ones(poses.shape[0], bool) if visible is None else np.asarray(visible, bool)
        p = poses[show]
        front = p[:, :2] + self.offset * np.stack([np.cos(p[:, 2]), np.sin(p[:, 2])], axis=-1)
        centres = np.concatenate([p[:, :2], front])
        radii = np.repeat(self.radii, p.shape[0])
        pixels = self.geometry.to_image(centres)
        for centre, radius, uv in zip(centres, radii, pixels, strict=True):
            self._draw(img, noise, centre, float(radius), uv)
        return img

    def _draw(
        self,
        img: UInt8Array,
        noise: npt.NDArray[np.float32],
        centre: FloatArray,
        radius: float,
        uv: FloatArray,
    ) -> None:
        w, h = self.geometry.resolution
        u, v = round(uv[0]), round(uv[1])
        if not (0 <= u < w and 0 <= v < h):
            return
        # Half-size: the radius in pixels, 30 % for perspective, plus the blur's reach.
        half = math.ceil(1.3 * radius / float(self._S[v, u]) + 3 + 3 * self.blur)
        v0, v1, u0, u1 = (
            max(v - half, 0),
            min(v + half + 1, h),
            max(u - half, 0),
            min(u + half + 1, w),
        )
        win = np.s_[v0:v1, u0:u1]
        cv2 = cv2_module()
        d = cv2.magnitude(
            self._X[win] - np.float32(centre[0]), self._Y[win] - np.float32(centre[1])
        )
        cover = np.clip((np.float32(radius) - d) * self._invS[win] + np.float32(0.5), 0, 1)
        if self.blur > 0:
            cover = cv2.GaussianBlur(cover, (0, 0), self.blur)
        gain = np.float32(self.exposure * (WHITE - FLOOR))
        level = cover * gain + np.float32(self.exposure * FLOOR) + noise[win]
        np.maximum(img[win], np.clip(level, 0, 255).astype(np.uint8), out=img[win])
