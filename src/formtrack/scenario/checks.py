"""Rules that span fields: what pydantic cannot check one field at a time."""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from formtrack.errors import ExpressionError, ScenarioError
from formtrack.paths import Formula
from formtrack.paths.check import MAX_PATH_VALUE, path_problem
from formtrack.scenario.live import CalibrationSpec, LiveSpec
from formtrack.scenario.messages import rows_of, show
from formtrack.scenario.model import Scenario
from formtrack.scenario.specs import (
    MAX_OUTPUT_ROWS,
    MAX_RATE,
    MAX_ROBOTS,
    MAX_SAMPLES,
    CircleSpec,
    ExpressionSpec,
    LemniscateSpec,
    LineSpec,
    RecordedSpec,
    UnicycleRobotsSpec,
    WaypointsSpec,
)
from formtrack.scenario.transport import check_transport
from formtrack.scenario.tree import check_parents


def _check_fleet(s: Scenario) -> None:
    """robots.count/layout against robots.initial, formation.repeat against offsets."""
    r, f = s.robots, s.formation
    if r.initial is not None and r.count is not None:
        raise ScenarioError(
            f"robots.initial and robots.count are mutually exclusive; give one, got "
            f"{rows_of(len(r.initial))} and count {r.count}"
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
            f"robots.layout.heading applies to unicycle robots, got {show(r.layout.heading)} "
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
    if r.initial is not None and len(r.initial) > MAX_ROBOTS:
        raise ScenarioError(
            f"robots.initial must have at most {MAX_ROBOTS} rows, got {len(r.initial)}"
        )


def _check_sizes(s: Scenario) -> None:
    """Initial positions and the formation's extent within MAX_PATH_VALUE metres (beyond, a
    float no longer resolves the errors; at 1e308 the law's products overflow)."""
    with np.errstate(over="ignore", invalid="ignore"):
        states = s.initial_states()
        c = s.formation_offsets()
        links = c if c.ndim == 2 else np.broadcast_to(c, (max(s.n_robots - 1, 0), 2))
        if s.formation.parents is not None and links.size:  # each robot's offset to the leader
            formation = s.build_formation()
            extent = float(np.abs(formation.accumulate(formation.offsets)).max())
        else:
            extent = float(np.abs(np.cumsum(links[::-1], axis=0)).max()) if links.size else 0.0
    if states.size:
        pos = np.abs(states[:, :2])
        worst = float(pos.max()) if np.isfinite(pos).all() else float("inf")
        if worst > MAX_PATH_VALUE:
            i = int(np.argmax(np.where(np.isfinite(pos), pos, np.inf).max(axis=1)))
            where = f"robots.initial[{i}]"
            if s.robots.initial is None:
                where = f"robots.layout: R{i + 1}"
            raise ScenarioError(
                f"{where} must lie within {MAX_PATH_VALUE:g} m of the origin, got "
                f"{show(states[i, :2].tolist())}"
            )
    if links.size and not extent <= MAX_PATH_VALUE:
        key = "formation.offsets" if s.formation.offsets is not None else "formation.repeat"
        raise ScenarioError(
            f"{key} must keep every robot within {MAX_PATH_VALUE:g} m of the leader (the "
            f"sum of the offsets down the {'tree' if s.formation.parents else 'chain'}), got "
            f"{extent:.3g} m"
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
                f"sensing.{key} must be 0, got {show(value)} (use engine 'reference')"
            )
    if s.is_tree:
        raise ScenarioError(
            "simulation.engine 'compiled' runs chains; formation.parents gives a tree "
            "(use engine 'reference')"
        )
    if s.safety.avoidance_radius != 0:
        raise ScenarioError(
            "simulation.engine 'compiled' has no avoidance; safety.avoidance_radius must be 0, "
            f"got {show(s.safety.avoidance_radius)} (use engine 'reference')"
        )


def check_scenario(s: Scenario) -> None:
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
                f"{width} ({names}), got {show(row)}"
            )
    if isinstance(s.robots, UnicycleRobotsSpec) and s.robots.offset_distance == 0:
        raise ScenarioError(
            "robots.offset_distance must be non-zero (the decoupling matrix of eq. (30) has "
            "determinant l), got 0"
        )
    offsets = s.formation.offsets
    have = f"robots.initial has {n}" if s.robots.initial is not None else f"robots.count is {n}"
    if s.formation.parents is not None:
        check_parents(s.formation.parents, n, have)
        have = f"formation.parents has {n - 1} follower{'s' if n != 2 else ''}"
    if offsets is not None and len(offsets) != n - 1:
        raise ScenarioError(
            f"formation.offsets has {rows_of(len(offsets))} but {have}; "
            f"expected {n - 1} (one offset per follower)"
        )
    _check_sizes(s)
    c = s.control
    if c.velocities == "approximate" and c.tau is None:
        raise ScenarioError("control.tau is required when control.velocities is 'approximate'")
    if c.tau is not None and c.tau < 1.0 / MAX_RATE:
        raise ScenarioError(
            f"control.tau must be >= {1.0 / MAX_RATE:g} s (a filter rate 1/tau of at most "
            f"{MAX_RATE:g} 1/s, as for k and km), got {show(c.tau)}"
        )
    p = s.path
    if isinstance(p, WaypointsSpec):
        _check_waypoints(p)
    if isinstance(p, RecordedSpec):
        _check_recorded(p)
    if isinstance(p, ExpressionSpec):
        for axis in ("x", "y"):
            try:
                Formula.parse(p.x if axis == "x" else "0", p.y if axis == "y" else "0")
            except ExpressionError as exc:
                raise ScenarioError(f"path.{axis}: {exc}") from None
    sim = s.simulation
    _check_mode(s)
    problem = _path_problem(s)
    if problem is not None:
        raise ScenarioError(f"path ({p.type}) over [0, {sim.t_final:g}] s: {problem}")
    if s.live is not None:
        _check_live(s, s.live)
    if s.transport is not None:
        check_transport(s.transport)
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


