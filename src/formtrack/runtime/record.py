"""What a live run keeps of every controlled frame, and the run's :class:`Trajectory`.

The loop (and :mod:`formtrack.runtime.recovery`, replaying a killed run's log) fills a
:class:`Record` frame by frame; :func:`record_trajectory` turns it into the simulator's record,
so a live run gets the same metrics and figures as a simulation.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from formtrack._types import FloatArray, Trajectory
from formtrack.estimators import velocity_estimate_errors
from formtrack.runtime.controller import ControllerConfig
from formtrack.safety import min_distance


@dataclass
class Record:
    """What the loop keeps of every controlled frame, for the run's :class:`Trajectory`.

    ``t`` (s), ``poses`` (n, 3) held poses, ``seen`` (n,) bool, ``command`` (n, 2) ``[v, w]``,
    ``phi``/``phi_m`` the filters' states, ``latency`` (s) and ``stages`` (4,) capture, track,
    control, send (s) per frame; counts of saturated frames, deadline misses and frames;
    ``segments``: (first frame, controller) of each controller in force (a run whose law,
    gains or offsets changed on the way has several; empty: one, the one given).
    """

    t: list[float] = field(default_factory=list)
    poses: list[FloatArray] = field(default_factory=list)
    seen: list[FloatArray] = field(default_factory=list)
    command: list[FloatArray] = field(default_factory=list)
    phi: list[FloatArray] = field(default_factory=list)
    phi_m: list[FloatArray] = field(default_factory=list)
    latency: list[float] = field(default_factory=list)
    stages: list[FloatArray] = field(default_factory=list)
    saturated: int = 0
    misses: int = 0
    frames: int = 0
    segments: list[tuple[int, ControllerConfig]] = field(default_factory=list)


def record_trajectory(
    config: ControllerConfig, rec: Record, meta: dict[str, Any]
) -> Trajectory | None:
    """The run's :class:`Trajectory` (the simulator's record), or None without a frame."""
    if not rec.t:
        return None
    t = np.array(rec.t)
    m, dm, _ = config.path.jet(t)
    states = np.stack(rec.poses)
    outputs = config.model.outputs(states)
    commands = np.stack(rec.command)
    segments = rec.segments or [(0, config)]
    ends = [start for start, _ in segments[1:]] + [t.shape[0]]
    errors = np.empty_like(outputs)
    approximate = any(c.law.approximate for _, c in segments)
    deltas = np.full((t.shape[0], outputs.shape[1] + 1, 2), np.nan) if approximate else None
    phi, phi_m = np.stack(rec.phi), np.stack(rec.phi_m)
    for (start, seg), end in zip(segments, ends, strict=True):
        rows = slice(start, end)
        errors[rows] = seg.formation.errors(outputs[rows], m[rows])
        if deltas is not None and seg.law.approximate:
            est = seg.law.estimated_robots(seg.formation)
            deltas[rows] = velocity_estimate_errors(
                seg.formation, phi[rows], phi_m[rows], dm[rows], est
            )
    law = config.law
    closest = min(min_distance(p[:, :2]) for p in states)
    return Trajectory(
        t=t,
        reference=m,
        reference_velocity=dm,
        states=states,
        outputs=outputs,
        commands=commands,
        errors=errors,
        deltas=deltas,
        extras={
            "wheels": config.model.wheels(commands),
            "seen": np.stack(rec.seen).astype(np.float64),
            "phi": phi,
        },
        metadata={
            **meta,
            "engine": "live",
            "law": law.label,
            "dt": config.period,
            "min_inter_robot_distance": closest,
            "saturated_steps": rec.saturated,
        },
    )
