"""laws.control against hand-written eqs. (4), (5), (17), (18); the Formation graph; estimators.

Hand formulas use the paper's 1-based indices through ``r(i) = i - 1`` so that each line reads
like the equation it transcribes.
"""

from __future__ import annotations

import numpy as np
import pytest

from formtrack.errors import FormtrackError, LawError
from formtrack.estimators import (
    dirty_derivative,
    initial_filter_state,
    velocity_estimate_errors,
)
from formtrack.formation import Formation
from formtrack.laws import Law, control


def r(i: int) -> int:
    """Row of the paper's robot R_i."""
    return i - 1


def _state(rng: np.random.Generator, n: int) -> tuple[np.ndarray, ...]:
    z = rng.normal(scale=2.0, size=(n, 2))
    m = rng.normal(scale=2.0, size=2)
    dm = rng.normal(size=2)
    phi = rng.normal(size=(n, 2))
    phi_m = rng.normal(size=2)
    return z, m, dm, phi, phi_m


def _tracking(z, m, c, k, km):
    """-1/2 k d gamma_i/dz_i = -k (z_i - z_(i+1) - c_(i+1)i); -km (z_n - m) for the leader."""
    n = z.shape[0]
    a = np.zeros_like(z)
    for i in range(1, n):
        a[r(i)] = -k * (z[r(i)] - z[r(i + 1)] - c[r(i)])
    a[r(n)] = -km * (z[r(n)] - m)
    return a


# --------------------------------------------------------------------------------------------
# control vs. the equations
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_gamma1_exact_is_eq4(params, offsets, chain5, seed):
    z, m, dm, _, _ = _state(np.random.default_rng(seed), params.n)
    law = Law("gamma1", "exact", params.k, params.km)
    u = control(law, chain5, z, m, dm)
    n = params.n
    expected = np.zeros_like(z)
    for i in range(1, n):
        expected[r(i)] = -params.k * (z[r(i)] - z[r(i + 1)] - offsets[r(i)]) + dm
    expected[r(n)] = dm - params.km * (z[r(n)] - m)
    np.testing.assert_allclose(u, expected, rtol=1e-13, atol=1e-13)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_gamma2_exact_is_eq5_solved_down_the_chain(params, offsets, chain5, seed):
    z, m, dm, _, _ = _state(np.random.default_rng(seed), params.n)
    law = Law("gamma2", "exact", params.k, params.km)
    u = control(law, chain5, z, m, dm)
    n = params.n
    expected = np.zeros_like(z)
    expected[r(n)] = dm - params.km * (z[r(n)] - m)
    for i in range(n - 1, 0, -1):  # u_i = -k e_i + dz_(i+1)/dt, and dz_(i+1)/dt = u_(i+1)
        e_i = z[r(i)] - z[r(i + 1)] - offsets[r(i)]
        expected[r(i)] = -params.k * e_i + expected[r(i + 1)]
    np.testing.assert_allclose(u, expected, rtol=1e-13, atol=1e-13)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_gamma1_approximate_is_eq17(params, offsets, chain5, seed):
    z, m, _, _, phi_m = _state(np.random.default_rng(seed), params.n)
    law = Law("gamma1", "approximate", params.k, params.km, params.tau)
    u = control(law, chain5, z, m, phi_m)
    n = params.n
    expected = np.zeros_like(z)
    for i in range(1, n):
        expected[r(i)] = -params.k * (z[r(i)] - z[r(i + 1)] - offsets[r(i)]) + phi_m
    expected[r(n)] = phi_m - params.km * (z[r(n)] - m)
    np.testing.assert_allclose(u, expected, rtol=1e-13, atol=1e-13)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_gamma2_approximate_is_eq18(params, offsets, chain5, seed):
    z, m, _, phi, phi_m = _state(np.random.default_rng(seed), params.n)
    # phi_1 is never used by eq. (18) (nobody follows R_1): poison it.
    phi[r(1)] = np.nan
    law = Law("gamma2", "approximate", params.k, params.km, params.tau)
    u = control(law, chain5, z, m, phi_m, phi)
    n = params.n
    expected = np.zeros_like(z)
    for i in range(1, n):
        expected[r(i)] = -params.k * (z[r(i)] - z[r(i + 1)] - offsets[r(i)]) + phi[r(i + 1)]
    expected[r(n)] = phi_m - params.km * (z[r(n)] - m)
    np.testing.assert_allclose(u, expected, rtol=1e-13, atol=1e-13)


