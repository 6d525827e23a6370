"""Scenario files: the one place where user input is parsed and validated.

A scenario is YAML (or a mapping) with the sections ``robots``, ``formation``, ``path``,
``control`` and ``simulation``; :func:`load_scenario` turns it into a frozen
:class:`Scenario` or raises :class:`~formtrack.errors.ScenarioError` with one line naming the
field path, the rule and the bad value (``control.k must be > 0, got -0.5``). The core trusts
a :class:`Scenario` and checks only array shapes. See ``docs/scenario-format.md``.
"""

from __future__ import annotations

import difflib
import math
from collections.abc import Mapping
from pathlib import Path as FilePath
from typing import Annotated, Any, Literal

import numpy as np
import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError

from formtrack._types import FloatArray
from formtrack.errors import ScenarioError
from formtrack.formation import Formation
from formtrack.laws import Law
from formtrack.models import PointModel, RobotModel, UnicycleModel
from formtrack.paths import Circle, Formula, Lemniscate, Line, Path, Waypoints
from formtrack.paths.expression import ExpressionError
from formtrack.sensing import Sensing

Num = Annotated[float, Field(strict=True)]
Positive = Annotated[float, Field(strict=True, gt=0)]
NonNegative = Annotated[float, Field(strict=True, ge=0)]
Count = Annotated[int, Field(strict=True, ge=0)]
Vec2 = Annotated[list[Num], Field(min_length=2, max_length=2)]

#: Most output rows a run may ask for (t_final / output_dt + 1).
MAX_OUTPUT_ROWS = 10_000_000


class _Spec(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)


class PointRobotsSpec(_Spec):
    """``robots`` for point robots: initial positions, one row per robot, the leader last."""

    model: Literal["point"] = "point"
    initial: list[list[Num]] = Field(min_length=1)


class UnicycleRobotsSpec(_Spec):
    """``robots`` for unicycles: initial ``[x, y, theta]`` rows and the platform's geometry."""

    model: Literal["unicycle"]
    initial: list[list[Num]] = Field(min_length=1)
    offset_distance: Num = 0.15
    wheel_radius: Positive = 0.03
    axle_length: Positive = 0.25
    max_wheel_speed: Positive | None = None
    quantize_commands: Annotated[bool, Field(strict=True)] = False


RobotsSpec = Annotated[PointRobotsSpec | UnicycleRobotsSpec, Field(discriminator="model")]
ROBOT_MODELS = ("point", "unicycle")


class FormationSpec(_Spec):
    """``formation``: offsets c_21, c_32, ...: the position of R_i relative to R_(i+1)."""

    offsets: list[Vec2]


class CircleSpec(_Spec):
    """``path: {type: circle, center, radius, omega, phase}``."""

    type: Literal["circle"]
    center: Vec2
    radius: Positive
    omega: Num
    phase: Num = 0.0


class LineSpec(_Spec):
    """``path: {type: line, start, velocity}``."""

    type: Literal["line"]
    start: Vec2
    velocity: Vec2


class LemniscateSpec(_Spec):
    """``path: {type: lemniscate, center, size, omega}`` (figure-eight of Gerono)."""

    type: Literal["lemniscate"]
    center: Vec2 = [0.0, 0.0]
    size: Positive
    omega: Num


class WaypointsSpec(_Spec):
    """``path: {type: waypoints, times, points, ends}``: a C2 cubic spline."""

    type: Literal["waypoints"]
    times: list[Num]
    points: list[Vec2]
    ends: Literal["natural", "clamped", "periodic"] = "natural"


class ExpressionSpec(_Spec):
    """``path: {type: expression, x, y}``: formulas in ``t``."""

    type: Literal["expression"]
    x: str
    y: str


PathSpec = Annotated[
    CircleSpec | LineSpec | LemniscateSpec | WaypointsSpec | ExpressionSpec,
    Field(discriminator="type"),
]


class ControlSpec(_Spec):
    """``control``: the law, its velocity source and gains."""

    law: Literal["gamma1", "gamma2", "none"] = "gamma1"
    velocities: Literal["exact", "approximate"] = "exact"
    k: Positive = 1.0
    km: Positive = 1.0
    tau: Positive | None = None
    filter_init: Literal["zero", "measured"] = "zero"


class SimulationSpec(_Spec):
    """``simulation``: engine, horizon and output grid."""

    mode: Literal["continuous", "sampled"] = "continuous"
    t_final: Positive = 40.0
    dt: Positive = 0.008
    output_dt: Positive | None = None
    method: Literal["auto", "exact", "RK45", "DOP853", "Radau", "BDF", "LSODA"] = "auto"
    rtol: Positive = 1e-9
    atol: Positive = 1e-11


