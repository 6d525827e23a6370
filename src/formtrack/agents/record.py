"""A decentralised run's :class:`~formtrack.Trajectory`, from what the supervisor recorded.

The same record as the sampled engine's (one row per sample): true states, measured states,
the commands the agents sent, their law outputs u, the velocity estimates each agent made
(``phi[:, p]`` is the estimate of robot p's velocity by its followers: they filter the same
measurements, so they agree), the leader's phi_m, the deltas of Section 4 and the error
integral over every sample; metrics and plots take it as they take any run.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from formtrack._types import Trajectory
from formtrack.agents.supervisor import Recording
from formtrack.controller import ControllerConfig
from formtrack.estimators import velocity_estimate_errors
from formtrack.geometry import fleet_norm
from formtrack.models import UnicycleModel
from formtrack.safety import min_distance


def recording_trajectory(
    config: ControllerConfig, rec: Recording, meta: dict[str, Any]
) -> Trajectory | None:
    """The run's record, or None when no sample was completed."""
    if not rec.states:
        return None
    f, law, model = config.formation, config.law, config.model
    T = len(rec.states)
    t = np.arange(T, dtype=np.float64) * config.period
    m, dm, _ = config.path.jet(t)
    states = np.stack(rec.states)
    outputs = model.outputs(states)
    commands = np.stack(rec.commands)
    status = np.stack(rec.statuses)  # (T, n, 9): command, u, phi_parent, phi_m, saturated
    errors = f.errors(outputs, m)
    phi = np.full((T, f.n, 2), np.nan)
    followers = f.followers
    if config.estimates_robots:
        phi[:, f.parents[followers]] = status[:, followers, 4:6]
    phi_m = status[:, f.leader, 6:8]
    integrals = {"e_norm": float(np.trapezoid(fleet_norm(errors), t))}
    extras = {"measured": np.stack(rec.measured), "u_bar": status[:, :, 2:4]}
    deltas = None
    if law.approximate:
        est = config.estimated
        deltas = velocity_estimate_errors(f, phi, phi_m, dm, est)
        skip = ~np.append(est, True)
        integrals["delta_norm"] = float(np.trapezoid(fleet_norm(deltas, skip=skip), t))
        extras |= {"phi": phi, "phi_m": phi_m}
    if isinstance(model, UnicycleModel):
        extras["wheels"] = model.wheels(commands)
    return Trajectory(
        t=t,
        reference=m,
        reference_velocity=dm,
        states=states,
        outputs=outputs,
        commands=commands,
        errors=errors,
        deltas=deltas,
        integrals=integrals,
        extras=extras,
        metadata={
            **meta,
            "engine": "decentralised",
            "law": law.label,
            "dt": config.period,
            "min_inter_robot_distance": min(min_distance(s[:, :2]) for s in states),
            "saturated_steps": int((status[:, :, 8] > 0).any(axis=1).sum()),
            "integration": "trapezoid over every sample",
        },
    )
