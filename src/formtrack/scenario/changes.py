"""Changes to a running scenario (the operator console's ``set``), validated like the file.

A change names a field and a value: one of :data:`SETTABLE`. The new scenario is built from
the old one's data with the field set and checked by the same rules as a scenario file, so a
``control.tau`` of 0 is refused with the message ``formtrack validate`` would give.
``formation.shape`` lays the robots out in a shape around the leader
(:func:`formtrack.formation.shape_offsets`) or, with ``scenario``, back in the scenario's own
offsets.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from formtrack.errors import FormationError, ScenarioError
from formtrack.formation import SHAPES, shape_offsets
from formtrack.scenario.messages import show
from formtrack.scenario.model import Scenario

#: The fields a running scenario may change.
SETTABLE = (
    "control.law",
    "control.velocities",
    "control.k",
    "control.km",
    "control.tau",
    "formation.shape",
)
#: ``formation.shape`` values: the scenario's own offsets, then the laid-out shapes.
SHAPE_CHOICES = ("scenario", *SHAPES)
#: The spacing of a shape when the scenario's offsets are all zero (m).
DEFAULT_SPACING = 0.5


def shape_spacing(original: Scenario) -> float:
    """The spacing of shapes: the mean length of the scenario's own nonzero offsets (m)."""
    c = original.build_formation().offsets
    lengths = np.hypot(c[:, 0], c[:, 1])
    lengths = lengths[lengths > 0]
    return float(lengths.mean()) if lengths.size else DEFAULT_SPACING


def apply_change(current: Scenario, original: Scenario, path: str, value: Any) -> Scenario:
    """``current`` with the field ``path`` set to ``value``, validated.

    Parameters
    ----------
    current : the scenario in force
    original : the scenario the run started from (``formation.shape: scenario`` restores its
        offsets)
    path : one of :data:`SETTABLE`
    value : the new value (a name for ``control.law``, ``control.velocities`` and
        ``formation.shape``; a number for the gains and tau)

    Raises
    ------
    ScenarioError
        An unknown field, or a value the scenario rules refuse (the message names the field,
        the rule and the value).
    """
    from formtrack.scenario.loading import parse_scenario

    if path not in SETTABLE:
        raise ScenarioError(f"set: the field must be one of {', '.join(SETTABLE)}, got {path!r}")
    data = current.to_dict()
    if path == "formation.shape":
        if value not in SHAPE_CHOICES:
            raise ScenarioError(
                f"formation.shape must be one of {', '.join(SHAPE_CHOICES)}, got {show(value)}"
            )
        if value == "scenario":
            data["formation"] = original.to_dict()["formation"]
        else:
            formation = original.build_formation()
            try:
                offsets = shape_offsets(formation, str(value), shape_spacing(original))
            except FormationError as exc:
                raise ScenarioError(f"formation.shape: {exc}") from None
            if not formation.is_chain:
                raise ScenarioError("formation.shape applies to chains of robots")
            data["formation"] = {"offsets": offsets[:-1].tolist(), "repeat": None}
    else:
        section, key = path.split(".")
        data[section][key] = value
        if (
            path == "control.velocities"
            and value == "approximate"
            and data["control"]["tau"] is None
        ):
            data["control"]["tau"] = original.control.tau or 0.1
    return parse_scenario(data, source="set")


def shape_of(current: Scenario, original: Scenario) -> str:
    """The :data:`SHAPE_CHOICES` name of ``current``'s offsets (``"custom"`` if none fits)."""
    c = current.build_formation().offsets
    if np.array_equal(c, original.build_formation().offsets):
        return "scenario"
    formation, spacing = original.build_formation(), shape_spacing(original)
    for name in SHAPES:
        if np.allclose(c, shape_offsets(formation, name, spacing)):
            return name
    return "custom"
