"""Scenario parsing: every example loads, every validation rule has a message test."""

from __future__ import annotations

import copy
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml

from formtrack.errors import ScenarioError
from formtrack.scenario import load_scenario, parse_scenario
from formtrack.scenario.presets import preset_names

ISSUE_EXAMPLE = """
name: paper-fig3            # optional
robots:
  model: point              # point (eq. 1); unicycle comes with its own issue
  initial: [[-1, 3], [2, 2], [2, 5]]   # rows R1..Rn; the LAST row is the leader
formation:
  offsets: [[0, -4], [-3, 2]]          # c_21, c_32, ...: position of Ri relative to R(i+1)
path: {type: circle, center: [3, 3], radius: 1, omega: 0.2, phase: 0}
control: {law: gamma1, velocities: approximate, k: 1, km: 1, tau: 0.5, filter_init: zero}
simulation: {mode: continuous, t_final: 40, output_dt: 0.01}
"""

OTHER_PATHS = [
    "{type: line, start: [0, 0], velocity: [0.3, 0.1]}",
    "{type: lemniscate, center: [0, 0], size: 2, omega: 0.1}",
    "{type: waypoints, times: [0, 5, 10], points: [[0, 0], [1, 2], [3, 2]]}",
    '{type: expression, x: "3 + cos(0.2*t)", y: "3 + sin(0.2*t)"}',
]


def base() -> dict[str, Any]:
    return yaml.safe_load(ISSUE_EXAMPLE)


def test_issue_example_loads_as_written(tmp_path: Path) -> None:
    f = tmp_path / "s.yaml"
    f.write_text(ISSUE_EXAMPLE)
    s = load_scenario(f)
    assert s.name == "paper-fig3"
    assert s.n_robots == 3
    assert s.control.tau == 0.5
    np.testing.assert_array_equal(s.initial_positions()[-1], [2, 5])


@pytest.mark.parametrize("path", OTHER_PATHS)
def test_other_path_forms_load_as_written(path: str) -> None:
    text = ISSUE_EXAMPLE.replace(
        "path: {type: circle, center: [3, 3], radius: 1, omega: 0.2, phase: 0}", f"path: {path}"
    )
    s = parse_scenario(yaml.safe_load(text))
    m, dm, ddm = s.build_path().jet(np.linspace(0, 10, 5))
    assert m.shape == dm.shape == ddm.shape == (5, 2)


@pytest.mark.parametrize("name", preset_names())
def test_every_preset_loads_and_round_trips(name: str) -> None:
    s = load_scenario(name)
    again = parse_scenario(yaml.safe_load(s.to_yaml()))
    assert again == s


def test_expression_path_equals_the_circle() -> None:
    d = base()
    d["path"] = {"type": "expression", "x": "3 + cos(0.2*t)", "y": "3 + sin(0.2*t)"}
    t = np.linspace(0, 40, 101)
    a = parse_scenario(d).build_path().jet(t)
    b = parse_scenario(base()).build_path().jet(t)
    for x, y in zip(a, b, strict=True):
        np.testing.assert_allclose(x, y, rtol=1e-13, atol=1e-14)


def test_defaults_are_filled_in() -> None:
    d = base()
    del d["control"]["filter_init"]
    del d["simulation"]
    s = parse_scenario(d)
    assert s.control.filter_init == "zero"
    assert s.simulation.t_final == 40
    assert s.time_grid()[-1] == 40
    assert len(s.time_grid()) == 4001


def _set(path: str, value: Any) -> dict[str, Any]:
    d = base()
    *parents, last = path.split(".")
    node = d
    for p in parents:
        node = node[p]
    if value is _DELETE:
        del node[last]
    else:
        node[last] = value
    return d


_DELETE = object()

