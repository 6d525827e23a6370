"""The exact engine (matrix exponential + particular solution) and the continuous engine
(solve_ivp): the ODE, each other, independently coded closed forms, and the metrics."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from formtrack._types import Trajectory
from formtrack.closedloop import closed_loop
from formtrack.errors import FormationError, FormtrackError
from formtrack.formation import Formation
from formtrack.geometry import fleet_norm, unused_rows
from formtrack.laws import Law, control
from formtrack.metrics import STEADY_STATE_FROM, compute_metrics
from formtrack.paths import Circle, Waypoints
from formtrack.sim import linear_response, simulate_continuous, simulate_exact

K, KM, TAU = 1.7, 0.6, 0.3

LAW_CASES = [
    (name, vel, init)
    for name in ("gamma1", "gamma2", "none")
    for vel, init in (("exact", "zero"), ("approximate", "zero"), ("approximate", "measured"))
]


def _law(name, vel, init="zero", tau=TAU, k=K, km=KM):
    return Law(name, vel, k, km, tau if vel == "approximate" else None, init)


def _d_dt(y: np.ndarray, h: float) -> np.ndarray:
    """Fourth-order central difference along axis 0 (interior points only)."""
    return (y[:-4] - 8 * y[1:-3] + 8 * y[3:-1] - y[4:]) / (12 * h)


# --------------------------------------------------------------------------------------------
# the exact engine satisfies the ODE
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize(("name", "vel", "init"), LAW_CASES)
def test_exact_engine_satisfies_the_ode(name, vel, init, chain5, z0, lemniscate):
    """Differencing the exact trajectory gives the laws' commands (laws.control, eqs. (4),
    (5), (17), (18)) and the filters' d eta/dt = phi; the full state satisfies A x + B w + f."""
    law = _law(name, vel, init)
    h = 1e-3
    t = 2.0 + h * np.arange(401)  # also exercises a grid that does not start at 0
    tr = simulate_exact(chain5, lemniscate, law, z0, t, integrals=False)
    m, dm, ddm = lemniscate.jet(t)
    zdot = _d_dt(tr.outputs, h)
    if law.approximate:
        phi, phi_m = tr.extras["phi"], tr.extras["phi_m"]
        u = control(
            law, chain5, tr.outputs, m, phi_m, np.nan_to_num(phi) if name == "gamma2" else None
        )
        eta_m = m - law.tau * phi_m
        np.testing.assert_allclose(_d_dt(eta_m, h), phi_m[2:-2], atol=1e-9)
        est = law.estimated_robots(chain5)
        if est.any():
            eta = tr.outputs[:, est] - law.tau * phi[:, est]
            np.testing.assert_allclose(_d_dt(eta, h), phi[2:-2, est], atol=1e-9)
    else:
        u = control(law, chain5, tr.outputs, m, dm)
    np.testing.assert_allclose(zdot, u[2:-2], atol=1e-9)
    np.testing.assert_allclose(tr.commands, u, atol=1e-12)
    # the full state from linear_response
    loop = closed_loop(chain5, law)
    X = linear_response(
        loop, lemniscate.harmonics(), loop.initial_state(z0, lemniscate(0.0), law), t
    )
    W = np.stack([m, dm, ddm], axis=-2)
    rhs = np.einsum("ij,tjk->tik", loop.A, X) + np.einsum("ij,tjk->tik", loop.B, W) + loop.f
    np.testing.assert_allclose(_d_dt(X, h), rhs[2:-2], atol=1e-9)
    np.testing.assert_allclose(X[:, : chain5.n], tr.outputs, atol=1e-13)


def test_linear_response_grid_independence(chain5, z0, circle):
    """Uniform grids (powers of one expm) and scattered grids (one expm per time) agree, and
    the state at t does not depend on which other times are asked for."""
    law = _law("gamma2", "approximate")
    loop = closed_loop(chain5, law)
    x0 = loop.initial_state(z0, circle(0.0), law)
    h = circle.harmonics()
    t_uniform = np.linspace(0.0, 20.0, 2001)
    t_scatter = np.array([0.0, 0.37, 3.3, 7.77, 12.5, 20.0])
    Xu = linear_response(loop, h, x0, t_uniform)
    Xs = linear_response(loop, h, x0, t_scatter)
    idx = [np.argmin(np.abs(t_uniform - s)) for s in (0.0, 20.0)]
    np.testing.assert_allclose(Xu[idx], Xs[[0, -1]], atol=1e-11)
    X1 = linear_response(loop, h, x0, np.array([7.77]))
    np.testing.assert_allclose(X1[0], Xs[3], atol=1e-13)
    np.testing.assert_allclose(Xs[0], x0, atol=1e-13)