@pytest.mark.parametrize("velocities", ["exact", "approximate"])
def test_none_law_has_no_follower_feedforward(params, offsets, chain5, velocities, rng):
    z, m, v, phi, _ = _state(rng, params.n)
    tau = params.tau if velocities == "approximate" else None
    law = Law("none", velocities, params.k, params.km, tau)
    u = control(law, chain5, z, m, v, phi if velocities == "approximate" else None)
    expected = _tracking(z, m, offsets, params.k, params.km)
    expected[r(params.n)] += v  # the leader keeps its feed-forward
    np.testing.assert_allclose(u, expected, rtol=1e-13, atol=1e-13)
    # and it is the gamma1 command minus exactly the followers' path velocity
    g1 = control(Law("gamma1", velocities, params.k, params.km, tau), chain5, z, m, v)
    np.testing.assert_allclose(g1[:-1] - u[:-1], np.broadcast_to(v, (params.n - 1, 2)), atol=1e-13)
    np.testing.assert_allclose(g1[-1], u[-1], atol=1e-13)


def test_gamma2_approximate_needs_estimates(params, chain5, rng):
    z, m, _, _, phi_m = _state(rng, params.n)
    law = Law("gamma2", "approximate", params.k, params.km, params.tau)
    with pytest.raises(LawError, match="gamma2 with approximate velocities needs v_robots"):
        control(law, chain5, z, m, phi_m)


@pytest.mark.parametrize(
    ("name", "velocities"),
    [(a, b) for a in ("gamma1", "gamma2", "none") for b in ("exact", "approximate")],
)
def test_control_broadcasts_over_leading_axes(params, chain5, name, velocities, rng):
    T, B, n = 7, 3, params.n
    z = rng.normal(size=(B, T, n, 2))
    m = rng.normal(size=(B, T, 2))
    v = rng.normal(size=(B, T, 2))
    phi = rng.normal(size=(B, T, n, 2))
    approx = velocities == "approximate"
    law = Law(name, velocities, params.k, params.km, params.tau if approx else None)
    vr = phi if (approx and name == "gamma2") else None
    u = control(law, chain5, z, m, v, vr)
    assert u.shape == (B, T, n, 2)
    for b in range(B):
        ub = control(law, chain5, z[b], m[b], v[b], None if vr is None else vr[b])
        np.testing.assert_allclose(ub, u[b], rtol=0, atol=1e-14)
        for j in range(T):
            uj = control(law, chain5, z[b, j], m[b, j], v[b, j], None if vr is None else vr[b, j])
            np.testing.assert_allclose(uj, u[b, j], rtol=0, atol=1e-14)


def test_control_does_not_modify_inputs(params, chain5, rng):
    z, m, dm, phi, phi_m = _state(rng, params.n)
    copies = [a.copy() for a in (z, m, dm, phi, phi_m)]
    for name in ("gamma1", "gamma2", "none"):
        control(Law(name, "exact", params.k, params.km), chain5, z, m, dm)
        control(Law(name, "approximate", params.k, params.km, params.tau), chain5, z, m, phi_m, phi)
    for a, b in zip((z, m, dm, phi, phi_m), copies, strict=True):
        np.testing.assert_array_equal(a, b)


def test_gamma2_exact_on_a_tree(params, rng):
    # rows 0 and 1 follow row 3, row 2 follows row 0, row 3 leads
    parents = np.array([3, 3, 0, -1])
    c = np.array([[0.4, -0.9], [-1.1, 0.3], [0.7, 0.6], [0.0, 0.0]])
    F = Formation(parents, c)
    z, m, dm, _, _ = _state(rng, 4)
    u = control(Law("gamma2", "exact", params.k, params.km), F, z, m, dm)
    u3 = dm - params.km * (z[3] - m)
    u0 = -params.k * (z[0] - z[3] - c[0]) + u3
    u1 = -params.k * (z[1] - z[3] - c[1]) + u3
    u2 = -params.k * (z[2] - z[0] - c[2]) + u0
    np.testing.assert_allclose(u, np.array([u0, u1, u2, u3]), atol=1e-13)


