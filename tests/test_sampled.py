"""The sampled-data engine: exactness, convergence to continuous time, sensing, safety."""

from __future__ import annotations

import numpy as np
import pytest

from formtrack.closedloop import closed_loop
from formtrack.estimators import filter_step
from formtrack.formation import Formation
from formtrack.laws import Law
from formtrack.metrics import compute_metrics
from formtrack.models import UnicycleModel, controlled_point
from formtrack.paths import Circle, Line
from formtrack.safety import Avoidance, avoidance, min_distance
from formtrack.sensing import Sensing
from formtrack.sim import simulate_continuous
from formtrack.sim.sampled import simulate_sampled

FORMATION = Formation.chain(np.array([[0.6, 0.1], [-0.4, 0.5], [0.3, -0.7], [0.5, 0.2]]))
PATH = Circle(np.array([0.4, -0.2]), 1.3, 0.37, 0.4)
Z0 = np.array([[-1.2, 3.1], [2.4, 1.7], [0.3, -0.8], [2.2, 5.3], [1.0, 1.0]])
POSES = np.column_stack([Z0, [0.3, -1.2, 2.0, 0.7, -2.9]])


def law(name: str = "gamma2", velocities: str = "approximate") -> Law:
    return Law(name, velocities, k=1.7, km=0.6, tau=0.3 if velocities == "approximate" else None)  # type: ignore[arg-type]


@pytest.mark.parametrize("name", ["gamma1", "gamma2", "none"])
def test_point_robots_follow_the_exact_discrete_recurrence(name: str) -> None:
    # Exact velocities: u_k = A z_k + B w_k + f, so z_(k+1) = z_k + dt u_k exactly.
    lw = law(name, "exact")
    loop = closed_loop(FORMATION, lw)
    dt, steps = 0.02, 300
    traj = simulate_sampled(FORMATION, PATH, lw, Z0, steps * dt, dt)
    x = Z0.copy()
    for k in range(steps + 1):
        np.testing.assert_allclose(traj.states[k], x, atol=1e-12, rtol=0)
        m, dm, ddm = PATH.jet(k * dt)
        u = loop.A @ x + loop.B @ np.stack([m, dm, ddm]) + loop.f
        np.testing.assert_allclose(traj.commands[k], u, atol=1e-12)
        x = x + dt * u


def test_filter_step_converges_to_the_continuous_filter_at_first_order() -> None:
    tau, T = 0.3, 3.0
    signal = lambda t: np.sin(1.9 * t) + 0.5 * t  # noqa: E731
    # Exact continuous filter output of s/(tau s + 1) on this signal with eta(0) = 0.
    from scipy.integrate import solve_ivp

    sol = solve_ivp(
        lambda t, e: (signal(t) - e) / tau, (0, T), [0.0], rtol=1e-12, atol=1e-14, dense_output=True
    )
    errs = []
    for dt in (0.02, 0.01, 0.005):
        eta = np.zeros(1)
        worst = 0.0
        for k in range(round(T / dt) + 1):
            t = k * dt
            eta, phi = filter_step(eta, np.array([signal(t)]), dt, tau)
            if t > 0.5:
                worst = max(worst, abs(phi[0] - (signal(t) - sol.sol(t)[0]) / tau))
        errs.append(worst)
    ratios = np.array(errs[:-1]) / np.array(errs[1:])
    np.testing.assert_allclose(ratios, 2.0, rtol=0.1)


def test_filter_with_tau_below_dt_is_the_backward_difference() -> None:
    dt = 0.01
    x = np.array([0.0, 0.3, 0.7, 1.6])
    eta = np.zeros(1)
    eta, _ = filter_step(eta, x[:1], dt, 0.0)
    for k in range(1, 4):
        eta, phi = filter_step(eta, x[k : k + 1], dt, 1e-12)
        np.testing.assert_allclose(phi, (x[k] - x[k - 1]) / dt, rtol=1e-9)


