"""The packed arguments of the kernels: slots of the flag, size and parameter vectors.

The kernels take their options as two small integer vectors (``FL`` flags, ``SZ`` sizes) and
one float matrix (``PAR``, a row per member) instead of a dozen scalar arguments, so one
compiled signature serves every law, model and sensor. :mod:`formtrack.sim.compiled.engine`
fills them.
"""

from __future__ import annotations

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