class SensingSpec(_Spec):
    """``sensing``: the measurement model of the sampled engine (every default is ideal)."""

    quantization: NonNegative = 0.0
    noise_std: NonNegative = 0.0
    heading_noise_std: NonNegative = 0.0
    latency_steps: Count = 0
    drop_rate: Annotated[float, Field(strict=True, ge=0, lt=1)] = 0.0
    seed: Count = 1
    comm_delay_steps: Count = 0


class SafetySpec(_Spec):
    """``safety``: the reactive inter-robot avoidance term (off when the radius is 0)."""

    avoidance_radius: NonNegative = 0.0
    avoidance_gain: Positive = 0.05


class Scenario(_Spec):
    """A validated scenario. Build the core objects with the ``build_*`` methods."""

    name: str | None = None
    description: str | None = None
    robots: RobotsSpec
    formation: FormationSpec
    path: PathSpec
    control: ControlSpec = ControlSpec()
    simulation: SimulationSpec = SimulationSpec()
    sensing: SensingSpec = SensingSpec()
    safety: SafetySpec = SafetySpec()

    @property
    def n_robots(self) -> int:
        """Number of robots n."""
        return len(self.robots.initial)

    def build_formation(self) -> Formation:
        """The chain of eq. (2)."""
        return Formation.chain(np.asarray(self.formation.offsets, dtype=np.float64).reshape(-1, 2))

    def build_path(self) -> Path:
        """The marching path object."""
        p = self.path
        if isinstance(p, CircleSpec):
            return Circle(np.array(p.center), p.radius, p.omega, p.phase)
        if isinstance(p, LineSpec):
            return Line(np.array(p.start), np.array(p.velocity))
        if isinstance(p, LemniscateSpec):
            return Lemniscate(np.array(p.center), p.size, p.omega)
        if isinstance(p, WaypointsSpec):
            return Waypoints(np.array(p.times), np.array(p.points), p.ends)
        return Formula.parse(p.x, p.y)

    def build_law(self) -> Law:
        """The control law with its gains."""
        c = self.control
        return Law(c.law, c.velocities, c.k, c.km, c.tau, c.filter_init)

    def initial_states(self) -> FloatArray:
        """``(n, d)`` initial states: positions (m), or ``[x, y, theta]`` for unicycles."""
        return np.asarray(self.robots.initial, dtype=np.float64)

    def initial_positions(self) -> FloatArray:
        """``(n, 2)`` initial controlled points (unicycles: alpha_i of eq. (29))."""
        return self.build_model().outputs(self.initial_states())

    def build_model(self) -> RobotModel:
        """The robots' kinematics and actuators."""
        r = self.robots
        if isinstance(r, UnicycleRobotsSpec):
            return UnicycleModel(
                r.offset_distance,
                r.wheel_radius,
                r.axle_length,
                r.max_wheel_speed,
                r.quantize_commands,
            )
        return PointModel()

    def build_sensing(self) -> Sensing:
        """The sampled engine's measurement model."""
        return Sensing(**self.sensing.model_dump())

    @property
    def output_dt(self) -> float:
        """The output period (s), resolved: 0.01 s (continuous) or dt (sampled) by default."""
        s = self.simulation
        if s.output_dt is not None:
            return s.output_dt
        return s.dt if s.mode == "sampled" else 0.01

    def time_grid(self) -> FloatArray:
        """Output times 0, output_dt, ..., t_final."""
        s = self.simulation
        return np.linspace(0.0, s.t_final, round(s.t_final / self.output_dt) + 1)

    def to_dict(self) -> dict[str, Any]:
        """The fully resolved scenario (every default filled in) as plain data."""
        return self.model_dump(mode="json")

    def to_yaml(self) -> str:
        """The fully resolved scenario as YAML; loading it gives the same scenario."""
        return yaml.safe_dump(self.to_dict(), sort_keys=False, default_flow_style=None)


_SECTIONS: dict[str, type[_Spec]] = {
    "": Scenario,
    "robots.point": PointRobotsSpec,
    "robots.unicycle": UnicycleRobotsSpec,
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
}
PATH_TYPES = ("circle", "line", "lemniscate", "waypoints", "expression")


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
            f"simulation; got {_kind(data)}"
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
        raise ScenarioError(prefix + _describe(errs[0]) + more) from None
    try:
        _check(scenario)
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
    from formtrack.presets import preset_names

    path = FilePath(source)
    if not path.is_file() and str(source) in preset_names():
        return load_preset(str(source))
    return parse_scenario(read_yaml(path, str(source)), str(source))


def load_preset(name: str) -> Scenario:
    """Load the bundled preset ``name`` (``formtrack scenarios`` lists them)."""
    from formtrack.presets import preset_names, preset_path

    if name not in preset_names():
        close = difflib.get_close_matches(name, preset_names(), n=1)
        hint = f"; did you mean '{close[0]}'?" if close else ""
        raise ScenarioError(f"no preset named '{name}'{hint}")
    return parse_scenario(read_yaml(preset_path(name), name), name)


