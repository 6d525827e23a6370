"""The formation-tracking control laws of eqs. (4), (5), (17) and (18): one implementation.

Every engine (continuous, sampled, batched) and the live loop call :func:`control`. A law is
a tracking term plus a feed-forward velocity:

* tracking: ``-1/2 k d gamma_i/d z_i = -k (z_i - z_i*)`` for followers (gamma_i of eq. (3)
  is ``||z_i - z_i*||^2``), ``-km (z_n - m)`` for the leader;
* feed-forward: the leader always adds the path velocity (dm/dt, or its estimate phi_m);
  followers add the path velocity (``gamma1``), their parent's velocity (``gamma2``) or
  nothing (``none``, Remark 2).

With exact velocities gamma2's parent velocity is the parent's own command, so the commands
are solved down the tree (:meth:`Formation.accumulate`); with approximate velocities it is
the parent's filter estimate phi_(i+1).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from typing import Literal, TypeVar

import numpy as np

from formtrack._types import BoolArray, FloatArray
from formtrack.errors import LawError
from formtrack.estimators import FilterInit
from formtrack.formation import Formation

LawName = Literal["gamma1", "gamma2", "none"]
FeedForward = Literal["path", "parent", "none"]
Velocities = Literal["exact", "approximate"]
LAWS: tuple[LawName, ...] = ("gamma1", "gamma2", "none")
#: A float or an array of them: the element-wise rules below take either.
Value = TypeVar("Value", float, FloatArray)


def tracking_feedback(gain: Value, error: Value) -> Value:
    """``-gain * error``, the tracking term of every law (``error = z_i - z_i*``, m; gain 1/s).

    Branch-free, on floats or arrays: :func:`control` calls it on arrays, and the compiled
    kernels inline it per robot (``numba.njit(inline="always")``), as they do
    :func:`tracking_command`.
    """
    return -gain * error


def tracking_command(gain: Value, error: Value, feed_forward: Value) -> Value:
    """``-gain * error + feed_forward``: :func:`tracking_feedback` plus a feed-forward velocity
    (m/s), eqs. (4), (5), (17), (18). (Written out, not calling it: numba inlines only numba
    functions.)"""
    return -gain * error + feed_forward


@dataclass(frozen=True)
class Law:
    """A control law with its gains.

    Parameters
    ----------
    name : {"gamma1", "gamma2", "none"}
    velocities : {"exact", "approximate"}
    k : follower gain (1/s), > 0
    km : leader gain (1/s), > 0
    tau : filter time constant (s), > 0; required for approximate velocities
    filter_init : {"zero", "measured"}, the filters' initial state

    Raises
    ------
    LawError
        An unknown name or velocity mode, a gain that is not > 0, or approximate velocities
        without a tau > 0.
    """

    name: LawName
    velocities: Velocities
    k: float
    km: float
    tau: float | None = None
    filter_init: FilterInit = "zero"

    def __post_init__(self) -> None:
        if self.name not in LAWS:
            raise LawError(f"law must be one of {', '.join(LAWS)}, got {self.name!r}")
        if self.velocities not in ("exact", "approximate"):
            raise LawError(f"velocities must be 'exact' or 'approximate', got {self.velocities!r}")
        if not (self.k > 0 and self.km > 0):
            raise LawError(f"gains must be > 0, got k={self.k}, km={self.km}")
        if self.approximate and (self.tau is None or not self.tau > 0):
            raise LawError(f"approximate velocities need tau > 0, got {self.tau}")

    @property
    def approximate(self) -> bool:
        """True when velocities are estimated by the filter."""
        return self.velocities == "approximate"

    @property
    def label(self) -> str:
        """Short human label, e.g. ``gamma1-approximate (tau=0.5)``."""
        tail = f" (tau={self.tau:g})" if self.approximate and self.tau is not None else ""
        return f"{self.name}-{self.velocities}{tail}"

    def estimated_robots(self, formation: Formation) -> BoolArray:
        """``(n,)`` mask of robots whose velocity this law estimates (gamma2-approximate)."""
        if self.name == "gamma2" and self.approximate:
            return formation.has_followers
        return np.zeros(formation.n, dtype=bool)

    @property
    def feed_forward(self) -> FeedForward:
        """What a follower adds to its tracking term: the path velocity (gamma1), its parent's
        velocity (gamma2) or nothing (none); the leader always adds the path velocity."""
        return _FEED_FORWARD[self.name]

    def gains(self, formation: Formation) -> FloatArray:
        """``(n,)`` tracking gains: k for followers, km for the leader."""
        g = np.full(formation.n, float(self.k))
        g[formation.leader] = self.km
        return g


def control(
    law: Law,
    formation: Formation,
    z: FloatArray,
    m: FloatArray,
    v_path: FloatArray,
    v_robots: FloatArray | None = None,
) -> FloatArray:
    """Velocity commands u of eqs. (4)/(5) (exact) and (17)/(18) (approximate).

    Parameters
    ----------
    law, formation
        The law and the formation graph.
    z : (..., n, 2) array
        Controlled points (positions of point robots, alpha_i of unicycles), m.
    m : (..., 2) array
        The marching path at the same instant, m.
    v_path : (..., 2) array
        The path velocity the law uses: dm/dt (exact) or its estimate phi_m, m/s.
    v_robots : (..., n, 2) array or None
        For gamma2 with approximate velocities, the estimates phi_i of the robots' velocities
        (rows of robots no one follows are ignored). None for exact velocities: gamma2 then
        uses each parent's actual command.

    Returns
    -------
    u : (..., n, 2) array, m/s
    """
    v_path = np.asarray(v_path, dtype=np.float64)
    u = tracking_feedback(_gain_column(law, formation), formation.errors(z, m))
    if law.feed_forward == "path":  # the leader and every follower add the path velocity
        u += v_path[..., None, :]
        return u
    if law.feed_forward == "parent" and v_robots is not None:
        v = np.asarray(v_robots, dtype=np.float64)
        if v.shape == u.shape:  # the leader adds the path velocity, a follower its parent's
            u += formation.parent_values(v, v_path)
            return u
        u[..., formation.leader, :] += v_path
        f = formation.followers
        u[..., f, :] += v[..., formation.parents[f], :]
        return u
    u[..., formation.leader, :] += v_path
    if law.feed_forward == "parent":
        if law.approximate:
            raise LawError("gamma2 with approximate velocities needs v_robots")
        return formation.accumulate(u)
    return u


def robot_control(
    law: Law,
    formation: Formation,
    i: int,
    error: FloatArray,
    v_path: FloatArray | None,
    v_parent: FloatArray | None,
) -> FloatArray:
    """Robot ``i``'s command u_i of eqs. (4), (5), (17), (18) from what it knows alone.

    The rule of :func:`control` for one row, with the same element-wise terms
    (:func:`tracking_feedback`, :func:`tracking_command`), so the agents of a decentralised
    run compute, robot by robot, what :func:`control` computes for the fleet.

    Parameters
    ----------
    law, formation : the law and the formation graph
    i : the robot's row
    error : (2,) its error e_i (:meth:`Formation.robot_error`), m
    v_path : (2,) the path velocity it uses (dm/dt or its estimate phi_m), m/s; None when
        its law does not add it (a gamma2 or none follower)
    v_parent : (2,) for a gamma2 follower, its parent's velocity: the parent's own command
        (exact) or its estimate phi_parent (approximate), m/s; None otherwise

    Returns
    -------
    u : (2,) m/s
    """
    leader = i == formation.leader
    gain = np.asarray(law.km if leader else law.k, dtype=np.float64)
    ff = "path" if leader else law.feed_forward
    if ff == "none":
        return tracking_feedback(gain, np.asarray(error, dtype=np.float64))
    v = v_path if ff == "path" else v_parent
    if v is None:
        raise LawError(f"robot {i + 1}'s {law.name} command needs its {ff}'s velocity")
    return tracking_command(gain, np.asarray(error, dtype=np.float64), np.asarray(v))


_FEED_FORWARD: dict[LawName, FeedForward] = {"gamma1": "path", "gamma2": "parent", "none": "none"}


@lru_cache(maxsize=4)
def _gain_column(law: Law, formation: Formation) -> FloatArray:
    """``(n, 1)`` read-only ``law.gains(formation)``, worked out once per law and formation
    (the live loop evaluates the law every few milliseconds). The cache holds the formations
    it is keyed on (by identity), so it stays small: a sweep of large fleets keeps at most a
    few alive."""
    g = law.gains(formation)[:, None]
    g.setflags(write=False)
    return g
