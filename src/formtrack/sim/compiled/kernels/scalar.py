"""Scalar building blocks of the kernels: sin/cos, the camera, actuators, the arc step, sums.

:func:`quantize` and :func:`actuate` are the numpy modules' own rules
(:mod:`.formulas`: :func:`formtrack.sensing.round_to_grid`, the wheel rules of
:mod:`formtrack.models`), with the actuator flags of the layout around them. Two rules keep a
form of their own, for speed, each with its reason beside it: :func:`measure_pose` (the
quantising camera of :func:`formtrack.sensing.measure_poses`) and :func:`arc_step`
(:func:`formtrack.models.arc_step`); ``tests/test_compiled_engine.py`` keeps them equal to the
reference engine, to rounding. All are inlined into the kernels' loops (``inline``), which LLVM
then vectorises.
"""

from __future__ import annotations

import contextlib
import math
from collections.abc import Callable
from typing import Any, cast

import numpy as np
from numba import njit, types
from numba.extending import intrinsic

from formtrack.sim.compiled.kernels.formulas import (
    body_pair,
    round_rim_speed,
    round_to_grid,
    wheel_limit_scale,
    wheel_pair,
)

# Cephes' minimax polynomials for sin and cos on [-pi/4, pi/4] and the three-part pi/4 of its
# Cody-Waite reduction: within 2 ulp of libm for |x| < 1e8, and written without calls or
# branches so LLVM vectorises it (the libm calls do not vectorise and cost 4-8x more here).
_S = (
    1.58962301576546568060e-10,
    -2.50507477628578072866e-8,
    2.75573136213857245213e-6,
    -1.98412698295895385996e-4,
    8.33333333332211858878e-3,
    -1.66666666666666307295e-1,
)
_C = (
    -1.13585365213876817300e-11,
    2.08757008419747316778e-9,
    -2.75573141792967388112e-7,
    2.48015872888517045348e-5,
    -1.38888888888730564116e-3,
    4.16666666666665929218e-2,
)
_DP1, _DP2, _DP3 = 7.85398125648498535156e-1, 3.77489470793079817668e-8, 2.69515142907905952645e-15
_FOPI = 1.27323954473516268615  # 4 / pi
S0, S1, S2, S3, S4, S5 = _S
C0, C1, C2, C3, C4, C5 = _C


@njit(cache=True, inline="always")
def unit_span(
    u: int, P: int, tile: int, T: int, W: int, n: int
) -> tuple[int, int, int, int, int, int]:
    """``(b, c, s0, s1, lo, hi)`` of work unit ``u`` at ``tile``: member ``b``, chunk ``c``
    (0 holds the leader), window samples ``s0:s1`` and robot rows ``lo:hi``; empty
    (``s1 <= s0`` or ``hi <= 0``) when the unit has nothing to do in this tile."""
    b = u // P
    c = u % P
    s0 = tile * T
    s1 = min(W, s0 + T)
    csize = (n + P - 1) // P
    hi = n - c * csize
    lo = max(0, hi - csize)
    return b, c, s0, s1, lo, hi


@njit(cache=True, inline="always")
def sincos(x: float) -> tuple[float, float]:
    """``(sin x, cos x)`` to within 2 ulp for |x| < 1e8 (Cephes), vectorisable."""
    ax = abs(x)
    y = np.floor(ax * _FOPI)
    q = np.int64(y)
    odd = q & 1
    q += odd
    y += odd
    z = ((ax - y * _DP1) - y * _DP2) - y * _DP3
    zz = z * z
    ps = z + z * zz * (((((S0 * zz + S1) * zz + S2) * zz + S3) * zz + S4) * zz + S5)
    pc = 1.0 - 0.5 * zz + zz * zz * (((((C0 * zz + C1) * zz + C2) * zz + C3) * zz + C4) * zz + C5)
    j = q & 7
    swap = (j & 2) != 0
    s = pc if swap else ps
    c = ps if swap else pc
    if (j & 4) != 0:
        s = -s
    if ((j + 2) & 4) != 0:
        c = -c
    if x < 0:
        s = -s
    return s, c


#: ``np.rint(x / step) * step``: :func:`formtrack.sensing.round_to_grid` itself.
quantize = round_to_grid


@njit(cache=True, inline="always")
def measure_pose(
    x: float, y: float, ztx: float, zty: float, el: float, sq: float
) -> tuple[float, float, float, float]:
    """The quantising camera of a unicycle: ``(zm_x, zm_y, cos, sin)`` of the measured heading.

    ``(x, y)`` is the axle point, ``(ztx, zty)`` the true controlled point ``l`` ahead; both are
    quantised to the grid ``sq`` and the heading is the direction between them.

    Own form, for speed: the reference takes ``arctan2`` of the marks' difference and then its
    cos and sin; here the normalised difference is cos and sin directly (no trigonometry).
    """
    rx = quantize(x, sq)
    ry = quantize(y, sq)
    fx = quantize(ztx, sq) - rx
    fy = quantize(zty, sq) - ry
    h = math.sqrt(fx * fx + fy * fy)
    cm = fx / h
    sm = fy / h
    return rx + el * cm, ry + el * sm, cm, sm


