"""What the theory predicts for a scenario, as plain data, and beside simulated values.

:func:`analyze` is the ``formtrack analyze --json`` object; :func:`simulated_quantities` measures
the same quantities on a :class:`~formtrack.Trajectory`; :func:`prediction_table` renders
predictions beside simulations as markdown (for ``formtrack reproduce``).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from formtrack._types import FloatArray, Trajectory
from formtrack.analysis.bounds import delta_bound, path_extremes, ultimate_bounds
from formtrack.analysis.discrete import (
    max_stable_dt,
    max_stable_dt_bisection,
    sampled_circle_amplitudes,
    spectral_radius,
)
from formtrack.analysis.errors import error_dynamics
from formtrack.analysis.frequency import circle_amplitudes, leader_delta_amplitude, steady_state
from formtrack.analysis.spectrum import (
    characteristic_polynomial_factors,
    characteristic_polynomial_finite,
    closed_form_eigenvalues,
    closed_form_spectrum,
    decay_envelope,
    is_hurwitz,
    jordan_blocks,
    left_eigenvector,
    numerical_eigenvalues,
)
from formtrack.analysis.string_stability import chain_gains
from formtrack.formation import Formation
from formtrack.laws import Law
from formtrack.metrics import STEADY_STATE_FROM
from formtrack.paths import Circle
from formtrack.scenario import Scenario

#: Above this many states (one axis) the dense ``O(N^3)`` numerical cross-checks are skipped.
NUMERICAL_CHECK_MAX_STATES = 400


def _floats(a: FloatArray | None) -> list[float | None] | None:
    """A JSON-safe list: NaN (a delta the law does not estimate) and inf become None."""
    if a is None:
        return None
    arr = np.asarray(a, dtype=np.float64)
    bad = ~np.isfinite(arr)
    if not bad.any():
        plain: list[float | None] = arr.tolist()
        return plain
    objects = arr.astype(object)
    objects[bad] = None
    out: list[float | None] = objects.tolist()
    return out


def _overflows(a: FloatArray | None, expected: FloatArray | None = None) -> bool:
    """True when ``a`` holds inf, or NaN outside the entries that are NaN by design."""
    if a is None:
        return False
    bad = ~np.isfinite(np.asarray(a, dtype=np.float64))
    if expected is not None:
        bad &= ~np.isnan(expected)
    return bool(bad.any())


def frequency_grid(law: Law, points: int = 400) -> FloatArray:
    """Angular frequencies (rad/s) from 1e-3 of the slowest rate to 1e3 of the fastest."""
    rates = [float(law.k), float(law.km)]
    if law.approximate and law.tau is not None:
        rates.append(1.0 / float(law.tau))
    out: FloatArray = np.logspace(np.log10(min(rates)) - 3, np.log10(max(rates)) + 3, points)
    return out


def model_notes(scenario: Scenario) -> list[str]:
    """What the linear analysis leaves out of this scenario, one sentence each."""
    notes = []
    if scenario.robots.model != "point":
        notes.append(
            "unicycles: the analysis is that of the controlled points alpha_i (eq. (29)), exact "
            "for the continuous loop without actuator limits; the sampled model assumes "
            "alpha_(k+1) = alpha_k + dt u_k"
        )
    sensing = getattr(scenario, "sensing", None)
    if sensing is not None:
        active = [
            k
            for k, v in sensing.model_dump().items()
            if k != "seed" and isinstance(v, int | float) and v
        ]
        if active:
            notes.append(f"sensing ({', '.join(active)}) is not modelled: ideal samples assumed")
    safety = getattr(scenario, "safety", None)
    if safety is not None and float(getattr(safety, "avoidance_radius", 0.0)) > 0.0:
        notes.append("the avoidance term is not modelled")
    return notes


def _string_stability(formation: Formation, law: Law, omega: float | None) -> dict[str, Any]:
    """The ``string_stability`` entry: peak gain ratios down the chain (and at the path's
    frequency ``omega``, rad/s, when the path is a circle)."""
    gains = chain_gains(formation, law, frequency_grid(law))
    f = formation.followers
    peaks = gains.peaks()
    deeper = f[formation.parents[f] != formation.leader]
    follower_peak = (
        float(np.nanmax(peaks[deeper]))
        if deeper.size and np.isfinite(peaks[deeper]).any()
        else None
    )
    at_path = None
    if omega is not None:
        at_path = _floats(chain_gains(formation, law, [omega], gains.excitation).ratios[:, 0])
    return {
        "excitation": gains.excitation,
        "peak_ratios": _floats(peaks),
        "follower_peak": follower_peak,
        "string_stable": None if follower_peak is None else bool(follower_peak <= 1.0 + 1e-9),
        "ratios_at_path_frequency": at_path,
    }


def analyze(scenario: Scenario) -> dict[str, Any]:
    """Predictions of the theory for ``scenario`` (the ``formtrack analyze --json`` object).

    Keys (one axis; lists per robot R_1 .. R_n, deltas in the ``Trajectory.deltas`` columns
    with null where the law estimates nothing):

    ``eigenvalues`` [[re, im]] closed form, repeated; ``eigenvalues_numerical``; ``spectrum``
    (value, multiplicity, Jordan blocks, origin); ``characteristic_polynomial_factors``
    ([[root, multiplicity]]); ``characteristic_polynomial`` (the expanded coefficients, null
    when some would leave the float range); ``hurwitz`` (closed form) and
    ``hurwitz_numerical``; ``decay`` (rate 1/s and power p of ``t^p e^{-rate t}``);
    ``steady_state_amplitude`` (``||e_i||`` on a circle, m, else null);
    ``steady_state_delta_amplitude``; ``steady_state_peak`` (max ``||e_i||`` over a period
    for any poly-harmonic path); ``delta_bound`` (tau max ``||d2m/dt2||``, eq. (27), null for
    exact laws); ``delta_amplitude`` (its actual value on a circle); ``ultimate_bound``;
    ``string_stability``; ``max_stable_dt`` (s, the sampled engine) and
    ``max_stable_dt_bisection``; ``sampled`` (at the scenario's dt).

    The dense ``O(N^3)`` cross-checks (``eigenvalues_numerical``, ``hurwitz_numerical``,
    ``max_stable_dt_bisection``) are null above :data:`NUMERICAL_CHECK_MAX_STATES` states, and
    ``numerical_checks`` says whether they ran. Values beyond the float range (errors that
    grow as ``|T|^(n-1)`` down a long gamma2 chain) are null, and ``overflow`` names the keys.
    """
    # Over 120 lines with its key-by-key docstring; the body (about 105) builds one dict.
    formation: Formation = scenario.build_formation()
    law = scenario.build_law()
    path = scenario.build_path()
    t_final = float(scenario.simulation.t_final)
    modes = closed_form_spectrum(formation, law)
    blocks = jordan_blocks(formation, law)
    rate, power = decay_envelope(formation, law)
    speed_max, accel_max = path_extremes(path, t_final)
    dyn = error_dynamics(formation, law)
    states = dyn.size
    dense = states <= NUMERICAL_CHECK_MAX_STATES
    by_design = dyn.to_record(np.zeros((states, 2)))[1]  # NaN where nothing is estimated
    no_delta = None if by_design is None else by_design[:, 0]
    overflow: list[str] = []

    def checked(key: str, a: FloatArray | None, deltas: bool = False) -> list[float | None] | None:
        if _overflows(a, no_delta if deltas else None):
            overflow.append(key)
        return _floats(a)

    amp_e: list[float | None] | None = None
    amp_d: list[float | None] | None = None
    delta_amp: float | None = None
    omega: float | None = None
    if isinstance(path, Circle) and path.omega != 0.0:
        amps = circle_amplitudes(formation, law, path)
        amp_e = checked("steady_state_amplitude", amps.errors)
        amp_d = checked("steady_state_delta_amplitude", amps.deltas, deltas=True)
        delta_amp = leader_delta_amplitude(law, path)
        omega = abs(float(path.omega))
    peak: dict[str, Any] | None = None
    harmonics = path.harmonics()
    if harmonics is not None:
        pk = steady_state(formation, law, harmonics).peaks()
        peak = {
            "errors": checked("steady_state_peak", pk.errors),
            "deltas": checked("steady_state_peak", pk.deltas, deltas=True),
        }
    ub = ultimate_bounds(formation, law, speed_max, accel_max)

    string = _string_stability(formation, law, omega)
    dt = float(scenario.simulation.dt)
    sampled: dict[str, Any] = {
        "dt": dt,
        "spectral_radius": spectral_radius(formation, law, dt),
        "stable": dt < max_stable_dt(formation, law),
        "steady_state_amplitude": None,
    }
    if isinstance(path, Circle) and sampled["stable"]:
        sampled["steady_state_amplitude"] = checked(
            "sampled.steady_state_amplitude",
            sampled_circle_amplitudes(formation, law, path, dt).errors,
        )
    ev = closed_form_eigenvalues(formation, law)
    coefficients = characteristic_polynomial_finite(formation, law)
    ultimate = {
        "errors": checked("ultimate_bound", ub.errors),
        "deltas": checked("ultimate_bound", ub.deltas, deltas=True),
    }

    result: dict[str, Any] = {
        "scenario": scenario.name,
        "law": law.label,
        "n_robots": formation.n,
        "gains": {"k": law.k, "km": law.km, "tau": law.tau},
        "model_notes": model_notes(scenario),
        "error_state_count": states,
        "numerical_checks": (
            f"computed (dense, {states} states)"
            if dense
            else f"skipped above {NUMERICAL_CHECK_MAX_STATES} states (dense O(N^3)); "
            "the closed forms above are exact"
        ),
        "eigenvalues": np.column_stack([ev, np.zeros_like(ev)]).tolist(),
        "eigenvalues_numerical": numerical_eigenvalues(formation, law).tolist() if dense else None,
        "spectrum": [
            {
                "value": m.value,
                "multiplicity": m.multiplicity,
                "jordan_blocks": list(blocks[m.value]),
                "origin": m.origin,
            }
            for m in modes
        ],
        "characteristic_polynomial_factors": [
            [v, m] for v, m in characteristic_polynomial_factors(formation, law)
        ],
        "characteristic_polynomial": None if coefficients is None else coefficients.tolist(),
        "hurwitz": is_hurwitz(formation, law, "closed-form"),
        "hurwitz_numerical": is_hurwitz(formation, law) if dense else None,
        "decay": {"rate": rate, "power": power},
        "error_states": list(dyn.labels),
        "path": {"type": scenario.path.type, "speed_max": speed_max, "accel_max": accel_max},
        "steady_state_amplitude": amp_e,
        "steady_state_delta_amplitude": amp_d,
        "steady_state_peak": peak,
        "delta_bound": delta_bound(law, accel_max),
        "delta_amplitude": delta_amp,
        "ultimate_bound": ultimate,
        "string_stability": string,
        "max_stable_dt": max_stable_dt(formation, law),
        "max_stable_dt_bisection": max_stable_dt_bisection(formation, law) if dense else None,
        "sampled": sampled,
    }
    _null_non_finite_scalars(result, "", overflow)  # e.g. a path whose acceleration is inf
    result["overflow"] = _overflow_note(overflow)
    return result


def _null_non_finite_scalars(node: Any, where: str, found: list[str]) -> None:
    """Replace inf and NaN floats held directly in (nested) dicts by None, noting their keys.

    Per-robot lists come from :func:`_floats`, which already maps them to None.
    """
    if not isinstance(node, dict):
        return
    for key, value in node.items():
        name = f"{where}.{key}" if where else str(key)
        if isinstance(value, float) and not np.isfinite(value):
            node[key] = None
            found.append(name)
        else:
            _null_non_finite_scalars(value, name, found)


def _overflow_note(keys: list[str]) -> dict[str, Any] | None:
    if not keys:
        return None
    return {
        "keys": list(dict.fromkeys(keys)),
        "note": "values beyond the float64 range (~1.8e308) are null; on a long chain the "
        "linear model's errors grow by a factor per link (string_stability.peak_ratios)",
    }


def simulated_quantities(traj: Trajectory, scenario: Scenario) -> dict[str, Any]:
    """The quantities :func:`analyze` predicts, measured on a simulated trajectory.

    Returns
    -------
    dict
        ``steady_state_amplitude``: max ``||e_i||`` over ``t >= 0.75 t_f`` per robot;
        ``delta_amplitude``: the same for each delta column (null where not estimated);
        ``decay_rate``: the rate (1/s) at which the simulated error state approaches the
        predicted steady state along the slowest mode: the fitted slope of
        ``log |w^T (xi(t) - xi_ss(t))|``, ``w`` a left eigenvector of E (exactly
        ``e^{l t}`` for the loop's true eigenvalue l, whatever its Jordan blocks), over the
        stretch where it falls from 1/2 to 1e-6 of its peak (null for paths without a
        poly-harmonic form or when too short).
    """
    t = traj.t
    late = t >= t[0] + STEADY_STATE_FROM * (t[-1] - t[0])
    e_norm = np.linalg.norm(traj.errors, axis=-1)
    out: dict[str, Any] = {"steady_state_amplitude": _floats(e_norm[late].max(axis=0))}
    out["delta_amplitude"] = None
    if traj.deltas is not None:
        d_norm = np.linalg.norm(traj.deltas, axis=-1)
        out["delta_amplitude"] = _floats(d_norm[late].max(axis=0))
    out["decay_rate"] = _decay_rate(traj, scenario)
    return out


def _decay_rate(traj: Trajectory, scenario: Scenario) -> float | None:
    formation, law, path = scenario.build_formation(), scenario.build_law(), scenario.build_path()
    h = path.harmonics()
    if h is None:
        return None
    steady = steady_state(formation, law, h)
    dyn = steady.dynamics
    parts = [traj.errors]
    if traj.deltas is not None and dyn.delta_columns.size:
        parts.append(traj.deltas[:, dyn.delta_columns])
    dev = np.concatenate(parts, axis=1) - steady.at(traj.t)
    w = left_eigenvector(dyn.E, closed_form_spectrum(formation, law)[0].value)
    proj = np.abs(np.einsum("q,tqa->ta", w, dev))
    y = proj[:, int(np.argmax(proj.max(axis=0)))]
    top = float(y.max())
    after = np.arange(y.size) > int(np.argmax(y))
    window = after & (y < 0.5 * top) & (y > 1e-6 * top)
    if window.sum() < 10 or top == 0.0:
        return None
    return float(-np.polyfit(traj.t[window], np.log(y[window]), 1)[0])


def prediction_table(cases: Sequence[tuple[str, Scenario, Mapping[str, Any]]]) -> str:
    """Markdown: predictions beside simulated values, one row per case.

    Parameters
    ----------
    cases : (label, scenario, simulated) triples; ``simulated`` holds at least
        ``steady_state_amplitude`` (per robot, as in ``Metrics.to_dict()``) and optionally
        ``delta_amplitude`` and ``decay_rate`` (see :func:`simulated_quantities`).
    """
    head = (
        "| case | law | slowest mode (1/s) | decay: predicted / simulated | "
        "steady-state max ||e_i||: predicted | simulated | max rel. diff | "
        "delta_(n+1): bound (27) | predicted | simulated |\n"
        "|---|---|---|---|---|---|---|---|---|---|\n"
    )
    rows = []
    for label, scenario, sim in cases:
        a = analyze(scenario)
        formation, law = scenario.build_formation(), scenario.build_law()
        h = scenario.build_path().harmonics()
        pred_e: list[float | None] | None = a["steady_state_amplitude"]
        pred_d: float | None = a["delta_amplitude"]
        if pred_e is None and h is not None:
            pred_e = steady_state(formation, law, h).peaks().errors.tolist()
            pk = a["steady_state_peak"]["deltas"]
            pred_d = None if pk is None else pk[-1]
        sim_e = sim.get("steady_state_amplitude")
        sim_d = sim.get("delta_amplitude")
        rate = a["decay"]["rate"]
        sim_rate = sim.get("decay_rate")
        diff = "-"
        if pred_e is not None and sim_e is not None:
            rel = [
                abs(float(s) - float(p)) / max(abs(float(p)), 1e-12)
                for p, s in zip(pred_e, sim_e, strict=True)
                if p is not None and s is not None and abs(float(p)) > 1e-9
            ]
            zeros = [
                float(s)
                for p, s in zip(pred_e, sim_e, strict=True)
                if p is not None and abs(float(p)) <= 1e-9 and s is not None
            ]
            diff = f"{max(rel):.2e}" if rel else (f"abs {max(zeros):.1e}" if zeros else "-")
        rows.append(
            f"| {label} | {law.label} | {-rate:.4g} (p = {a['decay']['power']}) | "
            f"{rate:.4g} / {_num(sim_rate)} | {_vec(pred_e)} | {_vec(sim_e)} | {diff} | "
            f"{_num(a['delta_bound'])} | {_num(pred_d)} | "
            f"{_num(None if sim_d is None else sim_d[-1])} |"
        )
    return head + "\n".join(rows) + "\n"


def _num(x: Any) -> str:
    return "-" if x is None else f"{float(x):.4g}"


def _vec(v: Sequence[float | None] | None) -> str:
    if v is None:
        return "-"
    return " ".join("-" if x is None else f"{float(x):.4g}" for x in v)
