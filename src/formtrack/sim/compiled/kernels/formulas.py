"""The numpy modules' element-wise rules, compiled for the kernels: one definition each.

Each rule is written once, branch-free, in the module it belongs to (and that module does not
import numba: it is the optional ``fast`` extra); here it is only wrapped with
``numba.njit(inline="always")``, so the kernels' loops inline it and LLVM vectorises them as if
it were written in place. What stays in the kernels is the work layout (blocks, tiles, lanes),
the flags that choose the rules, and two rules in their own form, each with its reason beside
it in :mod:`.scalar` (the arc step and the measured heading; ``tests/test_compiled_engine.py``
keeps them equal to the reference). numba revalidates a cached kernel against its own source
only: :func:`formtrack.sim.compiled.cache.prepare_cache` drops the cache when any of these
modules changes.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, cast

from numba import njit

from formtrack import estimators, laws, models, sensing


def _inline(rule: Callable[..., Any]) -> Any:
    return cast(Any, njit(inline="always"))(rule)


#: ``(eta_next, phi)`` of the velocity filter: :func:`formtrack.estimators.filter_update`.
filter_update = _inline(estimators.filter_update)
#: ``-g e + ff`` and ``-g e``: :func:`formtrack.laws.tracking_command`, ``tracking_feedback``.
tracking_command = _inline(laws.tracking_command)
tracking_feedback = _inline(laws.tracking_feedback)
#: The sensor's grid: :func:`formtrack.sensing.round_to_grid`.
round_to_grid = _inline(sensing.round_to_grid)
#: Kinematics and actuators of :mod:`formtrack.models`.
point_step = _inline(models.point_step)
linearizing_pair = _inline(models.linearizing_pair)
wheel_pair = _inline(models.wheel_pair)
body_pair = _inline(models.body_pair)
wheel_limit_scale = _inline(models.wheel_limit_scale)
round_rim_speed = _inline(models.round_rim_speed)
