"""What a batch of the compiled engine is made of and gives back: :class:`BatchResult`, and
the checks that the members of a batch share what the kernels need them to share."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import numpy.typing as npt

from formtrack._types import FloatArray, IntArray
from formtrack.laws import Law
from formtrack.models import RobotModel, UnicycleModel


@dataclass(frozen=True, eq=False)
class BatchResult:
    """What :func:`simulate_batch` measured, one entry per member.

    Parameters
    ----------
    t_final : last sample time (s)
    n_robots : n
    e_tilde : (B,) ``(1/t_f) int ||e|| dt`` (trapezoid over every sample), m
    delta_tilde : (B,) or None, the same for the velocity-estimate errors (approximate only), m/s
    final_error_norm : (B,) ``||e(t_f)||``, m
    max_error_norm : (B,) max ``||e||`` over the output rows, m
    steady_state_amplitude_max : (B,) max over robots of ``max ||e_i||`` for t >= 0.75 t_f, m
    steady_state_amplitude : (B, n) or None, per robot (None when run with ``per_robot=False``)
    rms_error : (B, n) or None, per robot RMS of ``||e_i||`` over the output rows, m
    min_inter_robot_distance : (B,) smallest distance between two robots' (x, y), m (NaN when
        distance checks are off)
    saturated_steps : (B,) samples in which a wheel limit scaled some robot's command
    final_states : (B, n, d) states at t_final
    times : (R,) output times (s) when records were kept, else None
    states, commands, errors : (R, B, n, d), (R, B, n, 2), (R, B, n, 2) records or None
    deltas : (R, B, n + 1, 2) records (approximate velocities) or None
    metadata : engine facts (threads, chunks, block and tile sizes, distance cadence, time)
    """

    t_final: float
    n_robots: int
    e_tilde: FloatArray
    delta_tilde: FloatArray | None
    final_error_norm: FloatArray
    max_error_norm: FloatArray
    steady_state_amplitude_max: FloatArray
    steady_state_amplitude: FloatArray | None
    rms_error: FloatArray | None
    min_inter_robot_distance: FloatArray
    saturated_steps: IntArray
    final_states: FloatArray
    times: FloatArray | None = None
    states: FloatArray | None = None
    commands: FloatArray | None = None
    errors: FloatArray | None = None
    deltas: FloatArray | None = None
    metadata: dict[str, Any] = field(default_factory=dict)

    @property
    def batch(self) -> int:
        """Number of members B."""
        return int(self.e_tilde.shape[0])


def per_member(value: Any, B: int, what: str) -> list[Any]:
    items = list(value) if isinstance(value, Sequence) and not isinstance(value, str) else None
    if items is None:
        return [value] * B
    if len(items) != B:
        raise ValueError(f"{what}: got {len(items)} entries for a batch of {B}")
    return items


def offsets_array(offsets: npt.ArrayLike, B: int, n: int) -> FloatArray:
    c = np.asarray(offsets, dtype=np.float64)
    if c.shape == (2,):
        return c.reshape(1, 1, 2).copy()
    if c.shape == (n - 1, 2):
        c = c[None]
    if c.ndim != 3 or c.shape[1:] != (n - 1, 2) or c.shape[0] not in (1, B):
        raise ValueError(
            f"offsets must be (2,), (n - 1, 2) or (B, n - 1, 2) with n = {n}, B = {B}; "
            f"got {c.shape}"
        )
    out = np.zeros((c.shape[0], n, 2))
    out[:, : n - 1] = c
    return out


def check_laws(laws: list[Law]) -> Law:
    first = laws[0]
    for lw in laws[1:]:
        if (lw.name, lw.velocities, lw.filter_init) != (
            first.name,
            first.velocities,
            first.filter_init,
        ):
            raise ValueError(
                "a batch shares the law, its velocities and filter_init; got "
                f"{first.label} and {lw.label}"
            )
    return first


def check_models(models: list[RobotModel]) -> RobotModel:
    first = models[0]
    for md in models[1:]:
        same = type(md) is type(first)
        if same and isinstance(md, UnicycleModel) and isinstance(first, UnicycleModel):
            same = (md.max_wheel_speed is None) == (first.max_wheel_speed is None) and (
                md.quantize == first.quantize
            )
        if not same:
            raise ValueError("a batch shares the robot model kind and its actuator options")
    return first
