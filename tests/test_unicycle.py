"""Unicycles (Section 5): kinematics, linearisation, wheels, and the continuous engine."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from formtrack.formation import Formation
from formtrack.laws import Law
from formtrack.models import (
    UnicycleModel,
    arc_step,
    body_speeds,
    controlled_point,
    linearizing_command,
    quantize_wheels,
    saturate_wheels,
    unicycle_rates,
    wheel_speeds,
)
from formtrack.paths import Circle
from formtrack.sim import simulate_continuous, simulate_exact

RNG = np.random.default_rng(7)


def _poses(n: int = 5) -> np.ndarray:
    return np.column_stack([RNG.normal(size=(n, 2)), RNG.uniform(-np.pi, np.pi, n)])


@pytest.mark.parametrize("w", [1.3, -0.7, 1e-9, 0.0])
def test_arc_step_matches_a_fine_integration(w: float) -> None:
    p = _poses(1)
    vw = np.array([[0.41, w]])
    dt = 0.37
    ref = solve_ivp(
        lambda t, y: unicycle_rates(y.reshape(1, 3), vw).ravel(),
        (0, dt),
        p.ravel(),
        rtol=1e-12,
        atol=1e-14,
    ).y[:, -1]
    np.testing.assert_allclose(arc_step(p, vw, dt)[0], ref, atol=1e-11)


def test_arc_step_composes_and_is_a_circle() -> None:
    p = _poses(3)
    vw = np.array([[0.3, 0.8], [0.2, -1.1], [0.5, 0.0]])
    once = arc_step(p, vw, 0.5)
    twice = arc_step(arc_step(p, vw, 0.25), vw, 0.25)
    np.testing.assert_allclose(once, twice, atol=1e-14)
    # Turning robots stay on a circle of radius v / w about a fixed centre.
    for i in range(2):
        v, w = vw[i]
        c = p[i, :2] + (v / w) * np.array([-np.sin(p[i, 2]), np.cos(p[i, 2])])
        assert np.isclose(np.linalg.norm(once[i, :2] - c), abs(v / w), atol=1e-12)


def test_linearisation_makes_alpha_follow_u_bar() -> None:
    l = 0.23
    p = _poses(6)
    u = RNG.normal(size=(6, 2))
    vw = linearizing_command(p, u, l)
    # d alpha / dt by differentiating eq. (29) along eq. (28), numerically.
    h = 1e-6
    fwd = controlled_point(p + h * unicycle_rates(p, vw), l)
    bwd = controlled_point(p - h * unicycle_rates(p, vw), l)
    np.testing.assert_allclose((fwd - bwd) / (2 * h), u, atol=1e-8)


def test_wheel_speeds_round_trip_and_match_the_corrected_eqs() -> None:
    r, L = 0.031, 0.27
    vw = np.array([[0.2, 0.5], [-0.1, 1.4]])
    wheels = wheel_speeds(vw, r, L)
    np.testing.assert_allclose(wheels[:, 0], vw[:, 0] / r + L / (2 * r) * vw[:, 1])
    np.testing.assert_allclose(wheels[:, 1], vw[:, 0] / r - L / (2 * r) * vw[:, 1])
    np.testing.assert_allclose(body_speeds(wheels, r, L), vw, atol=1e-15)


def test_saturation_keeps_curvature() -> None:
    r, L, limit = 0.03, 0.25, 9.0
    vw = np.array([[0.45, 1.7], [0.05, 0.1], [-0.4, -2.5]])
    wheels, over = saturate_wheels(wheel_speeds(vw, r, L), limit)
    assert over.tolist() == [True, False, True]
    np.testing.assert_allclose(np.max(np.abs(wheels[over]), axis=1), limit)
    applied = body_speeds(wheels, r, L)
    np.testing.assert_allclose(applied[:, 1] / applied[:, 0], vw[:, 1] / vw[:, 0], rtol=1e-12)
    np.testing.assert_allclose(applied[1], vw[1])


def test_wheel_quantisation_lands_on_mm_per_s() -> None:
    r = 0.03
    wheels = RNG.normal(scale=8.0, size=(50, 2))
    q = quantize_wheels(wheels, r)
    rim_mm = q * r * 1000
    np.testing.assert_allclose(rim_mm, np.round(rim_mm), atol=1e-9)
    assert np.max(np.abs(q - wheels) * r) <= 0.5e-3 + 1e-12


def test_model_command_counts_saturation() -> None:
    model = UnicycleModel(l=0.15, max_wheel_speed=5.0, quantize=True)
    p = _poses(4)
    u = np.array([[2.0, 0.0], [0.01, 0.02], [0.0, -3.0], [0.05, 0.0]])
    vw, sat = model.command(p, u)
    assert sat[0] and sat[2] and not sat[1]
    assert np.max(np.abs(model.wheels(vw))) <= 5.0 + 1e-9


@pytest.mark.parametrize(
    ("law", "velocities"),
    [
        ("gamma1", "exact"),
        ("gamma2", "exact"),
        ("gamma1", "approximate"),
        ("gamma2", "approximate"),
        ("none", "exact"),
    ],
)
def test_continuous_unicycle_alpha_equals_the_point_robot_solution(
    law: str, velocities: str
) -> None:
    n, l = 5, 0.23
    formation = Formation.chain(np.array([[0.6, 0.1], [-0.4, 0.5], [0.3, -0.7], [0.5, 0.2]]))
    path = Circle(np.array([0.4, -0.2]), 1.3, 0.37, 0.4)
    lw = Law(law, velocities, k=1.7, km=0.6, tau=0.3 if velocities == "approximate" else None)  # type: ignore[arg-type]
    poses = np.column_stack([RNG.normal(size=(n, 2)), RNG.uniform(-3, 3, n)])
    t = np.linspace(0, 12, 241)
    model = UnicycleModel(l=l)
    uni = simulate_continuous(formation, path, lw, poses, t, model=model, rtol=1e-10, atol=1e-12)
    point = simulate_exact(formation, path, lw, controlled_point(poses, l), t, integrals=False)
    np.testing.assert_allclose(uni.outputs, point.outputs, atol=2e-7)
    np.testing.assert_allclose(uni.errors, point.errors, atol=2e-7)
    np.testing.assert_allclose(uni.extras["u_bar"], point.commands, atol=2e-6)
    assert uni.states.shape == (241, n, 3) and uni.commands.shape == (241, n, 2)
