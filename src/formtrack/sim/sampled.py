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
from typing import NamedTuple

import numpy as np
import numpy.typing as npt

from formtrack._types import BoolArray, FloatArray, Trajectory
from formtrack.controller import ControllerConfig, carry_state, initial_state, step
from formtrack.estimators import velocity_estimate_errors
from formtrack.formation import Formation
from formtrack.geometry import fleet_norm
from formtrack.laws import Law
from formtrack.models import PointModel, RobotModel, UnicycleModel
from formtrack.paths import Path
from formtrack.safety import Avoidance, min_distance
from formtrack.sensing import Sensing, measure_points, measure_poses
from formtrack.sim.finite import Loop, check_state

__all__ = ["Avoidance", "Sample", "SampledRun", "simulate_sampled"]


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
    steps = round(t_final / dt)
    config = ControllerConfig(formation, path, law, robot, dt, avoid, sense.comm_delay_steps)
    run = SampledRun(config, initial, sense, output_every, steps)
    report_every = max(1, steps // 200)
    for k in range(steps + 1):
        run.sample()
        if progress is not None and k % report_every == 0:
            progress(k * dt)
        if k < steps:
            run.move()
    return run.trajectory()


class Sample(NamedTuple):
    """What one sample of a :class:`SampledRun` saw and did.

    Parameters
    ----------
    k : the sample's number; t : its time k dt (s)
    states : (n, d) the true states at t
    m, dm : (2,) the path and its velocity at t
    errors : (n, 2) the formation errors e_i
    command : (n, 2) the command held until the next sample
    wheels : (n, 2) unicycles' wheel speeds (rad/s), or None
    saturated : (n,) robots whose wheels were at their limit (False where the frame dropped)
    deltas : (n + 1, 2) velocity-estimate errors (NaN rows where none), or None
    """

    k: int
    t: float
    states: FloatArray
    m: FloatArray
    dm: FloatArray
    errors: FloatArray
    command: FloatArray
    wheels: FloatArray | None
    saturated: BoolArray
    deltas: FloatArray | None


class SampledRun:
    """The sampled-data loop one sample at a time, for whoever paces it: the engine's own
    loop (:func:`simulate_sampled`) or the clock (the operator console's simulated robots).

    :meth:`sample` takes the sample at t_k = k dt (measurement, controller, record) and
    :meth:`move` moves the robots over the period with the command held; :meth:`retune`
    changes the controller between samples. Online paths are advanced to each sample's time
    before they are read (:meth:`formtrack.paths.Path.advance`).

    Parameters
    ----------
    config : the controller (its path, law, formation, robot model, period)
    initial : (n, d) initial states
    sensing : the measurement model
    output_every : record every this many samples
    steps : the number of periods planned (the record grows beyond it when more are run)
    """

    def __init__(
        self,
        config: ControllerConfig,
        initial: FloatArray,
        sensing: Sensing,
        output_every: int = 1,
        steps: int = 0,
    ) -> None:
        self.config = config
        self.sensing = sensing
        self.output_every = output_every
        self.rng = np.random.default_rng(sensing.seed)
        self.states = np.array(initial, dtype=np.float64)
        self.k = 0
        self._frames: deque[FloatArray | None] = deque(maxlen=sensing.latency_steps + 1)
        self._first = _measure(config.model, self.states, sensing, self.rng)
        for _ in range(sensing.latency_steps):
            self._frames.append(self._first)
        self.memory = initial_state(config, 0.0, self._first)
        n = config.formation.n
        self.command = np.zeros((n, 2))
        self._u_bar = np.zeros((n, 2))
        self._phi = np.full((n, 2), np.nan)
        self._phi_m = np.full(2, np.nan)
        self._wheels: FloatArray | None = None
        self._saturated = np.zeros(n, dtype=bool)
        self.saturated_steps = 0
        self.dropped = 0
        self.closest = np.inf
        self._rec = _Rows(steps // output_every + 1)
        self._norms = _Rows(steps + 1)

    @property
    def t(self) -> float:
        """The time of the next sample (s)."""
        return self.k * self.config.period

    def retune(self, config: ControllerConfig) -> None:
        """Run the next samples with ``config`` (the same robots; the filters carried over:
        :func:`formtrack.controller.carry_state`)."""
        self.memory = carry_state(self.config, config, self.memory)
        self.config = config

    def sample(self) -> Sample:
        """Take the sample at t_k = k dt, run the controller, record it."""
        config, sense, robot = self.config, self.sensing, self.config.model
        k, t = self.k, self.t
        config.path.advance(t)
        m, dm, _ = config.path.jet(t)
        dropped_now = sense.drop_rate > 0 and self.rng.random() < sense.drop_rate
        if k == 0:
            frame: FloatArray | None = self._first
        else:
            frame = None if dropped_now else _measure(robot, self.states, sense, self.rng)
        self._frames.append(frame)
        seen = self._frames[0]
        if seen is not None:  # a dropped frame: the controller holds its command
            self.memory, out = step(config, self.memory, t, seen, (m, dm))
            self.command, self._u_bar = out.command, out.u_bar
            self._phi, self._phi_m, self._wheels = out.phi, out.phi_m, out.wheels
            self._saturated = out.saturated
            self.saturated_steps += int(out.saturated.any())
        else:
            self.dropped += 1
            self._saturated = config.nobody
        formation, law = config.formation, config.law
        z_true = robot.outputs(self.states)
        e = formation.errors(z_true, m)
        self.closest = min(self.closest, min_distance(self.states[:, :2]))
        deltas = None
        d_norm = np.nan
        if law.approximate:
            est = config.estimated
            deltas = velocity_estimate_errors(formation, self._phi, self._phi_m, dm, est)
            unestimated = ~np.append(est, True)  # rows the law leaves NaN
            d_norm = float(fleet_norm(deltas, skip=unestimated))
        self._norms.add(np.array([fleet_norm(e), d_norm]))
        if k % self.output_every == 0:
            meas = seen if seen is not None else np.full_like(self.states, np.nan)
            nan = np.full((formation.n + 1, 2), np.nan)
            self._rec.add(
                k, self.states, meas, self.command, self._u_bar, e, self._phi, self._phi_m,
                nan if deltas is None else deltas,
            )  # fmt: skip
        return Sample(
            k, t, self.states, m, dm, e, self.command, self._wheels, self._saturated, deltas
        )

    def move(self) -> None:
        """Move the robots over one period with the command held (exactly: a line or an arc)."""
        config = self.config
        self.states = config.model.step(self.states, self.command, config.period)
        self.k += 1
        loop = Loop(config.formation, config.law, config.path, config.period)
        check_state(self.t, self.states, loop)  # issue 10

    def trajectory(self) -> Trajectory:
        """The record of every sample taken so far."""
        config = self.config
        rows_k, states, meas, cmd, ubar, err, phi, phim, deltas = self._rec.arrays()
        norms = self._norms.arrays()[0]
        law = config.law
        rows = rows_k.astype(np.int64)
        return _trajectory(
            config.path, law, config.model, config.period, rows,
            (states, meas, cmd, ubar, err),
            (phi, phim, deltas if law.approximate else None),
            (norms[:, 0], norms[:, 1]),
            {"min_inter_robot_distance": self.closest, "saturated_steps": self.saturated_steps,
             "dropped_frames": self.dropped},
        )  # fmt: skip


class _Rows:
    """Rows of several arrays, appended one at a time into storage that doubles when full."""

    def __init__(self, capacity: int) -> None:
        self._capacity = max(1, capacity)
        self._store: list[FloatArray] | None = None
        self._n = 0

    def add(self, *values: npt.ArrayLike) -> None:
        arrays = [np.asarray(v, dtype=np.float64) for v in values]
        if self._store is None:
            self._store = [np.empty((self._capacity, *a.shape)) for a in arrays]
        elif self._n == self._store[0].shape[0]:
            self._store = [np.concatenate([s, np.empty_like(s)]) for s in self._store]
        for s, a in zip(self._store, arrays, strict=True):
            s[self._n] = a
        self._n += 1

    def arrays(self) -> list[FloatArray]:
        """The rows so far, one array per value (views of the storage)."""
        if self._store is None:
            return []
        return [s[: self._n] for s in self._store]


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
