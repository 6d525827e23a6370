"""Steady states from the frequency response, the bound (27) and ultimate bounds, against
simulations (continuous engine and exact solution), for non-unit gains and several n."""

from __future__ import annotations

from functools import cache

import numpy as np
import pytest

from formtrack.analysis import (
    circle_amplitudes,
    delta_bound,
    error_dynamics,
    frequency_response,
    leader_delta_amplitude,
    path_extremes,
    steady_state,
    ultimate_bounds,
)
from formtrack.closedloop import closed_loop
from formtrack.formation import Formation
from formtrack.geometry import row_norms
from formtrack.laws import Law
from formtrack.paths import Circle, Lemniscate, Waypoints
from formtrack.sim import simulate_continuous, simulate_exact

K, KM, TAU = 1.7, 0.6, 0.3
CIRCLE = Circle(center=np.array([2.1, -0.7]), radius=1.3, omega=0.37, phase=0.4)
LEMNISCATE = Lemniscate(center=np.array([-0.5, 1.2]), size=1.6, omega=0.29)
OFFSETS = np.array([[0.5, -0.3], [-0.4, 0.7], [0.9, 0.2], [-0.6, -0.8]])
Z0 = np.array([[1.9, -2.2], [-1.3, 0.4], [2.6, 1.7], [-0.8, -1.5], [0.35, 2.45]])
T_FINAL = 60.0  # slowest mode km = 0.6: e^{-0.6 * 45} ~ 2e-12 at the start of the late window
LATE = 0.75


def _law(name, vel, k=K, km=KM, tau=TAU):
    return Law(name, vel, k, km, tau if vel == "approximate" else None)


def _chain(n):
    rng = np.random.default_rng(n)
    return Formation.chain(rng.normal(scale=0.7, size=(n - 1, 2)))


def _z0(n):
    return np.random.default_rng(100 + n).normal(scale=1.5, size=(n, 2))


@cache
def _continuous(name, vel):
    """n = 5, the circle, the continuous engine (laws.control + filters + solve_ivp)."""
    t = np.linspace(0.0, T_FINAL, 1201)
    return simulate_continuous(Formation.chain(OFFSETS), CIRCLE, _law(name, vel), Z0, t)


def _late_max(traj):
    late = traj.t >= LATE * traj.t[-1]
    e = row_norms(traj.errors)[late]
    d = None if traj.deltas is None else row_norms(traj.deltas)[late]
    return e, d


CONTINUOUS = [("gamma1", "approximate"), ("gamma2", "approximate"), ("none", "exact"),
              ("none", "approximate")]  # fmt: skip


@pytest.mark.parametrize(("name", "vel"), CONTINUOUS)
def test_circle_amplitudes_match_the_continuous_engine(name, vel):
    """||e_i(t)|| and ||delta_j(t)|| settle to the constants R |H_j(i w)| (spec: within 1%)."""
    traj = _continuous(name, vel)
    pred = circle_amplitudes(Formation.chain(OFFSETS), _law(name, vel), CIRCLE)
    e, d = _late_max(traj)
    np.testing.assert_allclose(e.max(axis=0), pred.errors, rtol=1e-5, atol=1e-9)
    np.testing.assert_allclose(e.min(axis=0), pred.errors, rtol=1e-5, atol=1e-9)  # constant
    assert np.all(np.abs(e.max(axis=0) - pred.errors) <= 0.01 * pred.errors + 1e-9)
    if vel == "approximate":
        cols = ~np.isnan(pred.deltas)
        np.testing.assert_allclose(d.max(axis=0)[cols], pred.deltas[cols], rtol=1e-5)
        assert np.all(np.isnan(d[:, ~cols]))
    else:
        assert pred.deltas is None and d is None


@pytest.mark.parametrize("n", [1, 2, 3, 8])
@pytest.mark.parametrize(("name", "vel"), [("gamma1", "approximate"), ("gamma2", "approximate"),
                                           ("none", "exact"), ("gamma1", "exact")])  # fmt: skip
