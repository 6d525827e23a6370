"""Robot poses from the two marks of each robot, with identities kept across frames.

Each robot carries a large rear mark at its axle midpoint (x, y) and a small front mark at
alpha, l ahead (Section 6). Per frame:

1. robots seen in the previous frame are looked for in small windows around their marks'
   last pixels (:func:`~formtrack.runtime.camera.marks.measure`): a robot is confirmed when both
   windows hold one whole mark of the right size at the right distance, which gates the
   assignment by construction and costs a few microseconds;
2. if any robot was not confirmed, the whole frame is searched
   (:func:`~formtrack.runtime.camera.marks.find_blobs`), marks are told rear from front by their
   diameter on the floor, paired rear-to-front by distance ~ l (``linear_sum_assignment``),
   and the pairs are assigned to the unconfirmed robots by distance to where each robot was
   last seen, within a gate that grows with the time it has been missing (initially: the
   scenario's initial poses, within ``acquire_gate``);
3. a robot not found is reported missing (a NaN row), never invented.

The tracker's memory is an explicit :class:`TrackState`: ``state, result = tracker.step(state,
image, t)``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from scipy.optimize import linear_sum_assignment
from scipy.spatial.distance import cdist

from formtrack._types import BoolArray, FloatArray, IntArray
from formtrack.runtime.camera.calibration import Calibration
from formtrack.runtime.camera.marks import Measured, find_blobs, measure
from formtrack.runtime.interfaces import UInt8Array
from formtrack.scenario.live import LiveSafetySpec, TrackerSpec

#: Largest speed a robot's marks can move (m/s): the Create's rim-speed limit, the default of
#: ``live.safety.max_wheel_speed``.
MAX_SPEED = LiveSafetySpec().max_wheel_speed
_BIG = 1e9
_SPEC = TrackerSpec()  # the defaults' one home: a scenario's live.tracker
# ufunc reductions: ndarray.all() and friends go through a Python wrapper first
_ALL = np.logical_and.reduce
_ANY = np.logical_or.reduce
_SUM = np.add.reduce
_MIN = np.minimum.reduce
_MAX = np.maximum.reduce
_CELL = 16  # pixels per cell of the pixel-size map
_LABEL_FROM = 20  # robots from which labelling finds the blobs faster than contours


@dataclass(frozen=True)
class TrackerParams:
    """What the tracker knows of the marks.

    Parameters
    ----------
    offset : l, the distance from the rear mark to the front mark (m)
    rear_diameter, front_diameter : the marks' diameters (m)
    threshold : grey level that separates marks from the floor
    pair_tolerance : a rear and a front mark pair when their distance is within this
        fraction of l
    gate : how far beyond its largest possible motion a robot may be found (m)
    acquire_gate : how far from its initial pose a robot may be found at first (m)
    max_step : the motion the tracking windows allow between two frames (m)
    """

    offset: float
    rear_diameter: float = _SPEC.rear_diameter
    front_diameter: float = _SPEC.front_diameter
    threshold: int = _SPEC.threshold
    pair_tolerance: float = _SPEC.pair_tolerance
    gate: float = _SPEC.gate
    acquire_gate: float = _SPEC.acquire_gate
    max_step: float = 0.01


class TrackState(NamedTuple):
    """The tracker's memory.

    Parameters
    ----------
    poses : (n, 3) last known poses (the initial guesses until first seen)
    marks : (n, 2, 2) last pixel centroids of each robot's rear and front mark (NaN: unknown)
    last_seen : (n,) time each robot was last seen (s; -inf: never)
    """

    poses: FloatArray
    marks: FloatArray
    last_seen: FloatArray


class TrackResult(NamedTuple):
    """One frame's output.

    Parameters
    ----------
    poses : (n, 3) ``[x, y, theta]``; NaN rows for robots not seen
    seen : (n,) bool
    detections : (k, 5) marks measured: ``[u, v, x, y, diameter]`` (pixels, m)
    searched : True when the whole frame was searched
    """

    poses: FloatArray
    seen: BoolArray
    detections: FloatArray
    searched: bool


class _Windows(NamedTuple):
    """Robots measured in their tracking windows: ``all_good`` (every robot confirmed),
    ``good (r,)``, rear points ``(r, 2)``, headings ``(r,)``, mark pixels ``(2 r, 2)``,
    detections ``(2 r, 5)``."""

    all_good: bool
    good: BoolArray
    rear: FloatArray
    heading: FloatArray
    uv: FloatArray
    detections: FloatArray


class Tracker:
    """Mark tracker for ``n`` robots seen through ``calibration``."""

    def __init__(self, calibration: Calibration, params: TrackerParams, n: int) -> None:
        self.calibration, self.params, self.n = calibration, params, n
        self.low = max(1, params.threshold // 2)
        self.split = 0.5 * (params.rear_diameter + params.front_diameter)
        self.tolerance = params.pair_tolerance * params.offset
        size_map = self._pixel_size_map()
        # diameter = sqrt(area * 4 / pi) * pixel size: the map holds 4 / pi * pixel size^2
        self._area_map = size_map * size_map * (4 / np.pi)
        self._last_cell = np.array([size_map.shape[1] - 1, size_map.shape[0] - 1], np.intp)
        finest, coarsest = float(size_map.min()), float(size_map.max())
        reach = 1.2 * params.rear_diameter / 2 + params.max_step
        self.half = math.ceil(reach / finest) + 4
        # The search samples every `search_step`-th pixel: the front mark must hold samples
        # with room to spare, and a rough centre that far off must leave the mark inside
        # its measuring window.
        smallest = params.front_diameter / coarsest
        slack = self.half - 1.2 * params.rear_diameter / 2 / finest
        self.search_step = 1
        while self.search_step < 4 and (
            2 * self.search_step * math.sqrt(2) <= smallest / 2 and 2 * self.search_step <= slack
        ):
            self.search_step *= 2
        # The search's windows need no room for motion, only for the rough centre's error:
        # a sampled blob's box centre is within step / 2 (and a little, for the curved edge)
        # of the mark's, and rounding it to a pixel adds 1 / 2.
        rear_px = 1.2 * params.rear_diameter / 2 / finest
        self.search_half = min(self.half, math.ceil(rear_px) + (self.search_step + 1) // 2 + 1)
        self._sizes = (0.5 * params.front_diameter, 1.5 * params.rear_diameter)
        # a rear and a front mark pair at a distance in [l - tolerance, l + tolerance]
        self._pair_distances = (params.offset - self.tolerance, params.offset + self.tolerance)
        # what every frame needs, allocated once
        self._nan_poses = np.full((n, 3), np.nan)
        self._nan_marks = np.full((n, 2, 2), np.nan)
        self._ones = np.ones(n)
        self._everyone = np.ones(n, dtype=bool)
        self._everyone.setflags(write=False)

    def warm_up(self) -> None:
        """Run the search and the windows once on a blank frame, so that the first real frame
        does not pay for OpenCV's, BLAS's and the allocator's first calls."""
        w, h = self.calibration.resolution or (1024, 768)
        blank = np.zeros((h, w), np.uint8)
        find_blobs(blank, self.params.threshold, self.search_step, self.n >= _LABEL_FROM)
        for half in (self.half, self.search_half):
            m = measure(blank, np.array([[w / 2, h / 2], [w / 3, h / 3]]), half, self.low)
        self._detections(m)
        _match(np.array([[0.0, 1.0], [1.0, 0.0]]), 2.0)

    def initial_state(self, poses: FloatArray | None = None) -> TrackState:
        """The state before the first frame: ``poses (n, 3)`` are where robots should be."""
        guess = np.full((self.n, 3), np.nan) if poses is None else np.array(poses, np.float64)
        return TrackState(guess, np.full((self.n, 2, 2), np.nan), np.full(self.n, -np.inf))

    def step(
        self, state: TrackState, image: UInt8Array, t: float
    ) -> tuple[TrackState, TrackResult]:
        """Find the robots in ``image`` taken at time ``t`` (s)."""
        n = self.n
        everyone = not math.isnan(_SUM(state.marks.reshape(-1)))  # every robot's marks known
        win = self._windows(image, state.marks.reshape(-1, 2)) if everyone else None
        if win is not None and win.all_good:  # the steady state: all confirmed in windows
            poses = np.empty((n, 3))
            poses[:, :2] = win.rear
            # every robot was found in the last frame: its heading there is known
            poses[:, 2] = _unwrap(win.heading, state.poses[:, 2])
            new = TrackState(poses.copy(), win.uv.reshape(n, 2, 2), self._ones * t)
            return new, TrackResult(poses, self._everyone, win.detections, False)
        poses = self._nan_poses.copy()
        marks = self._nan_marks.copy()
        found = np.zeros(n, dtype=bool)
        detections: list[FloatArray] = []
        known = ~np.isnan(state.marks[:, 0, 0])
        if everyone or _ANY(known):
            rows = known.nonzero()[0]
            if win is None:
                win = self._windows(image, state.marks[rows].reshape(-1, 2))
            good = win.good
            hit = rows[good]
            poses[hit, :2] = win.rear[good]
            poses[hit, 2] = win.heading[good]
            marks[hit] = win.uv.reshape(-1, 2, 2)[good]
            found[hit] = True
            detections.append(win.detections)
        searched = not _ALL(found)
        if searched:
            self._search(state, image, t, poses, marks, found, detections)
        poses[:, 2] = _continuous(poses[:, 2], state.poses[:, 2])  # NaN rows stay NaN
        new = TrackState(
            np.where(found[:, None], poses, state.poses),
            marks,
            np.where(found, t, state.last_seen),
        )
        det = detections[0] if len(detections) == 1 else np.concatenate(detections)
        return new, TrackResult(poses, found, det, searched)

    def _windows(self, image: UInt8Array, centres: FloatArray) -> _Windows:
        """Measure each robot's [rear, front] marks in windows at ``centres (2 r, 2)``."""
        m = measure(image, centres, self.half, self.low)
        det = self._detections(m)
        rear, front = det[0::2], det[1::2]
        delta = front[:, 2:4] - rear[:, 2:4]
        dist = np.hypot(delta[:, 0], delta[:, 1])
        split, (near, far) = self.split, self._pair_distances
        # Whole marks of the right sizes at the right distance: first for all robots at once
        # (a few reductions), robot by robot only when one of them fails.
        all_good = bool(
            _ALL(m.ok)
            and _MIN(rear[:, 4]) > split
            and _MAX(front[:, 4]) < split
            and _MIN(dist) >= near
            and _MAX(dist) <= far
        )
        if all_good:
            good = self._everyone[: dist.shape[0]]
        else:
            ok = m.ok.reshape(-1, 2)
            good = ok[:, 0] & ok[:, 1] & (rear[:, 4] > split) & (front[:, 4] < split)
            good &= (dist >= near) & (dist <= far)
        heading = np.arctan2(delta[:, 1], delta[:, 0])
        return _Windows(all_good, good, rear[:, 2:4], heading, m.uv, det)

    # ------------------------------------------------------------------ the whole-frame search

    def _search(
        self,
        state: TrackState,
        image: UInt8Array,
        t: float,
        poses: FloatArray,
        marks: FloatArray,
        found: BoolArray,
        detections: list[FloatArray],
    ) -> None:
        p = self.params
        centres = find_blobs(image, p.threshold, self.search_step, self.n >= _LABEL_FROM)
        m = measure(image, centres, self.search_half, self.low)
        det = self._detections(m)
        small, large = self._sizes
        keep = m.ok & (det[:, 4] > small) & (det[:, 4] < large)
        if _ANY(found):  # marks of the robots already confirmed are theirs
            keep &= cdist(m.uv, marks[found].reshape(-1, 2)).min(axis=1) > 2.0
        det = det[keep]
        detections.append(det)
        is_rear = det[:, 4] > self.split
        rear, front = det[is_rear], det[~is_rear]
        if rear.shape[0] == 0 or front.shape[0] == 0:
            return
        ri, fi = _match(np.abs(cdist(rear[:, 2:4], front[:, 2:4]) - p.offset), self.tolerance)
        if ri.size == 0:
            return
        rear, front = rear[ri], front[fi]
        d = front[:, 2:4] - rear[:, 2:4]
        cand = np.empty((ri.size, 3))
        cand[:, :2], cand[:, 2] = rear[:, 2:4], np.arctan2(d[:, 1], d[:, 0])
        todo = (~found).nonzero()[0]
        fresh = todo[np.isnan(state.poses[todo, 0])]
        if fresh.size:  # no idea where these robots are: number them left to right
            ci = np.argsort(cand[:, 0], kind="stable")[: fresh.size]
            rows = fresh[: ci.size]
        else:
            since = t - state.last_seen[todo]
            gate = np.where(np.isfinite(since), p.gate + MAX_SPEED * since, p.acquire_gate)
            # too far, or never seen (a NaN pose) is no match
            ti, ci = _match(cdist(state.poses[todo, :2], cand[:, :2]), gate[:, None])
            rows = todo[ti]
        poses[rows] = cand[ci]
        marks[rows, 0], marks[rows, 1] = rear[ci, :2], front[ci, :2]
        found[rows] = True

    def _detections(self, m: Measured) -> FloatArray:
        """``(k, 5)`` rows ``[u, v, x, y, diameter]`` of the marks ``m`` measured (pixels, m):
        floor points and diameters of marks at pixels inside the image (as :func:`measure`
        gives them)."""
        uv = m.uv
        det = np.empty((uv.shape[0], 5))
        if uv.shape[0] == 0:
            return det
        det[:, :2] = uv
        det[:, 2:4] = self.calibration.to_world(uv)
        cell = (uv * (1 / _CELL)).astype(np.intp)
        np.minimum(cell, self._last_cell, out=cell)  # frames larger than the calibration's
        np.sqrt(m.area * self._area_map[cell[:, 1], cell[:, 0]], out=det[:, 4])
        return det

    def _pixel_size_map(self) -> FloatArray:
        """Floor size of a pixel (m) on a grid of ``_CELL``-pixel cells over the image."""
        w, h = self.calibration.resolution or (1024, 768)
        u, v = np.meshgrid(np.arange(0, w + _CELL, _CELL), np.arange(0, h + _CELL, _CELL))
        pts = np.column_stack([u.ravel() + _CELL / 2, v.ravel() + _CELL / 2]).astype(float)
        return self.calibration.pixel_size(pts).reshape(u.shape)