@pytest.mark.parametrize("unicycle", [False, True])
def test_sampled_converges_to_continuous_at_first_order(unicycle: bool) -> None:
    lw = law("gamma2", "approximate")
    model = UnicycleModel(l=0.23) if unicycle else None
    start = POSES if unicycle else Z0
    T = 4.0
    t = np.linspace(0, T, 41)
    ref = simulate_continuous(FORMATION, PATH, lw, start, t, model=model, rtol=1e-11, atol=1e-13)
    errs = []
    for dt in (0.004, 0.002, 0.001):
        s = simulate_sampled(
            FORMATION, PATH, lw, start, T, dt, model=model, output_every=round(0.1 / dt)
        )
        errs.append(np.max(np.abs(s.outputs - ref.outputs)))
    ratios = np.array(errs[:-1]) / np.array(errs[1:])
    np.testing.assert_allclose(ratios, 2.0, rtol=0.1)


def test_measurement_quantisation_lands_on_the_grid() -> None:
    q = 0.003
    traj = simulate_sampled(
        FORMATION,
        Line(np.zeros(2), np.array([0.2, 0.1])),
        law(),
        Z0,
        1.0,
        0.01,
        sensing=Sensing(quantization=q),
    )
    meas = traj.extras["measured"]
    np.testing.assert_allclose(meas / q, np.round(meas / q), atol=1e-9)
    assert np.max(np.abs(meas - traj.states)) <= q / 2 + 1e-12


def test_seeded_noise_has_the_stated_statistics() -> None:
    sigma, sigma_th = 0.004, 0.02
    model = UnicycleModel(l=0.15)
    traj = simulate_sampled(
        FORMATION,
        PATH,
        law("gamma1", "exact"),
        POSES,
        20.0,
        0.01,
        model=model,
        sensing=Sensing(noise_std=sigma, seed=11),
    )
    err = traj.extras["measured"][..., :2] - traj.states[..., :2]
    assert abs(err.mean()) < 3 * sigma / np.sqrt(err.size)
    assert err.std() == pytest.approx(sigma, rel=0.03)
    # Heading from two noisy marks l apart: std sqrt(2) sigma / l.
    dth = traj.extras["measured"][..., 2] - traj.states[..., 2]
    assert dth.std() == pytest.approx(np.sqrt(2) * sigma / 0.15, rel=0.05)
    th_only = simulate_sampled(
        FORMATION,
        PATH,
        law("gamma1", "exact"),
        POSES,
        20.0,
        0.01,
        model=model,
        sensing=Sensing(heading_noise_std=sigma_th, seed=3),
    )
    d = th_only.extras["measured"][..., 2] - th_only.states[..., 2]
    assert d.std() == pytest.approx(sigma_th, rel=0.03)
    again = simulate_sampled(
        FORMATION,
        PATH,
        law("gamma1", "exact"),
        POSES,
        20.0,
        0.01,
        model=model,
        sensing=Sensing(noise_std=sigma, seed=11),
    )
    np.testing.assert_array_equal(again.extras["measured"], traj.extras["measured"])


def test_latency_feeds_the_controller_old_frames() -> None:
    L = 3
    traj = simulate_sampled(FORMATION, PATH, law(), Z0, 2.0, 0.01, sensing=Sensing(latency_steps=L))
    meas, states = traj.extras["measured"], traj.states
    np.testing.assert_array_equal(meas[L:], states[:-L])
    np.testing.assert_array_equal(meas[:L], np.broadcast_to(states[0], meas[:L].shape))


def test_dropped_frames_hold_the_command() -> None:
    rate = 0.2
    traj = simulate_sampled(
        FORMATION, PATH, law(), Z0, 20.0, 0.01, sensing=Sensing(drop_rate=rate, seed=5)
    )
    lost = np.isnan(traj.extras["measured"][:, 0, 0])
    assert traj.metadata["dropped_frames"] == int(lost.sum())
    assert lost.mean() == pytest.approx(rate, abs=3 * np.sqrt(rate * (1 - rate) / lost.size))
    k = np.flatnonzero(lost[1:]) + 1
    np.testing.assert_array_equal(traj.commands[k], traj.commands[k - 1])
    assert compute_metrics(traj).e_tilde < 1.0