def read_yaml(path: FilePath, label: str) -> Any:
    """Read a YAML file safely (no tags, no duplicate keys) with one-line errors."""
    from formtrack.presets import preset_names

    if not path.exists():
        hint = ""
        close = difflib.get_close_matches(label, preset_names(), n=1)
        if close:
            hint = f"; did you mean the preset '{close[0]}'?"
        raise ScenarioError(
            f"no scenario file or preset named '{label}'{hint} (formtrack scenarios lists presets)"
        )
    if path.is_dir():
        raise ScenarioError(f"{label}: is a directory, not a scenario file")
    try:
        text = path.read_text(encoding="utf-8")
    except UnicodeDecodeError:
        raise ScenarioError(f"{label}: is not UTF-8 text") from None
    except OSError as exc:
        raise ScenarioError(f"{label}: cannot be read ({exc.strerror})") from None
    try:
        return yaml.load(text, Loader=_UniqueKeyLoader)
    except yaml.MarkedYAMLError as exc:
        mark = exc.problem_mark
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark else ""
        raise ScenarioError(f"{label}: invalid YAML{where}: {exc.problem}") from None
    except yaml.YAMLError as exc:
        raise ScenarioError(f"{label}: invalid YAML: {exc}") from None


class _UniqueKeyLoader(yaml.SafeLoader):
    """SafeLoader that rejects duplicate keys (PyYAML silently keeps the last one)."""


def _construct_mapping(loader: yaml.SafeLoader, node: yaml.MappingNode, deep: bool = False) -> Any:
    seen: set[Any] = set()
    for key_node, _ in node.value:
        key = loader.construct_object(key_node, deep=deep)
        if key in seen:
            raise yaml.constructor.ConstructorError(
                None, None, f"duplicate key {key!r}", key_node.start_mark
            )
        seen.add(key)
    return loader.construct_mapping(node, deep=deep)


_UniqueKeyLoader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG, _construct_mapping)


def _check(s: Scenario) -> None:
    """Rules that span fields (pydantic checked each field alone)."""
    n = s.n_robots
    unicycle = isinstance(s.robots, UnicycleRobotsSpec)
    width, names = (3, "x, y, theta") if unicycle else (2, "x, y")
    for i, row in enumerate(s.robots.initial):
        if len(row) != width:
            raise ScenarioError(
                f"robots.initial[{i}] has {len(row)} numbers; {s.robots.model} robots need "
                f"{width} ({names}), got {_show(row)}"
            )
    if isinstance(s.robots, UnicycleRobotsSpec) and s.robots.offset_distance == 0:
        raise ScenarioError(
            "robots.offset_distance must be non-zero (the decoupling matrix of eq. (30) has "
            "determinant l), got 0"
        )
    if len(s.formation.offsets) != n - 1:
        raise ScenarioError(
            f"formation.offsets has {_rows(len(s.formation.offsets))} but robots.initial has {n}; "
            f"expected {n - 1} (one offset per follower)"
        )
    c = s.control
    if c.velocities == "approximate" and c.tau is None:
        raise ScenarioError("control.tau is required when control.velocities is 'approximate'")
    p = s.path
    if isinstance(p, WaypointsSpec):
        _check_waypoints(p)
    if isinstance(p, ExpressionSpec):
        for axis in ("x", "y"):
            try:
                Formula.parse(p.x if axis == "x" else "0", p.y if axis == "y" else "0")
            except ExpressionError as exc:
                raise ScenarioError(f"path.{axis}: {exc}") from None
    sim = s.simulation
    _check_mode(s)
    output_dt = s.output_dt
    if output_dt > sim.t_final:
        raise ScenarioError(
            f"simulation.output_dt must be <= simulation.t_final ({sim.t_final:g}), "
            f"got {output_dt:g}"
        )
    steps = sim.t_final / output_dt
    if abs(steps - round(steps)) > 1e-9 * max(1.0, steps):
        raise ScenarioError(
            f"simulation.output_dt must divide simulation.t_final ({sim.t_final:g}) into whole "
            f"steps, got {output_dt:g} ({steps:.6g} steps)"
        )
    if steps + 1 > MAX_OUTPUT_ROWS:
        raise ScenarioError(
            f"simulation.output_dt gives {int(steps) + 1} output rows; at most {MAX_OUTPUT_ROWS} "
            f"(raise output_dt), got {output_dt:g}"
        )
    if sim.method == "exact" and not isinstance(p, CircleSpec | LineSpec | LemniscateSpec):
        raise ScenarioError(
            "simulation.method 'exact' needs a circle, line or lemniscate path, "
            f"got path.type '{p.type}'"
        )


def _whole(a: float, b: float) -> bool:
    q = a / b
    return abs(q - round(q)) <= 1e-9 * max(1.0, q)


