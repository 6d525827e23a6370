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
Pixels = Annotated[int, Field(strict=True, gt=0)]
Row3 = Annotated[list[Num], Field(min_length=3, max_length=3)]

#: Most output rows a run may ask for (t_final / output_dt + 1).
MAX_OUTPUT_ROWS = 10_000_000


class _Spec(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)


class LayoutSpec(_Spec):
    """``robots.layout``: where ``robots.count`` robots start, instead of listing rows.

    ``type: line``: R_i at ``origin + (i - 1) spacing``, all with heading ``heading`` (rad,
    unicycles only).
    """

    type: Literal["line"] = "line"
    origin: Vec2 = [0.0, 0.0]
    spacing: Vec2
    heading: Num = 0.0


FleetCount = Annotated[int, Field(strict=True, ge=1)]


class PointRobotsSpec(_Spec):
    """``robots`` for point robots: initial positions, one row per robot, the leader last."""

    model: Literal["point"] = "point"
    initial: Annotated[list[list[Num]], Field(min_length=1)] | None = None
    count: FleetCount | None = None
    layout: LayoutSpec | None = None


class UnicycleRobotsSpec(_Spec):
    """``robots`` for unicycles: initial ``[x, y, theta]`` rows and the platform's geometry."""

    model: Literal["unicycle"]
    initial: Annotated[list[list[Num]], Field(min_length=1)] | None = None
    count: FleetCount | None = None
    layout: LayoutSpec | None = None
    offset_distance: Num = 0.15
    wheel_radius: Positive = 0.03
    axle_length: Positive = 0.25
    max_wheel_speed: Positive | None = None
    quantize_commands: Annotated[bool, Field(strict=True)] = False


RobotsSpec = Annotated[PointRobotsSpec | UnicycleRobotsSpec, Field(discriminator="model")]
ROBOT_MODELS = ("point", "unicycle")


class FormationSpec(_Spec):
    """``formation``: offsets c_21, c_32, ...: the position of R_i relative to R_(i+1).

    ``repeat: [cx, cy]`` instead of ``offsets`` uses the same offset for every link.
    """

    offsets: list[Vec2] | None = None
    repeat: Vec2 | None = None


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
    engine: Literal["auto", "reference", "compiled"] = "auto"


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


class CameraSpec(_Spec):
    """``live.camera``: where the live loop's frames come from (``--emulate`` films its own)."""

    source: Literal["opencv", "genicam", "folder"] = "opencv"
    device: Annotated[int, Field(strict=True, ge=0)] | str = 0
    serial: str | None = None
    fps: Positive | None = None
    resolution: list[Pixels] | None = None
    exposure_us: Positive | None = None


class TrackerSpec(_Spec):
    """``live.tracker``: the two white marks of each robot and how they are followed."""

    threshold: Annotated[int, Field(strict=True, ge=1, le=254)] = 100
    rear_diameter: Positive = 0.06
    front_diameter: Positive = 0.04
    pair_tolerance: Annotated[float, Field(strict=True, gt=0, lt=1)] = 0.3
    gate: Positive = 0.05
    acquire_gate: Positive = 0.3


class LinkSpec(_Spec):
    """``live.robots``: one serial port per robot (the paper's Bluetooth links)."""

    model: Literal["create", "create2"] = "create"
    ports: list[str] = []
    baud: Annotated[int, Field(strict=True, gt=0)] | None = None
    mode: Literal["safe", "full"] = "safe"
    command_interval: Annotated[float, Field(strict=True, ge=0.015)] = 0.015
    reply_timeout: Positive = 1.0


class LiveSafetySpec(_Spec):
    """``live.safety``: the watchdog, the arena and the limits of a live run."""

    watchdog_timeout: Positive = 0.25
    stall_timeout: Positive = 0.25
    arena: list[Vec2] | None = None
    max_wheel_speed: Annotated[float, Field(strict=True, gt=0, le=0.5)] = 0.5
    min_distance: NonNegative = 0.35
    saturation_allowed_s: NonNegative = 5.0


class DeadlinesSpec(_Spec):
    """``live.deadlines``: per-stage budgets of one frame (ms); a frame over one is a miss."""

    track_ms: Positive = 2.0
    control_ms: Positive = 1.0
    send_ms: Positive = 2.0
    total_ms: Positive = 4.0


