"""One-line error messages: field path, rule and bad value, with "did you mean"."""

from __future__ import annotations

import difflib
import math
from collections.abc import Mapping
from typing import Any

from formtrack.scenario.live import (
    CalibrationSpec,
    CameraSpec,
    DeadlinesSpec,
    EmulateSpec,
    LinkSpec,
    LiveSafetySpec,
    LiveSpec,
    TrackerSpec,
)
from formtrack.scenario.model import Scenario
from formtrack.scenario.specs import (
    ROBOT_MODELS,
    CircleSpec,
    ControlSpec,
    ExpressionSpec,
    FormationSpec,
    LayoutSpec,
    LemniscateSpec,
    LineSpec,
    OperatorSpec,
    PointRobotsSpec,
    RecordedSpec,
    SafetySpec,
    SensingSpec,
    SimulationSpec,
    UnicycleRobotsSpec,
    WaypointsSpec,
    _Spec,
)
from formtrack.scenario.transport import TransportSpec

_SECTIONS: dict[str, type[_Spec]] = {
    "": Scenario,
    "robots.point": PointRobotsSpec,
    "robots.unicycle": UnicycleRobotsSpec,
    "robots.layout": LayoutSpec,
    "sensing": SensingSpec,
    "safety": SafetySpec,
    "formation": FormationSpec,
    "control": ControlSpec,
    "simulation": SimulationSpec,
    "path.circle": CircleSpec,
    "path.line": LineSpec,
    "path.lemniscate": LemniscateSpec,
    "path.waypoints": WaypointsSpec,
    "path.expression": ExpressionSpec,
    "path.operator": OperatorSpec,
    "path.recorded": RecordedSpec,
    "live": LiveSpec,
    "live.camera": CameraSpec,
    "live.tracker": TrackerSpec,
    "live.robots": LinkSpec,
    "live.safety": LiveSafetySpec,
    "live.deadlines": DeadlinesSpec,
    "live.emulate": EmulateSpec,
    "calibration": CalibrationSpec,
    "transport": TransportSpec,
}
PATH_TYPES = ("circle", "line", "lemniscate", "waypoints", "expression", "operator", "recorded")


def describe(err: Mapping[str, Any]) -> str:
    loc = list(err["loc"])
    kind = err["type"]
    ctx = err.get("ctx") or {}
    value = err.get("input")
    # A discriminated union puts the tag in the location: ("path", "circle", "radius").
    section = ""
    if len(loc) >= 2 and loc[0] == "path" and loc[1] in PATH_TYPES:
        section = f"path.{loc[1]}"
        del loc[1]
    elif len(loc) >= 2 and loc[0] == "robots" and loc[1] in ROBOT_MODELS:
        section = f"robots.{loc[1]}"
        del loc[1]
    where = _dotted(loc)
    if kind == "extra_forbidden":
        parent = _dotted(loc[:-1])
        model = _SECTIONS.get(parent) if parent in _SECTIONS else _SECTIONS.get(section or parent)
        key = str(loc[-1])
        hint = ""
        if model is not None:
            close = difflib.get_close_matches(key, list(model.model_fields), n=1, cutoff=0.6)
            hint = (
                f"; did you mean '{close[0]}'?"
                if close
                else f"; expected one of {', '.join(model.model_fields)}"
            )
        return f"unknown key '{key}' in {parent or 'the scenario'}{hint}"
    if kind == "missing":
        return f"{where} is required"
    if kind == "union_tag_not_found":
        return f"{where}.type is required (one of {', '.join(PATH_TYPES)})"
    if kind == "union_tag_invalid":
        tag = str(ctx.get("tag"))
        key, options = ("model", ROBOT_MODELS) if where == "robots" else ("type", PATH_TYPES)
        close = difflib.get_close_matches(tag, options, n=1)
        hint = f"; did you mean '{close[0]}'?" if close else ""
        return f"{where}.{key} must be one of {', '.join(options)}, got {show(tag)}{hint}"
    if kind == "literal_error":
        expected = str(ctx.get("expected", ""))
        choices = [o.strip(" '") for o in expected.replace(" or ", ",").split(",")]
        close = (
            difflib.get_close_matches(str(value), choices, n=1) if isinstance(value, str) else []
        )
        hint = f"; did you mean '{close[0]}'?" if close else ""
        return f"{where} must be one of {expected}, got {show(value)}{hint}"
    if kind in ("too_short", "too_long"):
        lo, hi = ctx.get("min_length"), ctx.get("max_length")
        if 2 in (lo, hi):
            need = "be a pair of numbers [x, y]"
        elif kind == "too_short":
            need = f"have at least {lo} entr{'y' if lo == 1 else 'ies'}"
        else:
            need = f"have at most {hi} entries"
        return f"{where} must {need}, got {show(value)}"
    return f"{where} {_rule(kind, ctx, err)}, got {show(value)}"


_BOUNDS = {
    "greater_than": (">", "gt"),
    "greater_than_equal": (">=", "ge"),
    "less_than": ("<", "lt"),
    "less_than_equal": ("<=", "le"),
}
_TYPES = {
    "finite_number": "must be a finite number",
    "float_type": "must be a number",
    "float_parsing": "must be a number",
    "int_type": "must be a whole number",
    "string_type": "must be a string",
    "list_type": "must be a list",
    "model_type": "must be a mapping of keys",
    "dict_type": "must be a mapping of keys",
    "model_attributes_type": "must be a mapping of keys",
    "bool_type": "must be true or false",
}


def _rule(kind: str, ctx: Mapping[str, Any], err: Mapping[str, Any]) -> str:
    if kind in _BOUNDS:
        op, key = _BOUNDS[kind]
        return f"must be {op} {show(ctx.get(key))}"
    return _TYPES.get(kind, str(err.get("msg", "is invalid")).lower())


def rows_of(k: int) -> str:
    return f"{k} row" if k == 1 else f"{k} rows"


def _dotted(loc: list[Any]) -> str:
    out = ""
    for part in loc:
        out += f"[{part}]" if isinstance(part, int) else (f".{part}" if out else str(part))
    return out


def kind_of(v: Any) -> str:
    if v is None:
        return "an empty document"
    if isinstance(v, list):
        return "a list"
    if isinstance(v, str):
        return "a string"
    return f"a {type(v).__name__}"


def show(v: Any) -> str:
    if isinstance(v, float) and not math.isfinite(v):
        return str(v)
    if isinstance(v, float) and v.is_integer() and abs(v) < 1e15:
        return str(int(v))
    if isinstance(v, str):
        text = repr(v)
    elif isinstance(v, Mapping):
        text = "{" + ", ".join(f"{k}: {show(x)}" for k, x in v.items()) + "}"
    elif isinstance(v, list | tuple):
        text = "[" + ", ".join(show(x) for x in v) + "]"
    elif v is None:
        text = "null"
    else:
        text = repr(v)
    return text if len(text) <= 80 else text[:77] + "..."
