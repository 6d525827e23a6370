"""Robot poses from the two marks of each robot, with identities kept across frames.

Each robot carries a large rear mark at its axle midpoint (x, y) and a small front mark at
alpha, l ahead (Section 6). Per frame:

1. robots seen in the previous frame are looked for in small windows around their marks'
   last pixels (:func:`~formtrack.runtime.marks.measure`): a robot is confirmed when both
   windows hold one whole mark of the right size at the right distance, which gates the
   assignment by construction and costs a few microseconds;
2. if any robot was not confirmed, the whole frame is searched
   (:func:`~formtrack.runtime.marks.find_blobs`), marks are told rear from front by their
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

import numpy as np
from scipy.optimize import linear_sum_assignment

from formtrack._types import BoolArray, FloatArray
from formtrack.runtime.calibration import Calibration
from formtrack.runtime.interfaces import UInt8Array
from formtrack.runtime.marks import find_blobs, measure

#: Largest speed a robot's marks can move (m/s): the Create's 0.5 m/s.
MAX_SPEED = 0.5
_BIG = 1e9
_CELL = 16  # pixels per cell of the pixel-size map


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
    rear_diameter: float = 0.06
    front_diameter: float = 0.04
    threshold: int = 100
    pair_tolerance: float = 0.3
    gate: float = 0.05
    acquire_gate: float = 0.3
    max_step: float = 0.01


@dataclass(frozen=True, eq=False)
class TrackState:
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


@dataclass(frozen=True, eq=False)
class TrackResult:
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


class Tracker:
    """Mark tracker for ``n`` robots seen through ``calibration``."""

    def __init__(self, calibration: Calibration, params: TrackerParams, n: int) -> None:
        self.calibration, self.params, self.n = calibration, params, n
        self.low = max(1, params.threshold // 2)
        self.split = 0.5 * (params.rear_diameter + params.front_diameter)
        self.tolerance = params.pair_tolerance * params.offset
        self._size_map = self._pixel_size_map()
        reach = 1.2 * params.rear_diameter / 2 + params.max_step
        self.half = math.ceil(reach / float(self._size_map.min())) + 4

    def initial_state(self, poses: FloatArray | None = None) -> TrackState:
        """The state before the first frame: ``poses (n, 3)`` are where robots should be."""
        guess = np.full((self.n, 3), np.nan) if poses is None else np.array(poses, np.float64)
        return TrackState(guess, np.full((self.n, 2, 2), np.nan), np.full(self.n, -np.inf))

    def step(
        self, state: TrackState, image: UInt8Array, t: float
    ) -> tuple[TrackState, TrackResult]:
        """Find the robots in ``image`` taken at time ``t`` (s)."""
        poses = np.full((self.n, 3), np.nan)
        marks = np.full((self.n, 2, 2), np.nan)
        found = np.zeros(self.n, dtype=bool)
        detections: list[FloatArray] = []
        known = ~np.isnan(state.marks[:, 0, 0])
        if known.any():
            rows = np.flatnonzero(known)
            m = measure(image, state.marks[rows].reshape(-1, 2), self.half, self.low)
            xy, diam = self._world(m.uv, m.area)
            detections.append(np.column_stack([m.uv, xy, diam]))
            d = diam.reshape(-1, 2)
            ok = m.ok.reshape(-1, 2)
            delta = xy[1::2] - xy[0::2]
            dist = np.hypot(delta[:, 0], delta[:, 1])
            good = (
                ok[:, 0]
                & ok[:, 1]
                & (d[:, 0] > self.split)
                & (d[:, 1] < self.split)
                & (np.abs(dist - self.params.offset) <= self.tolerance)
            )
            hit = rows[good]
            poses[hit, :2] = xy[0::2][good]
            poses[hit, 2] = np.arctan2(delta[good, 1], delta[good, 0])
            marks[hit] = m.uv.reshape(-1, 2, 2)[good]
            found[hit] = True
        searched = not found.all()
        if searched:
            self._search(state, image, t, poses, marks, found, detections)
            poses[found, 2] = _continuous(poses[found, 2], state.poses[found, 2])
            new = TrackState(
                np.where(found[:, None], poses, state.poses),
                marks,
                np.where(found, t, state.last_seen),
            )
        else:
            poses[:, 2] = _continuous(poses[:, 2], state.poses[:, 2])
            new = TrackState(poses.copy(), marks, np.full(self.n, float(t)))
        det = detections[0] if len(detections) == 1 else np.concatenate(detections)
        return new, TrackResult(poses, found, det, searched)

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
        centres = find_blobs(image, p.threshold)
        m = measure(image, centres, self.half, self.low)
        xy, diam = self._world(m.uv, m.area)
        keep = m.ok & (diam > 0.5 * p.front_diameter) & (diam < 1.5 * p.rear_diameter)
        if found.any():  # marks of the robots already confirmed are theirs
            taken = marks[found].reshape(-1, 2)
            near = np.hypot(*(m.uv[:, None, :] - taken[None, :, :]).transpose(2, 0, 1))
            keep &= near.min(axis=1) > 2.0
        uv, xy, diam = m.uv[keep], xy[keep], diam[keep]
        detections.append(np.column_stack([uv, xy, diam]))
        rear, front = np.flatnonzero(diam > self.split), np.flatnonzero(diam <= self.split)
        if rear.size == 0 or front.size == 0:
            return
        dist = np.hypot(*(xy[rear][:, None, :] - xy[front][None, :, :]).transpose(2, 0, 1))
        cost = np.abs(dist - p.offset)
        cost = np.where(cost <= p.pair_tolerance * p.offset, cost, _BIG)
        ri, fi = linear_sum_assignment(cost)
        paired = cost[ri, fi] < _BIG
        ri, fi = rear[ri[paired]], front[fi[paired]]
        if ri.size == 0:
            return
        cand = _pose(np.stack([xy[ri], xy[fi]], axis=1))
        todo = np.flatnonzero(~found)
        fresh = todo[np.isnan(state.poses[todo, 0])]
        if fresh.size:  # no idea where these robots are: number them left to right
            order = np.argsort(cand[:, 0], kind="stable")[: fresh.size]
            poses[fresh[: order.size]] = cand[order]
            marks[fresh[: order.size]] = np.stack([uv[ri[order]], uv[fi[order]]], axis=1)
            found[fresh[: order.size]] = True
            return
        last = state.poses[todo]
        since = t - state.last_seen[todo]
        gate = np.where(np.isfinite(since), p.gate + MAX_SPEED * since, p.acquire_gate)
        dist = np.hypot(*(last[:, None, :2] - cand[None, :, :2]).transpose(2, 0, 1))
        dist = np.where(np.isfinite(dist), dist, _BIG)
        cost = np.where(dist <= gate[:, None], dist, _BIG)
        ti, ci = linear_sum_assignment(cost)
        hit = cost[ti, ci] < _BIG
        rows = todo[ti[hit]]
        poses[rows] = cand[ci[hit]]
        marks[rows] = np.stack([uv[ri[ci[hit]]], uv[fi[ci[hit]]]], axis=1)
        found[rows] = True

    def _world(self, uv: FloatArray, area: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Floor points ``(k, 2)`` and diameters ``(k,)`` (m) of marks at pixels ``uv``."""
        if uv.shape[0] == 0:
            return np.zeros((0, 2)), np.zeros(0)
        xy = self.calibration.to_world(uv)
        cell = np.clip((uv * (1 / _CELL)).astype(np.intp), 0, None)
        rows = np.minimum(cell[:, 1], self._size_map.shape[0] - 1)
        cols = np.minimum(cell[:, 0], self._size_map.shape[1] - 1)
        return xy, np.sqrt(area * (4 / np.pi)) * self._size_map[rows, cols]

    def _pixel_size_map(self) -> FloatArray:
        """Floor size of a pixel (m) on a grid of ``_CELL``-pixel cells over the image."""
        w, h = self.calibration.resolution or (1024, 768)
        u, v = np.meshgrid(np.arange(0, w + _CELL, _CELL), np.arange(0, h + _CELL, _CELL))
        pts = np.column_stack([u.ravel() + _CELL / 2, v.ravel() + _CELL / 2]).astype(float)
        return self.calibration.pixel_size(pts).reshape(u.shape)


def _pose(pairs: FloatArray) -> FloatArray:
    """``(k, 3)`` poses from ``(k, 2, 2)`` [rear, front] floor points."""
    d = pairs[:, 1] - pairs[:, 0]
    return np.column_stack([pairs[:, 0], np.arctan2(d[:, 1], d[:, 0])])


def _continuous(theta: FloatArray, previous: FloatArray) -> FloatArray:
    """``theta`` shifted by whole turns to be within pi of ``previous`` (where known)."""
    prev = np.where(np.isfinite(previous), previous, theta)
    return np.asarray(prev + np.mod(theta - prev + np.pi, 2 * np.pi) - np.pi)
