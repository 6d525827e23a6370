"""The sections of a scenario as frozen pydantic models (one field rule each)."""

from __future__ import annotations

from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, SerializerFunctionWrapHandler, model_serializer

from formtrack.safety import AVOIDANCE_GAIN

Num = Annotated[float, Field(strict=True)]
Positive = Annotated[float, Field(strict=True, gt=0)]
NonNegative = Annotated[float, Field(strict=True, ge=0)]
Count = Annotated[int, Field(strict=True, ge=0)]
Vec2 = Annotated[list[Num], Field(min_length=2, max_length=2)]
Pixels = Annotated[int, Field(strict=True, gt=0)]
Row3 = Annotated[list[Num], Field(min_length=3, max_length=3)]

#: Most output rows a run may ask for (t_final / output_dt + 1).
MAX_OUTPUT_ROWS = 10_000_000
#: Most robots a scenario may hold: memory bounds it. ``formtrack analyze`` peaks at about
#: 2.6 GB per 10^6 robots (docs/analysis.md), the compiled engine keeps O(n) state; twice the
#: largest preset (``fleet-million-unicycles``).
MAX_ROBOTS = 2_000_000
#: Largest gain or filter rate (k, km, 1/tau), 1/s: a nanosecond time constant. Beyond it the
#: products of gains and positions leave the precision (and at 1e308 the range) of a float.
MAX_RATE = 1e9
#: Longest horizon t_final and filter time constant tau (s): about 32 years.
MAX_SECONDS = 1e9
#: Most samples t_final / dt of a sampled run (the reference engine keeps two floats a sample).
MAX_SAMPLES = 100_000_000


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


FleetCount = Annotated[int, Field(strict=True, ge=1, le=MAX_ROBOTS)]
Rate = Annotated[float, Field(strict=True, gt=0, le=MAX_RATE)]
Seconds = Annotated[float, Field(strict=True, gt=0, le=MAX_SECONDS)]
TimeConstant = Annotated[float, Field(strict=True, gt=0, le=MAX_SECONDS)]  # >= 1/MAX_RATE: checks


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


RobotNumber = Annotated[int, Field(strict=True)]


class FormationSpec(_Spec):
    """``formation``: offsets c_21, c_32, ...: the position of R_i relative to R_(i+1).

    ``repeat: [cx, cy]`` instead of ``offsets`` uses the same offset for every link.
    ``parents`` makes the formation a tree: one entry per robot, R_1 first, each the number
    (1-based) of the robot it follows, null for the one leader; ``offsets`` then holds one row
    per follower in robot order (the leader skipped), its position relative to its parent.
    ``parents: [2, 3, ..., n, null]`` is the chain.
    """

    offsets: list[Vec2] | None = None
    repeat: Vec2 | None = None
    parents: list[RobotNumber | None] | None = None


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


#: Fastest operator reference and its largest acceleration (m/s, m/s^2): far beyond any lab
#: robot, small enough that a shaped path stays in :data:`formtrack.paths.check.MAX_PATH_VALUE`.
MAX_OPERATOR_SPEED = 1e3


class OperatorSpec(_Spec):
    """``path: {type: operator, start, max_speed, max_accel}``: m(t) made online by an
    operator (``formtrack console``), shaped so |dm/dt| <= max_speed, |d2m/dt2| <= max_accel.

    Run offline (``formtrack run``), no operator gives input and the reference holds still at
    ``start``.
    """

    type: Literal["operator"]
    start: Vec2 = [0.0, 0.0]
    max_speed: Annotated[float, Field(strict=True, gt=0, le=MAX_OPERATOR_SPEED)] = 0.1
    max_accel: Annotated[float, Field(strict=True, gt=0, le=MAX_OPERATOR_SPEED)] = 0.2


class RecordedSpec(_Spec):
    """``path: {type: recorded, times, points, velocities}``: a recorded m(t) (an operator's
    run): cubic Hermite through the samples with their velocities (exact for the shaper's
    paths), or piecewise linear without ``velocities``; the end points hold outside."""

    type: Literal["recorded"]
    times: list[Num]
    points: list[Vec2]
    velocities: list[Vec2] | None = None


PathSpec = Annotated[
    CircleSpec
    | LineSpec
    | LemniscateSpec
    | WaypointsSpec
    | ExpressionSpec
    | OperatorSpec
    | RecordedSpec,
    Field(discriminator="type"),
]


class ControlSpec(_Spec):
    """``control``: the law, its velocity source and gains."""

    law: Literal["gamma1", "gamma2", "none"] = "gamma1"
    velocities: Literal["exact", "approximate"] = "exact"
    k: Rate = 1.0
    km: Rate = 1.0
    tau: TimeConstant | None = None
    filter_init: Literal["zero", "measured"] = "zero"


class SimulationSpec(_Spec):
    """``simulation``: engine, horizon and output grid.

    ``allow_unstable: true`` runs a sampled scenario whose period is beyond the stability limit
    ``dt < 2 / max(k, km)`` (refused otherwise); it is written out only when set.
    """

    mode: Literal["continuous", "sampled"] = "continuous"
    t_final: Seconds = 40.0
    dt: Positive = 0.008
    output_dt: Positive | None = None
    method: Literal["auto", "exact", "RK45", "DOP853", "Radau", "BDF", "LSODA"] = "auto"
    rtol: Positive = 1e-9
    atol: Positive = 1e-11
    engine: Literal["auto", "reference", "compiled"] = "auto"
    allow_unstable: Annotated[bool, Field(strict=True)] = False

    @model_serializer(mode="wrap")
    def _drop_defaults(self, handler: SerializerFunctionWrapHandler) -> dict[str, Any]:
        # allow_unstable appears in a resolved scenario only when it is set, so the scenario
        # files of ordinary runs stay as they were.
        out: dict[str, Any] = handler(self)
        if not self.allow_unstable:
            out.pop("allow_unstable", None)
        return out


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
    avoidance_gain: Positive = AVOIDANCE_GAIN
