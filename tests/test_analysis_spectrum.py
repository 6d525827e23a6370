"""The closed-form spectrum against numerical eigenvalues, the paper's printed polynomials, Jordan
structure, and the decay rates of simulated errors."""

from __future__ import annotations

import numpy as np
import pytest

from formtrack.analysis import (
    characteristic_polynomial,
    closed_form_eigenvalues,
    closed_form_spectrum,
    decay_envelope,
    error_dynamics,
    is_hurwitz,
    jordan_blocks,
    numerical_eigenvalues,
    simulated_quantities,
    steady_state,
)
from formtrack.closedloop import closed_loop
from formtrack.formation import Formation
from formtrack.laws import Law
from formtrack.scenario import load_scenario
from formtrack.sim import simulate, simulate_continuous

LAWS = [(a, b) for a in ("gamma1", "gamma2", "none") for b in ("exact", "approximate")]


def _law(name, vel, k, km, tau, init="zero"):
    return Law(name, vel, k, km, tau if vel == "approximate" else None, init)


_rng = np.random.default_rng(4)
CASES = [
    (int(n), float(k), float(km), float(tau))
    for n, k, km, tau in zip(
        _rng.integers(1, 10, 40), _rng.uniform(0.1, 5, 40), _rng.uniform(0.1, 5, 40),
        _rng.uniform(0.01, 3, 40), strict=True,
    )
] + [(5, 1.7, 0.6, 0.3), (4, 1.7, 1.7, 0.3), (3, 1.0, 1.0, 1.0), (6, 0.8, 2.1, 1.25)]  # fmt: skip


@pytest.mark.parametrize(("n", "k", "km", "tau"), CASES)
def test_closed_form_matches_numerical_eigenvalues(n, k, km, tau):
    F = Formation.chain(np.random.default_rng(n).normal(size=(n - 1, 2)))
    for name, vel in LAWS:
        law = _law(name, vel, k, km, tau)
        A = closed_loop(F, law).A
        want = closed_form_eigenvalues(F, law)
        assert want.shape == (A.shape[0],)
        # characteristic polynomials: robust to the Jordan blocks
        coeffs = characteristic_polynomial(F, law)
        scale = np.poly(np.abs(want)).max()
        np.testing.assert_allclose(np.poly(A), coeffs, rtol=0, atol=1e-10 * scale)
        # eigenvalues themselves: within the eps^(1/p) spread of a Jordan block of size p
        p = max(max(b) for b in jordan_blocks(F, law).values())
        got = numerical_eigenvalues(F, law)
        r = np.abs(want).max()
        tol = 20 * r * (np.finfo(float).eps * 10) ** (1.0 / p)
        got_c = got[:, 0] + 1j * got[:, 1]
        for lam in want:  # each closed-form value has a numerical eigenvalue nearby
            assert np.abs(got_c - lam).min() < tol
        assert is_hurwitz(F, law)
        assert np.all(got[:, 0] < 0)


def test_planar_polynomial_is_the_square_and_the_paper_misprints_are_not_used():
    n, k, km, tau = 4, 1.7, 0.6, 0.3
    F = Formation.chain(np.full((n - 1, 2), 0.3))
    for name in ("gamma1", "gamma2"):
        law = _law(name, "approximate", k, km, tau)
        one = characteristic_polynomial(F, law)
        planar = characteristic_polynomial(F, law, planar=True)
        np.testing.assert_allclose(planar, np.polymul(one, one), rtol=1e-12)
        A2 = np.kron(closed_loop(F, law).A, np.eye(2))  # the paper's (. ⊗ I_2)
        np.testing.assert_allclose(np.poly(A2), planar, rtol=1e-7, atol=1e-7 * np.abs(planar).max())
    # gamma1 as printed: (l+k)^(2(n-1)) (l+km)^2 + (l+1/tau)^2 -- a sum, not the polynomial
    printed = np.polyadd(
        np.polymul(np.poly([-k] * (2 * (n - 1))), np.poly([-km] * 2)), np.poly([-1 / tau] * 2)
    )
    g1 = characteristic_polynomial(F, _law("gamma1", "approximate", k, km, tau), planar=True)
    assert printed.size != g1.size or not np.allclose(printed, g1)
    # gamma2 as printed: (l+1)^(2n) (l+k)^(2(n-1)) (l+km)^2, "independent of tau" -- it is not
    spectra = [
        closed_form_eigenvalues(F, _law("gamma2", "approximate", k, km, t)) for t in (0.3, 0.7)
    ]
    assert not np.allclose(spectra[0], spectra[1])
    for t, s in zip((0.3, 0.7), spectra, strict=True):
        A = closed_loop(F, _law("gamma2", "approximate", k, km, t)).A
        assert np.sum(np.isclose(np.linalg.eigvals(A).real, -1 / t, rtol=1e-2)) == n
        assert np.sum(np.isclose(s, -1 / t)) == n