def _match(cost: FloatArray, limit: FloatArray | float) -> tuple[IntArray, IntArray]:
    """Rows and columns ``(i, j)`` of the admissible entries (``cost <= limit``; NaN is not)
    paired one-to-one: as many pairs as possible, then the smallest total cost
    (``linear_sum_assignment``). When no row or column has two admissible entries, the
    pairs are those entries and the assignment is not solved."""
    ok = cost <= limit
    i, j = ok.nonzero()
    rows, cols = i.tolist(), j.tolist()  # (a set of a few ints costs less than reductions)
    if len(set(rows)) == len(rows) == len(set(cols)):
        return i, j
    ri, ci = linear_sum_assignment(np.where(ok, cost, _BIG))
    hit = ok[ri, ci]
    return ri[hit], ci[hit]


def _unwrap(theta: FloatArray, previous: FloatArray) -> FloatArray:
    """``theta`` shifted by whole turns to be within pi of ``previous`` (finite)."""
    return np.asarray(previous + np.mod(theta - previous + np.pi, 2 * np.pi) - np.pi)


def _continuous(theta: FloatArray, previous: FloatArray) -> FloatArray:
    """``theta`` shifted by whole turns to be within pi of ``previous`` (where known)."""
    prev = np.where(np.isfinite(previous), previous, theta)
    return np.asarray(prev + np.mod(theta - prev + np.pi, 2 * np.pi) - np.pi)
