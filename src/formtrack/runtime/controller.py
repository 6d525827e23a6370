"""The live loop's per-frame controller: :mod:`formtrack.controller` plus what a camera meets.

Each frame (measured poses at time t) runs one sample of :func:`formtrack.controller.step`,
the pipeline of the sampled-data engine, so a live run with ideal timing reproduces a
sampled simulation; the wheel speeds sent are the model's own (as rim speeds, m/s), not
converted back from the command.

What the simulator never meets: a robot the camera missed keeps its last measured pose for
the others' laws and its last command (the watchdog stops the run if it stays unseen); a
frame with no robot at all is skipped like a dropped frame. The memory is explicit:
``state, out = step(config, state, t, poses)``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from formtrack import controller
from formtrack._types import BoolArray, FloatArray
from formtrack.controller import ControllerState, initial_state
from formtrack.models import UnicycleModel

__all__ = ["ControllerConfig", "ControllerOutput", "ControllerState", "initial_state", "step"]

_SUM = np.add.reduce  # ufunc reductions: ndarray.sum() and .any() have Python wrappers
_ANY = np.logical_or.reduce


@dataclass(frozen=True, eq=False)
class ControllerConfig(controller.ControllerConfig):
    """:class:`formtrack.controller.ControllerConfig` of a live run: the robots are unicycles.

    Parameters
    ----------
    model : the unicycles (geometry, wheel limit, quantisation)
    """

    model: UnicycleModel


class ControllerOutput(NamedTuple):
    """One frame's result.

    Parameters
    ----------
    command : (n, 2) ``[v, w]`` after the wheel limit and quantisation (m/s, rad/s)
    wheels : (n, 2) wheel rim speeds ``[right, left]`` to send (m/s)
    u_bar : (n, 2) the velocity of the controlled points asked for (m/s)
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


def step(
    config: ControllerConfig, state: ControllerState, t: float, poses: FloatArray
) -> tuple[ControllerState, ControllerOutput]:
    """One frame: measured ``poses (n, 3)`` (NaN rows: not seen) at time ``t`` (s)."""
    model = config.model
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
        measured = np.where(seen[:, None], poses, state.measured)
    new, out = controller.step(config, state, t, measured)
    command, saturated = out.command, out.saturated
    wheels = model.wheels(command) if out.wheels is None else out.wheels
    if seen is None:
        wheels *= model.wheel_radius  # rim speeds (m/s)
        held = config.nobody
    else:  # a robot not seen keeps its last command
        command = np.where(seen[:, None], command, state.command)
        wheels = np.where(seen[:, None], wheels * model.wheel_radius, _wheels(model, command))
        saturated = saturated & seen
        held = ~seen
        new = new._replace(command=command)
    return new, ControllerOutput(command, wheels, out.u_bar, out.phi, out.phi_m, saturated, held)


def _wheels(model: UnicycleModel, command: FloatArray) -> FloatArray:
    """Wheel rim speeds (m/s) of ``[v, w]`` commands."""
    wheels = model.wheels(command)
    wheels *= model.wheel_radius
    return wheels