# --------------------------------------------------------------------------------------------
# exact engine == continuous engine
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("path_name", ["circle", "line", "lemniscate"])
@pytest.mark.parametrize(("name", "vel", "init"), LAW_CASES)
def test_exact_equals_continuous(name, vel, init, path_name, request, chain5, z0):
    path = request.getfixturevalue(path_name)
    law = _law(name, vel, init)
    t = np.linspace(0.0, 8.0, 161)
    a = simulate_exact(chain5, path, law, z0, t, integrals=False)
    b = simulate_continuous(chain5, path, law, z0, t, rtol=1e-11, atol=1e-12)
    np.testing.assert_allclose(b.outputs, a.outputs, rtol=0, atol=1e-7)
    np.testing.assert_allclose(b.errors, a.errors, rtol=0, atol=1e-7)
    np.testing.assert_allclose(b.commands, a.commands, rtol=0, atol=1e-7)
    np.testing.assert_allclose(b.reference, a.reference, atol=1e-14)
    np.testing.assert_allclose(b.reference_velocity, a.reference_velocity, atol=1e-14)
    if law.approximate:
        np.testing.assert_allclose(b.deltas, a.deltas, rtol=0, atol=1e-7)
        np.testing.assert_array_equal(np.isnan(b.deltas), np.isnan(a.deltas))
        np.testing.assert_allclose(b.extras["phi_m"], a.extras["phi_m"], rtol=0, atol=1e-7)
    else:
        assert a.deltas is None and b.deltas is None
    # the run is not trivial: the robots start far from the formation
    assert np.abs(a.errors[0]).max() > 1.0


@pytest.mark.parametrize(("name", "vel", "init"), [LAW_CASES[0], LAW_CASES[4], LAW_CASES[8]])
def test_exact_and_continuous_integrals_agree(name, vel, init, chain5, z0, circle):
    law = _law(name, vel, init)
    t = np.linspace(0.0, 6.0, 61)
    a = simulate_exact(chain5, circle, law, z0, t)
    b = simulate_continuous(chain5, circle, law, z0, t)
    assert set(a.integrals) == set(b.integrals)
    assert set(a.integrals) == ({"e_norm", "delta_norm"} if law.approximate else {"e_norm"})
    for key in a.integrals:
        assert b.integrals[key] == pytest.approx(a.integrals[key], rel=1e-7)


@pytest.mark.parametrize(("name", "vel", "init"), LAW_CASES)
def test_exact_equals_continuous_on_a_tree(name, vel, init, circle):
    F = Formation(
        np.array([3, 3, 0, -1, 2]),
        np.array([[0.4, -0.9], [-1.1, 0.3], [0.7, 0.6], [0.0, 0.0], [-0.2, 0.5]]),
    )
    z0 = np.array([[1.0, 2.0], [-1.0, 0.5], [0.2, -0.3], [2.0, 2.0], [0.0, -2.0]])
    law = _law(name, vel, init)
    t = np.linspace(0.0, 6.0, 61)
    a = simulate_exact(F, circle, law, z0, t, integrals=False)
    b = simulate_continuous(F, circle, law, z0, t, rtol=1e-11, atol=1e-12)
    np.testing.assert_allclose(b.outputs, a.outputs, atol=1e-7)
    np.testing.assert_allclose(b.errors, a.errors, atol=1e-7)
    if law.approximate:
        np.testing.assert_allclose(b.deltas, a.deltas, atol=1e-7)


