"""The scenario's ``live:`` section: defaults, and a message test for every rule."""

from __future__ import annotations

from typing import Any

import pytest

from formtrack.errors import ScenarioError
from formtrack.scenario import load_scenario, parse_scenario


def _scenario(live: Any, name: str = "paper-exp1-sampled") -> dict[str, Any]:
    data = load_scenario(name).to_dict()
    data["live"] = live
    return data


def test_defaults_and_round_trip() -> None:
    s = parse_scenario(
        _scenario({"robots": {"ports": ["/dev/rfcomm0", "/dev/rfcomm1", "/dev/rfcomm2"]}})
    )
    assert s.live is not None
    assert s.live.robots.model == "create" and s.live.robots.command_interval == 0.015
    assert s.live.tracker.rear_diameter == 0.06 and s.live.tracker.front_diameter == 0.04
    assert s.live.emulate.resolution == [1024, 768]
    assert parse_scenario(s.to_dict()) == s
    assert load_scenario("paper-exp1-sampled").live is None


BAD: list[tuple[Any, str]] = [
    (
        {"robots": {"ports": ["/dev/a"]}},
        "live.robots.ports has 1 entry but robots.initial has 3; expected 3 (one port per robot)",
    ),
    (
        {"robots": {"ports": ["/dev/a", "/dev/b", "/dev/a"]}},
        "live.robots.ports lists '/dev/a' twice; each robot needs its own port",
    ),
    (
        {"robots": {"model": "roomba"}},
        "live.robots.model must be one of 'create' or 'create2', got 'roomba'",
    ),
    (
        {"robots": {"command_interval": 0.01}},
        "live.robots.command_interval must be >= 0.015, got 0.01",
    ),
    ({"robots": {"baud": 0}}, "live.robots.baud must be > 0, got 0"),
    ({"robot": {}}, "unknown key 'robot' in live; did you mean 'robots'?"),
    (
        {"safety": {"watchdog_timout": 1}},
        "unknown key 'watchdog_timout' in live.safety; did you mean 'watchdog_timeout'?",
    ),
    ({"safety": {"watchdog_timeout": 0}}, "live.safety.watchdog_timeout must be > 0, got 0"),
    ({"safety": {"max_wheel_speed": 0.7}}, "live.safety.max_wheel_speed must be <= 0.5, got 0.7"),
    (
        {"safety": {"arena": [[0, 0], [3, 2], [1, 1]]}},
        "live.safety.arena must be [[xmin, ymin], [xmax, ymax]] with xmin < xmax and ymin < ymax, got [[0, 0], [3, 2], [1, 1]]",
    ),
    (
        {"safety": {"arena": [[3, 0], [0, 2]]}},
        "live.safety.arena must be [[xmin, ymin], [xmax, ymax]] with xmin < xmax",
    ),
    (
        {"safety": {"arena": [[0, 0], [2, 2]]}},
        "robots.initial[0] starts outside live.safety.arena [[0, 0], [2, 2]], got [2.23, 0.68]",
    ),
    ({"safety": {"min_distance": -1}}, "live.safety.min_distance must be >= 0, got -1"),
    (
        {"tracker": {"rear_diameter": 0.04}},
        "live.tracker.rear_diameter must be > live.tracker.front_diameter (rear and front marks are told apart by size), got 0.04 and 0.04",
    ),
    (
        {"tracker": {"rear_diameter": 0.2, "front_diameter": 0.15}},
        "live.tracker: the marks overlap; (rear_diameter + front_diameter) / 2 must be < robots.offset_distance (0.15), got 0.175",
    ),
    ({"tracker": {"threshold": 255}}, "live.tracker.threshold must be <= 254, got 255"),
    ({"tracker": {"pair_tolerance": 1}}, "live.tracker.pair_tolerance must be < 1, got 1"),
    (
        {"camera": {"source": "webcam"}},
        "live.camera.source must be one of 'opencv', 'genicam' or 'folder', got 'webcam'",
    ),
    (
        {"camera": {"source": "folder"}},
        "live.camera.device must be a folder of images for source 'folder', got 0",
    ),
    (
        {"camera": {"source": "genicam", "device": 0}},
        "live.camera.device must be a GenTL producer (.cti) for source 'genicam', got 0",
    ),
    (
        {"camera": {"resolution": [1024]}},
        "live.camera.resolution must be [width, height] in pixels, got [1024]",
    ),
    ({"camera": {"fps": -117}}, "live.camera.fps must be > 0, got -117"),
    ({"deadlines": {"total_ms": 0}}, "live.deadlines.total_ms must be > 0, got 0"),
    ({"log_flush": 2}, "live.log_flush must be <= 1, got 2"),
    ({"emulate": {"tilt": 40}}, "live.emulate.tilt must be <= 30, got 40"),
    ({"emulate": {"distortion": [0.1, 0]}}, "live.emulate.distortion must have at least 5 entries"),
    (
        {"emulate": {"view": [[0, 0], [0, 1]]}},
        "live.emulate.view must be [[xmin, ymin], [xmax, ymax]]",
    ),
    (
        {"emulate": {"faults": [{"type": "hide", "robot": 4, "at": 1}]}},
        "live.emulate.faults[0].robot must be <= 3 (the number of robots), got 4",
    ),
    (
        {"emulate": {"faults": [{"type": "hide", "robot": 0, "at": 1}]}},
        "live.emulate.faults[0].robot must be >= 1, got 0",
    ),
    (
        {"emulate": {"faults": [{"type": "hide", "robot": 1, "at": 2, "until": 1}]}},
        "live.emulate.faults[0].until must be > at (2), got 1",
    ),
    (
        {"emulate": {"faults": [{"type": "unplug", "robot": 1, "at": 2, "until": 3}]}},
        "live.emulate.faults[0].until applies to type 'hide' (an unplugged link stays unplugged), got 3",
    ),
    (
        {"emulate": {"faults": [{"type": "explode", "robot": 1, "at": 2}]}},
        "live.emulate.faults[0].type must be one of 'hide' or 'unplug', got 'explode'",
    ),
]


@pytest.mark.parametrize(("live", "message"), BAD, ids=[m[:40] for _, m in BAD])
def test_bad_live_sections_name_field_rule_and_value(live: Any, message: str) -> None:
    with pytest.raises(ScenarioError) as info:
        parse_scenario(_scenario(live), "s.yaml")
    text = str(info.value)
    assert "\n" not in text
    assert text.startswith("s.yaml: " + message), text


def test_live_needs_unicycles_ahead_of_their_marks() -> None:
    with pytest.raises(
        ScenarioError, match=r"^live applies to unicycle robots .* got robots.model 'point'"
    ):
        parse_scenario(_scenario({}, "paper-fig5a"))
    data = _scenario({})
    data["robots"]["offset_distance"] = -0.15
    with pytest.raises(ScenarioError, match=r"^robots.offset_distance must be > 0 for a live run"):
        parse_scenario(data)