def test_comm_delay_changes_gamma2_only_through_the_neighbour_velocity() -> None:
    base = simulate_sampled(FORMATION, PATH, law(), Z0, 4.0, 0.01)
    delayed = simulate_sampled(
        FORMATION, PATH, law(), Z0, 4.0, 0.01, sensing=Sensing(comm_delay_steps=5)
    )
    # The leader does not use neighbour velocities: its first steps are identical.
    np.testing.assert_allclose(delayed.commands[:, -1][:2], base.commands[:, -1][:2])
    assert np.max(np.abs(delayed.commands[:, 0] - base.commands[:, 0])) > 1e-3
    exact = simulate_sampled(
        FORMATION, PATH, law("gamma2", "exact"), Z0, 4.0, 0.01, sensing=Sensing(comm_delay_steps=2)
    )
    assert np.all(np.isfinite(exact.commands))


def test_avoidance_is_zero_outside_the_radius_and_repels_inside() -> None:
    z = np.array([[0.0, 0.0], [0.25, 0.0], [3.0, 3.0]])
    du = avoidance(z, radius=0.3, gain=0.05)
    assert du[0, 0] < 0 < du[1, 0]
    np.testing.assert_array_equal(du[2], 0.0)
    np.testing.assert_allclose(du[0] + du[1], 0.0, atol=1e-15)
    np.testing.assert_array_equal(avoidance(z, radius=0.2, gain=0.05), 0.0)


def test_avoidance_keeps_crossing_robots_apart() -> None:
    # Two robots whose formation slots sit on each other's start: they must cross.
    formation = Formation.chain(np.array([[1.0, 0.0]]))
    path = Line(np.array([-0.5, 0.0]), np.zeros(2))
    z0 = np.array([[-0.5, 0.01], [0.5, 0.0]])
    lw = Law("gamma1", "exact", k=1.7, km=0.6)
    free = simulate_sampled(formation, path, lw, z0, 10.0, 0.01)
    safe = simulate_sampled(formation, path, lw, z0, 10.0, 0.01, safety=Avoidance(0.3, 0.05))
    assert free.metadata["min_inter_robot_distance"] < 0.05
    assert safe.metadata["min_inter_robot_distance"] > 0.15


def test_min_inter_robot_distance_is_recorded_over_every_sample() -> None:
    traj = simulate_sampled(FORMATION, PATH, law(), Z0, 5.0, 0.01)
    brute = min(min_distance(s) for s in traj.states)
    assert traj.metadata["min_inter_robot_distance"] == pytest.approx(brute)
    assert compute_metrics(traj).extra["min_inter_robot_distance"] == pytest.approx(brute)


def test_saturated_steps_are_counted() -> None:
    model = UnicycleModel(l=0.15, max_wheel_speed=40.0)
    traj = simulate_sampled(
        FORMATION, PATH, law("gamma1", "approximate"), POSES, 10.0, 0.01, model=model
    )
    sat = traj.metadata["saturated_steps"]
    assert 0 < sat < 1001
    assert np.max(np.abs(traj.extras["wheels"])) <= 40.0 + 1e-9
    assert compute_metrics(traj).extra["saturated_steps"] == sat


def test_metric_integrals_use_every_sample_not_the_output_rows() -> None:
    full = simulate_sampled(FORMATION, PATH, law(), Z0, 4.0, 0.01)
    thin = simulate_sampled(FORMATION, PATH, law(), Z0, 4.0, 0.01, output_every=50)
    assert thin.t.shape == (9,)
    assert compute_metrics(thin).e_tilde == pytest.approx(compute_metrics(full).e_tilde, rel=1e-12)
    np.testing.assert_allclose(thin.states, full.states[::50])


def test_unicycle_sampled_outputs_are_the_alpha_points() -> None:
    model = UnicycleModel(l=0.15)
    traj = simulate_sampled(FORMATION, PATH, law(), POSES, 1.0, 0.01, model=model)
    np.testing.assert_allclose(traj.outputs, controlled_point(traj.states, 0.15))
