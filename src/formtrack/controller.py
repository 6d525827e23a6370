"""The per-sample controller: filters, neighbour velocities, law, avoidance, actuator command.

One sample of the pipeline that every sampled-data loop runs: the sampled engine
(:func:`formtrack.sim.sampled.simulate_sampled`) at each t_k, the live loop
(:mod:`formtrack.runtime.controller`, which adds what only a camera meets: robots not seen)
at each frame, and the per-robot agents of a decentralised run. At a sample taken at time t:

1. the velocity filters (:func:`formtrack.estimators.filter_step`, with the time elapsed
   since the last sample used) estimate the path's velocity phi_m and, for gamma2, the
   velocities phi_i of the robots that are followed;
2. gamma2's neighbour velocities as communicated, ``comm_delay_steps`` samples old: the
   estimates phi (approximate velocities) or the parents' commands (exact velocities; with
   no delay the commands are solved down the tree within the sample);
3. the law (:func:`formtrack.laws.control`, the one implementation);
4. the reactive avoidance term (:func:`formtrack.safety.avoidance`);
5. the robot model's command (input-output linearisation, wheel limit, quantisation).

The memory is explicit: ``state, out = step(config, state, t, measured)``; arrays have one
row per robot.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property
from typing import NamedTuple, TypeVar

import numpy as np

from formtrack._types import BoolArray, FloatArray
from formtrack.errors import LawError
from formtrack.estimators import filter_step, initial_filter_state
from formtrack.formation import Formation
from formtrack.laws import Law, control, robot_control
from formtrack.models import RobotModel, UnicycleModel
from formtrack.paths import Path
from formtrack.safety import Avoidance, avoidance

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
    model : the robots' kinematics and actuators (point robots or unicycles)
    period : the nominal sampling period (s), the filters' first step
    avoidance : the reactive avoidance term (radius 0: off)
    comm_delay_steps : age of gamma2's communicated neighbour velocities (samples)
    """

    formation: Formation
    path: Path
    law: Law
    model: RobotModel
    period: float
    avoidance: Avoidance = field(default_factory=Avoidance)
    comm_delay_steps: int = 0

    # What every sample needs and no sample changes, worked out once.

    @cached_property
    def estimated(self) -> BoolArray:
        """``(n,)`` robots whose velocity the law estimates."""
        return _constant(self.law.estimated_robots(self.formation))

    @cached_property
    def estimates_robots(self) -> bool:
        """True when the law estimates some robot's velocity."""
        return bool(self.estimated.any())

    @cached_property
    def nobody(self) -> BoolArray:
        """Read-only ``(n,)`` False: no robot selected."""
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
    def shares_commands(self) -> bool:
        """True when gamma2 with exact velocities reads its parents' delayed commands."""
        return self.law.name == "gamma2" and not self.law.approximate and self.comm_delay_steps > 0

    @cached_property
    def no_estimate(self) -> tuple[FloatArray, FloatArray]:
        """Read-only NaN ``phi (n, 2)`` and ``phi_m (2,)``: no velocity estimated."""
        n = self.formation.n
        return _constant(np.full((n, 2), np.nan)), _constant(np.full(2, np.nan))


class ControllerState(NamedTuple):
    """The controller's memory between samples.

    Parameters
    ----------
    eta : (e, 2) filter states of the robots whose velocity the law estimates (m)
    eta_m : (2,) filter state of the path (m)
    last_t : time of the last sample used (s)
    measured : (n, d) the last measured states (positions, or poses ``[x, y, theta]``)
    command : (n, 2) the last commands (``u`` of point robots, ``[v, w]`` of unicycles)
    shared : gamma2's communication line, oldest first: the last ``comm_delay_steps + 1``
        estimates phi (approximate) or ``comm_delay_steps`` commands (exact), (n, 2) each;
        empty without a delay
    """

    eta: FloatArray
    eta_m: FloatArray
    last_t: float
    measured: FloatArray
    command: FloatArray
    shared: tuple[FloatArray, ...] = ()


