"""What the controller measures: a seeded model of an overhead camera's imperfections.

Each imperfection is optional and off when zero: quantisation of mark positions to a grid,
Gaussian position noise, heading noise, whole-sample latency and dropped frames. For unicycles
the camera sees two marks, the rear one at the axle midpoint (x, y) and the front one at
alpha (eq. (29)); the measured heading is the direction between the measured marks (plus
heading noise), so quantisation shows up in the heading as it would on the real platform.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TypeVar

import numpy as np

from formtrack._types import FloatArray

#: A float or an array of them: the element-wise rule below takes either.
Value = TypeVar("Value", float, FloatArray)


@dataclass(frozen=True)
class Sensing:
    """Measurement model; every field at its default is an ideal sensor.

    Parameters
    ----------
    quantization : grid step of measured positions (m); 0 = off (the paper's camera: 0.003)
    noise_std : standard deviation of Gaussian noise on each position coordinate (m)
    heading_noise_std : standard deviation of Gaussian noise on the heading (rad)
    latency_steps : the controller at t_k sees the frame taken at t_(k - latency_steps)
    drop_rate : probability that a frame is lost (the controller then holds its command)
    seed : seed of the random generator
    comm_delay_steps : delay of the velocities robots communicate (gamma2's neighbour
        velocity), in samples
    """

    quantization: float = 0.0
    noise_std: float = 0.0
    heading_noise_std: float = 0.0
    latency_steps: int = 0
    drop_rate: float = 0.0
    seed: int = 0
    comm_delay_steps: int = 0

    @property
    def ideal(self) -> bool:
        """True when the sensor adds nothing."""
        return self == Sensing(seed=self.seed)


def round_to_grid(x: Value, step: float) -> Value:
    """``x`` to the nearest multiple of ``step`` (> 0), halves to even, element by element.

    Branch-free, on floats or arrays: :func:`quantize` calls it on arrays, and the compiled
    kernels inline it per mark (``numba.njit(inline="always")``).
    """
    out: Value = np.rint(x / step) * step
    return out


def quantize(x: FloatArray, step: float) -> FloatArray:
    """Round to the nearest multiple of ``step``; identity for step 0."""
    if step <= 0:
        return x
    return round_to_grid(x, step)


def measure_points(z: FloatArray, sensing: Sensing, rng: np.random.Generator) -> FloatArray:
    """Measured positions of marks ``z (..., 2)``: noise, then the pixel grid."""
    noisy = z + rng.normal(0.0, sensing.noise_std, z.shape) if sensing.noise_std > 0 else z
    return quantize(noisy, sensing.quantization)


def measure_poses(
    poses: FloatArray, l: float, sensing: Sensing, rng: np.random.Generator
) -> FloatArray:
    """Measured unicycle poses ``(n, 3)`` from the two marks of each robot.

    The rear mark is at (x, y), the front one at alpha, ``l`` ahead; both are measured with
    :func:`measure_points`, and the heading is the direction from rear to front plus heading
    noise.
    """
    rear = poses[..., :2]
    th = poses[..., 2]
    front = rear + l * np.stack([np.cos(th), np.sin(th)], axis=-1)
    rear_m = measure_points(rear, sensing, rng)
    front_m = measure_points(front, sensing, rng)
    d = front_m - rear_m
    heading = np.arctan2(d[..., 1], d[..., 0])
    # Keep the heading continuous with the true one (no 2 pi jumps in the log).
    heading = th + np.mod(heading - th + np.pi, 2 * np.pi) - np.pi
    if sensing.heading_noise_std > 0:
        heading = heading + rng.normal(0.0, sensing.heading_noise_std, heading.shape)
    return np.concatenate([rear_m, heading[..., None]], axis=-1)