BAD: list[tuple[str, Any, str]] = [
    ("control.k", -0.5, "control.k must be > 0, got -0.5"),
    ("control.km", 0, "control.km must be > 0, got 0"),
    ("control.tau", 0, "control.tau must be > 0, got 0"),
    ("control.tau", -1e-3, "control.tau must be > 0, got -0.001"),
    ("control.tau", None, "control.tau is required when control.velocities is 'approximate'"),
    ("control.tua", 0.5, "unknown key 'tua' in control; did you mean 'tau'?"),
    ("robts", {}, "unknown key 'robts' in the scenario; did you mean 'robots'?"),
    ("control.km", math.nan, "control.km must be a finite number, got nan"),
    ("path.radius", math.inf, "path.radius must be a finite number, got inf"),
    (
        "robots.initial",
        [[0, 0], [1, math.nan], [2, 2]],
        "robots.initial[1][1] must be a finite number, got nan",
    ),
    ("control.k", "fast", "control.k must be a number, got 'fast'"),
    ("control.k", True, "control.k must be a number, got True"),
    (
        "control.law",
        "gama1",
        "control.law must be one of 'gamma1', 'gamma2' or 'none', got 'gama1'; did you mean 'gamma1'?",
    ),
    ("control.velocities", "approx", "control.velocities must be one of 'exact' or 'approximate'"),
    (
        "formation.offsets",
        [[0, 1]],
        "formation.offsets has 1 row but robots.initial has 3; expected 2 (one offset per follower)",
    ),
    (
        "formation.offsets",
        [[0, 1], [1, 1], [2, 2]],
        "formation.offsets has 3 rows but robots.initial has 3; expected 2",
    ),
    (
        "robots.initial",
        [[1, 2], [3, 4, 5], [5, 6]],
        "robots.initial[1] has 3 numbers; point robots need 2 (x, y), got [3, 4, 5]",
    ),
    ("robots.initial", [], "robots.initial must have at least 1 entry, got []"),
    ("robots.model", "tank", "robots.model must be one of point, unicycle, got 'tank'"),
    (
        "robots.model",
        "unicycl",
        "robots.model must be one of point, unicycle, got 'unicycl'; did you mean 'unicycle'?",
    ),
    (
        "robots.offset_distance",
        0.15,
        "unknown key 'offset_distance' in robots; expected one of model, initial",
    ),
    (
        "sensing",
        {"quantization": 0.003},
        "sensing.quantization applies to simulation.mode 'sampled', got 0.003 with mode 'continuous'",
    ),
    (
        "safety",
        {"avoidance_radius": 0.3},
        "safety.avoidance_radius applies to simulation.mode 'sampled'",
    ),
    ("sensing", {"latency_steps": 1.5}, "sensing.latency_steps must be a whole number, got 1.5"),
    ("sensing", {"drop_rate": 1.0}, "sensing.drop_rate must be < 1, got 1"),
    ("sensing", {"noise_std": -0.1}, "sensing.noise_std must be >= 0, got -0.1"),
    (
        "sensing",
        {"quantisation": 0.1},
        "unknown key 'quantisation' in sensing; did you mean 'quantization'?",
    ),
    ("robots", _DELETE, "robots is required"),
    ("robots", [1, 2], "robots must be a mapping of keys, got [1, 2]"),
    ("simulation.t_final", 0, "simulation.t_final must be > 0, got 0"),
    ("simulation.t_final", -4, "simulation.t_final must be > 0, got -4"),
    (
        "simulation.output_dt",
        0.03,
        "simulation.output_dt must divide simulation.t_final (40) into whole steps, got 0.03",
    ),
    ("simulation.output_dt", 50, "simulation.output_dt must be <= simulation.t_final (40), got 50"),
    ("simulation.output_dt", 1e-6, "simulation.output_dt gives 40000001 output rows; at most"),
    ("simulation.method", "euler", "simulation.method must be one of 'auto', 'exact'"),
    (
        "simulation.mode",
        "sampld",
        "simulation.mode must be one of 'continuous' or 'sampled', got 'sampld'; did you mean 'sampled'?",
    ),
    (
        "path.type",
        "circl",
        "path.type must be one of circle, line, lemniscate, waypoints, expression, operator, recorded, got 'circl'; did you mean 'circle'?",
    ),
    ("path.type", _DELETE, "path.type is required (one of circle, line"),
    ("path.raduis", 1, "unknown key 'raduis' in path; did you mean 'radius'?"),
    ("path.center", [1, 2, 3], "path.center must be a pair of numbers [x, y], got [1, 2, 3]"),
    ("path.center", [1], "path.center must be a pair of numbers [x, y], got [1]"),
    ("path.radius", _DELETE, "path.radius is required"),
    (
        "path",
        {"type": "expression", "x": "__import__('os').system('true')", "y": "t"},
        "path.x: not a plain formula: attribute access",
    ),
    (
        "path",
        {"type": "expression", "x": "t", "y": "sine(t)"},
        "path.y: unknown function 'sine'; did you mean 'sin'?",
    ),
    ("path", {"type": "expression", "x": "t.real", "y": "t"}, "path.x: not a plain formula"),
    (
        "path",
        {"type": "waypoints", "times": [0, 2, 1], "points": [[0, 0], [1, 1], [2, 2]]},
        "path.times must be strictly increasing, got 1 after 2",
    ),
    (
        "path",
        {"type": "waypoints", "times": [0, 2], "points": [[0, 0], [1, 1], [2, 2]]},
        "path.times has 2 entries but path.points has 3; they must match",
    ),
    (
        "path",
        {"type": "waypoints", "times": [0], "points": [[0, 0]]},
        "path.points must have at least 2 waypoints, got 1",
    ),
    (
        "path",
        {
            "type": "waypoints",
            "times": [0, 1, 2],
            "points": [[0, 0], [1, 1], [2, 2]],
            "ends": "periodic",
        },
        "path.ends 'periodic' needs the first and last points equal, got [0, 0] and [2, 2]",
    ),
    (
        "path",
        {"type": "expression", "x": "t", "y": "t", "extra": 1},
        "unknown key 'extra' in path; expected one of type, x, y",
    ),
]