_PATH_PROBLEMS: dict[tuple[str, float], str | None] = {}
_PATH_PROBLEMS_MAX = 256


def _path_problem(s: Scenario) -> str | None:
    """:func:`~formtrack.paths.check.path_problem` of ``s.path``, once per path and horizon
    (a sweep validates many variants of one path)."""
    key = (s.path.model_dump_json(), float(s.simulation.t_final))
    if key not in _PATH_PROBLEMS:
        if len(_PATH_PROBLEMS) >= _PATH_PROBLEMS_MAX:
            _PATH_PROBLEMS.clear()
        _PATH_PROBLEMS[key] = path_problem(s.build_path(), key[1])
    return _PATH_PROBLEMS[key]


def max_stable_dt(s: Scenario) -> float:
    """Supremum of the stable sampling periods (s): ``2 / max(k, km)`` (``2 / km`` for n = 1).

    The closed form of :func:`formtrack.analysis.max_stable_dt` (the sampled loop's
    eigenvalues are ``1 - k dt``, ``1 - km dt`` and ``tau / (tau + dt)``); a test keeps the
    two equal.
    """
    c = s.control
    gains = [c.km] + ([c.k] if s.n_robots > 1 else [])
    return 2.0 / max(gains)


def _check_stability(s: Scenario) -> None:
    """A sampled period at or beyond the stability limit, unless ``allow_unstable``."""
    sim = s.simulation
    limit = max_stable_dt(s)
    if sim.dt >= limit and not sim.allow_unstable:
        which = "max(control.k, control.km)" if s.n_robots > 1 else "control.km"
        raise ScenarioError(
            f"simulation.dt must be < 2 / {which} = {limit:.6g} s (the largest stable sampling "
            f"period, as formtrack analyze predicts), got {sim.dt:g}; set "
            "simulation.allow_unstable: true to run it anyway"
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
        if sim.t_final / sim.dt > MAX_SAMPLES:
            raise ScenarioError(
                f"simulation.dt gives {sim.t_final / sim.dt:.3g} samples over t_final "
                f"{sim.t_final:g} s; at most {MAX_SAMPLES:.0e} (raise dt), got {sim.dt:g}"
            )
        _check_stability(s)
        return
    for section, spec in (("sensing", s.sensing), ("safety", s.safety)):
        default = type(spec)()
        for key in type(spec).model_fields:
            if key != "seed" and getattr(spec, key) != getattr(default, key):
                raise ScenarioError(
                    f"{section}.{key} applies to simulation.mode 'sampled', got "
                    f"{show(getattr(spec, key))} with mode 'continuous'"
                )


def _check_samples(times: list[float], rows: dict[str, list[list[float]] | None]) -> None:
    """``path.times`` strictly increasing, with one row of each of ``rows`` per time."""
    for name, values in rows.items():
        if values is not None and len(values) != len(times):
            raise ScenarioError(
                f"path.times has {len(times)} entries but path.{name} has {len(values)}; "
                "they must match"
            )
    d = np.diff(times)
    if np.any(d <= 0):
        i = int(np.flatnonzero(d <= 0)[0]) + 1
        raise ScenarioError(
            f"path.times must be strictly increasing, got {show(times[i])} "
            f"after {show(times[i - 1])}"
        )


def _check_waypoints(p: WaypointsSpec) -> None:
    if len(p.times) == len(p.points) and len(p.times) < 2:
        raise ScenarioError(f"path.points must have at least 2 waypoints, got {len(p.points)}")
    _check_samples(p.times, {"points": p.points})
    if p.ends == "periodic" and p.points[0] != p.points[-1]:
        raise ScenarioError(
            f"path.ends 'periodic' needs the first and last points equal, got {show(p.points[0])} "
            f"and {show(p.points[-1])}"
        )


def _check_recorded(p: RecordedSpec) -> None:
    if not p.times and not p.points:
        raise ScenarioError("path.times must have at least 1 sample, got none")
    _check_samples(p.times, {"points": p.points, "velocities": p.velocities})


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
            f"the rear one), got {show(s.robots.offset_distance)}"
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
            f"live.robots.ports lists {show(twice[0])} twice; each robot needs its own port"
        )
    for key, size in (
        ("live.camera.resolution", live.camera.resolution),
        ("live.emulate.resolution", live.emulate.resolution),
    ):
        if size is not None and len(size) != 2:
            raise ScenarioError(f"{key} must be [width, height] in pixels, got {show(size)}")
    for key, box in (
        ("live.safety.arena", live.safety.arena),
        ("live.emulate.view", live.emulate.view),
    ):
        if box is not None and (
            len(box) != 2 or not (box[0][0] < box[1][0] and box[0][1] < box[1][1])
        ):
            raise ScenarioError(
                f"{key} must be [[xmin, ymin], [xmax, ymax]] with xmin < xmax and ymin < ymax, "
                f"got {show(box)}"
            )
    tr = live.tracker
    if tr.rear_diameter <= tr.front_diameter:
        raise ScenarioError(
            "live.tracker.rear_diameter must be > live.tracker.front_diameter (rear and front "
            f"marks are told apart by size), got {show(tr.rear_diameter)} and "
            f"{show(tr.front_diameter)}"
        )
    l = s.robots.offset_distance
    if (tr.rear_diameter + tr.front_diameter) / 2 >= l:
        raise ScenarioError(
            "live.tracker: the marks overlap; (rear_diameter + front_diameter) / 2 must be < "
            f"robots.offset_distance ({show(l)}), got "
            f"{show((tr.rear_diameter + tr.front_diameter) / 2)}"
        )
    arena = live.safety.arena
    if arena is not None:
        (x0, y0), (x1, y1) = arena
        for i, row in enumerate(s.initial_states().tolist()):
            if not (x0 <= row[0] <= x1 and y0 <= row[1] <= y1):
                raise ScenarioError(
                    f"robots.initial[{i}] starts outside live.safety.arena {show(arena)}, got "
                    f"{show(row[:2])}"
                )
    camera = live.camera
    if camera.source in ("folder", "genicam") and not isinstance(camera.device, str):
        what = "a folder of images" if camera.source == "folder" else "a GenTL producer (.cti)"
        raise ScenarioError(
            f"live.camera.device must be {what} for source '{camera.source}', got "
            f"{show(camera.device)}"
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
                f"{show(f.until)}"
            )
        if f.until is not None and f.until <= f.at:
            raise ScenarioError(f"{where}.until must be > at ({show(f.at)}), got {show(f.until)}")