def test_modes_merge_when_gains_coincide():
    F = Formation.chain(np.full((3, 2), 0.3))
    modes = closed_form_spectrum(F, _law("gamma2", "approximate", 2.0, 2.0, 0.5))
    assert [(m.value, m.multiplicity) for m in modes] == [(-2.0, 8)]
    assert closed_form_spectrum(
        Formation.chain(np.zeros((0, 2))), _law("gamma2", "approximate", 1.7, 0.6, 0.3)
    ) == (
        closed_form_spectrum(
            Formation.chain(np.zeros((0, 2))), _law("gamma1", "approximate", 1.7, 0.6, 0.3)
        )
    )  # one robot: only -km and the path filter -1/tau


@pytest.mark.parametrize("n", [2, 3, 5, 8])
def test_jordan_structure_generic_gains(n):
    k, km, tau = 1.7, 0.6, 0.3
    F = Formation.chain(np.full((n - 1, 2), 0.3))
    for name, vel in LAWS:
        blocks = jordan_blocks(F, _law(name, vel, k, km, tau))
        ones = (1,) * (n - 1)
        want_k = ones if (name, vel) == ("gamma2", "exact") else (n - 1,)
        assert blocks[-k] == want_k
        assert blocks[-km] == (1,)
        if vel == "approximate":
            assert blocks[-1 / tau] == ((n,) if name == "gamma2" else (1,))
    # k == km: gamma1's chain of B1 runs into the leader's mode -> one block of size n
    assert jordan_blocks(F, _law("gamma1", "exact", 1.3, 1.3, None)) == {-1.3: (n,)}


def _left_eigenvector(E, lam):
    """A unit w with w^T E = lam w^T (the last right-singular vector of (E - lam I)^T)."""
    _, sv, vt = np.linalg.svd((E - lam * np.eye(E.shape[0])).T)
    assert sv[-1] < 1e-9 * max(1.0, sv[0])
    np.testing.assert_allclose(vt[-1] @ E, lam * vt[-1], atol=1e-10)
    return vt[-1]


MODE_CASES = [
    # (law, velocities, k, km, tau): every distinct eigenvalue checked, slowest to fastest
    ("gamma1", "approximate", 1.7, 0.6, 0.3),
    ("gamma2", "approximate", 1.7, 0.6, 0.3),
    ("gamma2", "approximate", 0.45, 1.3, 0.3),  # -k slowest, a Jordan block of size n - 1
    ("gamma2", "approximate", 1.7, 2.3, 1.25),  # -1/tau slowest, a Jordan block of size n
    ("gamma1", "exact", 0.45, 1.3, None),
    ("gamma2", "exact", 1.7, 0.6, None),
    ("none", "approximate", 0.7, 1.9, 0.3),
    ("none", "exact", 1.7, 0.6, None),
]


@pytest.mark.parametrize(("name", "vel", "k", "km", "tau"), MODE_CASES)
def test_every_eigenvalue_is_a_decay_rate_of_the_simulation(
    name, vel, k, km, tau, chain5, z0, line
):
    """For a left eigenvector w of E (w^T E = l w^T), w^T (xi(t) - xi_ss) = e^{l t} w^T (xi(0) - xi_ss)
    exactly, whatever the Jordan structure. xi(t) comes from the continuous engine (laws.control
    and the filters integrated by solve_ivp), so its decay measures the loop's true spectrum."""
    law = _law(name, vel, k, km, tau)
    dyn = error_dynamics(chain5, law)
    t = np.linspace(0.0, 30.0, 1501)
    traj = simulate_continuous(chain5, line, law, z0, t, rtol=1e-11, atol=1e-12)
    parts = [traj.errors]
    if traj.deltas is not None:
        parts.append(traj.deltas[:, dyn.delta_columns])
    xi = np.concatenate(parts, axis=1)  # (T, q, 2)
    xi_ss = steady_state(chain5, law, line.harmonics()).at(t)
    dev = xi - xi_ss
    for mode in closed_form_spectrum(chain5, law):
        w = _left_eigenvector(dyn.E, mode.value)
        y = np.abs(np.einsum("q,tqa->ta", w, dev))
        axis = int(np.argmax(y[0]))
        y = y[:, axis]
        assert y[0] > 1e-3
        win = (y > 1e-6 * y[0]) & (y < 0.5 * y[0])
        assert win.sum() >= 20
        rate = -np.polyfit(t[win], np.log(y[win]), 1)[0]
        assert rate == pytest.approx(-mode.value, rel=2e-3), mode