class FaultSpec(_Spec):
    """``live.emulate.faults[i]``: hide a robot from the camera, or unplug its link."""

    type: Literal["hide", "unplug"]
    robot: Annotated[int, Field(strict=True, ge=1)]
    at: NonNegative
    until: Positive | None = None


class EmulateSpec(_Spec):
    """``live.emulate``: the synthetic camera and the emulated Creates of ``--emulate``."""

    resolution: list[Pixels] = [1024, 768]
    view: list[Vec2] | None = None
    height: Positive = 2.5
    tilt: Annotated[float, Field(strict=True, ge=0, le=30)] = 0.0
    distortion: Annotated[list[Num], Field(min_length=5, max_length=5)] | None = None
    blur: NonNegative = 0.7
    noise: NonNegative = 1.5
    exposure: Positive = 1.0
    update_period: NonNegative = 0.015
    seed: Count = 0
    faults: list[FaultSpec] = []


class LiveSpec(_Spec):
    """``live``: the real-time platform of Section 6 (``formtrack live``)."""

    camera: CameraSpec = CameraSpec()
    calibration: str | None = None
    tracker: TrackerSpec = TrackerSpec()
    robots: LinkSpec = LinkSpec()
    safety: LiveSafetySpec = LiveSafetySpec()
    deadlines: DeadlinesSpec = DeadlinesSpec()
    emulate: EmulateSpec = EmulateSpec()
    log_flush: Annotated[float, Field(strict=True, gt=0, le=1)] = 0.2


class CalibrationSpec(_Spec):
    """A camera calibration file: floor points seen in the image (``formtrack calibrate``)."""

    image_points: list[Vec2] = Field(min_length=4)
    world_points: list[Vec2] = Field(min_length=4)
    camera_matrix: Annotated[list[Row3], Field(min_length=3, max_length=3)] | None = None
    distortion: Annotated[list[Num], Field(min_length=4, max_length=8)] | None = None
    resolution: list[Pixels] | None = None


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
    live: LiveSpec | None = None

    @property
    def n_robots(self) -> int:
        """Number of robots n."""
        r = self.robots
        return len(r.initial) if r.initial is not None else int(r.count or 0)

    def formation_offsets(self) -> FloatArray:
        """``(n - 1, 2)`` offsets c_21, c_32, ... (m), or ``(2,)`` when one serves every link."""
        f = self.formation
        if f.repeat is not None:
            return np.asarray(f.repeat, dtype=np.float64)
        return np.asarray(f.offsets or [], dtype=np.float64).reshape(-1, 2)

    def build_formation(self) -> Formation:
        """The chain of eq. (2)."""
        c = self.formation_offsets()
        if c.shape == (2,):
            c = np.tile(c, (self.n_robots - 1, 1))
        return Formation.chain(c)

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
        r = self.robots
        if r.initial is not None or r.layout is None:
            return np.asarray(r.initial, dtype=np.float64)
        n = self.n_robots
        pos = np.asarray(r.layout.origin) + np.arange(n)[:, None] * np.asarray(r.layout.spacing)
        if isinstance(r, UnicycleRobotsSpec):
            pos = np.column_stack([pos, np.full(n, float(r.layout.heading))])
        out: FloatArray = pos.astype(np.float64)
        return out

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
    "live": LiveSpec,
    "live.camera": CameraSpec,
    "live.tracker": TrackerSpec,
    "live.robots": LinkSpec,
    "live.safety": LiveSafetySpec,
    "live.deadlines": DeadlinesSpec,
    "live.emulate": EmulateSpec,
    "calibration": CalibrationSpec,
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