def _check_mode(s: Scenario) -> None:
    sim = s.simulation
    if sim.mode == "sampled":
        if sim.dt > sim.t_final:
            raise ScenarioError(
                f"simulation.dt must be <= simulation.t_final ({sim.t_final:g}), got {sim.dt:g}"
            )
        if not _whole(sim.t_final, sim.dt):
            raise ScenarioError(
                f"simulation.dt must divide simulation.t_final ({sim.t_final:g}) into whole "
                f"periods, got {sim.dt:g}"
            )
        if sim.output_dt is not None and not _whole(sim.output_dt, sim.dt):
            raise ScenarioError(
                f"simulation.output_dt must be a multiple of simulation.dt ({sim.dt:g}) in "
                f"sampled mode, got {sim.output_dt:g}"
            )
        if sim.method != "auto":
            raise ScenarioError(
                "simulation.method applies to mode 'continuous' (the sampled engine is exact "
                f"between samples), got {sim.method!r}"
            )
        return
    for section, spec in (("sensing", s.sensing), ("safety", s.safety)):
        default = type(spec)()
        for key in type(spec).model_fields:
            if key != "seed" and getattr(spec, key) != getattr(default, key):
                raise ScenarioError(
                    f"{section}.{key} applies to simulation.mode 'sampled', got "
                    f"{_show(getattr(spec, key))} with mode 'continuous'"
                )


def _check_waypoints(p: WaypointsSpec) -> None:
    if len(p.times) != len(p.points):
        raise ScenarioError(
            f"path.times has {len(p.times)} entries but path.points has {len(p.points)}; "
            "they must match"
        )
    if len(p.times) < 2:
        raise ScenarioError(f"path.points must have at least 2 waypoints, got {len(p.points)}")
    d = np.diff(p.times)
    if np.any(d <= 0):
        i = int(np.flatnonzero(d <= 0)[0]) + 1
        raise ScenarioError(
            f"path.times must be strictly increasing, got {_show(p.times[i])} "
            f"after {_show(p.times[i - 1])}"
        )
    if p.ends == "periodic" and p.points[0] != p.points[-1]:
        raise ScenarioError(
            f"path.ends 'periodic' needs the first and last points equal, got {_show(p.points[0])} "
            f"and {_show(p.points[-1])}"
        )


# ---------------------------------------------------------------------------- messages


def _describe(err: Mapping[str, Any]) -> str:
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
        model = _SECTIONS.get(section or parent)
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
        return f"{where}.{key} must be one of {', '.join(options)}, got {_show(tag)}{hint}"
    if kind == "literal_error":
        expected = str(ctx.get("expected", ""))
        choices = [o.strip(" '") for o in expected.replace(" or ", ",").split(",")]
        close = (
            difflib.get_close_matches(str(value), choices, n=1) if isinstance(value, str) else []
        )
        hint = f"; did you mean '{close[0]}'?" if close else ""
        return f"{where} must be one of {expected}, got {_show(value)}{hint}"
    if kind in ("too_short", "too_long"):
        lo, hi = ctx.get("min_length"), ctx.get("max_length")
        if 2 in (lo, hi):
            need = "be a pair of numbers [x, y]"
        elif kind == "too_short":
            need = f"have at least {lo} entr{'y' if lo == 1 else 'ies'}"
        else:
            need = f"have at most {hi} entries"
        return f"{where} must {need}, got {_show(value)}"
    return f"{where} {_rule(kind, ctx, err)}, got {_show(value)}"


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
        return f"must be {op} {_show(ctx.get(key))}"
    return _TYPES.get(kind, str(err.get("msg", "is invalid")).lower())


def _rows(k: int) -> str:
    return f"{k} row" if k == 1 else f"{k} rows"


def _dotted(loc: list[Any]) -> str:
    out = ""
    for part in loc:
        out += f"[{part}]" if isinstance(part, int) else (f".{part}" if out else str(part))
    return out


def _kind(v: Any) -> str:
    if v is None:
        return "an empty document"
    if isinstance(v, list):
        return "a list"
    if isinstance(v, str):
        return "a string"
    return f"a {type(v).__name__}"


def _show(v: Any) -> str:
    if isinstance(v, float) and not math.isfinite(v):
        return str(v)
    if isinstance(v, float) and v.is_integer() and abs(v) < 1e15:
        return str(int(v))
    if isinstance(v, str):
        text = repr(v)
    elif isinstance(v, Mapping):
        text = "{" + ", ".join(f"{k}: {_show(x)}" for k, x in v.items()) + "}"
    elif isinstance(v, list | tuple):
        text = "[" + ", ".join(_show(x) for x in v) + "]"
    elif v is None:
        text = "null"
    else:
        text = repr(v)
    return text if len(text) <= 80 else text[:77] + "..."
