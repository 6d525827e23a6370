"""Reading scenarios: YAML files, presets and plain data, into a validated :class:`Scenario`."""

from __future__ import annotations

import difflib
from collections.abc import Mapping
from pathlib import Path as FilePath
from typing import Any

from pydantic import ValidationError

from formtrack.errors import ScenarioError
from formtrack.scenario.checks import check_calibration, check_scenario
from formtrack.scenario.live import CalibrationSpec
from formtrack.scenario.messages import describe, kind_of
from formtrack.scenario.model import Scenario
from formtrack.scenario.specs import _Spec


def parse_scenario(data: Any, source: str | None = None) -> Scenario:
    """Validate plain data (a mapping, as from YAML) into a :class:`Scenario`.

    Raises
    ------
    ScenarioError
        One line: ``[source: ]field.path <rule>, got <value>``.
    """
    prefix = f"{source}: " if source else ""
    if not isinstance(data, Mapping):
        raise ScenarioError(
            f"{prefix}a scenario must be a mapping with keys robots, formation, path, control, "
            f"simulation; got {kind_of(data)}"
        )
    data = dict(data)
    robots = data.get("robots")
    if isinstance(robots, Mapping) and "model" not in robots:
        data["robots"] = {"model": "point", **robots}
    try:
        scenario = Scenario.model_validate(data)
    except ValidationError as exc:
        errs = exc.errors()
        more = (
            f" (and {len(errs) - 1} more problem{'s' if len(errs) > 2 else ''})"
            if len(errs) > 1
            else ""
        )
        raise ScenarioError(prefix + describe(errs[0]) + more) from None
    try:
        check_scenario(scenario)
    except ScenarioError as exc:
        raise ScenarioError(prefix + str(exc)) from None
    if scenario.simulation.output_dt is None:
        sim = scenario.simulation.model_copy(update={"output_dt": scenario.output_dt})
        scenario = scenario.model_copy(update={"simulation": sim})
    return scenario


def load_scenario(source: str | FilePath | Mapping[str, Any]) -> Scenario:
    """Load a scenario from a mapping, a YAML file or a bundled preset name.

    A string that names an existing file is read as a file; otherwise it must be a preset
    (``formtrack scenarios`` lists them). A folder of the same name as a preset does not hide
    the preset.
    """
    if isinstance(source, Mapping):
        return parse_scenario(source)
    from formtrack.scenario.presets import preset_names

    path = FilePath(source)
    if not path.is_file() and str(source) in preset_names():
        return load_preset(str(source))
    return parse_scenario(read_yaml(path, str(source)), str(source))


def load_preset(name: str) -> Scenario:
    """Load the bundled preset ``name`` (``formtrack scenarios`` lists them)."""
    from formtrack.scenario.presets import preset_names, preset_path

    if name not in preset_names():
        close = difflib.get_close_matches(name, preset_names(), n=1)
        hint = f"; did you mean '{close[0]}'?" if close else ""
        raise ScenarioError(f"no preset named '{name}'{hint}")
    return parse_scenario(read_yaml(preset_path(name), name), name)


def read_yaml(path: FilePath, label: str, what: str = "scenario file") -> Any:
    """Read a user's YAML file with one-line errors (see :mod:`formtrack.files.yaml12`):
    YAML 1.2 numbers, no tags, no duplicate or non-scalar keys, bounded nesting; a regular
    file of at most :data:`~formtrack.files.MAX_USER_FILE_BYTES` (no FIFO, no ``/dev/zero``)."""
    from formtrack.files import one_line, read_user_text
    from formtrack.files.yaml12 import load_yaml
    from formtrack.scenario.presets import preset_names

    shown = one_line(label)
    if not path.exists():
        hint = ""
        close = difflib.get_close_matches(label, preset_names(), n=1)
        if close:
            hint = f"; did you mean the preset '{close[0]}'?"
        raise ScenarioError(
            f"no scenario file or preset named '{shown}'{hint} (formtrack scenarios lists presets)"
        )
    if path.is_dir():
        raise ScenarioError(f"{shown}: is a directory, not a {what}")
    return load_yaml(read_user_text(path, "", error=ScenarioError), label)


class _CalibrationFile(_Spec):
    calibration: CalibrationSpec


def load_calibration(source: str | FilePath) -> CalibrationSpec:
    """Read and validate a calibration file (``image_points``, ``world_points``, optional
    ``camera_matrix``, ``distortion``, ``resolution``).

    Raises
    ------
    ScenarioError
        One line naming the file, the field, the rule and the bad value.
    """
    path = FilePath(source)
    if not path.exists():
        raise ScenarioError(
            f"calibration file '{source}' not found (formtrack calibrate makes one)"
        )
    data = read_yaml(path, str(source), "calibration file")
    if not isinstance(data, Mapping):
        raise ScenarioError(
            f"{source}: a calibration file must be a mapping with keys image_points, "
            f"world_points; got {kind_of(data)}"
        )
    try:
        spec = _CalibrationFile.model_validate({"calibration": dict(data)}).calibration
    except ValidationError as exc:
        errs = sorted(exc.errors(), key=lambda e: e["type"] != "extra_forbidden")  # typos first
        raise ScenarioError(f"{source}: {describe(errs[0])}") from None
    try:
        check_calibration(spec)
    except ScenarioError as exc:
        raise ScenarioError(f"{source}: {exc}") from None
    return spec