class ControllerOutput(NamedTuple):
    """One sample's result.

    Parameters
    ----------
    command : (n, 2) the actuator command (``u`` of point robots, m/s; ``[v, w]`` of
        unicycles after the wheel limit and quantisation, m/s and rad/s)
    wheels : (n, 2) unicycles' wheel speeds ``[w_r, w_l]`` that realise it (rad/s, the
        model's own, not converted back from the command); None for point robots
    u_bar : (n, 2) the velocity of the controlled points asked for: law plus avoidance (m/s)
    phi : (n, 2) velocity estimates (NaN where none), phi_m : (2,) the path's (m/s)
    saturated : (n,) robots whose wheels were scaled to the limit
    """

    command: FloatArray
    wheels: FloatArray | None
    u_bar: FloatArray
    phi: FloatArray
    phi_m: FloatArray
    saturated: BoolArray


def initial_state(config: ControllerConfig, t: float, measured: FloatArray) -> ControllerState:
    """The state before the first sample, at time ``t`` (s) with the robots at ``measured``."""
    z = config.model.outputs(measured)
    return ControllerState(
        eta=initial_filter_state(z[config.estimated], config.law.filter_init),
        eta_m=initial_filter_state(config.path.jet(t)[0], config.law.filter_init),
        last_t=t - config.period,
        measured=np.array(measured, dtype=np.float64),
        command=np.zeros((measured.shape[0], 2)),
    )


def step(
    config: ControllerConfig,
    state: ControllerState,
    t: float,
    measured: FloatArray,
    reference: tuple[FloatArray, FloatArray] | None = None,
) -> tuple[ControllerState, ControllerOutput]:
    """One sample: the states ``measured (n, d)`` taken at time ``t`` (s).

    Parameters
    ----------
    config, state : the controller and its memory
    t : the sample's time (s)
    measured : (n, d) measured states (finite rows)
    reference : the path's ``(m (2,), dm/dt (2,))`` at ``t`` if the caller has them
        (default: ``config.path.jet(t)``)

    Returns
    -------
    state, out : the memory for the next sample and this sample's result
    """
    law, model = config.law, config.model
    if reference is None:
        m, dm, _ = config.path.jet(t)
    else:
        m, dm = reference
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
    shared, v_robots = _neighbour_velocities(config, state.shared, phi)
    u_bar = control(law, config.formation, z, m, v_path, v_robots)
    if config.shares_commands:
        shared = (*shared, u_bar)[-config.comm_delay_steps :]
    # Off, the term is zero: adding 0.0 still turns -0.0 into 0.0, as adding the term did.
    a = config.avoidance
    u_bar = u_bar + (avoidance(z, a.radius, a.gain) if a.radius > 0 else 0.0)
    if isinstance(model, UnicycleModel):
        command, wheels, saturated = model.command_wheels(measured, u_bar)
    else:
        wheels = None
        command, saturated = model.command(measured, u_bar)
    new = ControllerState(eta, eta_m, t, measured, command, shared)
    return new, ControllerOutput(command, wheels, u_bar, phi, phi_m, saturated)


def _neighbour_velocities(
    config: ControllerConfig, shared: tuple[FloatArray, ...], phi: FloatArray
) -> tuple[tuple[FloatArray, ...], FloatArray | None]:
    """gamma2's communication line after this sample, and the velocities ``(n, 2)`` it reads
    (None: gamma2 with exact velocities and no delay solves the commands down the tree, and
    the other laws read none)."""
    delay = config.comm_delay_steps
    if config.shares_estimates:
        if delay == 0:  # the estimates of the robots followed; the others' NaN rows go unread
            return shared, phi
        shared = (*shared, np.nan_to_num(phi))[-(delay + 1) :]
        return shared, shared[0]
    if config.shares_commands:  # the oldest command kept; zeros before the first sample
        return shared, shared[0] if shared else np.zeros((config.formation.n, 2))
    return shared, None