def test_circle_amplitudes_for_several_n(name, vel, n):
    F = _chain(n)
    law = _law(name, vel)
    t = np.linspace(45.0, 62.0, 341)
    traj = simulate_exact(F, CIRCLE, law, _z0(n), t, integrals=False)
    pred = circle_amplitudes(F, law, CIRCLE)
    e = row_norms(traj.errors)
    np.testing.assert_allclose(e.max(axis=0), pred.errors, rtol=1e-7, atol=1e-10)
    np.testing.assert_allclose(e.min(axis=0), pred.errors, rtol=1e-7, atol=1e-10)
    if vel == "exact" and name != "none":
        assert np.all(pred.errors == 0.0)  # Proposition 1
    if traj.deltas is not None:
        cols = ~np.isnan(pred.deltas)
        np.testing.assert_allclose(
            row_norms(traj.deltas)[:, cols].max(0), pred.deltas[cols], rtol=1e-7
        )


def test_delta_bound_27_and_its_actual_value():
    F, law = Formation.chain(OFFSETS), _law("gamma2", "approximate")
    speed, accel = path_extremes(CIRCLE, T_FINAL)
    R, w = CIRCLE.radius, CIRCLE.omega
    assert (speed, accel) == pytest.approx((R * w, R * w * w), rel=1e-12)
    bound = delta_bound(law, accel)
    actual = leader_delta_amplitude(law, CIRCLE)
    assert bound == pytest.approx(TAU * R * w * w)
    assert actual == pytest.approx(bound / np.sqrt(1 + (TAU * w) ** 2), rel=1e-12)
    assert circle_amplitudes(F, law, CIRCLE).deltas[-1] == pytest.approx(actual, rel=1e-12)
    _, d = _late_max(_continuous("gamma2", "approximate"))
    assert d[:, -1].max() == pytest.approx(actual, rel=1e-5)
    assert d[:, -1].max() < bound
    assert delta_bound(_law("gamma1", "exact"), accel) is None


def test_the_two_routes_to_the_frequency_response_agree():
    """(s I - E)^-1 F(s) in error coordinates against T (s I - A)^-1 B(s) + Tw(s) of the loop."""
    w = np.array([0.01, 0.37, 1.9, 23.0])
    for n in (1, 3, 5):
        F = _chain(n)
        for name in ("gamma1", "gamma2", "none"):
            for vel in ("exact", "approximate"):
                law = _law(name, vel)
                loop, dyn = closed_loop(F, law), error_dynamics(F, law)
                got = frequency_response(F, law, w).gains
                for j, wj in enumerate(w):
                    s = 1j * wj
                    jet = np.array([1.0, s, s * s])
                    x = np.linalg.solve(s * np.eye(loop.n_states) - loop.A, loop.B @ jet)
                    np.testing.assert_allclose(got[:, j], dyn.T @ x + dyn.Tw @ jet, atol=1e-12)


def test_closed_forms_of_the_leader_and_first_link():
    """e_n = -tau s^2 / ((tau s + 1)(s + km)) m; gamma1: e_(n-1) = km / (s + k) e_n."""
    w = np.geomspace(0.01, 100, 9)
    s = 1j * w
    for name in ("gamma1", "gamma2"):
        fr = frequency_response(_chain(4), _law(name, "approximate"), w)
        np.testing.assert_allclose(fr["e4"], -TAU * s**2 / ((TAU * s + 1) * (s + KM)), rtol=1e-10)
        np.testing.assert_allclose(fr["delta5"], -TAU * s**2 / (TAU * s + 1), rtol=1e-10)
    fr = frequency_response(_chain(4), _law("gamma1", "approximate"), w)
    np.testing.assert_allclose(fr["e3"] / fr["e4"], KM / (s + K), rtol=1e-10)
    np.testing.assert_allclose(fr["e1"] / fr["e2"], K / (s + K), rtol=1e-10)
    with pytest.raises(KeyError, match="no output 'delta2'"):
        fr["delta2"]