def _check_fleet(s: Scenario) -> None:
    """robots.count/layout against robots.initial, formation.repeat against offsets."""
    r, f = s.robots, s.formation
    if r.initial is not None and r.count is not None:
        raise ScenarioError(
            f"robots.initial and robots.count are mutually exclusive; give one, got "
            f"{_rows(len(r.initial))} and count {r.count}"
        )
    if r.layout is not None and r.count is None:
        raise ScenarioError("robots.layout needs robots.count, got a layout and no count")
    if r.count is not None and r.layout is None:
        raise ScenarioError(f"robots.layout is required with robots.count, got count {r.count}")
    if r.initial is None and r.count is None:
        raise ScenarioError(
            "robots.initial is required (one row per robot), or robots.count with robots.layout"
        )
    if r.layout is not None and r.layout.heading != 0 and not isinstance(r, UnicycleRobotsSpec):
        raise ScenarioError(
            f"robots.layout.heading applies to unicycle robots, got {_show(r.layout.heading)} "
            f"with model '{r.model}'"
        )
    if f.offsets is not None and f.repeat is not None:
        raise ScenarioError(
            "formation.offsets and formation.repeat are mutually exclusive; give one, got both"
        )
    if f.offsets is None and f.repeat is None:
        raise ScenarioError(
            "formation.offsets is required (one [cx, cy] per follower), or formation.repeat"
        )


def _check_engine(s: Scenario) -> None:
    """simulation.engine 'compiled': sampled mode, ideal or quantised sensing, no avoidance."""
    sim = s.simulation
    if sim.engine != "compiled":
        return
    if sim.mode != "sampled":
        raise ScenarioError(
            f"simulation.engine 'compiled' needs simulation.mode 'sampled', got '{sim.mode}'"
        )
    for key in ("noise_std", "heading_noise_std", "latency_steps", "drop_rate", "comm_delay_steps"):
        value = getattr(s.sensing, key)
        if value != 0:
            raise ScenarioError(
                f"simulation.engine 'compiled' supports ideal or quantised sensing only; "
                f"sensing.{key} must be 0, got {_show(value)} (use engine 'reference')"
            )
    if s.safety.avoidance_radius != 0:
        raise ScenarioError(
            "simulation.engine 'compiled' has no avoidance; safety.avoidance_radius must be 0, "
            f"got {_show(s.safety.avoidance_radius)} (use engine 'reference')"
        )


