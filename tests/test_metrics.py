"""The smallest inter-robot distance of a record without the engine's own (over output rows)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.distance import pdist

from formtrack._types import Trajectory
from formtrack.metrics import compute_metrics


def record(positions: np.ndarray, metadata: dict[str, float] | None = None) -> Trajectory:
    T, n, _ = positions.shape
    t = np.linspace(0.0, 2.0, T)
    zeros = np.zeros((T, 2))
    e = np.zeros((T, n, 2))
    return Trajectory(t, zeros, zeros, positions, positions, e, e, None, metadata=metadata or {})


@pytest.mark.parametrize("n", [2, 30, 64, 65, 400])  # pair by pair up to 64, k-d tree above
def test_min_distance_over_the_rows_equals_brute_force(n: int) -> None:
    rng = np.random.default_rng(n)
    p = rng.uniform(-3.0, 3.0, (6, n, 2))
    p[4, n // 2] = p[4, 0] + [1e-4, -2e-4]  # the closest pair, at one row only
    want = min(pdist(row).min() for row in p)
    assert want == pytest.approx(np.hypot(1e-4, 2e-4), rel=1e-9)
    got = compute_metrics(record(p)).extra["min_inter_robot_distance"]
    assert got == pytest.approx(want, rel=1e-12)


def test_the_engines_own_distance_is_used_when_it_has_one() -> None:
    p = np.zeros((3, 2, 2))  # two robots on top of each other at every output row
    got = compute_metrics(record(p, {"min_inter_robot_distance": 0.7}))
    assert got.extra["min_inter_robot_distance"] == 0.7
    assert compute_metrics(record(p)).extra["min_inter_robot_distance"] == 0.0