def test_lemniscate_steady_state_trajectory_and_peaks():
    """Two harmonics (w, 2w): the predicted periodic steady state is the simulated one."""
    F = Formation.chain(OFFSETS)
    for name in ("gamma1", "gamma2", "none"):
        law = _law(name, "approximate")
        t = np.linspace(50.0, 50.0 + 2 * np.pi / LEMNISCATE.omega, 1500)
        traj = simulate_exact(F, LEMNISCATE, law, Z0, t, integrals=False)
        st = steady_state(F, law, LEMNISCATE.harmonics())
        xi = st.at(t)
        errors, deltas = st.dynamics.to_record(xi)
        np.testing.assert_allclose(errors, traj.errors, atol=1e-9)
        np.testing.assert_allclose(deltas, traj.deltas, atol=1e-9, equal_nan=True)
        assert st.period() == pytest.approx(2 * np.pi / LEMNISCATE.omega)
        peaks = st.peaks()
        np.testing.assert_allclose(peaks.errors, row_norms(traj.errors).max(0), rtol=2e-4)


def test_line_without_feed_forward_leaves_a_constant_error(line):
    """Remark 2 on a line: e_(n-1) -> -v/k, and (k/(s+k) at s = 0) the same for every follower."""
    F = Formation.chain(OFFSETS)
    law = _law("none", "exact")
    st = steady_state(F, law, line.harmonics())
    v = line.velocity
    np.testing.assert_allclose(st.constant[:4], np.tile(-v / K, (4, 1)), rtol=1e-12)
    np.testing.assert_allclose(st.constant[4], 0.0, atol=1e-15)
    traj = simulate_continuous(F, line, law, Z0, np.linspace(0, 40, 41))
    np.testing.assert_allclose(traj.errors[-1], st.constant, atol=1e-8)
    assert st.peaks().errors == pytest.approx(np.r_[[np.linalg.norm(v) / K] * 4, 0.0])


def test_ultimate_bounds_gamma1_closed_form_and_simulation():
    """gamma1's impulse responses are positive lags: ||e_i|| <= tau A / k, ||e_n|| <= tau A / km."""
    F = Formation.chain(OFFSETS)
    law = _law("gamma1", "approximate")
    A = 0.21
    ub = ultimate_bounds(F, law, speed_max=0.5, accel_max=A)
    np.testing.assert_allclose(ub.errors, np.r_[[TAU * A / K] * 4, TAU * A / KM], rtol=1e-7)
    assert ub.deltas[-1] == pytest.approx(TAU * A, rel=1e-7)
    # the circle attains neither (|e| on a circle is |H(i w)| R w^2 / w^2 < ||h||_1 R w^2)
    _, accel = path_extremes(CIRCLE, T_FINAL)
    amp = circle_amplitudes(F, law, CIRCLE)
    assert np.all(amp.errors < ultimate_bounds(F, law, 0.0, accel).errors)


@pytest.mark.parametrize(("name", "vel"), [("gamma1", "approximate"), ("gamma2", "approximate"),
                                           ("none", "exact")])  # fmt: skip
def test_ultimate_bounds_hold_on_a_non_periodic_path(name, vel):
    """A waypoint spline (no closed form): after the transient, every ||e_i|| and ||delta_j||
    stays below the bound computed from sup ||dm/dt|| and sup ||d2m/dt2||."""
    times = np.array([0.0, 6.0, 13.0, 19.0, 27.0, 34.0, 40.0])
    pts = np.array(
        [[0, 0], [2.5, 1.0], [3.0, 4.0], [0.5, 5.5], [-1.5, 3.0], [0.0, 1.2], [1.8, 0.4]]
    )
    path = Waypoints(times, pts.astype(float))
    F = Formation.chain(OFFSETS)
    law = _law(name, vel)
    speed, accel = path_extremes(path, 40.0)
    ub = ultimate_bounds(F, law, speed, accel)
    t = np.linspace(0.0, 40.0, 1601)
    # start in formation on the path: z_n = m(0), z_i = z_(i+1) + c_(i+1)i
    z0 = path(0.0) + np.vstack([np.cumsum(OFFSETS[::-1], axis=0)[::-1], [0.0, 0.0]])
    traj = simulate_continuous(F, path, law, z0, t)
    late = t >= 12.0
    e = row_norms(traj.errors)[late].max(0)
    assert np.all(e <= ub.errors * (1 + 1e-6) + 1e-7)
    assert e.max() > 0.2 * ub.errors.max()  # the bound is not vacuous
    if traj.deltas is not None:
        d = row_norms(traj.deltas)[late].max(0)
        cols = ~np.isnan(ub.deltas)
        assert np.all(d[cols] <= ub.deltas[cols] * (1 + 1e-6))
