"""python-control ``StateSpace`` systems of the loops, with named signals (one axis).

Inputs are the path's jet on one axis, named ``"m"``, ``"dm/dt"`` and ``"d2m/dt2"``; outputs
are ``"e1" .. "en"`` and the deltas the law estimates (``"delta2" .. "delta{n+1}"``, the
paper's numbering). The offsets' constant forcing is not an input: it moves the positions, but
cancels in the errors (``e`` of a zero-state response is the error's response to the path).

python-control is an optional dependency (``pip install 'formtrack[analysis]'``) and is
imported only when one of these functions is called (it pulls in matplotlib).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from formtrack.analysis.discrete import discrete_loop
from formtrack.analysis.errors import error_dynamics
from formtrack.closedloop import closed_loop
from formtrack.errors import FormtrackError
from formtrack.formation import Formation
from formtrack.laws import Law

#: Names of the inputs: the path's position, velocity and acceleration on one axis.
INPUTS = ("m", "dm/dt", "d2m/dt2")


def _control(purpose: str) -> Any:
    try:
        import control
    except ImportError:
        raise FormtrackError(
            f"python-control is needed for {purpose}; pip install 'formtrack[analysis]'"
        ) from None
    return control


def closed_loop_statespace(formation: Formation, law: Law, dt: float | None = None) -> Any:
    """The closed loop of eqs. (6), (7), (19), (20) (``dt`` None) or the sampled loop.

    Parameters
    ----------
    formation, law : the system
    dt : sampling period (s) of the sampled engine, or None for continuous time

    Returns
    -------
    control.StateSpace
        States ``z1 .. zn, eta.., eta_m`` (the filters the law uses), inputs :data:`INPUTS`,
        outputs ``e1 .. en`` and ``delta..``.
    """
    ct = _control("StateSpace systems")
    if dt is None:
        loop = closed_loop(formation, law)
        dyn = error_dynamics(formation, law)
        A, B = loop.A, loop.B
    else:
        dloop = discrete_loop(formation, law, dt)
        loop, dyn = dloop.continuous, dloop.outputs
        A, B = dloop.Phi, dloop.Gamma
    name = f"{law.name}-{law.velocities}" + ("" if dt is None else "-sampled")
    return ct.ss(
        A,
        B,
        dyn.T,
        dyn.Tw,
        dt=0 if dt is None else dt,
        inputs=list(INPUTS),
        outputs=list(dyn.labels),
        states=list(loop.labels),
        name=name,
    )


def error_statespace(formation: Formation, law: Law) -> Any:
    """The error dynamics (9), (10), (23)-(26): states and outputs ``e.., delta..``.

    Returns
    -------
    control.StateSpace
        ``A = E``, ``B = F`` (the ``m`` column is zero), ``C = I``, ``D = 0``; state names are
        prefixed ``x_`` to keep them apart from the outputs.
    """
    ct = _control("StateSpace systems")
    dyn = error_dynamics(formation, law)
    q = dyn.size
    return ct.ss(
        dyn.E,
        dyn.F,
        np.eye(q),
        np.zeros((q, 3)),
        inputs=list(INPUTS),
        outputs=list(dyn.labels),
        states=[f"x_{s}" for s in dyn.labels],
        name=f"errors-{law.name}-{law.velocities}",
    )
