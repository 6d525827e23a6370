"""The live loop's per-frame controller: the sampled-data engine's pipeline, step for step.

For each frame (measured poses at time t) it does what :func:`formtrack.sim.sampled.
simulate_sampled` does at each sample: the velocity filters
(:func:`formtrack.estimators.filter_step`, with the time elapsed since the last frame used),
the law (:func:`formtrack.laws.control`, the one implementation), the reactive avoidance term
(:func:`formtrack.safety.avoidance`), then the robot model's command (input-output
linearisation, wheel limit, 1 mm/s quantisation; the wheel speeds sent are the model's own,
not converted back from the command). So a live run with ideal timing reproduces a sampled
simulation.

What the simulator never meets: a robot the camera missed keeps its last measured pose for
the others' laws and its last command (the watchdog stops the run if it stays unseen); a
frame with no robot at all is skipped like a dropped frame. The memory is explicit:
``state, out = step(config, state, t, poses)``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property
from typing import NamedTuple, TypeVar

import numpy as np

from formtrack._types import BoolArray, FloatArray
from formtrack.estimators import filter_step, initial_filter_state
from formtrack.formation import Formation
from formtrack.laws import Law, control
from formtrack.models import UnicycleModel
from formtrack.paths import Path
from formtrack.safety import avoidance

_SUM = np.add.reduce  # ufunc reductions: ndarray.sum() and .any() have Python wrappers
_ANY = np.logical_or.reduce


_A = TypeVar("_A", bound=np.ndarray)


def _constant(a: _A) -> _A:
    a.setflags(write=False)
    return a


@dataclass(frozen=True, eq=False)
class ControllerConfig:
    """What the controller runs.

    Parameters
    ----------
    formation, path, law : the system
    model : the unicycles (geometry, wheel limit, quantisation)
    avoidance_radius, avoidance_gain : the reactive avoidance term (radius 0: off)
    period : the nominal frame period (s), the filters' first step
    """

    formation: Formation
    path: Path
    law: Law
    model: UnicycleModel
    avoidance_radius: float = 0.0
    avoidance_gain: float = 0.05
    period: float = 0.008

    # What every frame needs and no frame changes, worked out once.

    @cached_property
    def estimated(self) -> BoolArray:
        """``(n,)`` robots whose velocity the law estimates."""
        mask = self.law.estimated_robots(self.formation)
        mask.setflags(write=False)
        return mask

    @cached_property
    def estimates_robots(self) -> bool:
        """True when the law estimates some robot's velocity."""
        return bool(self.estimated.any())

    @cached_property
    def nobody(self) -> BoolArray:
        """Read-only ``(n,)`` False: no robot held."""
        return _constant(np.zeros(self.formation.n, dtype=bool))

    @cached_property
    def tau(self) -> float:
        """The filters' time constant (s; 0 with exact velocities)."""
        return float(self.law.tau) if self.law.approximate and self.law.tau is not None else 0.0

    @cached_property
    def shares_estimates(self) -> bool:
        """True when the law feeds forward the parents' estimated velocities (gamma2)."""
        return self.law.name == "gamma2" and self.law.approximate

    @cached_property
    def no_estimate(self) -> tuple[FloatArray, FloatArray]:
        """Read-only NaN ``phi (n, 2)`` and ``phi_m (2,)``: no velocity estimated."""
        n = self.formation.n
        return _constant(np.full((n, 2), np.nan)), _constant(np.full(2, np.nan))


class ControllerState(NamedTuple):
    """The controller's memory between frames.

    Parameters
    ----------
    eta : (e, 2) filter states of the robots whose velocity the law estimates
    eta_m : (2,) filter state of the path
    last_t : time of the last frame used (s)
    poses : (n, 3) last measured poses
    command : (n, 2) last ``[v, w]`` commands
    """

    eta: FloatArray
    eta_m: FloatArray
    last_t: float
    poses: FloatArray
    command: FloatArray


