"""The packed arguments of the kernels: slots of the flag, size and parameter vectors.

The kernels take their options as two small integer vectors (``FL`` flags, ``SZ`` sizes) and
one float matrix (``PAR``, a row per member) instead of a dozen scalar arguments, so one
compiled signature serves every law, model and sensor. :mod:`formtrack.sim.compiled.engine`
fills them. The robot-lane kernels take all their arrays as one :class:`RobotLanes` (a named
tuple, which numba passes as a struct of arrays), whose docstring gives every shape and unit.
"""

from __future__ import annotations

from typing import NamedTuple

from formtrack._types import FloatArray, IntArray

#: Law codes of the kernels.
GAMMA1, GAMMA2, NONE = 0, 1, 2

# Flag slots of the integer flag vector FL: robot model (1 = unicycle), law code, approximate
# velocities, filters initialised at the measurement, wheel limit, wheel quantisation, sensor
# quantisation, any actuator model, keep records, in-kernel distances (1: pair by pair, 2: the
# hashed grid), per-robot metrics, the fused tile of ideal point robots.
(F_MODEL, F_LAW, F_APPROX, F_INIT, F_SAT, F_WQ, F_SQ, F_ACT, F_REC, F_PAIRS, F_PER_ROBOT,
 F_FUSED) = range(12)  # fmt: skip
N_FLAGS = 12
# Size slots of the integer size vector SZ: robots, chunks per member, samples per tile, robots
# per cache block (members per lane block in the member-lane kernel), first sample of the
# window, samples in the window, samples in the run, output grid, first late row, first output
# row of the window, samples between distance checks (member-lane kernel).
S_N, S_P, S_T, S_BS, S_K0, S_W, S_STEPS, S_OE, S_LATE, S_ROW0, S_DIST = range(11)
N_SIZES = 11
# Parameter columns of PAR (B, 9): gains k and k_m, filter constant tau, unicycle offset l,
# wheel radius, axle length, wheel-speed limit, sensor grid, wheel-speed grid.
P_K, P_KM, P_TAU, P_L, P_R, P_AXLE, P_LIM, P_SQ, P_WQ = range(9)
N_PARAMS = 9
# History fields (per sample of a block's bottom robot, for the block below).
H_ZMX, H_ZMY, H_ZTX, H_ZTY, H_PHX, H_PHY, H_UX, H_UY = range(8)
N_HISTORY = 8
# Columns of the metric accumulators ACC (B, 8): integral of ||e|| (trapezoid over every
# sample), last ||e||, integral of ||delta||, last ||delta||, max ||e|| over output rows, ||e||
# at the last sample, saturated samples, ||delta|| at the last sample.
A_EINT, A_ELAST, A_DINT, A_DLAST, A_EMAX, A_EFINAL, A_SAT, A_DFINAL = range(8)
N_ACC = 8


class RobotLanes(NamedTuple):
    """The arrays of the robot-lane kernels (:func:`formtrack.sim.compiled.kernels.advance`).

    ``B`` members, ``n`` robots (row ``n - 1`` the leader), ``P`` chunks per member (``U = B P``
    work units), ``W`` samples in the window, ``T`` samples per tile, ``R`` output rows in the
    run, ``d`` state columns (2 points, 3 unicycles). Arrays marked "dummy" are ``(1, 1)`` (or
    ``(1, 1, 1, 1)``) when their option is off. Positions in m, velocities in m/s, headings in rad.
    """

    X: FloatArray  # (B, n) x of every robot (updated in place)
    Y: FloatArray  # (B, n) y
    TH: FloatArray  # (B, n) heading theta (unicycles; else dummy)
    EX: FloatArray  # (B, n) filter states eta_i, x (gamma2-approximate; else dummy)
    EY: FloatArray  # (B, n) filter states eta_i, y
    EM: FloatArray  # (U, 2) each unit's copy of the path filter's state eta_m
    OFF: FloatArray  # (1 or B, 1 or n, 2) offsets c_i of each robot's link, row n - 1 zero
    M: FloatArray  # (1 or B, W, 2) the path m(t) at the window's samples
    DM: FloatArray  # (1 or B, W, 2) its velocity dm/dt
    PAR: FloatArray  # (B, N_PARAMS) per-member parameters, columns P_*
    FL: IntArray  # (N_FLAGS,) options, slots F_*
    SZ: IntArray  # (N_SIZES,) sizes and the window, slots S_*
    E2P: FloatArray  # (U, W) per-unit sums of ||e_i||^2 per sample (P > 1; else (U, 1))
    D2P: FloatArray  # (U, W) per-unit sums of ||delta_i||^2 per sample
    SATP: IntArray  # (U, W) per-unit saturation flag per sample
    AMP: FloatArray  # (B, n) per-robot steady-state amplitude (per-robot metrics; else dummy)
    RMS: FloatArray  # (B, n) per-robot integral of ||e_i||^2 (m^2 s)
    AMAX: FloatArray  # (U,) each unit's steady-state amplitude (m)
    MIND: FloatArray  # (B,) smallest inter-robot distance so far (m)
    RS: FloatArray  # (R, B, n, d) recorded states (records; else dummy)
    RC: FloatArray  # (R, B, n, 2) recorded commands
    RE: FloatArray  # (R, B, n, 2) recorded errors e_i
    RD: FloatArray  # (R, B, n + 1, 2) recorded deltas, the path filter's last
    HIST: FloatArray  # (U, 2, T, N_HISTORY) bottom-robot history handed down, double-buffered
    GH: FloatArray  # (U, 2, T) ghost rows of the fused point tile (chunks side by side)
    ACC: FloatArray  # (B, N_ACC) the metric accumulators, columns A_*