@pytest.mark.parametrize(
    ("field", "value", "message"), BAD, ids=[b[0] + ":" + repr(b[1])[:20] for b in BAD]
)
def test_bad_input_names_field_rule_and_value(field: str, value: Any, message: str) -> None:
    with pytest.raises(ScenarioError) as info:
        parse_scenario(_set(field, value), "s.yaml")
    text = str(info.value)
    assert "\n" not in text
    assert text.startswith("s.yaml: " + message)


def test_exact_method_needs_a_closed_form_path() -> None:
    d = _set("path", {"type": "expression", "x": "t", "y": "t"})
    d["simulation"]["method"] = "exact"
    with pytest.raises(
        ScenarioError,
        match=r"simulation\.method 'exact' needs a circle, line or lemniscate path, got path.type 'expression'",
    ):
        parse_scenario(d)


def test_only_first_problem_is_reported_with_a_count() -> None:
    d = base()
    d["control"]["k"] = -1
    d["control"]["km"] = -1
    with pytest.raises(
        ScenarioError, match=r"^control.k must be > 0, got -1 \(and 1 more problem\)$"
    ):
        parse_scenario(d)


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("a: [1, 2", "invalid YAML at line 1, column 9"),
        (
            "- 1\n- 2\n",
            "a scenario must be a mapping with keys robots, formation, path, control, simulation; got a list",
        ),
        (
            "",
            "a scenario must be a mapping with keys robots, formation, path, control, simulation; got an empty document",
        ),
        ("control: {k: 1, k: 2}\n", "invalid YAML at line 1, column 17: duplicate key 'k'"),
        (
            "!!python/object/apply:os.system ['true']\n",
            "invalid YAML at line 1, column 1: could not determine a constructor",
        ),
    ],
)
def test_bad_files(tmp_path: Path, text: str, message: str) -> None:
    f = tmp_path / "s.yaml"
    f.write_text(text)
    with pytest.raises(ScenarioError) as info:
        load_scenario(f)
    assert str(info.value).startswith(f"{f}: {message}")