def test_continuous_engine_on_a_waypoint_path_satisfies_the_ode(chain5, z0):
    """The exact engine has no closed form for splines; check continuous against the laws."""
    path = Waypoints(
        np.array([0.0, 1.3, 2.1, 3.7, 5.0]),
        np.array([[0.2, 1.0], [1.5, -0.3], [2.2, 0.8], [3.1, 2.0], [4.0, 1.1]]),
    )
    law = _law("gamma2", "approximate")
    h = 1e-3
    t = np.concatenate([[0.0], 1.0 + h * np.arange(201)])  # engines start at t = 0
    tr = simulate_continuous(chain5, path, law, z0, t, rtol=1e-12, atol=1e-13)
    m = path(t[1:])
    z = tr.outputs[1:]
    u = control(law, chain5, z, m, tr.extras["phi_m"][1:], np.nan_to_num(tr.extras["phi"][1:]))
    np.testing.assert_allclose(_d_dt(z, h), u[2:-2], atol=1e-7)
    with pytest.raises(FormtrackError, match="exact engine"):
        simulate_exact(chain5, path, law, z0, t)


@pytest.mark.parametrize("name", ["gamma1", "gamma2", "none"])
def test_filter_init_is_irrelevant_for_exact_velocities(name, chain5, z0, circle):
    t = np.linspace(0.0, 5.0, 51)
    a = simulate_exact(chain5, circle, _law(name, "exact", "zero"), z0, t, integrals=False)
    b = simulate_exact(chain5, circle, _law(name, "exact", "measured"), z0, t, integrals=False)
    c = simulate_continuous(chain5, circle, _law(name, "exact", "measured"), z0, t)
    np.testing.assert_array_equal(a.outputs, b.outputs)
    np.testing.assert_allclose(c.outputs, a.outputs, atol=1e-7)


@pytest.mark.parametrize("vel", ["exact", "approximate"])
def test_standing_path_exact_equals_continuous(vel, chain5, z0):
    """A circle with omega = 0 is a constant m: the poly-harmonic form has no frequencies."""
    path = Circle(np.array([2.1, -0.7]), 1.3, 0.0, 0.4)
    t = np.linspace(0.0, 6.0, 61)
    for name in ("gamma1", "gamma2"):
        law = _law(name, vel)
        a = simulate_exact(chain5, path, law, z0, t, integrals=False)
        b = simulate_continuous(chain5, path, law, z0, t, rtol=1e-11, atol=1e-12)
        np.testing.assert_allclose(b.outputs, a.outputs, atol=1e-7)
        np.testing.assert_allclose(a.reference, np.broadcast_to(path(0.0), (t.size, 2)), atol=1e-15)


# --------------------------------------------------------------------------------------------
# independently coded solutions of trivial cases
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("path_name", ["circle", "line", "lemniscate"])
@pytest.mark.parametrize("name", ["gamma1", "gamma2", "none"])
def test_leader_only_exact_velocities(name, path_name, request):
    """n = 1, exact velocities: e' = -km e, so e(t) = e(0) exp(-km t) on any path."""
    path = request.getfixturevalue(path_name)
    F = Formation.chain(np.zeros((0, 2)))
    z0 = np.array([[0.35, 2.45]])
    t = np.linspace(0.0, 9.0, 91)
    e0 = z0[0] - path(0.0)
    want = e0[None, :] * np.exp(-KM * t)[:, None]
    for engine in (simulate_exact, simulate_continuous):
        tr = engine(F, path, _law(name, "exact"), z0, t)
        np.testing.assert_allclose(tr.errors[:, 0], want, atol=1e-8)
        # e_tilde integrand: int_0^T ||e0|| e^{-km t} dt
        assert tr.integrals["e_norm"] == pytest.approx(
            np.linalg.norm(e0) * (1 - np.exp(-KM * t[-1])) / KM, rel=1e-8
        )


@pytest.mark.parametrize("init", ["zero", "measured"])
def test_leader_only_approximate_on_a_line(init, line):
    """n = 1, gamma1-approx, m = m0 + v t: delta' = -delta/tau (ddm = 0), e' = -km e + delta:
    delta(t) = d0 e^{-t/tau}, e(t) = e0 e^{-km t} + d0 (e^{-t/tau} - e^{-km t}) / (km - 1/tau),
    with d0 = phi_m(0) - v = (m0 - eta_m(0))/tau - v."""
    F = Formation.chain(np.zeros((0, 2)))
    z0 = np.array([[0.35, 2.45]])
    t = np.linspace(0.0, 7.0, 141)
    m0, v = line.start, line.velocity
    eta0 = np.zeros(2) if init == "zero" else m0
    d0 = (m0 - eta0) / TAU - v
    e0 = z0[0] - m0
    a = KM - 1.0 / TAU
    e = e0 * np.exp(-KM * t)[:, None] + d0 * ((np.exp(-t / TAU) - np.exp(-KM * t)) / a)[:, None]
    d = d0 * np.exp(-t / TAU)[:, None]
    for engine in (simulate_exact, simulate_continuous):
        tr = engine(F, line, _law("gamma1", "approximate", init), z0, t)
        np.testing.assert_allclose(tr.errors[:, 0], e, atol=1e-8)
        np.testing.assert_allclose(tr.deltas[:, 1], d, atol=1e-7)
        np.testing.assert_allclose(tr.extras["phi_m"], v + d, atol=1e-7)