class ControllerOutput(NamedTuple):
    """One frame's result.

    Parameters
    ----------
    command : (n, 2) ``[v, w]`` after the wheel limit and quantisation (m/s, rad/s)
    wheels : (n, 2) wheel rim speeds ``[right, left]`` to send (m/s)
    u_bar : (n, 2) the law's velocity of the controlled points (m/s)
    phi : (n, 2) velocity estimates (NaN where none), phi_m : (2,) the path's
    saturated : (n,) robots whose wheels were scaled to the limit
    held : (n,) robots whose command was held (not seen in this frame)
    """

    command: FloatArray
    wheels: FloatArray
    u_bar: FloatArray
    phi: FloatArray
    phi_m: FloatArray
    saturated: BoolArray
    held: BoolArray


def initial_state(config: ControllerConfig, t: float, poses: FloatArray) -> ControllerState:
    """The state before the first frame at time ``t`` with all robots seen at ``poses``."""
    z = config.model.outputs(poses)
    return ControllerState(
        eta=initial_filter_state(z[config.estimated], config.law.filter_init),
        eta_m=initial_filter_state(config.path.jet(t)[0], config.law.filter_init),
        last_t=t - config.period,
        poses=np.array(poses, dtype=np.float64),
        command=np.zeros((poses.shape[0], 2)),
    )


def step(
    config: ControllerConfig, state: ControllerState, t: float, poses: FloatArray
) -> tuple[ControllerState, ControllerOutput]:
    """One frame: measured ``poses (n, 3)`` (NaN rows: not seen) at time ``t`` (s)."""
    law, model = config.law, config.model
    seen: BoolArray | None = None  # None: every robot seen (one reduction tells)
    measured = poses
    if math.isnan(_SUM(poses[:, 0])):
        seen = ~np.isnan(poses[:, 0])
        if not _ANY(seen):
            n = poses.shape[0]
            phi, phi_m = config.no_estimate
            wheels = _wheels(model, state.command)
            held = np.ones(n, dtype=bool)
            return state, ControllerOutput(
                state.command, wheels, np.zeros((n, 2)), phi, phi_m, np.zeros(n, bool), held
            )
        measured = np.where(seen[:, None], poses, state.poses)
    m, dm, _ = config.path.jet(t)
    z = model.outputs(measured)
    eta, eta_m = state.eta, state.eta_m
    if law.approximate:
        elapsed = t - state.last_t
        eta_m, phi_m = filter_step(eta_m, m, elapsed, config.tau)
        phi = config.no_estimate[0].copy()
        if config.estimates_robots:
            est = config.estimated
            eta, phi_est = filter_step(eta, z[est], elapsed, config.tau)
            phi[est] = phi_est
        v_path = phi_m
    else:
        phi, phi_m = config.no_estimate
        v_path = dm
    # gamma2 reads the estimates of the robots that are followed; the NaN rows of the others
    # are not read
    v_robots = phi if config.shares_estimates else None
    u_bar = control(law, config.formation, z, m, v_path, v_robots)
    if config.avoidance_radius > 0:  # the term is zero when off
        u_bar = u_bar + avoidance(z, config.avoidance_radius, config.avoidance_gain)
    command, wheels, saturated = model.command_wheels(measured, u_bar)
    if seen is None:
        wheels *= model.wheel_radius  # rim speeds (m/s)
        held = config.nobody
    else:  # a robot not seen keeps its last command
        command = np.where(seen[:, None], command, state.command)
        wheels = np.where(seen[:, None], wheels * model.wheel_radius, _wheels(model, command))
        saturated = saturated & seen
        held = ~seen
    new = ControllerState(eta, eta_m, t, measured, command)
    out = ControllerOutput(command, wheels, u_bar, phi, phi_m, saturated, held)
    return new, out


def _wheels(model: UnicycleModel, command: FloatArray) -> FloatArray:
    """Wheel rim speeds (m/s) of ``[v, w]`` commands."""
    wheels = model.wheels(command)
    wheels *= model.wheel_radius
    return wheels
