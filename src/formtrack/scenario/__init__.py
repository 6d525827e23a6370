"""Scenario files: the one place where user input is parsed and validated.

A scenario is YAML (or a mapping) with the sections ``robots``, ``formation``, ``path``,
``control`` and ``simulation``; :func:`load_scenario` turns it into a frozen
:class:`Scenario` or raises :class:`~formtrack.errors.ScenarioError` with one line naming the
field path, the rule and the bad value (``control.k must be > 0, got -0.5``). The core trusts
a :class:`Scenario` and checks only array shapes. See ``docs/scenario-format.md``.
"""

from formtrack.scenario.live import (
    CalibrationSpec,
    CameraSpec,
    DeadlinesSpec,
    EmulateSpec,
    FaultSpec,
    LinkSpec,
    LiveSafetySpec,
    LiveSpec,
    TrackerSpec,
)
from formtrack.scenario.loading import (
    load_calibration,
    load_preset,
    load_scenario,
    parse_scenario,
    read_yaml,
)
from formtrack.scenario.messages import PATH_TYPES
from formtrack.scenario.model import Scenario
from formtrack.scenario.specs import (
    MAX_OUTPUT_ROWS,
    ROBOT_MODELS,
    CircleSpec,
    ControlSpec,
    ExpressionSpec,
    FormationSpec,
    LayoutSpec,
    LemniscateSpec,
    LineSpec,
    OperatorSpec,
    PathSpec,
    PointRobotsSpec,
    RecordedSpec,
    RobotsSpec,
    SafetySpec,
    SensingSpec,
    SimulationSpec,
    UnicycleRobotsSpec,
    WaypointsSpec,
)

__all__ = [
    "MAX_OUTPUT_ROWS",
    "PATH_TYPES",
    "ROBOT_MODELS",
    "CalibrationSpec",
    "CameraSpec",
    "CircleSpec",
    "ControlSpec",
    "DeadlinesSpec",
    "EmulateSpec",
    "ExpressionSpec",
    "FaultSpec",
    "FormationSpec",
    "LayoutSpec",
    "LemniscateSpec",
    "LineSpec",
    "LinkSpec",
    "LiveSafetySpec",
    "LiveSpec",
    "OperatorSpec",
    "PathSpec",
    "PointRobotsSpec",
    "RecordedSpec",
    "RobotsSpec",
    "SafetySpec",
    "Scenario",
    "SensingSpec",
    "SimulationSpec",
    "TrackerSpec",
    "UnicycleRobotsSpec",
    "WaypointsSpec",
    "load_calibration",
    "load_preset",
    "load_scenario",
    "parse_scenario",
    "read_yaml",
]
