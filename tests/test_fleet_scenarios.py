"""Large fleets in a few lines: robots.count/layout, formation.repeat, engine choice, --metrics-only."""

from __future__ import annotations

import copy
import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml

from formtrack.cli import main
from formtrack.errors import ScenarioError
from formtrack.scenario import parse_scenario

FLEET = """
name: fleet
robots:
  model: unicycle
  count: 4
  layout: {type: line, origin: [0.5, -0.2], spacing: [-0.6, 0.1], heading: 0.3}
formation: {repeat: [-0.6, 0.1]}
path: {type: circle, center: [0, 0], radius: 1.3, omega: 0.37}
control: {law: gamma1, velocities: approximate, k: 1.7, km: 0.6, tau: 0.3}
simulation: {mode: sampled, t_final: 1, dt: 0.01}
"""


def base() -> dict[str, Any]:
    return yaml.safe_load(FLEET)


def test_count_and_layout_equal_the_listed_rows() -> None:
    s = parse_scenario(base())
    assert s.n_robots == 4
    rows = [[0.5 - 0.6 * i, -0.2 + 0.1 * i, 0.3] for i in range(4)]
    np.testing.assert_allclose(s.initial_states(), rows, rtol=0, atol=1e-15)
    listed = base()
    listed["robots"] = {
        **{k: v for k, v in listed["robots"].items() if k not in ("count", "layout")},
        "initial": rows,
    }
    listed["formation"] = {"offsets": [[-0.6, 0.1]] * 3}
    a, b = parse_scenario(listed), parse_scenario(base())
    np.testing.assert_array_equal(a.build_formation().offsets, b.build_formation().offsets)
    assert b.formation_offsets().shape == (2,)


def test_point_layout_has_no_heading_column() -> None:
    d = base()
    d["robots"] = {"count": 3, "layout": {"spacing": [1.0, 0.0]}}
    np.testing.assert_array_equal(parse_scenario(d).initial_states(), [[0, 0], [1, 0], [2, 0]])


def test_fleet_scenarios_round_trip_compactly() -> None:
    s = parse_scenario(base())
    text = s.to_yaml()
    assert "count: 4" in text and "repeat:" in text
    assert parse_scenario(yaml.safe_load(text)) == s


_DELETE = object()
BAD: list[tuple[str, Any, str]] = [
    (
        "robots.initial",
        [[0, 0, 0]] * 4,
        "robots.initial and robots.count are mutually exclusive; give one, got 4 rows and count 4",
    ),
    ("robots.count", _DELETE, "robots.layout needs robots.count, got a layout and no count"),
    ("robots.layout", _DELETE, "robots.layout is required with robots.count, got count 4"),
    ("robots.count", 0, "robots.count must be >= 1, got 0"),
    ("robots.count", 2.5, "robots.count must be a whole number, got 2.5"),
    (
        "robots.layout",
        {"type": "grid", "spacing": [1, 0]},
        "robots.layout.type must be one of 'line', got 'grid'",
    ),
    ("robots.layout", {"origin": [0, 0]}, "robots.layout.spacing is required"),
    (
        "robots.layout",
        {"spacing": [1, 0], "spcing": 1},
        "unknown key 'spcing' in robots.layout; did you mean 'spacing'?",
    ),
    (
        "robots.layout",
        {"spacing": [1]},
        "robots.layout.spacing must be a pair of numbers [x, y], got [1]",
    ),
    (
        "formation.offsets",
        [[0, 1]] * 3,
        "formation.offsets and formation.repeat are mutually exclusive; give one, got both",
    ),
    (
        "formation.repeat",
        _DELETE,
        "formation.offsets is required (one [cx, cy] per follower), or formation.repeat",
    ),
    (
        "formation.repeat",
        [1, 2, 3],
        "formation.repeat must be a pair of numbers [x, y], got [1, 2, 3]",
    ),
    (
        "simulation.engine",
        "numba",
        "simulation.engine must be one of 'auto', 'reference' or 'compiled', got 'numba'",
    ),
]


def _edit(d: dict[str, Any], field: str, value: Any) -> dict[str, Any]:
    d = copy.deepcopy(d)
    *parents, key = field.split(".")
    node = d
    for p in parents:
        node = node.setdefault(p, {})
    if value is _DELETE:
        node.pop(key, None)
    else:
        node[key] = value
    return d


@pytest.mark.parametrize(("field", "value", "message"), BAD, ids=[b[2][:40] for b in BAD])
def test_bad_fleet_input_names_field_rule_and_value(field: str, value: Any, message: str) -> None:
    with pytest.raises(ScenarioError) as info:
        parse_scenario(_edit(base(), field, value))
    assert message in str(info.value)


def test_a_point_layout_rejects_a_heading() -> None:
    d = base()
    d["robots"] = {"count": 4, "layout": {"spacing": [1, 0], "heading": 0.5}}
    with pytest.raises(
        ScenarioError,
        match=r"^robots.layout.heading applies to unicycle robots, got 0.5 with model 'point'$",
    ):
        parse_scenario(d)


def test_neither_rows_nor_count_is_an_error() -> None:
    d = base()
    del d["robots"]["count"], d["robots"]["layout"]
    with pytest.raises(
        ScenarioError,
        match=r"^robots.initial is required \(one row per robot\), or robots.count with robots.layout$",
    ):
        parse_scenario(d)


def test_offsets_against_a_count() -> None:
    d = _edit(_edit(base(), "formation.repeat", _DELETE), "formation.offsets", [[0, 1]])
    with pytest.raises(
        ScenarioError,
        match=r"^formation.offsets has 1 row but robots.count is 4; expected 3 \(one offset per follower\)$",
    ):
        parse_scenario(d)