def test_law_validation_and_helpers(params, chain5):
    with pytest.raises(LawError, match=r"approximate velocities need tau > 0, got None"):
        Law("gamma1", "approximate", params.k, params.km, None)
    with pytest.raises(LawError, match=r"need tau > 0, got 0\.0"):
        Law("gamma2", "approximate", params.k, params.km, 0.0)
    with pytest.raises(LawError, match=r"need tau > 0, got -0\.3"):
        Law("gamma2", "approximate", params.k, params.km, -0.3)
    with pytest.raises(LawError, match=r"law must be one of gamma1, gamma2, none, got 'gamma3'"):
        Law("gamma3", "exact", params.k, params.km)  # type: ignore[arg-type]
    with pytest.raises(LawError, match=r"velocities must be 'exact' or 'approximate', got 'fast'"):
        Law("gamma1", "fast", params.k, params.km)  # type: ignore[arg-type]
    with pytest.raises(LawError, match=r"gains must be > 0, got k=-1\.7, km=0\.6"):
        Law("gamma1", "exact", -1.7, 0.6)
    assert issubclass(LawError, FormtrackError) and issubclass(LawError, ValueError)
    law = Law("gamma2", "approximate", params.k, params.km, params.tau)
    np.testing.assert_array_equal(law.gains(chain5), [1.7, 1.7, 1.7, 1.7, 0.6])
    # gamma2-approximate estimates the velocity of every robot someone follows: R_2..R_5
    np.testing.assert_array_equal(law.estimated_robots(chain5), [False, True, True, True, True])
    for other in (
        Law("gamma1", "approximate", params.k, params.km, params.tau),
        Law("gamma2", "exact", params.k, params.km),
        Law("none", "approximate", params.k, params.km, params.tau),
    ):
        assert not other.estimated_robots(chain5).any()


# --------------------------------------------------------------------------------------------
# estimators
# --------------------------------------------------------------------------------------------


def test_dirty_derivative_and_initial_state(rng):
    x = rng.normal(size=(6, 2))
    eta = rng.normal(size=(6, 2))
    np.testing.assert_allclose(dirty_derivative(x, eta, 0.3), (x - eta) / 0.3, rtol=1e-15)
    np.testing.assert_array_equal(initial_filter_state(x, "zero"), np.zeros_like(x))
    s = initial_filter_state(x, "measured")
    np.testing.assert_array_equal(s, x)
    s[0, 0] += 1.0
    assert x[0, 0] != s[0, 0]  # a copy, not a view


def test_dirty_derivative_is_the_filter_g(rng):
    """Integrate d eta/dt = (x - eta)/tau for x = sin(w t): phi -> |g(iw)| sin(wt + arg g(iw))."""
    from scipy.integrate import solve_ivp

    tau, w = 0.3, 2.3
    sol = solve_ivp(
        lambda t, y: (np.sin(w * t) - y) / tau,
        (0, 12),
        [0.0],
        dense_output=True,
        rtol=1e-11,
        atol=1e-13,
    )
    t = np.linspace(8.0, 12.0, 50)  # transients e^{-t/tau} are gone
    phi = dirty_derivative(np.sin(w * t), sol.sol(t)[0], tau)
    g = 1j * w / (1j * w * tau + 1)
    np.testing.assert_allclose(phi, np.abs(g) * np.sin(w * t + np.angle(g)), atol=1e-8)


def test_velocity_estimate_errors_on_the_chain(params, chain5, rng):
    n = params.n
    phi = rng.normal(size=(3, n, 2))
    phi_m = rng.normal(size=(3, 2))
    dm = rng.normal(size=(3, 2))
    est = Law("gamma2", "approximate", params.k, params.km, params.tau).estimated_robots(chain5)
    phi_in = phi.copy()
    phi_in[:, ~est] = np.nan
    d = velocity_estimate_errors(chain5, phi_in, phi_m, dm, est)
    assert d.shape == (3, n + 1, 2)
    # column j - 1 holds delta_j
    assert np.isnan(d[:, 0]).all()  # delta_1 does not exist
    for i in range(2, n):
        np.testing.assert_allclose(d[:, i - 1], phi[:, r(i)] - phi[:, r(i + 1)], atol=1e-14)
    np.testing.assert_allclose(d[:, n - 1], phi[:, r(n)] - phi_m, atol=1e-14)
    np.testing.assert_allclose(d[:, n], phi_m - dm, atol=1e-14)
    # gamma1 estimates only phi_m: only delta_(n+1)
    d1 = velocity_estimate_errors(chain5, None, phi_m, dm, np.zeros(n, bool))
    assert np.isnan(d1[:, :n]).all()
    np.testing.assert_allclose(d1[:, n], phi_m - dm, atol=1e-14)


# --------------------------------------------------------------------------------------------
# Formation
# --------------------------------------------------------------------------------------------


def test_chain_structure(offsets):
    F = Formation.chain(offsets)
    assert F.n == 5 and F.leader == 4 and F.is_chain
    np.testing.assert_array_equal(F.parents, [1, 2, 3, 4, -1])
    np.testing.assert_array_equal(F.followers, [0, 1, 2, 3])
    np.testing.assert_array_equal(F.offsets[:4], offsets)
    np.testing.assert_array_equal(F.offsets[4], [0.0, 0.0])
    P = F.transfer_matrix()
    np.testing.assert_array_equal(P, np.eye(5, k=1))