def carry_state(
    old: ControllerConfig, new: ControllerConfig, state: ControllerState
) -> ControllerState:
    """The memory of ``old`` carried over to ``new`` between two samples (a law, a gain, tau or
    the offsets changed during a run, e.g. from the operator console).

    The filters keep their states where both estimate the same signal (changing tau alone
    keeps every filter); a filter ``new`` adds starts at the last measured position (or the
    path's last sample), so its first estimate is the displacement since then over
    ``tau + dt``, without the kick of an empty filter. gamma2's communication line restarts
    when what it carries changes; the last commands are kept (a dropped frame holds them).

    Parameters
    ----------
    old, new : the controller before and after the change (the same robots)
    state : ``old``'s memory after its last sample

    Raises
    ------
    LawError
        ``new`` controls another number of robots.
    """
    from formtrack.errors import LawError

    n = old.formation.n
    if new.formation.n != n:
        raise LawError(f"a change during a run must keep the {n} robots, got {new.formation.n}")
    z = new.model.outputs(state.measured)
    full = z.copy()
    if old.law.approximate:
        full[old.estimated] = state.eta
    eta = full[new.estimated].copy()
    if old.law.approximate:
        eta_m = state.eta_m
    else:  # the exact path at the last sample
        eta_m = np.asarray(new.path.jet(state.last_t)[0], dtype=np.float64).copy()
    same_line = (
        old.shares_estimates == new.shares_estimates
        and old.shares_commands == new.shares_commands
        and old.comm_delay_steps == new.comm_delay_steps
    )
    shared = state.shared if same_line else ()
    return ControllerState(eta, eta_m, state.last_t, state.measured, state.command, shared)


# One robot's sample: what the agent of a decentralised run computes from its own inputs.


@dataclass(frozen=True)
class RobotNeeds:
    """What robot ``i``'s law reads at each sample, besides its own measured state.

    Parameters
    ----------
    parent : the row of the robot whose measured state it reads (None: the leader)
    path_position : m(t) (the leader's tracking term, or the filter of phi_m)
    path_velocity : dm/dt (exact velocities, the leader and gamma1 followers)
    parent_velocity : its parent's published command (gamma2, exact velocities)
    publishes_velocity : some follower reads this robot's command (gamma2, exact velocities)
    """

    parent: int | None
    path_position: bool
    path_velocity: bool
    parent_velocity: bool
    publishes_velocity: bool

    @property
    def path(self) -> bool:
        """True when the robot reads the path at all."""
        return self.path_position or self.path_velocity


def robot_needs(config: ControllerConfig, i: int) -> RobotNeeds:
    """The information robot ``i``'s law needs (Sections 3 and 4; docs/decentralised.md)."""
    f, law = config.formation, config.law
    leader = i == f.leader
    uses_path = leader or law.feed_forward == "path"
    exact_parent = law.feed_forward == "parent" and not law.approximate
    return RobotNeeds(
        parent=None if leader else int(f.parents[i]),
        path_position=leader or (uses_path and law.approximate),
        path_velocity=uses_path and not law.approximate,
        parent_velocity=exact_parent and not leader,
        publishes_velocity=exact_parent and bool(f.has_followers[i]),
    )


class RobotState(NamedTuple):
    """One robot's controller memory between samples.

    Parameters
    ----------
    eta_m : (2,) its filter of the path (m); NaN when its law does not estimate phi_m
    eta_parent : (2,) its filter of its parent's controlled point (gamma2, approximate
        velocities; m); NaN otherwise
    last_t : time of the last sample used (s)
    """

    eta_m: FloatArray
    eta_parent: FloatArray
    last_t: float


class RobotInputs(NamedTuple):
    """What robot ``i`` receives for one sample (None where :class:`RobotNeeds` says no).

    Parameters
    ----------
    measured : (d,) its own measured state (a position, or ``[x, y, theta]``)
    parent : (d,) its parent's measured state, None for the leader
    m, dm : (2,) the path's position and velocity (m, m/s)
    v_parent : (2,) its parent's command u (gamma2, exact velocities; m/s)
    """

    measured: FloatArray
    parent: FloatArray | None = None
    m: FloatArray | None = None
    dm: FloatArray | None = None
    v_parent: FloatArray | None = None