def test_leader_only_approximate_on_a_circle_phasor(circle):
    """n = 1 on a circle, steady state: e = (g(iw) - iw) m / (iw + km), per axis (phasors
    coded here, not through the engine's particular solution)."""
    F = Formation.chain(np.zeros((0, 2)))
    z0 = np.array([[0.35, 2.45]])
    w, R, ph = circle.omega, circle.radius, circle.phase
    t = np.linspace(40.0, 50.0, 41)  # e^{-0.6 * 40}: transients gone
    tr = simulate_exact(F, circle, _law("gamma1", "approximate"), z0, t, integrals=False)
    H = (1j * w / (1j * w * TAU + 1) - 1j * w) / (1j * w + KM)
    Mx = R * np.exp(1j * ph)
    My = -1j * R * np.exp(1j * ph)
    ex = np.real(H * Mx * np.exp(1j * w * t))
    ey = np.real(H * My * np.exp(1j * w * t))
    np.testing.assert_allclose(tr.errors[:, 0, 0], ex, atol=1e-9)
    np.testing.assert_allclose(tr.errors[:, 0, 1], ey, atol=1e-9)


def test_two_robot_gamma1_exact_closed_form(line):
    """n = 2, gamma1-exact: e_2 = e_2(0) e^{-km t}; e_1' = -k e_1 + km e_2 so
    e_1 = e_1(0) e^{-kt} + km e_2(0) (e^{-km t} - e^{-k t}) / (k - km)."""
    c = np.array([[0.9, -0.45]])
    F = Formation.chain(c)
    z0 = np.array([[-1.2, 0.8], [0.35, 2.45]])
    t = np.linspace(0.0, 8.0, 81)
    e2_0 = z0[1] - line.start
    e1_0 = z0[0] - z0[1] - c[0]
    tr = simulate_exact(F, line, _law("gamma1", "exact"), z0, t, integrals=False)
    ek, ekm = np.exp(-K * t)[:, None], np.exp(-KM * t)[:, None]
    np.testing.assert_allclose(tr.errors[:, 1], e2_0 * ekm, atol=1e-10)
    np.testing.assert_allclose(
        tr.errors[:, 0], e1_0 * ek + KM * e2_0 * (ekm - ek) / (K - KM), atol=1e-10
    )


# --------------------------------------------------------------------------------------------
# metrics
# --------------------------------------------------------------------------------------------


def _dyadic(t_start: float, t_stop: float, log2_step: int) -> np.ndarray:
    """An exactly uniform grid (binary-exact times), so linear_response uses one expm."""
    h = 2.0**log2_step
    j0, j1 = round(t_start / h), round(t_stop / h)
    assert j0 * h == t_start and j1 * h == t_stop
    return np.arange(j0, j1 + 1) * h


def _fine_reference_integral(F, path, law, z0, pieces):
    """Trapezoid of the e_tilde / delta_tilde integrands over consecutive dyadic grids."""
    e_int = d_int = 0.0
    for tt in pieces:
        tr = simulate_exact(F, path, law, z0, tt, integrals=False)
        e_int += np.trapezoid(fleet_norm(tr.errors), tt)
        if tr.deltas is not None:
            d_int += np.trapezoid(fleet_norm(tr.deltas, skip=unused_rows(tr.deltas)), tt)
    return e_int, d_int