def test_chain_errors_are_eq8(offsets, rng):
    F = Formation.chain(offsets)
    z = rng.normal(size=(5, 2))
    m = rng.normal(size=2)
    e = F.errors(z, m)
    for i in range(1, 5):
        np.testing.assert_allclose(e[r(i)], z[r(i)] - (z[r(i + 1)] + offsets[r(i)]), atol=1e-15)
    np.testing.assert_allclose(e[r(5)], z[r(5)] - m, atol=1e-15)
    # broadcasting over time
    zt = rng.normal(size=(4, 5, 2))
    mt = rng.normal(size=(4, 2))
    et = F.errors(zt, mt)
    for j in range(4):
        np.testing.assert_allclose(et[j], F.errors(zt[j], mt[j]), atol=0)


def _accumulate_loop(parents: np.ndarray, a: np.ndarray) -> np.ndarray:
    u = np.zeros_like(a)
    for i in range(parents.shape[0]):
        j = i
        while j >= 0:  # u_i = a_i + a_parent + a_grandparent + ... + a_leader
            u[..., i, :] += a[..., j, :]
            j = int(parents[j])
    return u


def test_accumulate_on_chain_is_explicit_loop(offsets, rng):
    F = Formation.chain(offsets)
    a = rng.normal(size=(5, 2))
    expected = np.zeros_like(a)
    expected[4] = a[4]
    for i in range(3, -1, -1):
        expected[i] = a[i] + expected[i + 1]
    np.testing.assert_allclose(F.accumulate(a), expected, atol=1e-14)
    at = rng.normal(size=(6, 5, 3))  # leading axis, d = 3
    np.testing.assert_allclose(F.accumulate(at), _accumulate_loop(F.parents, at), atol=1e-14)


@pytest.mark.parametrize(
    "parents",
    [[2, 2, -1], [3, 0, 3, -1, 2], [4, 0, 1, 2, -1], [-1, 0, 1, 0, 3, 3]],
)
def test_accumulate_on_trees(parents, rng):
    p = np.array(parents)
    F = Formation(p, rng.normal(size=(p.size, 2)) * (p >= 0)[:, None])
    assert not F.is_chain
    a = rng.normal(size=(4, p.size, 2))
    np.testing.assert_allclose(F.accumulate(a), _accumulate_loop(p, a), atol=1e-14)
    if parents == [2, 2, -1]:
        a0 = a[0]
        np.testing.assert_allclose(F.accumulate(a0)[0], a0[0] + a0[2], atol=1e-15)
        np.testing.assert_allclose(F.accumulate(a0)[1], a0[1] + a0[2], atol=1e-15)
        np.testing.assert_allclose(F.accumulate(a0)[2], a0[2], atol=0)


def test_tree_levels_and_masks():
    F = Formation(np.array([3, 0, 3, -1, 2]), np.zeros((5, 2)))
    assert F.leader == 3
    assert [lvl.tolist() for lvl in F.levels] == [[3], [0, 2], [1, 4]]
    np.testing.assert_array_equal(F.has_followers, [True, False, True, True, False])
    z = np.arange(10.0).reshape(5, 2)
    m = np.array([-7.0, 9.0])
    pv = F.parent_values(z, m)
    np.testing.assert_array_equal(pv, [z[3], z[0], z[3], m, z[2]])


@pytest.mark.parametrize(
    "parents",
    [
        [1, 0, -1],  # two-cycle beside the leader
        [1, 2, 0, -1],  # three-cycle
        [1, 2, 3, 4, 5, 6, 7, 0, -1],  # long cycle: pointer doubling must not stop early
        [1, 2, 3, 1, -1],  # a tail leading into a cycle
    ],
)
def test_cycles_are_rejected(parents):
    with pytest.raises(ValueError):
        Formation(np.array(parents), np.zeros((len(parents), 2)))


@pytest.mark.parametrize(
    "parents",
    [[-1, -1, 0], [0, 1, 2], [0, -1], [5, -1], [1, 2, 7, -1]],
)
def test_malformed_parents_are_rejected(parents):
    with pytest.raises(ValueError):
        Formation(np.array(parents), np.zeros((len(parents), 2)))


def test_deep_chain_in_scrambled_order_is_accepted(rng):
    n = 17
    order = rng.permutation(n)  # order[-1] leads; order[j] follows order[j + 1]
    parents = np.full(n, -1)
    parents[order[:-1]] = order[1:]
    F = Formation(parents, np.zeros((n, 2)))
    assert F.leader == order[-1]
    assert len(F.levels) == n
    a = rng.normal(size=(n, 2))
    np.testing.assert_allclose(F.accumulate(a), _accumulate_loop(parents, a), atol=1e-13)


def test_shape_checks():
    with pytest.raises(ValueError):
        Formation(np.array([1, -1]), np.zeros((3, 2)))
    with pytest.raises(ValueError):
        Formation(np.array([[1, -1]]), np.zeros((2, 2)))