@njit(cache=True, inline="always")
def actuate(
    v: float, w: float, r: float, axle: float, lim: float, wq: float, sat_on: bool, wq_on: bool
) -> tuple[float, float, int]:
    """Wheel limit (a common scale) and wheel quantisation of a unicycle command.

    Returns the ``(v, w)`` the wheels deliver and 1 when the limit scaled the command. The
    rules are :mod:`formtrack.models`' (``wheel_pair``, ``wheel_limit_scale``,
    ``round_rim_speed``, ``body_pair``); the flags (the model's options) choose them.
    """
    wr, wl = wheel_pair(v, w, r, axle)
    saturated = 0
    if sat_on:
        scale, over = wheel_limit_scale(wr, wl, lim)
        wr = wr * scale
        wl = wl * scale
        saturated = 1 if over else 0
    if wq_on:
        wr = round_rim_speed(wr, r, wq)
        wl = round_rim_speed(wl, r, wq)
    vb, wb = body_pair(wr, wl, r, axle)
    return vb, wb, saturated


@njit(cache=True, inline="always")
def arc_step(
    x: float, y: float, th: float, ct: float, st: float, v: float, w: float, dt: float
) -> tuple[float, float, float]:
    """The exact unicycle motion over a hold period: the chord ``v dt sinc(w dt / 2)`` along
    ``theta + w dt / 2`` (``ct, st`` are cos and sin of ``th``).

    Own form, for speed: the reference evaluates ``np.sinc`` and cos, sin of the chord's heading;
    here the heading is turned by the half angle from the cos and sin of ``th`` that the kernel
    already has (one vectorised :func:`sincos` of a small angle instead of two libm calls).
    """
    half = 0.5 * w * dt
    sh, ch = sincos(half)
    chord = v * dt * (sh / half if half != 0.0 else 1.0)
    return x + chord * (ct * ch - st * sh), y + chord * (st * ch + ct * sh), th + 2 * half


@njit(cache=True, fastmath={"reassoc", "nsz"})
def add_reassoc(acc: float, x: float) -> float:
    """``acc + x`` that LLVM may reassociate: a metric sum inside a loop becomes a vectorised
    reduction, while the loop's other arithmetic (the states) keeps its exact order."""
    return acc + x


@njit(cache=True, fastmath={"reassoc", "nsz"})
def block_sum(a: Any, nb: int) -> float:
    """``sum(a[:nb])`` in any order (metric sums only)."""
    acc = 0.0
    for q in range(nb):
        acc += a[q]
    return acc


@njit(cache=True)
def block_max(a: Any, nb: int, box: Any) -> float:
    """``max(0, max(a[:nb]))`` of non-negative numbers (squared norms), NaN if one is NaN.

    The bit patterns of non-negative doubles, read as unsigned integers, order like the
    numbers, and every NaN (of either sign) reads larger than +inf; an integer max reduction
    vectorises where LLVM keeps a float max scalar. ``box`` is a scratch array of at least one
    float, to read the result back as a double.
    """
    bits = a.view(np.uint64)
    acc = np.uint64(0)
    for q in range(nb):
        acc = max(acc, bits[q])
    out = box[:1].view(np.uint64)
    out[0] = acc
    return float(box[0])


@intrinsic
def _wide_vectors(typingctx: Any) -> Any:
    """Let LLVM vectorise the calling kernel with the widest registers of the CPU.

    LLVM's tuning for recent Xeons prefers 256-bit vectors even where AVX-512 exists; the
    function attribute ``prefer-vector-width=512`` lifts that for one function (clang's
    ``-mprefer-vector-width=512``). It changes no result: the kernels' state arithmetic is
    element-wise, and only the metric sums (already in any order) see a different order. On a
    CPU without AVX-512 the attribute is inert. llvmlite lists no key-value attributes, so it
    is added to the set directly; should that ever fail, the kernel just keeps 256-bit vectors.
    """

    def codegen(context: Any, builder: Any, signature: Any, args: Any) -> Any:
        with contextlib.suppress(AttributeError, TypeError):
            set.add(builder.function.attributes, '"prefer-vector-width"="512"')
        return context.get_dummy_value()

    return types.void(), codegen


#: The intrinsic as its callers see it (numba's typing context is supplied by numba).
wide_vectors = cast(Callable[[], None], _wide_vectors)
