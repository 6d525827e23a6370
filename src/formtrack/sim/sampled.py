"""The sampled-data engine: the controller of a real platform, simulated sample by sample.

At every t_k = k dt the controller takes a measurement (the :mod:`formtrack.sensing` model:
quantisation, noise, latency, dropped frames) and runs one sample of
:mod:`formtrack.controller`, the pipeline the live loop runs too: velocity filters, law,
optional avoidance term, actuator commands through the robot model (wheel limits,
quantisation). The command is held until t_(k+1) (zero-order hold) and the robots move
exactly over the period (an arc for a unicycle, a line for a point robot).

The record's row at t_k holds the true state at t_k and the command computed from the sample
taken then. Metric integrals use the trapezoidal rule over every sample, whatever the output
decimation.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable

import numpy as np
import numpy.typing as npt

from formtrack._types import FloatArray, Trajectory
from formtrack.controller import ControllerConfig, initial_state, step
from formtrack.estimators import velocity_estimate_errors
from formtrack.formation import Formation
from formtrack.geometry import fleet_norm
from formtrack.laws import Law
from formtrack.models import PointModel, RobotModel, UnicycleModel
from formtrack.paths import Path
from formtrack.safety import Avoidance, min_distance
from formtrack.sensing import Sensing, measure_points, measure_poses
from formtrack.sim.finite import Loop, check_state

__all__ = ["Avoidance", "simulate_sampled"]


def _measure(
    model: RobotModel, states: FloatArray, sensing: Sensing, rng: np.random.Generator
) -> FloatArray:
    if isinstance(model, UnicycleModel):
        return measure_poses(states, model.l, sensing, rng)
    return measure_points(states, sensing, rng)


def simulate_sampled(
    formation: Formation,
    path: Path,
    law: Law,
    initial: FloatArray,
    t_final: float,
    dt: float,
    model: RobotModel | None = None,
    sensing: Sensing | None = None,
    safety: Avoidance | None = None,
    output_every: int = 1,
    progress: Callable[[float], None] | None = None,
) -> Trajectory:
    """Run the sampled-data loop from t = 0 to ``t_final`` with period ``dt``.

    Parameters
    ----------
    formation, path, law
        The system.
    initial : (n, d) initial states (positions, or ``[x, y, theta]`` for unicycles)
    t_final : horizon (s), a whole number of periods
    dt : sampling period (s)
    model : robot kinematics and actuators; default point robots
    sensing : measurement model; default ideal
    safety : reactive avoidance; default off
    output_every : record every this many samples (metrics still use every sample)
    progress : called with the simulated time now and then

    Returns
    -------
    Trajectory
        ``metadata`` holds ``min_inter_robot_distance``, ``saturated_steps``,
        ``dropped_frames``; ``extras`` the measured states, the law output ``u_bar``, wheel
        speeds (unicycles) and filter estimates.
    """
    robot = PointModel() if model is None else model
    sense = Sensing() if sensing is None else sensing
    avoid = Avoidance() if safety is None else safety
    rng = np.random.default_rng(sense.seed)
    steps = round(t_final / dt)
    n = formation.n
    config = ControllerConfig(formation, path, law, robot, dt, avoid, sense.comm_delay_steps)
    est = config.estimated
    unestimated = ~np.append(est, True)  # delta rows the law leaves NaN by design
    states = np.array(initial, dtype=np.float64)

    rows = np.arange(0, steps + 1, output_every)
    T = rows.shape[0]
    rec_states = np.empty((T, n, robot.state_dim))
    rec_meas = np.empty((T, n, robot.state_dim))
    rec_cmd = np.empty((T, n, 2))
    rec_ubar = np.empty((T, n, 2))
    rec_err = np.empty((T, n, 2))
    rec_phi = np.full((T, n, 2), np.nan)
    rec_phim = np.full((T, 2), np.nan)
    rec_deltas = np.full((T, n + 1, 2), np.nan) if law.approximate else None
    e_norm = np.empty(steps + 1)
    d_norm = np.empty(steps + 1)

    frames: deque[FloatArray | None] = deque(maxlen=sense.latency_steps + 1)
    first = _measure(robot, states, sense, rng)
    for _ in range(sense.latency_steps):
        frames.append(first)
    memory = initial_state(config, 0.0, first)
    command = np.zeros((n, 2))
    u_bar = np.zeros((n, 2))
    phi = np.full((n, 2), np.nan)
    phi_m = np.full(2, np.nan)
    saturated_steps = 0
    dropped = 0
    closest = np.inf
    out = 0
    report_every = max(1, steps // 200)

    for k in range(steps + 1):
        t = k * dt
        m, dm, _ = path.jet(t)
        dropped_now = sense.drop_rate > 0 and rng.random() < sense.drop_rate
        frame = first if k == 0 else (None if dropped_now else _measure(robot, states, sense, rng))
        frames.append(frame)
        seen = frames[0]
        if seen is not None:  # a dropped frame: the controller holds its command
            memory, sample = step(config, memory, t, seen, (m, dm))
            command, u_bar, phi, phi_m = sample.command, sample.u_bar, sample.phi, sample.phi_m
            saturated_steps += int(sample.saturated.any())
        else:
            dropped += 1

        z_true = robot.outputs(states)
        e = formation.errors(z_true, m)
        e_norm[k] = fleet_norm(e)
        closest = min(closest, min_distance(states[:, :2]))
        deltas = None
        if law.approximate:
            deltas = velocity_estimate_errors(formation, phi, phi_m, dm, est)
            d_norm[k] = fleet_norm(deltas, skip=unestimated)
        if out < T and rows[out] == k:
            rec_states[out], rec_cmd[out], rec_ubar[out], rec_err[out] = states, command, u_bar, e
            rec_meas[out] = seen if seen is not None else np.nan
            rec_phi[out], rec_phim[out] = phi, phi_m
            if rec_deltas is not None and deltas is not None:
                rec_deltas[out] = deltas
            out += 1
        if progress is not None and k % report_every == 0:
            progress(t)
        if k < steps:
            states = robot.step(states, command, dt)
            check_state((k + 1) * dt, states, Loop(formation, law, path, dt))  # issue 10

    return _trajectory(
        path, law, robot, dt, rows, (rec_states, rec_meas, rec_cmd, rec_ubar, rec_err),
        (rec_phi, rec_phim, rec_deltas), (e_norm, d_norm),
        {"min_inter_robot_distance": closest, "saturated_steps": saturated_steps,
         "dropped_frames": dropped},
    )  # fmt: skip


def _trajectory(
    path: Path,
    law: Law,
    robot: RobotModel,
    dt: float,
    rows: npt.NDArray[np.int64],
    records: tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray],
    estimates: tuple[FloatArray, FloatArray, FloatArray | None],
    norms: tuple[FloatArray, FloatArray],
    facts: dict[str, float | int],
) -> Trajectory:
    """The record of a sampled run: ``records`` = (states, measured, commands, u_bar, errors)
    on the output ``rows``, ``estimates`` = (phi, phi_m, deltas), ``norms`` = the fleet error
    and delta norms at every sample (their trapezoid integrals), ``facts`` for the metadata."""
    rec_states, rec_meas, rec_cmd, rec_ubar, rec_err = records
    rec_phi, rec_phim, rec_deltas = estimates
    e_norm, d_norm = norms
    steps = e_norm.shape[0] - 1
    t_all = np.arange(steps + 1) * dt
    t_rec = rows.astype(np.float64) * dt
    m_rec, dm_rec, _ = path.jet(t_rec)
    integrals = {"e_norm": float(np.trapezoid(e_norm, t_all))}
    if law.approximate:
        integrals["delta_norm"] = float(np.trapezoid(d_norm, t_all))
    extras: dict[str, FloatArray] = {"measured": rec_meas, "u_bar": rec_ubar}
    if law.approximate:
        extras |= {"phi": rec_phi, "phi_m": rec_phim}
    if isinstance(robot, UnicycleModel):
        extras["wheels"] = robot.wheels(rec_cmd)
    return Trajectory(
        t=t_rec,
        reference=m_rec,
        reference_velocity=dm_rec,
        states=rec_states,
        outputs=robot.outputs(rec_states),
        commands=rec_cmd,
        errors=rec_err,
        deltas=rec_deltas,
        integrals=integrals,
        extras=extras,
        metadata={
            "engine": "sampled",
            "law": law.label,
            "dt": dt,
            **facts,
            "integration": "trapezoid over every sample",
        },
    )
