"""The one check every engine makes: is the state still finite, and if not, why not.

A diverging loop (a sampling period beyond the stability limit), a path that leaves the float
range or gains so large that their products overflow all end as NaN or infinite states; a run
that went on would print metrics such as ``e_tilde 0`` (NaN rows summed as zero) or ``inf``
that look like results. :func:`check_state` stops the run at the first non-finite value with
a :class:`~formtrack.errors.NonFiniteError` naming the time, the robot and the likely cause.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
import numpy.typing as npt

from formtrack.errors import NonFiniteError
from formtrack.formation import Formation
from formtrack.laws import Law
from formtrack.paths import Path

if TYPE_CHECKING:
    from formtrack.scenario import Scenario
    from formtrack.sim.compiled.batch import BatchResult

#: A gain (or 1/tau) this large is named as the likely cause of an overflow (1/s).
LARGE_RATE = 1e6


@dataclass(frozen=True, eq=False)
class Loop:
    """What :func:`likely_cause` needs to know about a run.

    Parameters
    ----------
    formation, law, path : the system
    dt : sampling period (s), None for a continuous-time run
    """

    formation: Formation
    law: Law
    path: Path
    dt: float | None = None


def check_state(
    t: float | npt.ArrayLike,
    values: npt.ArrayLike,
    loop: Loop,
    what: str = "state",
    by: bool = False,
) -> None:
    """Raise :class:`~formtrack.errors.NonFiniteError` if ``values`` holds NaN or inf.

    Parameters
    ----------
    t : the time (s) of ``values``, or ``(T,)`` times of its first axis
    values : ``(..., n, d)`` robot rows (states, rates or errors) at ``t``; with ``(T,)``
        times, shape ``(T, ..., n, d)``
    loop : the run, to name the likely cause
    what : what ``values`` are, for the message ("state", "rate", "error")
    by : the values were not followed sample by sample: say "by t", not "at t"
    """
    a = np.asarray(values, dtype=np.float64)
    if math.isfinite(a.sum()):  # one fast pass; a sum that overflows falls through
        return
    bad = ~np.isfinite(a)
    if not bad.any():
        return
    times = np.asarray(t, dtype=np.float64)
    first = np.argwhere(bad)[0]
    at = float(times[first[0]]) if times.ndim == 1 else float(times)
    robot = int(first[-2])
    value = float(a[tuple(first)])
    raise NonFiniteError(
        f"the {what} of R{robot + 1} is not finite {'by' if by else 'at'} t = {at:.6g} s "
        f"(got {value}); likely "
        f"cause: {likely_cause(loop, at)}"
    )


def likely_cause(loop: Loop, t: float) -> str:
    """The most likely reason a run of ``loop`` left the float range by time ``t`` (s)."""
    law = loop.law
    if loop.dt is not None:
        from formtrack.analysis.discrete import max_stable_dt

        limit = max_stable_dt(loop.formation, law)
        if loop.dt >= limit:
            return (
                f"simulation.dt = {loop.dt:g} s is at or beyond the largest stable sampling "
                f"period, {limit:.6g} s = 2 / max(k, km), that formtrack analyze predicts"
            )
    from formtrack.paths.check import path_problem

    problem = path_problem(loop.path, max(t, 1e-9))
    if problem is not None:
        return f"the path is not usable: {problem}"
    rates = {"k": law.k, "km": law.km}
    if law.approximate and law.tau is not None:
        rates["1/tau"] = 1.0 / law.tau
    name, rate = max(rates.items(), key=lambda kv: kv[1])
    if rate >= LARGE_RATE:
        return f"gains too large ({name} = {rate:g} 1/s; products with positions overflow)"
    return "the closed loop diverged (check control.k, control.km, control.tau and the path)"


def check_batch(result: BatchResult, scenarios: Sequence[Scenario]) -> None:
    """:func:`check_state` for every member of a compiled batch (records, final states and
    the accumulated metrics)."""
    for b, s in enumerate(scenarios):
        parts = [result.e_tilde[b], result.final_error_norm[b], result.max_error_norm[b]]
        finals = result.final_states[b]
        records = None if result.states is None else result.states[:, b]
        with np.errstate(all="ignore"):
            total = float(np.sum(finals)) + float(np.sum(parts))
        if math.isfinite(total) and records is None:
            continue
        loop = Loop(s.build_formation(), s.build_law(), s.build_path(), s.simulation.dt)
        if records is not None and result.times is not None:
            check_state(result.times, records, loop)
        check_state(result.t_final, finals, loop, by=True)
        if not all(math.isfinite(float(p)) for p in parts):
            raise NonFiniteError(
                f"the error metrics are not finite by t = {result.t_final:g} s; likely cause: "
                f"{likely_cause(loop, result.t_final)}"
            )