class RobotOutput(NamedTuple):
    """One robot's sample: the rows of :class:`ControllerOutput` for it.

    Parameters
    ----------
    command : (2,) its actuator command; wheels : (2,) or None
    u : (2,) the law's command before avoidance (what a gamma2 follower feeds forward)
    phi_parent : (2,) its estimate of its parent's velocity (NaN when none), phi_m : (2,)
    saturated : True when its wheels were scaled to the limit
    """

    command: FloatArray
    wheels: FloatArray | None
    u: FloatArray
    phi_parent: FloatArray
    phi_m: FloatArray
    saturated: bool


def robot_initial_state(
    config: ControllerConfig, i: int, t: float, inputs: RobotInputs
) -> RobotState:
    """Robot ``i``'s memory before its first sample at ``t`` (s), as :func:`initial_state`
    sets the fleet's: the filters start at zero or at the first measurement."""
    needs, init = robot_needs(config, i), config.law.filter_init
    nan = np.full(2, np.nan)
    eta_m, eta_parent = nan, nan.copy()
    if config.law.approximate and needs.path_position and inputs.m is not None:
        eta_m = initial_filter_state(inputs.m, init)
    if config.estimates_robots and inputs.parent is not None:
        z_parent = config.model.outputs(inputs.parent[None])[0]
        eta_parent = initial_filter_state(z_parent, init)
    return RobotState(eta_m, eta_parent, t - config.period)


def robot_step(
    config: ControllerConfig, i: int, state: RobotState, t: float, inputs: RobotInputs
) -> tuple[RobotState, RobotOutput]:
    """Robot ``i``'s sample at time ``t`` (s) from its own inputs: the row ``i`` of
    :func:`step` (without avoidance, which needs every robot's position, and without a
    communication delay, which a transport gives instead).

    Raises
    ------
    LawError
        An input its law needs is missing.
    """
    law, model, f = config.law, config.model, config.formation
    leader = i == f.leader
    z = model.outputs(inputs.measured[None])[0]
    eta_m, eta_parent = state.eta_m, state.eta_parent
    phi_m = phi_parent = np.full(2, np.nan)
    elapsed = t - state.last_t
    target = _robot_target(config, i, inputs)
    if law.approximate and not np.isnan(eta_m[0]) and inputs.m is not None:
        eta_m, phi_m = filter_step(eta_m, inputs.m, elapsed, config.tau)
    if config.estimates_robots and not leader:
        eta_parent, phi_parent = filter_step(eta_parent, target, elapsed, config.tau)
    v_path = phi_m if law.approximate else inputs.dm
    v_parent = phi_parent if law.approximate else inputs.v_parent
    u = robot_control(law, f, i, f.robot_error(i, z, target), v_path, v_parent)
    if isinstance(model, UnicycleModel):
        command, wheels, saturated = model.command_wheels(inputs.measured[None], u[None])
        out = RobotOutput(command[0], wheels[0], u, phi_parent, phi_m, bool(saturated[0]))
    else:
        command, saturated = model.command(inputs.measured[None], u[None])
        out = RobotOutput(command[0], None, u, phi_parent, phi_m, bool(saturated[0]))
    return RobotState(eta_m, eta_parent, t), out


def _robot_target(config: ControllerConfig, i: int, inputs: RobotInputs) -> FloatArray:
    """``(2,)`` what robot ``i`` keeps its offset from: m(t) (the leader) or its parent's
    controlled point."""
    if i == config.formation.leader:
        if inputs.m is None:
            raise LawError(f"robot {i + 1} is the leader: its law needs the path m(t)")
        return inputs.m
    if inputs.parent is None:
        p = int(config.formation.parents[i]) + 1
        raise LawError(f"robot {i + 1}'s law needs its parent's (robot {p}) measured state")
    out: FloatArray = config.model.outputs(inputs.parent[None])[0]
    return out