def _check(s: Scenario) -> None:
    """Rules that span fields (pydantic checked each field alone)."""
    _check_fleet(s)
    _check_engine(s)
    n = s.n_robots
    unicycle = isinstance(s.robots, UnicycleRobotsSpec)
    width, names = (3, "x, y, theta") if unicycle else (2, "x, y")
    for i, row in enumerate(s.robots.initial or []):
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
    offsets = s.formation.offsets
    if offsets is not None and len(offsets) != n - 1:
        have = f"robots.initial has {n}" if s.robots.initial is not None else f"robots.count is {n}"
        raise ScenarioError(
            f"formation.offsets has {_rows(len(offsets))} but {have}; "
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
    if s.live is not None:
        _check_live(s, s.live)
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


def _check_live(s: Scenario, live: LiveSpec) -> None:
    """Rules of the ``live`` section that span fields."""
    n = s.n_robots
    if not isinstance(s.robots, UnicycleRobotsSpec):
        raise ScenarioError(
            "live applies to unicycle robots (the Creates of Section 6), got robots.model "
            f"'{s.robots.model}'"
        )
    if s.robots.offset_distance < 0:
        raise ScenarioError(
            "robots.offset_distance must be > 0 for a live run (the front mark is l ahead of "
            f"the rear one), got {_show(s.robots.offset_distance)}"
        )
    ports = live.robots.ports
    if ports and len(ports) != n:
        raise ScenarioError(
            f"live.robots.ports has {len(ports)} entr{'y' if len(ports) == 1 else 'ies'} but "
            f"robots.initial has {n}; expected {n} (one port per robot)"
        )
    twice = [p for i, p in enumerate(ports) if p in ports[:i]]
    if twice:
        raise ScenarioError(
            f"live.robots.ports lists {_show(twice[0])} twice; each robot needs its own port"
        )
    for key, size in (
        ("live.camera.resolution", live.camera.resolution),
        ("live.emulate.resolution", live.emulate.resolution),
    ):
        if size is not None and len(size) != 2:
            raise ScenarioError(f"{key} must be [width, height] in pixels, got {_show(size)}")
    for key, box in (
        ("live.safety.arena", live.safety.arena),
        ("live.emulate.view", live.emulate.view),
    ):
        if box is not None and (
            len(box) != 2 or not (box[0][0] < box[1][0] and box[0][1] < box[1][1])
        ):
            raise ScenarioError(
                f"{key} must be [[xmin, ymin], [xmax, ymax]] with xmin < xmax and ymin < ymax, "
                f"got {_show(box)}"
            )
    tr = live.tracker
    if tr.rear_diameter <= tr.front_diameter:
        raise ScenarioError(
            "live.tracker.rear_diameter must be > live.tracker.front_diameter (rear and front "
            f"marks are told apart by size), got {_show(tr.rear_diameter)} and "
            f"{_show(tr.front_diameter)}"
        )
    l = s.robots.offset_distance
    if (tr.rear_diameter + tr.front_diameter) / 2 >= l:
        raise ScenarioError(
            "live.tracker: the marks overlap; (rear_diameter + front_diameter) / 2 must be < "
            f"robots.offset_distance ({_show(l)}), got "
            f"{_show((tr.rear_diameter + tr.front_diameter) / 2)}"
        )
    arena = live.safety.arena
    if arena is not None:
        (x0, y0), (x1, y1) = arena
        for i, row in enumerate(s.initial_states().tolist()):
            if not (x0 <= row[0] <= x1 and y0 <= row[1] <= y1):
                raise ScenarioError(
                    f"robots.initial[{i}] starts outside live.safety.arena {_show(arena)}, got "
                    f"{_show(row[:2])}"
                )
    camera = live.camera
    if camera.source in ("folder", "genicam") and not isinstance(camera.device, str):
        what = "a folder of images" if camera.source == "folder" else "a GenTL producer (.cti)"
        raise ScenarioError(
            f"live.camera.device must be {what} for source '{camera.source}', got "
            f"{_show(camera.device)}"
        )
    for i, f in enumerate(live.emulate.faults):
        where = f"live.emulate.faults[{i}]"
        if f.robot > n:
            raise ScenarioError(
                f"{where}.robot must be <= {n} (the number of robots), got {f.robot}"
            )
        if f.until is not None and f.type == "unplug":
            raise ScenarioError(
                f"{where}.until applies to type 'hide' (an unplugged link stays unplugged), got "
                f"{_show(f.until)}"
            )
        if f.until is not None and f.until <= f.at:
            raise ScenarioError(f"{where}.until must be > at ({_show(f.at)}), got {_show(f.until)}")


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
    if not path.is_file():
        raise ScenarioError(
            f"calibration file '{source}' not found (formtrack calibrate makes one)"
        )
    data = read_yaml(path, str(source))
    if not isinstance(data, Mapping):
        raise ScenarioError(
            f"{source}: a calibration file must be a mapping with keys image_points, "
            f"world_points; got {_kind(data)}"
        )
    try:
        spec = _CalibrationFile.model_validate({"calibration": dict(data)}).calibration
    except ValidationError as exc:
        errs = sorted(exc.errors(), key=lambda e: e["type"] != "extra_forbidden")  # typos first
        raise ScenarioError(f"{source}: {_describe(errs[0])}") from None
    try:
        _check_calibration(spec)
    except ScenarioError as exc:
        raise ScenarioError(f"{source}: {exc}") from None
    return spec


def _check_calibration(c: CalibrationSpec) -> None:
    if len(c.image_points) != len(c.world_points):
        raise ScenarioError(
            f"calibration.image_points has {len(c.image_points)} entries but "
            f"calibration.world_points has {len(c.world_points)}; they must match"
        )
    for key in ("world_points", "image_points"):
        pts = np.asarray(getattr(c, key), dtype=np.float64)
        sv = np.linalg.svd(pts - pts.mean(axis=0), compute_uv=False)
        if not sv[0] > 0 or sv[1] < 1e-3 * sv[0]:
            raise ScenarioError(
                f"calibration.{key} must not all lie on one line (a homography needs 4 points "
                f"in general position), got {_show(getattr(c, key))}"
            )
    if c.distortion is not None and c.camera_matrix is None:
        raise ScenarioError(
            "calibration.distortion needs calibration.camera_matrix (the distortion model is "
            "in its pixel units)"
        )
    if c.resolution is not None and len(c.resolution) != 2:
        raise ScenarioError(
            f"calibration.resolution must be [width, height] in pixels, got {_show(c.resolution)}"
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