ENGINE_BAD = [
    (
        {"simulation": {"mode": "continuous"}},
        "simulation.engine 'compiled' needs simulation.mode 'sampled', got 'continuous'",
    ),
    (
        {"sensing": {"noise_std": 0.01}},
        "simulation.engine 'compiled' supports ideal or quantised sensing only; sensing.noise_std must be 0, got 0.01 (use engine 'reference')",
    ),
    (
        {"sensing": {"latency_steps": 2}},
        "sensing.latency_steps must be 0, got 2 (use engine 'reference')",
    ),
    ({"sensing": {"drop_rate": 0.1}}, "sensing.drop_rate must be 0, got 0.1"),
    ({"sensing": {"comm_delay_steps": 1}}, "sensing.comm_delay_steps must be 0, got 1"),
    ({"sensing": {"heading_noise_std": 0.2}}, "sensing.heading_noise_std must be 0, got 0.2"),
    (
        {"safety": {"avoidance_radius": 0.3}},
        "simulation.engine 'compiled' has no avoidance; safety.avoidance_radius must be 0, got 0.3 (use engine 'reference')",
    ),
]


@pytest.mark.parametrize(("change", "message"), ENGINE_BAD, ids=[m[:50] for _, m in ENGINE_BAD])
def test_the_compiled_engine_scope_is_checked(change: dict[str, Any], message: str) -> None:
    d = base()
    d["simulation"]["engine"] = "compiled"
    for section, values in change.items():
        d.setdefault(section, {}).update(values)
    if d["simulation"]["mode"] == "continuous":
        d["simulation"].pop("dt")
    with pytest.raises(ScenarioError) as info:
        parse_scenario(d)
    assert message in str(info.value)


def test_quantised_sensing_is_in_the_compiled_scope() -> None:
    d = base()
    d["simulation"]["engine"] = "compiled"
    d["sensing"] = {"quantization": 0.003}
    assert parse_scenario(d).simulation.engine == "compiled"


@pytest.mark.parametrize("engine", ["reference", "compiled"])
def test_run_metrics_only_writes_only_metrics_json(
    tmp_path: Path, engine: str, capsys: pytest.CaptureFixture[str]
) -> None:
    if engine == "compiled":
        pytest.importorskip("numba")
    d = base()
    d["robots"]["count"] = 200
    d["simulation"]["engine"] = engine
    f = tmp_path / "fleet.yaml"
    f.write_text(yaml.safe_dump(d))
    out = tmp_path / "run"
    assert main(["run", str(f), "--metrics-only", "--out", str(out)]) == 0
    assert sorted(p.name for p in out.iterdir()) == ["metrics.json"]
    m = json.loads((out / "metrics.json").read_text())
    assert m["n_robots"] == 200 and m["engine"] == (
        "compiled" if engine == "compiled" else "sampled"
    )
    assert m["e_tilde"] > 0 and len(m["steady_state_amplitude"]) == 200
    assert "engine " + m["engine"] in capsys.readouterr().out


def test_metrics_only_agrees_between_engines(tmp_path: Path) -> None:
    pytest.importorskip("numba")
    got = {}
    for engine in ("reference", "compiled"):
        d = base()
        d["robots"]["count"] = 40
        d["simulation"]["engine"] = engine
        f = tmp_path / f"{engine}.yaml"
        f.write_text(yaml.safe_dump(d))
        assert (
            main(["run", str(f), "--metrics-only", "--quiet", "--out", str(tmp_path / engine)]) == 0
        )
        got[engine] = json.loads((tmp_path / engine / "metrics.json").read_text())
    for key in (
        "e_tilde",
        "delta_tilde",
        "final_error_norm",
        "max_error_norm",
        "min_inter_robot_distance",
    ):
        assert got["compiled"][key] == pytest.approx(got["reference"][key], abs=1e-11)
    np.testing.assert_allclose(
        got["compiled"]["rms_error"], got["reference"]["rms_error"], atol=1e-11
    )


def test_a_run_folder_refuses_a_record_too_large_before_any_work(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    # 5001 rows x 2100 robots is over the 1e7 robot-rows a trajectory.csv may hold: a
    # one-line error at once (not an out-of-memory crash at the end), and nothing written.
    d = base()
    d["robots"]["count"] = 2100
    d["simulation"].update(t_final=50.0)
    f = tmp_path / "fleet.yaml"
    f.write_text(yaml.safe_dump(d))
    out = tmp_path / "run"
    assert main(["run", str(f), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err == (
        "formtrack: error: the trajectory would hold 5001 rows x 2100 robots = 1.05e+07 "
        "robot-rows, more than a run folder takes (1e+07); run with --metrics-only, or raise "
        "simulation.output_dt\n"
    )
    assert not out.exists() and list(tmp_path.iterdir()) == [f]
    assert main(["run", str(f), "--metrics-only", "--out", str(out), "--quiet"]) == 0
    assert sorted(p.name for p in out.iterdir()) == ["metrics.json"]


def test_the_run_summary_of_a_fleet_names_the_largest_amplitude_not_every_robot(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    d = base()
    d["robots"]["count"] = 40
    f = tmp_path / "fleet.yaml"
    f.write_text(yaml.safe_dump(d))
    out = tmp_path / "run"
    assert main(["run", str(f), "--out", str(out), "--no-figures"]) == 0
    line = next(ln for ln in capsys.readouterr().out.splitlines() if "steady_state" in ln)
    amp = json.loads((out / "metrics.json").read_text())["steady_state_amplitude"]
    worst = int(np.argmax(amp))
    assert line.split(None, 1)[1] == (
        f"largest R{worst + 1} {amp[worst]:.4g}  R1 {amp[0]:.4g}  leader R40 {amp[-1]:.4g}  "
        "(all 40 in metrics.json)"
    )
