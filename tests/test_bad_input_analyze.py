"""``formtrack analyze`` at the edges (issue 10, item 10).

The stable-dt bisection never runs down to dt = 0, gains and paths beyond the float range
are refused in one line before any work, and ``--plot`` never overwrites a folder silently.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml
from hypothesis import given, settings
from hypothesis import strategies as st

from formtrack.analysis import analyze, max_stable_dt, max_stable_dt_bisection
from formtrack.cli import main
from formtrack.formation import Formation
from formtrack.laws import Law
from formtrack.scenario import parse_scenario

OFFSETS = np.array([[0.5, -0.3], [-0.4, 0.7], [0.9, 0.2]])
BASE: dict[str, Any] = {
    "robots": {"model": "point", "initial": [[1.9, -2.2], [-1.3, 0.4], [2.6, 1.7], [-0.8, -1.5]]},
    "formation": {"offsets": OFFSETS.tolist()},
    "path": {"type": "circle", "center": [2.1, -0.7], "radius": 1.3, "omega": 0.37},
    "control": {"law": "gamma2", "velocities": "approximate", "k": 1.7, "km": 0.6, "tau": 0.3},
    "simulation": {"t_final": 20.0},
}


def _write(tmp_path: Path, **sections: dict[str, Any]) -> Path:
    d = json.loads(json.dumps(BASE))
    for key, value in sections.items():
        d[key] = value if key in ("robots", "formation", "path") else {**d[key], **value}
    f = tmp_path / "s.yaml"
    f.write_text(yaml.safe_dump(d))
    return f


# --- the bisection ---------------------------------------------------------------------------


@pytest.mark.parametrize(
    "law",
    [
        Law("gamma1", "exact", 1e17, 1.0),  # was: ValueError: dt must be > 0
        Law("gamma1", "approximate", 1.3, 0.7, 1e20),  # the filter mode rounds to 1
        Law("gamma2", "approximate", 1e9, 1e-9, 1e9),
        Law("gamma2", "exact", 2.3e-9, 4.1e8),
        Law("none", "exact", 0.45, 6.5e15),
    ],
    ids=lambda lw: f"{lw.label}-k{lw.k:g}-km{lw.km:g}",
)
def test_bisection_finds_the_closed_form_for_extreme_gains(law: Law) -> None:
    formation = Formation.chain(OFFSETS)
    found = max_stable_dt_bisection(formation, law)
    assert found > 0
    assert found == pytest.approx(max_stable_dt(formation, law), rel=1e-6)


@settings(max_examples=40, deadline=None)
@given(
    log_k=st.floats(-9, 9),
    log_km=st.floats(-9, 9),
    log_tau=st.floats(-9, 9),
    name=st.sampled_from(["gamma1", "gamma2"]),
    approximate=st.booleans(),
)
def test_bisection_agrees_with_the_closed_form_over_the_allowed_gains(
    log_k: float, log_km: float, log_tau: float, name: str, approximate: bool
) -> None:
    law = Law(
        name,
        "approximate" if approximate else "exact",
        10**log_k,
        10**log_km,
        10**log_tau if approximate else None,
    )
    formation = Formation.chain(OFFSETS[:2])
    found = max_stable_dt_bisection(formation, law)
    assert found == pytest.approx(max_stable_dt(formation, law), rel=1e-4)


# --- analyze at the bounds: plain JSON, no traceback -----------------------------------------

CORNERS = [
    {"control": {"k": 1e9, "km": 1e-9, "tau": 1e9}},
    {"control": {"k": 1e-9, "km": 1e9, "tau": 1e-9}},
    {"control": {"law": "gamma1", "velocities": "exact", "k": 1e9, "km": 1e9}},
    {"path": {"type": "circle", "center": [1e6, -1e6], "radius": 1.0, "omega": 3e4}},
    {"path": {"type": "lemniscate", "size": 2.5, "omega": 1e4}},
    {"simulation": {"mode": "sampled", "t_final": 1e-3, "dt": 1e-9}},
]


@pytest.mark.parametrize("sections", CORNERS, ids=range(len(CORNERS)))
def test_analyze_is_plain_json_at_the_bounds(sections: dict[str, Any]) -> None:
    d = json.loads(json.dumps(BASE))
    for key, value in sections.items():
        d[key] = value if key == "path" else {**d[key], **value}
    out = analyze(parse_scenario(d))
    text = json.dumps(out, allow_nan=False)
    assert json.loads(text)["max_stable_dt"] > 0


REFUSED = [
    ({"control": {"k": 1e17}}, "control.k must be <= 1000000000, got 1e+17"),
    ({"control": {"tau": 1e20}}, "control.tau must be <= 1000000000, got 1e+20"),
    ({"control": {"tau": 1e160}}, "control.tau must be <= 1000000000"),
    (
        {"path": {"type": "circle", "center": [0, 0], "radius": 1.0, "omega": 1e155}},
        "path (circle) over [0, 20] s: |dy/dt| reaches 1e+155 m/s at t = 0 s",
    ),
    (
        {"robots": {"model": "point", "count": 10**12, "layout": {"spacing": [0.5, 0]}},
         "formation": {"repeat": [-0.5, 0]}},
        "robots.count must be <= 2000000, got 1000000000000",
    ),
]  # fmt: skip


@pytest.mark.parametrize(("sections", "message"), REFUSED)
def test_analyze_refuses_beyond_the_bounds_in_one_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], sections: dict[str, Any], message: str
) -> None:
    assert main(["analyze", str(_write(tmp_path, **sections)), "--json"]) == 2
    captured = capsys.readouterr()
    assert captured.out == ""
    assert captured.err.count("\n") == 1
    assert message in captured.err


# --- --plot: refused before the work, never a silent overwrite -------------------------------


def test_plot_into_a_non_empty_folder_needs_force(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    scenario = _write(tmp_path)
    plots = tmp_path / "plots"
    plots.mkdir()
    (plots / "notes.txt").write_text("mine")
    (plots / "bode.png").write_bytes(b"old")
    assert main(["analyze", str(scenario), "--plot", str(plots)]) == 2
    captured = capsys.readouterr()
    assert "folder exists and is not empty; pass --force" in captured.err
    assert captured.err.count("\n") == 1 and captured.out == ""
    assert (plots / "bode.png").read_bytes() == b"old"
    assert main(["analyze", str(scenario), "--plot", str(plots), "--force"]) == 0
    names = sorted(p.name for p in plots.iterdir())
    assert names == ["bode.png", "notes.txt", "stability_map.png", "string_stability.png"]
    assert (plots / "bode.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert (plots / "notes.txt").read_text() == "mine"


@pytest.mark.parametrize("where", ["parent-is-a-file", "read-only"])
def test_unwritable_plot_folder_is_refused_before_the_work(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], where: str
) -> None:
    scenario = _write(tmp_path)
    if where == "parent-is-a-file":
        (tmp_path / "file").write_text("x")
        target = tmp_path / "file" / "plots"
        reason = "is not a folder"
    else:
        if os.geteuid() == 0:
            pytest.skip("root writes into a read-only folder")
        locked = tmp_path / "locked"
        locked.mkdir()
        locked.chmod(0o500)
        target = locked / "plots"
        reason = "is not writable"
    try:
        assert main(["analyze", str(scenario), "--plot", str(target)]) == 2
    finally:
        if (tmp_path / "locked").exists():
            (tmp_path / "locked").chmod(0o700)
    captured = capsys.readouterr()
    assert captured.out == ""  # refused before the analysis printed anything
    assert captured.err.count("\n") == 1 and reason in captured.err