SLOWEST_CASES = [
    ("gamma1", "approximate", 1.7, 0.6, 0.3, 0.6),  # km slowest
    ("gamma2", "approximate", 1.7, 0.6, 0.3, 0.6),
    ("gamma1", "approximate", 1.7, 2.3, 1.25, 0.8),  # 1/tau slowest
]


@pytest.mark.parametrize(("name", "vel", "k", "km", "tau", "rate"), SLOWEST_CASES)
def test_error_norm_decays_at_the_slowest_rate(name, vel, k, km, tau, rate, chain5, z0, line):
    """When the slowest eigenvalue is simple, ||xi(t)|| itself decays at min(k, km, 1/tau)."""
    law = _law(name, vel, k, km, tau)
    assert decay_envelope(chain5, law) == pytest.approx((rate, 0))
    t = np.linspace(0.0, 30.0, 601)
    traj = simulate_continuous(chain5, line, law, z0, t, rtol=1e-11, atol=1e-12)
    y = np.sqrt(np.sum(traj.errors**2, axis=(1, 2)) + np.nansum(traj.deltas**2, axis=(1, 2)))
    # after the Jordan chain of -k (t^3 e^{-1.7 t}) has died out, above the solver's noise
    win = (t >= 15.0) & (y > 1e-9 * y.max())
    assert win.sum() > 40
    assert -np.polyfit(t[win], np.log(y[win]), 1)[0] == pytest.approx(rate, rel=0.01)


def test_gamma2_exact_errors_decay_one_by_one(chain5, z0, circle):
    """B2 is diagonal: each e_i(t) = e_i(0) exp(-g_i t), on any path (eq. (10))."""
    k, km = 1.7, 0.6
    t = np.linspace(0.0, 8.0, 81)
    traj = simulate_continuous(chain5, circle, _law("gamma2", "exact", k, km, None), z0, t)
    rates = np.r_[[k] * 4, km]
    expected = traj.errors[0] * np.exp(-rates[None, :, None] * t[:, None, None])
    np.testing.assert_allclose(traj.errors, expected, atol=1e-8)


def test_transient_around_the_predicted_steady_state_decays_at_the_slowest_rate():
    """On a circle, xi(t) - xi_ss(t) (the predicted steady state) decays like t^p e^{-r t}."""
    s = load_scenario({
        "robots": {"initial": [[1.9, -2.2], [-1.3, 0.4], [2.6, 1.7]]},
        "formation": {"offsets": [[0.5, -0.3], [-0.4, 0.7]]},
        "path": {"type": "circle", "center": [2.1, -0.7], "radius": 1.3, "omega": 0.37},
        "control": {"law": "gamma2", "velocities": "approximate", "k": 1.7, "km": 0.6, "tau": 0.3},
        "simulation": {"t_final": 40.0, "output_dt": 0.05},
    })  # fmt: skip
    traj = simulate(s)
    got = simulated_quantities(traj, s)["decay_rate"]
    assert got == pytest.approx(0.6, rel=0.02)


@pytest.mark.parametrize("tau", [0.5, 0.05, 0.005])
def test_one_jordan_block_per_eigenvalue_on_the_chain_even_with_tiny_couplings(tau):
    """gamma2-approximate with k == km: -1 has multiplicity n and one block of size n, however
    small tau makes the couplings; compare e^{E t}'s growth t^(n-1) e^{-t}."""
    n = 3
    F = Formation.chain(np.full((n - 1, 2), 0.3))
    law = _law("gamma2", "approximate", 1.0, 1.0, tau)
    assert jordan_blocks(F, law)[-1.0] == (n,)
    E = error_dynamics(F, law).E
    # rank deficiency of (E + I): exactly one (geometric multiplicity 1)
    Eo = E[np.ix_(error_dynamics(F, law).order, error_dynamics(F, law).order)]
    assert np.all(np.diag(Eo, -1) != 0)


@pytest.mark.parametrize("parents", [[2, 2, -1], [3, 0, 3, -1, 2]])
def test_tree_jordan_blocks_are_consistent(parents):
    p = np.array(parents)
    F = Formation(p, np.full((p.size, 2), 0.25) * (p >= 0)[:, None])
    for name, vel in LAWS:
        law = _law(name, vel, 1.7, 0.6, 0.3)
        blocks = jordan_blocks(F, law)
        for m in closed_form_spectrum(F, law):
            assert sum(blocks[m.value]) == m.multiplicity
