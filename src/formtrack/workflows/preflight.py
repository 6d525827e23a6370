"""The pre-flight check of a live run: simulate the planned run first, refuse a bad one.

Before robots move, :func:`preflight` runs the sampled-data engine on the planned run (the
camera's frame period, the run's duration, the live wheel limits and 1 mm/s commands) and
reports what would go wrong: two robots closer than ``live.safety.min_distance`` (a
collision), a robot or its controlled point leaving ``live.safety.arena``, or the wheels
saturated for longer than ``live.safety.saturation_allowed_s``. ``formtrack live`` refuses to
start on any of these unless ``--force``.

This module sits above both :mod:`formtrack.sim` and :mod:`formtrack.runtime` (which never
import each other).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from formtrack._types import FloatArray, Trajectory
from formtrack.errors import SafetyStop
from formtrack.runtime.rig import frame_rate, live_model, live_spec
from formtrack.scenario import Scenario, SimulationSpec
from formtrack.sim import simulate


@dataclass(frozen=True, eq=False)
class PreflightReport:
    """What the simulated run predicts.

    Parameters
    ----------
    trajectory : the simulated run
    issues : one line per problem found (empty: clear to start)
    min_distance : smallest distance between two robots (m)
    saturated_s : time the wheels spend saturated (s)
    extent : (2, 2) bounding box of every robot's rear mark and controlled point (m)
    """

    trajectory: Trajectory
    issues: list[str] = field(default_factory=list)
    min_distance: float = float("inf")
    saturated_s: float = 0.0
    extent: FloatArray = field(default_factory=lambda: np.zeros((2, 2)))

    @property
    def ok(self) -> bool:
        """True when nothing was found."""
        return not self.issues

    def raise_for_issues(self) -> None:
        """Raise :class:`~formtrack.errors.SafetyStop` naming the first issue (and the count)."""
        if self.issues:
            more = f" (and {len(self.issues) - 1} more)" if len(self.issues) > 1 else ""
            raise SafetyStop(f"pre-flight: {self.issues[0]}{more}; pass --force to run anyway")


def planned_scenario(scenario: Scenario, duration: float | None = None) -> Scenario:
    """``scenario`` as it will run live: sampled at the camera's period for ``duration`` s,
    with the live wheel limit and 1 mm/s wheel commands."""
    period = 1.0 / frame_rate(scenario)
    t_final = scenario.simulation.t_final if duration is None else duration
    steps = max(1, round(t_final / period))
    model = live_model(scenario)
    robots = scenario.robots.model_copy(
        update={"max_wheel_speed": model.max_wheel_speed, "quantize_commands": True}
    )
    sim = SimulationSpec(mode="sampled", t_final=steps * period, dt=period, output_dt=period)
    return scenario.model_copy(update={"robots": robots, "simulation": sim})


def preflight(scenario: Scenario, duration: float | None = None) -> PreflightReport:
    """Simulate the planned live run of ``scenario`` and list what would go wrong."""
    planned = planned_scenario(scenario, duration)
    traj = simulate(planned)
    live = live_spec(scenario)
    issues: list[str] = []
    t = traj.t
    rear, alpha = traj.states[..., :2], traj.outputs
    finite = np.isfinite(traj.states).all(axis=(1, 2)) & np.isfinite(traj.outputs).all(axis=(1, 2))
    if not finite.all():  # the live loop would stop there (its commands are not finite)
        k = int(np.argmin(finite))
        path_ok = np.isfinite(traj.reference[k]).all()
        cause = "the controller diverges" if path_ok else "the desired path is not finite"
        issues.append(f"predicted non-finite run from t = {t[k]:.2f} s: {cause}")
    closest = float(traj.metadata.get("min_inter_robot_distance", np.inf))
    limit = live.safety.min_distance
    if closest < limit:
        diff = rear[:, :, None, :] - rear[:, None, :, :]
        d = np.hypot(diff[..., 0], diff[..., 1])
        n = d.shape[1]
        d[:, np.arange(n), np.arange(n)] = np.inf
        k = int(np.argmax(d.min(axis=(1, 2)) < limit))
        i, j = np.unravel_index(int(np.argmin(d[k])), (n, n))
        a, b = sorted((int(i) + 1, int(j) + 1))
        issues.append(
            f"predicted collision: robots {a} and {b} come within {closest:.3f} m of each other "
            f"(live.safety.min_distance {limit:g} m), first at t = {t[k]:.2f} s"
        )
    if live.safety.arena is not None:
        lo, hi = np.asarray(live.safety.arena, dtype=np.float64)
        for what, pts in (("axle midpoint", rear), ("controlled point", alpha)):
            out = np.any((pts < lo) | (pts > hi), axis=-1)  # (T, n)
            if out.any():
                k, i = np.argwhere(out)[0]
                issues.append(
                    f"predicted boundary violation: robot {i + 1}'s {what} leaves "
                    f"live.safety.arena at t = {t[k]:.2f} s, at ({pts[k, i, 0]:.3f}, "
                    f"{pts[k, i, 1]:.3f})"
                )
                break
    period = planned.simulation.dt
    saturated_s = int(traj.metadata.get("saturated_steps", 0)) * period
    allowed = live.safety.saturation_allowed_s
    if saturated_s > allowed:
        issues.append(
            f"predicted wheel saturation for {saturated_s:.2f} s (live.safety."
            f"saturation_allowed_s {allowed:g} s): lower the gains or start closer to the formation"
        )
    pts = np.concatenate([rear.reshape(-1, 2), alpha.reshape(-1, 2)])
    pts = pts[np.isfinite(pts).all(axis=1)]
    extent = np.array([pts.min(axis=0), pts.max(axis=0)]) if pts.size else np.zeros((2, 2))
    return PreflightReport(traj, issues, closest, saturated_s, extent)