def test_missing_file_and_unknown_preset() -> None:
    with pytest.raises(ScenarioError, match=r"^no scenario file or preset named 'nope\.yaml'"):
        load_scenario("nope.yaml")
    with pytest.raises(ScenarioError, match="did you mean the preset 'paper-fig5b'"):
        load_scenario("paper-fig5x")


def test_directory_and_binary_files(tmp_path: Path) -> None:
    with pytest.raises(ScenarioError, match="is a directory, not a scenario file"):
        load_scenario(tmp_path)
    f = tmp_path / "b.yaml"
    f.write_bytes(b"\xff\xfe\x00bad")
    with pytest.raises(ScenarioError, match="is not UTF-8 text"):
        load_scenario(f)


def test_scenario_objects_are_frozen() -> None:
    s = load_scenario("paper-fig5a")
    with pytest.raises(ValueError, match="frozen"):
        s.control.k = 2.0  # type: ignore[misc]
    assert copy.deepcopy(s) == s


UNICYCLE = """
robots:
  model: unicycle
  initial: [[2.23, 0.68, 1.56], [1.69, 0.68, 1.50], [1.14, 0.66, 1.65]]  # x, y, theta (rad)
  offset_distance: 0.15      # l
  wheel_radius: 0.03
  axle_length: 0.25
  max_wheel_speed: null      # rad/s
formation: {offsets: [[0.6, 0], [0.6, 0]]}
path: {type: circle, center: [0.5, 0.5], radius: 0.4, omega: 0.15707963267948966}
control: {law: gamma1, velocities: exact, k: 1, km: 1}
simulation: {mode: sampled, t_final: 40, dt: 0.008}
sensing: {quantization: 0.003, noise_std: 0.0, heading_noise_std: 0.0, latency_steps: 0, drop_rate: 0.0, seed: 1}
"""


def test_issue3_example_loads_as_written() -> None:
    s = parse_scenario(yaml.safe_load(UNICYCLE))
    assert s.robots.model == "unicycle"
    assert s.simulation.output_dt == 0.008  # resolved: every sample
    assert len(s.time_grid()) == 5001
    alpha = s.initial_positions()
    np.testing.assert_allclose(alpha[0], [2.23 + 0.15 * np.cos(1.56), 0.68 + 0.15 * np.sin(1.56)])


def _unicycle(**changes: Any) -> dict[str, Any]:
    d = yaml.safe_load(UNICYCLE)
    for path, value in changes.items():
        section, key = path.split("__")
        d[section][key] = value
    return d


@pytest.mark.parametrize(
    ("changes", "message"),
    [
        ({"robots__offset_distance": 0}, "robots.offset_distance must be non-zero"),
        ({"robots__wheel_radius": -0.03}, "robots.wheel_radius must be > 0, got -0.03"),
        ({"robots__max_wheel_speed": 0}, "robots.max_wheel_speed must be > 0, got 0"),
        (
            {"robots__quantize_commands": "yes"},
            "robots.quantize_commands must be true or false, got 'yes'",
        ),
        (
            {"robots__initial": [[1, 2], [3, 4], [5, 6]]},
            "robots.initial[0] has 2 numbers; unicycle robots need 3 (x, y, theta), got [1, 2]",
        ),
        (
            {"robots__wheel_radious": 1},
            "unknown key 'wheel_radious' in robots; did you mean 'wheel_radius'?",
        ),
        (
            {"simulation__dt": 0.007},
            "simulation.dt must divide simulation.t_final (40) into whole periods, got 0.007",
        ),
        (
            {"simulation__output_dt": 0.01},
            "simulation.output_dt must be a multiple of simulation.dt (0.008) in sampled mode, got 0.01",
        ),
        ({"simulation__method": "Radau"}, "simulation.method applies to mode 'continuous'"),
        ({"simulation__dt": 0}, "simulation.dt must be > 0, got 0"),
    ],
)
def test_unicycle_and_sampled_rules(changes: dict[str, Any], message: str) -> None:
    with pytest.raises(ScenarioError) as info:
        parse_scenario(_unicycle(**changes))
    assert str(info.value).startswith(message)