@pytest.mark.parametrize(("name", "vel"), [("gamma1", "exact"), ("gamma2", "approximate")])
def test_engine_integral_matches_a_fine_trapezoid(name, vel, chain5, z0, circle):
    law = _law(name, vel)
    t_f = 6.0
    e_ref, d_ref = _fine_reference_integral(chain5, circle, law, z0, [_dyadic(0.0, t_f, -13)])
    t = np.linspace(0.0, t_f, 61)
    for engine in (simulate_exact, simulate_continuous):
        tr = engine(chain5, circle, law, z0, t)
        met = compute_metrics(tr)
        assert met.integration == "engine"
        assert met.e_tilde == pytest.approx(e_ref / t_f, rel=1e-7)
        if law.approximate:
            assert met.delta_tilde == pytest.approx(d_ref / t_f, rel=1e-7)
        else:
            assert met.delta_tilde is None


@pytest.mark.parametrize("name", ["gamma1", "gamma2"])
def test_small_tau_kick_needs_the_integral_states(name, chain5, z0, circle):
    """tau = 1e-3, filter_init zero: phi_m(0) = m(0)/tau kicks the robots within ~ms; a
    trapezoid on a 0.01 grid misses the kick's shape, the engines' integrals do not."""
    law = _law(name, "approximate", "zero", tau=1e-3)
    t_f = 1.0
    pieces = [_dyadic(0.0, 2.0**-6, -21), _dyadic(2.0**-6, t_f, -15)]  # ~0.5 us steps first
    e_ref, d_ref = _fine_reference_integral(chain5, circle, law, z0, pieces)
    t = np.linspace(0.0, t_f, 101)
    for engine in (simulate_exact, simulate_continuous):
        tr = engine(chain5, circle, law, z0, t)
        assert tr.integrals["e_norm"] == pytest.approx(e_ref, rel=1e-6)
        assert tr.integrals["delta_norm"] == pytest.approx(d_ref, rel=1e-6)
        coarse = compute_metrics(replace(tr, integrals={}))
        assert coarse.integration == "trapezoid"
        assert abs(coarse.e_tilde * t_f - e_ref) > 3e-4 * e_ref  # vs 1e-6 above
        assert abs(coarse.delta_tilde * t_f - d_ref) > 0.1 * d_ref
        assert compute_metrics(tr).e_tilde == pytest.approx(e_ref / t_f, rel=1e-6)


def _synthetic_trajectory(t, errors, deltas=None, integrals=None):
    T, n = errors.shape[:2]
    zeros = np.zeros((T, n, 2))
    return Trajectory(
        t=t,
        reference=np.zeros((T, 2)),
        reference_velocity=np.zeros((T, 2)),
        states=zeros,
        outputs=zeros,
        commands=zeros,
        errors=errors,
        deltas=deltas,
        integrals=integrals or {},
    )


def test_metrics_definitions_on_a_synthetic_record():
    """e_i(t) known in closed form: e_1 = (a cos(wt), a sin(wt)) (norm a), e_2 = (b t, 0)."""
    a, b, w = 0.7, 0.3, 2.1
    t = np.linspace(0.0, 4.0, 40001)
    e = np.zeros((t.size, 2, 2))
    e[:, 0, 0], e[:, 0, 1] = a * np.cos(w * t), a * np.sin(w * t)
    e[:, 1, 0] = b * t
    d = np.full((t.size, 3, 2), np.nan)
    d[:, 2, 0] = 0.25  # gamma1 records only delta_(n+1)
    met = compute_metrics(_synthetic_trajectory(t, e, d))
    t_f = 4.0
    # int_0^T sqrt(a^2 + b^2 t^2) dt, closed form
    u = b * t_f
    closed = (u * np.sqrt(a * a + u * u) + a * a * np.arcsinh(u / a)) / (2 * b)
    assert met.integration == "trapezoid"
    assert met.e_tilde == pytest.approx(closed / t_f, rel=1e-8)
    assert met.delta_tilde == pytest.approx(0.25, rel=1e-12)
    assert met.final_error_norm == pytest.approx(np.hypot(a, b * t_f), rel=1e-12)
    assert met.max_error_norm == pytest.approx(np.hypot(a, b * t_f), rel=1e-12)
    assert met.steady_state_amplitude == pytest.approx([a, b * t_f], rel=1e-12)
    # rms_error[i] = sqrt((1/T) int ||e_i||^2): a and b T / sqrt(3)
    assert met.rms_error == pytest.approx([a, b * t_f / np.sqrt(3)], rel=1e-6)
    assert met.t_final == 4.0 and met.n_robots == 2
    # the engine's integral wins over the samples when present
    met2 = compute_metrics(_synthetic_trajectory(t, e, d, {"e_norm": 8.0, "delta_norm": 2.0}))
    assert met2.integration == "engine"
    assert met2.e_tilde == pytest.approx(2.0) and met2.delta_tilde == pytest.approx(0.5)
    d_dict = met.to_dict()
    assert d_dict["e_tilde"] == met.e_tilde and "extra" not in d_dict


