"""The validated :class:`Scenario` and the core objects it builds."""

from __future__ import annotations

from typing import Any

import numpy as np

from formtrack._types import FloatArray
from formtrack.formation import Formation
from formtrack.laws import Law
from formtrack.models import PointModel, RobotModel, UnicycleModel
from formtrack.paths import Circle, Formula, Lemniscate, Line, Path, Waypoints
from formtrack.paths.operator import OperatorPath, Recorded
from formtrack.scenario.live import LiveSpec
from formtrack.scenario.specs import (
    CircleSpec,
    ControlSpec,
    FormationSpec,
    LemniscateSpec,
    LineSpec,
    OperatorSpec,
    PathSpec,
    RecordedSpec,
    RobotsSpec,
    SafetySpec,
    SensingSpec,
    SimulationSpec,
    UnicycleRobotsSpec,
    WaypointsSpec,
    _Spec,
)
from formtrack.scenario.transport import TransportSpec
from formtrack.sensing import Sensing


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
    transport: TransportSpec | None = None

    @property
    def n_robots(self) -> int:
        """Number of robots n."""
        r = self.robots
        return len(r.initial) if r.initial is not None else int(r.count or 0)

    def formation_offsets(self) -> FloatArray:
        """``(n - 1, 2)`` offsets (m), one per follower in robot order (the chain's c_21, c_32,
        ...), or ``(2,)`` when one serves every link."""
        f = self.formation
        if f.repeat is not None:
            return np.asarray(f.repeat, dtype=np.float64)
        return np.asarray(f.offsets or [], dtype=np.float64).reshape(-1, 2)

    @property
    def is_tree(self) -> bool:
        """True when ``formation.parents`` gives a formation other than the chain of eq. (2)."""
        p = self.formation.parents
        n = self.n_robots
        return p is not None and p != [*range(2, n + 1), None]

    def build_formation(self) -> Formation:
        """The chain of eq. (2), or the tree of ``formation.parents``."""
        c = self.formation_offsets()
        if c.shape == (2,):
            c = np.tile(c, (self.n_robots - 1, 1))
        parents = self.formation.parents
        if parents is None:
            return Formation.chain(c)
        rows = np.array([-1 if p is None else p - 1 for p in parents], dtype=np.int64)
        offsets = np.zeros((rows.shape[0], 2))
        offsets[rows >= 0] = c
        return Formation(rows, offsets)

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
        if isinstance(p, OperatorSpec):
            return OperatorPath(np.array(p.start), p.max_speed, p.max_accel)
        if isinstance(p, RecordedSpec):
            vel = None if p.velocities is None else np.array(p.velocities)
            return Recorded(np.array(p.times), np.array(p.points), vel)
        return Formula.parse(p.x, p.y)

    def with_path(self, path: Path, t_final: float | None = None) -> Scenario:
        """This scenario with ``path`` written out as its ``path`` section (an operator's run
        as ``type: recorded``), and ``simulation.t_final`` if given.

        Raises
        ------
        ScenarioError
            The path has no scenario form (only :class:`~formtrack.paths.operator.Recorded`
            and :class:`~formtrack.paths.operator.OperatorPath` do, here).
        """
        from formtrack.errors import ScenarioError

        if isinstance(path, OperatorPath):
            path = path.recorded()
        if not isinstance(path, Recorded):
            raise ScenarioError(f"a {type(path).__name__} path has no recorded form")
        vel = None if path.velocities is None else path.velocities.tolist()
        spec = RecordedSpec(
            type="recorded", times=path.times.tolist(), points=path.points.tolist(),
            velocities=vel,
        )  # fmt: skip
        update: dict[str, Any] = {"path": spec}
        if t_final is not None:
            update["simulation"] = self.simulation.model_copy(update={"t_final": t_final})
        return self.model_copy(update=update)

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
        from formtrack.files.yaml12 import dump_yaml

        return dump_yaml(self.to_dict(), sort_keys=False, default_flow_style=None)
