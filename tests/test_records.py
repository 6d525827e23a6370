"""trajectory.csv round trips: 17 significant digits give the doubles back exactly."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from formtrack.scenario import load_preset
from formtrack.sim import simulate
from formtrack.workflows.records import (
    read_trajectory_csv,
    trajectory_columns,
    write_trajectory_csv,
)


@pytest.mark.parametrize("preset", ["paper-fig5b", "paper-exp4-sampled"])
def test_round_trip_is_exact(tmp_path: Path, preset: str) -> None:
    s = load_preset(preset)
    s = s.model_copy(update={"simulation": s.simulation.model_copy(update={"t_final": 2.0})})
    traj = simulate(s)
    f = tmp_path / "trajectory.csv"
    write_trajectory_csv(traj, f)
    back = read_trajectory_csv(f)
    for name in ("t", "reference", "states", "outputs", "commands", "errors"):
        np.testing.assert_array_equal(getattr(back, name), getattr(traj, name), err_msg=name)
    if traj.states.shape[-1] == 3:
        np.testing.assert_array_equal(back.extras["wheels"], traj.extras["wheels"])
    header = f.read_text().splitlines()[0].split(",")
    assert header == trajectory_columns(3, unicycle=traj.states.shape[-1] == 3)


def test_unicycle_columns_follow_the_contract() -> None:
    cols = trajectory_columns(2, unicycle=True)
    assert cols[:11] == ["t", "mx", "my", "x1", "y1", "ex1", "ey1", "x2", "y2", "ex2", "ey2"]
    assert cols[11:18] == ["theta1", "p1", "q1", "v1", "w1", "wr1", "wl1"]