def test_steady_state_window_is_the_last_quarter():
    t = np.linspace(0.0, 8.0, 801)
    e = np.zeros((t.size, 1, 2))
    e[:, 0, 0] = np.where(t < STEADY_STATE_FROM * 8.0 - 0.05, 5.0, 1.5)
    met = compute_metrics(_synthetic_trajectory(t, e))
    assert STEADY_STATE_FROM == 0.75
    assert met.steady_state_amplitude == [pytest.approx(1.5)]
    assert met.max_error_norm == pytest.approx(5.0)


# --------------------------------------------------------------------------------------------
# linear_response: "uniform grid: one matrix exponential, then powers of it"
# --------------------------------------------------------------------------------------------


def _count_expm(monkeypatch, limit):
    from formtrack.sim import exact as exact_module

    real = exact_module.expm
    calls = []

    def counting(M):
        calls.append(1)
        if len(calls) > limit:
            raise AssertionError(f"more than {limit} expm calls for a uniform grid")
        return real(M)

    monkeypatch.setattr(exact_module, "expm", counting)
    return calls


def _loop_and_x0(chain5, z0, circle):
    law = _law("gamma1", "approximate")
    loop = closed_loop(chain5, law)
    return loop, loop.initial_state(z0, circle(0.0), law)


def test_exactly_uniform_grid_uses_one_expm(monkeypatch, chain5, z0, circle):
    loop, x0 = _loop_and_x0(chain5, z0, circle)
    calls = _count_expm(monkeypatch, 3)
    t = np.arange(40001) * 2.0**-10  # exactly uniform, 0..39.06 s
    X = linear_response(loop, circle.harmonics(), x0, t)
    assert len(calls) <= 2 and X.shape == (t.size, loop.n_states, 2)


def test_linspace_grid_uses_one_expm(monkeypatch, chain5, z0, circle):
    loop, x0 = _loop_and_x0(chain5, z0, circle)
    calls = _count_expm(monkeypatch, 3)
    # What Scenario.time_grid() builds for t_final = 40 s, dt = 1 ms: its steps jitter by
    # ~N eps = 5e-12 relative, which must still count as uniform (regression: an rtol of
    # 1e-12 once sent such grids to one expm per sample, 40001 of them).
    t = np.linspace(0.0, 40.0, 40001)
    X = linear_response(loop, circle.harmonics(), x0, t)
    assert len(calls) <= 2
    # and the powers of one expm do not drift from the per-time solution over 40000 steps
    monkeypatch.undo()
    idx = np.array([0, 1, 12345, 39999, 40000])
    np.testing.assert_allclose(
        X[idx], linear_response(loop, circle.harmonics(), x0, t[idx]), atol=1e-10
    )


# --------------------------------------------------------------------------------------------
# contract gaps between the engines
# --------------------------------------------------------------------------------------------


def test_nonzero_leader_offset_is_rejected():
    # The leader follows m(t) itself; an offset in its row would make the law and the
    # closed-loop matrices disagree, so Formation refuses it.
    with pytest.raises(FormationError, match="leader's offset row must be zero"):
        Formation(np.array([1, -1]), np.array([[0.5, 0.2], [0.3, -0.4]]))
    with pytest.raises(FormationError, match="exactly one leader"):
        Formation(np.array([-1, -1]), np.zeros((2, 2)))
    with pytest.raises(FormationError, match="cycle"):
        Formation(np.array([1, 2, 1, -1]), np.zeros((4, 2)))


def test_continuous_engine_starts_at_zero(chain5, z0, circle):
    with pytest.raises(ValueError, match="starting at 0"):
        simulate_continuous(chain5, circle, _law("gamma1", "exact"), z0, np.linspace(2, 6, 41))