#: Largest coordinate of a calibration point: metres on the floor, pixels in the image.
MAX_CALIBRATION_COORDINATE = 1e6


def check_calibration_points(points: npt.ArrayLike, key: str) -> None:
    """Refuse calibration points ``(k, 2)`` a homography cannot be fitted to: non-finite or
    beyond :data:`MAX_CALIBRATION_COORDINATE`, fewer than 4, repeated, or all on one line.

    The one rule for points: a calibration file read by ``track`` and the world points given
    to ``calibrate`` both go through it.

    Raises
    ------
    ScenarioError
        ``calibration.{key}...`` with the rule and the bad value, on one line.
    """
    p = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    limit = MAX_CALIBRATION_COORDINATE
    for i, row in enumerate(p):
        if not (np.all(np.isfinite(row)) and np.all(np.abs(row) <= limit)):
            raise ScenarioError(
                f"calibration.{key}[{i}] must be finite and within +-{limit:g}, "
                f"got {show(row.tolist())}"
            )
    if p.shape[0] < 4:
        raise ScenarioError(f"calibration.{key} needs at least 4 points, got {p.shape[0]}")
    scale = max(float(np.ptp(p, axis=0).max()), 1e-300)
    gaps = np.hypot(*(p[:, None, :] - p[None, :, :]).transpose(2, 0, 1))  # (k, k), k is small
    first, second = np.nonzero(np.triu(gaps <= 1e-9 * scale, 1))
    if first.size:
        a, b = int(first[0]), int(second[0])
        raise ScenarioError(
            f"calibration.{key}[{b}] repeats {key}[{a}] ({show(p[a].tolist())}); "
            "each mark must be a different point"
        )
    sv = np.linalg.svd(p - p.mean(axis=0), compute_uv=False)
    if not sv[0] > 0 or sv[1] < 1e-3 * sv[0]:
        raise ScenarioError(
            f"calibration.{key} must not all lie on one line (a homography needs 4 points "
            f"in general position), got {show(p.tolist())}"
        )


def check_calibration(c: CalibrationSpec) -> None:
    if len(c.image_points) != len(c.world_points):
        raise ScenarioError(
            f"calibration.image_points has {len(c.image_points)} entries but "
            f"calibration.world_points has {len(c.world_points)}; they must match"
        )
    for key in ("world_points", "image_points"):
        check_calibration_points(getattr(c, key), key)
    if c.distortion is not None and c.camera_matrix is None:
        raise ScenarioError(
            "calibration.distortion needs calibration.camera_matrix (the distortion model is "
            "in its pixel units)"
        )
    if c.resolution is not None and len(c.resolution) != 2:
        raise ScenarioError(
            f"calibration.resolution must be [width, height] in pixels, got {show(c.resolution)}"
        )
