"""Per-robot metrics at every scale (issue 10, item 4): never an empty list.

Up to :data:`~formtrack.workflows.runs.PER_ROBOT_JSON_MAX_N` robots they stay in
``metrics.json``; above, they go to ``metrics_per_robot.csv`` and ``metrics.json`` says so.
"""

from __future__ import annotations

import csv
import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from formtrack.scenario import parse_scenario
from formtrack.sim.compiled import engine as compiled
from formtrack.workflows import runs
from formtrack.workflows.runs import PER_ROBOT_FILE, run_metrics, write_per_robot

needs_numba = pytest.mark.skipif(not compiled.available(), reason="numba is not installed")


def _fleet(n: int, t_final: float = 0.08) -> dict[str, Any]:
    return {
        "name": "fleet",
        "robots": {"model": "point", "count": n,
                   "layout": {"origin": [-0.5 * (n - 1), 0.0], "spacing": [0.5, 0.0]}},
        "formation": {"repeat": [-0.5, 0.0]},
        "path": {"type": "circle", "center": [0.0, 6.0], "radius": 5.0, "omega": 0.2,
                 "phase": -1.5707963267948966},
        "control": {"law": "gamma1", "k": 1.3, "km": 0.7},
        "simulation": {"mode": "sampled", "t_final": t_final, "dt": 0.008},
    }  # fmt: skip


@pytest.mark.parametrize(("n", "side"), [(3, False), (10_000, False), (10_001, True)])
def test_side_file_above_the_threshold_only(tmp_path: Path, n: int, side: bool) -> None:
    amp = (np.arange(n) * 0.37 + 0.1).tolist()
    rms = (np.arange(n) * 1e-3 + 1 / 3).tolist()
    info = {"e_tilde": 0.5, "steady_state_amplitude": amp, "rms_error": rms, "n_robots": n}
    out = write_per_robot(info, tmp_path)
    assert (tmp_path / PER_ROBOT_FILE).exists() == side
    if not side:
        assert out == info
        return
    assert out["per_robot"] == PER_ROBOT_FILE
    assert "steady_state_amplitude" not in out and "rms_error" not in out
    with (tmp_path / PER_ROBOT_FILE).open() as fh:
        rows = list(csv.reader(fh))
    assert rows[0] == ["robot", "steady_state_amplitude", "rms_error"]
    assert len(rows) == n + 1
    assert [int(r[0]) for r in rows[1:4]] == [1, 2, 3]
    assert [float(r[1]) for r in rows[1:]] == amp  # exact round trip
    assert [float(r[2]) for r in rows[1:]] == rms


@needs_numba
def test_metrics_only_writes_the_side_file(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(runs, "PER_ROBOT_JSON_MAX_N", 40)
    scenario = parse_scenario(_fleet(70))
    result = run_metrics(scenario, tmp_path / "run")
    info = json.loads((tmp_path / "run" / "metrics.json").read_text())
    assert info["per_robot"] == PER_ROBOT_FILE
    assert "steady_state_amplitude" not in info
    with (tmp_path / "run" / PER_ROBOT_FILE).open() as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == 70
    amps = [float(r["steady_state_amplitude"]) for r in rows]
    assert amps == result.metrics.steady_state_amplitude
    assert max(amps) == info["steady_state_amplitude_max"]
    assert all(float(r["rms_error"]) >= 0 for r in rows)


@needs_numba
def test_per_robot_metrics_beyond_the_old_engine_limit(tmp_path: Path) -> None:
    """Above the former PER_ROBOT_MAX_N (10^5) the lists were empty."""
    n = 100_003
    result = run_metrics(parse_scenario(_fleet(n, t_final=0.016)), tmp_path / "run")
    assert len(result.metrics.steady_state_amplitude) == n
    assert len(result.metrics.rms_error) == n
    with (tmp_path / "run" / PER_ROBOT_FILE).open() as fh:
        assert sum(1 for _ in fh) == n + 1
    info = json.loads((tmp_path / "run" / "metrics.json").read_text())
    assert info["per_robot"] == PER_ROBOT_FILE
    assert max(result.metrics.steady_state_amplitude) == info["steady_state_amplitude_max"]
