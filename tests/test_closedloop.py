"""Closed-loop matrices (eqs. (6), (7), (19), (20)), their spectra, and Propositions 1, 2 and
Remark 2 checked against closed forms.

Corrections to the paper used here (derived from the equations, not from the code):

* eq. (21): in state coordinates [z, eta_m] the (n-1, n) entry of Lambda_11 is k (the follower
  R_(n-1) tracks z_n with gain k), not k_m; Lambda_12 is -1/tau in every row (every robot
  adds phi_m = (m - eta_m)/tau), not 0. (In the error coordinates of eq. (24) k_m at
  (n-1, n) is right.)
* spectra, per axis: gamma1-approx: -k (n-1 times), -km, -1/tau; gamma2-approx: -k (n-1),
  -km, -1/tau (n times); exact laws: -k (n-1), -km.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.linalg import expm

from formtrack.closedloop import closed_loop
from formtrack.formation import Formation
from formtrack.geometry import fleet_norm, row_norms, unused_rows
from formtrack.laws import Law
from formtrack.sim import linear_response, simulate_exact

K, KM, TAU = 1.7, 0.6, 0.3


def _law(name, velocities, k=K, km=KM, tau=TAU, init="zero"):
    return Law(name, velocities, k, km, tau if velocities == "approximate" else None, init)


# --------------------------------------------------------------------------------------------
# matrices by hand, n = 3
# --------------------------------------------------------------------------------------------

C3 = np.array([[0.5, -0.3], [-0.4, 0.7]])  # c_21, c_32


def _hand(name: str, velocities: str):
    """A, B, f (x, y columns), C, D, g for n = 3, written from eqs. (6), (7), (19), (20)."""
    k, km, it = K, KM, 1.0 / TAU
    c1, c2 = C3
    Cz = np.array([[1.0, -1.0, 0.0], [0.0, 1.0, -1.0], [0.0, 0.0, 1.0]])
    D = np.array([[0.0, 0, 0], [0, 0, 0], [-1, 0, 0]])
    g = np.array([-c1, -c2, [0.0, 0.0]])
    if velocities == "exact":
        if name == "gamma1":  # eq. (6): z_i' = -k(z_i - z_(i+1) - c) + dm
            A = np.array([[-k, k, 0], [0, -k, k], [0, 0, -km]])
            B = np.array([[0, 1, 0], [0, 1, 0], [km, 1, 0]])
            f = np.array([k * c1, k * c2, [0, 0]])
        elif name == "gamma2":
            # eq. (7): z_3' = -km z_3 + km m + dm
            #          z_2' = -k(z_2 - z_3 - c2) + z_3' = -k z_2 + (k - km) z_3 + k c2 + km m + dm
            #          z_1' = -k(z_1 - z_2 - c1) + z_2' = -k z_1 + (k - km) z_3 + k(c1 + c2) + ...
            A = np.array([[-k, 0, k - km], [0, -k, k - km], [0, 0, -km]])
            B = np.array([[km, 1, 0], [km, 1, 0], [km, 1, 0]])
            f = np.array([k * (c1 + c2), k * c2, [0, 0]])
        else:  # Remark 2: no follower feed-forward
            A = np.array([[-k, k, 0], [0, -k, k], [0, 0, -km]])
            B = np.array([[0, 0, 0], [0, 0, 0], [km, 1, 0]])
            f = np.array([k * c1, k * c2, [0, 0]])
        return A.astype(float), B.astype(float), f, Cz, D, g
    if name == "gamma1":  # eq. (19), state [z1, z2, z3, eta_m]
        A = np.array([[-k, k, 0, -it], [0, -k, k, -it], [0, 0, -km, -it], [0, 0, 0, -it]])
        B = np.array([[it, 0, 0], [it, 0, 0], [km + it, 0, 0], [it, 0, 0]])
        f = np.array([k * c1, k * c2, [0, 0], [0, 0]])
        C = np.hstack([Cz, np.zeros((3, 1))])
    elif name == "gamma2":  # eq. (20), state [z1, z2, z3, eta2, eta3, eta_m]
        A = np.array(
            [
                [-k, k + it, 0, -it, 0, 0],  # z1' = -k(z1 - z2 - c1) + (z2 - eta2)/tau
                [0, -k, k + it, 0, -it, 0],  # z2' = -k(z2 - z3 - c2) + (z3 - eta3)/tau
                [0, 0, -km, 0, 0, -it],  # z3' = -km(z3 - m) + (m - eta_m)/tau
                [0, it, 0, -it, 0, 0],  # eta2' = (z2 - eta2)/tau
                [0, 0, it, 0, -it, 0],  # eta3' = (z3 - eta3)/tau
                [0, 0, 0, 0, 0, -it],  # eta_m' = (m - eta_m)/tau
            ]
        )
        B = np.array([[0, 0, 0], [0, 0, 0], [km + it, 0, 0], [0, 0, 0], [0, 0, 0], [it, 0, 0]])
        f = np.array([k * c1, k * c2, [0, 0], [0, 0], [0, 0], [0, 0]])
        C = np.hstack([Cz, np.zeros((3, 3))])
    else:  # none-approximate: only the leader uses phi_m
        A = np.array([[-k, k, 0, 0], [0, -k, k, 0], [0, 0, -km, -it], [0, 0, 0, -it]])
        B = np.array([[0, 0, 0], [0, 0, 0], [km + it, 0, 0], [it, 0, 0]])
        f = np.array([k * c1, k * c2, [0, 0], [0, 0]])
        C = np.hstack([Cz, np.zeros((3, 1))])
    return A.astype(float), B.astype(float), f, C, D, g


@pytest.mark.parametrize("velocities", ["exact", "approximate"])
@pytest.mark.parametrize("name", ["gamma1", "gamma2", "none"])
def test_matrices_match_hand_derivation_n3(name, velocities):
    loop = closed_loop(Formation.chain(C3), _law(name, velocities))
    A, B, f, C, D, g = _hand(name, velocities)
    np.testing.assert_allclose(loop.A, A, rtol=1e-14, atol=1e-14)
    np.testing.assert_allclose(loop.B, B, rtol=1e-14, atol=1e-14)
    np.testing.assert_allclose(loop.f, f, rtol=1e-14, atol=1e-14)
    np.testing.assert_allclose(loop.C, C, atol=0)
    np.testing.assert_allclose(loop.D, D, atol=0)
    np.testing.assert_allclose(loop.g, g, atol=0)
    expected_labels = {
        ("gamma2", "approximate"): ("z1", "z2", "z3", "eta2", "eta3", "eta_m"),
        ("gamma1", "approximate"): ("z1", "z2", "z3", "eta_m"),
        ("none", "approximate"): ("z1", "z2", "z3", "eta_m"),
    }.get((name, velocities), ("z1", "z2", "z3"))
    assert loop.labels == expected_labels


def test_paper_eq21_misprints_are_not_reproduced():
    """Lambda_11 (n-1, n) is k, not km, and Lambda_12 is -1/tau, not 0 (eq. (19))."""
    loop = closed_loop(Formation.chain(C3), _law("gamma1", "approximate"))
    assert loop.A[1, 2] == pytest.approx(K)
    np.testing.assert_allclose(loop.A[:3, 3], -1.0 / TAU)


def test_initial_state(rng):
    F = Formation.chain(C3)
    z0 = rng.normal(size=(3, 2))
    m0 = np.array([0.7, -1.9])
    for init in ("zero", "measured"):
        law = _law("gamma2", "approximate", init=init)
        x0 = closed_loop(F, law).initial_state(z0, m0, law)
        if init == "zero":
            expected = np.vstack([z0, np.zeros((3, 2))])
        else:
            expected = np.vstack([z0, z0[1], z0[2], m0])
        np.testing.assert_array_equal(x0, expected)


# --------------------------------------------------------------------------------------------
# the error coordinates of the proofs, eqs. (9), (10), (23)-(26)
# --------------------------------------------------------------------------------------------


def _lambda_tilde(n, k, km, tau):
    """Eq. (24): d/dt [e; delta_(n+1)] = Lt [e; delta_(n+1)] - e_(n+1) ddm."""
    L = np.zeros((n + 1, n + 1))
    for i in range(n - 1):
        L[i, i] = -k
        L[i, i + 1] = k
    L[n - 2, n - 1] = km
    L[n - 1, n - 1] = -km
    L[n - 1, n] = 1.0
    L[n, n] = -1.0 / tau
    return L


def _upsilon_tilde(n, k, km, tau):
    """Eq. (26) with state [e_1..e_n, delta_2..delta_(n+1)]."""
    L11 = _lambda_tilde(n, k, km, tau)[:n, :n]
    U = np.zeros((2 * n, 2 * n))
    U[:n, :n] = L11
    U[:n, n:] = np.eye(n)
    for j in range(n):  # delta_(j+2) row: (1/tau)(e'_(j+1) row of L11 - delta_(j+2) + delta_(j+3))
        if j + 1 < n:
            U[n + j, :n] = L11[j + 1] / tau
            U[n + j, n + j + 1] = 1.0 / tau
        U[n + j, n + j] = -1.0 / tau
    return U


def test_error_coordinate_matrices_of_the_proof(params):
    """A in state coordinates is similar to eq. (24)'s / eq. (26)'s matrices, and eq. (26)'s
    Upsilon_21 is (1/tau) times the shifted Lambda_11 rows as printed."""
    n, k, km, tau = params.n, params.k, params.km, params.tau
    U = _upsilon_tilde(n, k, km, tau)
    # the printed Upsilon_21's first row: (1/tau)[0, -k, k, 0, ...]
    np.testing.assert_allclose(U[n, :n], np.r_[0, -k, k, np.zeros(n - 3)] / tau)
    np.testing.assert_allclose(U[2 * n - 2, :n], np.r_[np.zeros(n - 1), -km] / tau)
    np.testing.assert_allclose(U[2 * n - 1, :n], 0)
    F = Formation.chain(np.ones((n - 1, 2)) * 0.3)
    for name, Mt in (("gamma1", _lambda_tilde(n, k, km, tau)), ("gamma2", U)):
        A = closed_loop(F, _law(name, "approximate")).A
        np.testing.assert_allclose(np.poly(A), np.poly(Mt), rtol=1e-9, atol=1e-9)


@pytest.mark.parametrize("name", ["gamma1", "gamma2"])
def test_error_dynamics_along_a_trajectory(name, params, offsets, z0, lemniscate):
    """On the exact trajectory with a curved path, d/dt[e; delta] = Mt [e; delta] - e_last ddm
    (eqs. (23)-(26)); d/dt is computed from the loop's own right-hand side, not differenced."""
    n = params.n
    F = Formation.chain(offsets)
    law = _law(name, "approximate")
    loop = closed_loop(F, law)
    t = np.linspace(0.0, 9.0, 61)
    X = linear_response(
        loop, lemniscate.harmonics(), loop.initial_state(z0, lemniscate(0.0), law), t
    )
    m, dm, ddm = lemniscate.jet(t)
    W = np.stack([m, dm, ddm], axis=-2)
    Xd = np.einsum("ij,tjk->tik", loop.A, X) + np.einsum("ij,tjk->tik", loop.B, W) + loop.f
    tau = law.tau
    z, zd = X[:, :n], Xd[:, :n]
    e = z - np.concatenate([z[:, 1:] + offsets, m[:, None]], axis=1)
    ed = zd - np.concatenate([zd[:, 1:], dm[:, None]], axis=1)
    phi_m = (m - X[:, -1]) / tau
    phi_md = (dm - Xd[:, -1]) / tau
    dlast, dlast_d = phi_m - dm, phi_md - ddm
    if name == "gamma1":
        s, sd = np.concatenate([e, dlast[:, None]], 1), np.concatenate([ed, dlast_d[:, None]], 1)
        Mt = _lambda_tilde(n, law.k, law.km, tau)
    else:
        phi = (z[:, 1:] - X[:, n : 2 * n - 1]) / tau  # phi_2..phi_n
        phid = (zd[:, 1:] - Xd[:, n : 2 * n - 1]) / tau
        d = np.concatenate([phi[:, :-1] - phi[:, 1:], (phi[:, -1] - phi_m)[:, None]], 1)
        dd = np.concatenate([phid[:, :-1] - phid[:, 1:], (phid[:, -1] - phi_md)[:, None]], 1)
        s = np.concatenate([e, d, dlast[:, None]], 1)
        sd = np.concatenate([ed, dd, dlast_d[:, None]], 1)
        Mt = _upsilon_tilde(n, law.k, law.km, tau)
    rhs = np.einsum("ij,tjk->tik", Mt, s)
    rhs[:, -1] -= ddm
    assert np.abs(ddm).max() > 0.1  # the forcing is really exercised
    np.testing.assert_allclose(sd, rhs, atol=1e-10 * np.abs(sd).max())


# --------------------------------------------------------------------------------------------
# spectra
# --------------------------------------------------------------------------------------------

RNG_PARAMS = np.random.default_rng(7)
SPECTRUM_CASES = [
    (int(n), float(k), float(km), float(tau))
    for n, k, km, tau in zip(
        RNG_PARAMS.integers(1, 8, size=24),
        RNG_PARAMS.uniform(0.2, 4.0, size=24),
        RNG_PARAMS.uniform(0.2, 4.0, size=24),
        RNG_PARAMS.uniform(0.02, 2.0, size=24),
        strict=True,
    )
] + [(5, K, KM, TAU), (4, 0.6, 1.7, 0.3), (2, 1.7, 0.6, 1 / 1.7)]


def _expected_roots(name, velocities, n, k, km, tau):
    roots = [-k] * (n - 1) + [-km]
    if velocities == "approximate":
        roots += [-1.0 / tau] * (n if (name == "gamma2" and n > 1) else 1)
    return np.array(roots)


@pytest.mark.parametrize(("n", "k", "km", "tau"), SPECTRUM_CASES)
def test_spectrum_closed_form(n, k, km, tau):
    rng = np.random.default_rng(n)
    F = Formation.chain(rng.normal(size=(n - 1, 2)))
    for name in ("gamma1", "gamma2", "none"):
        for vel in ("exact", "approximate"):
            A = closed_loop(F, _law(name, vel, k, km, tau)).A
            roots = _expected_roots(name, vel, n, k, km, tau)
            assert A.shape == (roots.size, roots.size)
            want = np.poly(roots)
            got = np.poly(A)
            scale = np.poly(np.abs(roots))  # coefficient magnitudes of the same polynomial
            np.testing.assert_allclose(got, want, rtol=0, atol=1e-9 * scale.max())
            # Hurwitz: every eigenvalue strictly in the left half-plane
            assert np.linalg.eigvals(A).real.max() < 0


def test_gamma1_has_a_jordan_block_gamma2_does_not(params):
    """-k is defective for gamma1 (B1 is a shifted Jordan chain) but not for gamma2 (B2 diag)."""
    n, k = params.n, params.k
    F = Formation.chain(np.full((n - 1, 2), 0.4))
    for name, rank_deficit in (("gamma1", 1), ("gamma2", n - 1)):
        A = closed_loop(F, _law(name, "exact")).A
        # geometric multiplicity of -k = dim ker(A + k I)
        geo = A.shape[0] - np.linalg.matrix_rank(A + k * np.eye(A.shape[0]), tol=1e-9)
        assert geo == rank_deficit


@pytest.mark.parametrize("parents", [[2, 2, -1], [3, 0, 3, -1, 2]])
@pytest.mark.parametrize("name", ["gamma1", "gamma2", "none"])
def test_tree_loops_are_hurwitz_with_the_chain_spectrum(parents, name):
    p = np.array(parents)
    F = Formation(p, np.full((p.size, 2), 0.25) * (p >= 0)[:, None])
    n = p.size
    for vel in ("exact", "approximate"):
        A = closed_loop(F, _law(name, vel)).A
        roots = [-K] * (n - 1) + [-KM]
        if vel == "approximate":
            roots += [-1 / TAU] * (1 + (int(F.has_followers.sum()) if name == "gamma2" else 0))
        np.testing.assert_allclose(np.poly(A), np.poly(roots), atol=1e-8)
        assert np.linalg.eigvals(A).real.max() < 0


# --------------------------------------------------------------------------------------------
# Proposition 1: exact velocities
# --------------------------------------------------------------------------------------------


def _errors(name, vel, F, path, z0, t, k=K, km=KM, tau=TAU):
    return simulate_exact(F, path, _law(name, vel, k, km, tau), z0, t, integrals=False)


@pytest.mark.parametrize("name", ["gamma1", "gamma2"])
def test_prop1_errors_follow_eq9_eq10(name, params, chain5, z0, circle):
    """e(t) = expm(B t) e(0) with B1 / B2 written from eqs. (9)/(10), on a circle."""
    n, k, km = params.n, params.k, params.km
    t = np.linspace(0.0, 12.0, 121)
    tr = _errors(name, "exact", chain5, circle, z0, t)
    if name == "gamma1":
        Bm = np.diag(np.r_[[-k] * (n - 1), -km]) + np.diag(np.r_[[k] * (n - 2), km], 1)
    else:
        Bm = np.diag(np.r_[[-k] * (n - 1), -km])
    e0 = tr.errors[0]
    expected = np.stack([expm(Bm * tj) @ e0 for tj in t])
    np.testing.assert_allclose(tr.errors, expected, atol=1e-10)
    assert np.abs(e0).min() > 0.1  # non-trivial start


@pytest.mark.parametrize("name", ["gamma1", "gamma2"])
@pytest.mark.parametrize(("k", "km"), [(K, KM), (KM, K)])
def test_prop1_decay_rate(name, k, km, params, chain5, z0, circle):
    """||e|| decays like t^p exp(-min(k, km) t), p = n - 2 only for gamma1 with k < km."""
    n = params.n
    t = np.linspace(0.0, 40.0, 801)
    e = fleet_norm(_errors(name, "exact", chain5, circle, z0, t, k, km).errors)
    lam = min(k, km)
    p = (n - 2) if (name == "gamma1" and k < km) else 0
    # bound: ||e(t)|| <= C (1 + t)^(n-1) e^(-lam t) with C from t = 0 alone
    bound = e[0] * (1 + t) ** (n - 1) * np.exp(-lam * t) * 10.0
    assert np.all(e <= bound)
    late = (t >= 25.0) & (t <= 38.0)
    slope = np.polyfit(t[late], np.log(e[late]) - p * np.log(t[late]), 1)[0]
    assert -slope == pytest.approx(lam, rel=0.03)
    if p:
        # without the Jordan factor the apparent rate is visibly slower than lam
        raw = -np.polyfit(t[late], np.log(e[late]), 1)[0]
        assert raw < 0.9 * lam
    assert e[-1] < 1e-6 * e[0]


# --------------------------------------------------------------------------------------------
# Proposition 2: approximate velocities
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("init", ["zero", "measured"])
@pytest.mark.parametrize("name", ["gamma1", "gamma2"])
def test_prop2_line_errors_and_deltas_converge_exponentially(name, init, chain5, z0, line):
    t = np.linspace(0.0, 40.0, 801)
    tr = simulate_exact(chain5, line, _law(name, "approximate", init=init), z0, t, integrals=False)
    total = np.sqrt(
        fleet_norm(tr.errors) ** 2 + fleet_norm(tr.deltas, skip=unused_rows(tr.deltas)) ** 2
    )
    assert total[-1] < 1e-7 * total[0]
    late = (t >= 20.0) & (t <= 38.0)
    rate = -np.polyfit(t[late], np.log(total[late]), 1)[0]
    # slowest mode is -km (< k, < 1/tau); no Jordan block on it
    assert rate == pytest.approx(KM, rel=0.03)


def _phasor_steady_errors(name, n, k, km, tau, w):
    """Steady-state complex gains e_i / m (per axis) for a sinusoid m = M e^{iwt}.

    delta_(n+1) = phi_m - dm = (g(iw) - iw) m = tau w^2/(1 + i tau w) m;
    e_n' = -km e_n + delta_(n+1); gamma1: e_(n-1)' = -k e_(n-1) + km e_n, e_i' = -k e_i + k e_(i+1);
    gamma2 (eq. (25)): delta_i = i w e_i / (1 + i w tau) for i = 2..n and
    e_i (iw + k) = k e_(i+1) + delta_(i+1) (km e_n for i = n - 1);
    none-exact (Remark 2): e_n -> 0, e_(n-1) = -iw m / (iw + k), e_i = k e_(i+1)/(iw + k).
    """
    iw = 1j * w
    E = np.zeros(n, complex)
    if name == "none":
        E[n - 1] = 0.0
        E[n - 2] = -iw / (iw + k)
        for i in range(n - 3, -1, -1):
            E[i] = k * E[i + 1] / (iw + k)
        return E, None
    d_last = tau * w * w / (1 + iw * tau)
    E[n - 1] = d_last / (iw + km)
    gain_next = km  # coefficient of e_(i+1) in e_i'
    for i in range(n - 2, -1, -1):
        extra = iw * E[i + 1] / (1 + iw * tau) if name == "gamma2" else 0.0
        E[i] = (gain_next * E[i + 1] + extra) / (iw + k)
        gain_next = k
    return E, d_last


@pytest.mark.parametrize("name", ["gamma1", "gamma2"])
def test_prop2_circle_steady_state_closed_form(name, params, chain5, z0, circle):
    n, R, w, tau = params.n, circle.radius, circle.omega, params.tau
    t = np.linspace(45.0, 62.0, 171)  # e^{-0.6 * 45} ~ 2e-12: transients gone
    tr = simulate_exact(chain5, circle, _law(name, "approximate"), z0, t, integrals=False)
    E, d_last = _phasor_steady_errors(name, n, K, KM, tau, w)
    # On a circle both axes carry the same phasor a quarter period apart, so every ||e_i(t)||
    # and ||delta_(n+1)(t)|| is constant: |gain| * R.
    np.testing.assert_allclose(
        row_norms(tr.errors), np.broadcast_to(np.abs(E) * R, (t.size, n)), rtol=1e-7
    )
    d = row_norms(tr.deltas[:, n])
    closed = tau * R * w**2 / np.sqrt(1 + (tau * w) ** 2)
    assert abs(d_last) * R == pytest.approx(closed, rel=1e-12)
    np.testing.assert_allclose(d, closed, rtol=1e-7)
    # bound (27): |delta_(n+1)| <= tau |ddm|
    ddm = row_norms(circle.jet(t)[2])
    assert np.all(d <= tau * ddm)
    # bounded and NOT converging: the errors stay at a positive level
    e = fleet_norm(tr.errors)
    assert e.min() > 0.5 * e.max() > 1e-3


def test_prop2_deltas_of_gamma2_on_the_circle(params, chain5, z0, circle):
    """gamma2's delta_i (i = 2..n) in steady state: iw e_i / (1 + iw tau) per axis."""
    name = "gamma2"
    n, R, w, tau = params.n, circle.radius, circle.omega, params.tau
    t = np.linspace(45.0, 55.0, 51)
    tr = simulate_exact(chain5, circle, _law(name, "approximate"), z0, t, integrals=False)
    E, _ = _phasor_steady_errors(name, n, K, KM, tau, w)
    want = np.abs(1j * w * E[1:] / (1 + 1j * w * tau)) * R  # delta_2..delta_n
    np.testing.assert_allclose(
        row_norms(tr.deltas[:, 1:n]), np.broadcast_to(want, (t.size, n - 1)), rtol=1e-6
    )


@pytest.mark.parametrize("name", ["gamma1", "gamma2"])
def test_prop2_steady_error_shrinks_with_tau(name, chain5, z0, circle):
    t = np.linspace(45.0, 62.0, 171)
    amps = []
    for tau in (0.3, 0.1, 0.03):
        tr = simulate_exact(
            chain5, circle, _law(name, "approximate", tau=tau), z0, t, integrals=False
        )
        amps.append(fleet_norm(tr.errors).max())
    assert amps[0] > amps[1] > amps[2] > 0
    # the leader's steady error is O(tau): the whole chain's is too
    assert amps[2] < 0.2 * amps[0]


# --------------------------------------------------------------------------------------------
# Remark 2: no follower feed-forward
# --------------------------------------------------------------------------------------------


def test_remark2_circle_followers_stay_off(params, chain5, z0, circle):
    n, R, w = params.n, circle.radius, circle.omega
    t = np.linspace(45.0, 62.0, 171)
    tr = simulate_exact(chain5, circle, _law("none", "exact"), z0, t, integrals=False)
    E, _ = _phasor_steady_errors("none", n, K, KM, TAU, w)
    norms = row_norms(tr.errors)
    np.testing.assert_allclose(
        norms[:, : n - 1], np.broadcast_to(np.abs(E[:-1]) * R, (t.size, n - 1)), rtol=1e-7
    )
    # ||e_(n-1)|| = R w / sqrt(w^2 + k^2), each further follower scaled by k/sqrt(w^2 + k^2)
    assert np.abs(E[n - 2]) * R == pytest.approx(R * w / np.hypot(w, K), rel=1e-12)
    assert norms[:, : n - 1].min() > 0.05  # bounded away from zero
    assert norms[:, n - 1].max() < 1e-8  # the leader itself tracks: e_n -> 0


def test_remark2_line_followers_lag_by_v_over_k(params, chain5, z0, line):
    """none-exact on a line: z_i' = -k e_i and in steady state every robot moves at v, so
    e_i = -v/k for every follower (each lags v/k behind its slot) and e_n = 0."""
    n = params.n
    t = np.linspace(0.0, 45.0, 451)
    tr = simulate_exact(chain5, line, _law("none", "exact"), z0, t, integrals=False)
    v = line.velocity
    np.testing.assert_allclose(
        tr.errors[-1, : n - 1], np.broadcast_to(-v / K, (n - 1, 2)), atol=1e-8
    )
    np.testing.assert_allclose(tr.errors[-1, n - 1], 0.0, atol=1e-10)
    # gamma1 on the same line converges to the formation: the lag is Remark 2's defect
    tr1 = simulate_exact(chain5, line, _law("gamma1", "exact"), z0, t, integrals=False)
    assert fleet_norm(tr1.errors[-1]) < 1e-8


def test_exact_and_none_laws_on_a_line_tree(line):
    """On a tree, none-exact lags by v/k per hop: the steady error of every follower is -v/k."""
    p = np.array([2, 2, -1, 0])
    F = Formation(p, np.array([[0.3, 0.2], [-0.5, 0.6], [0, 0], [0.8, -0.1]]))
    z0 = np.array([[1.0, 2.0], [-1.0, 0.5], [0.2, -0.3], [2.0, 2.0]])
    t = np.linspace(0.0, 45.0, 91)
    tr = simulate_exact(F, line, _law("none", "exact"), z0, t, integrals=False)
    np.testing.assert_allclose(
        tr.errors[-1, [0, 1, 3]], np.broadcast_to(-line.velocity / K, (3, 2)), atol=1e-8
    )
    for name in ("gamma1", "gamma2"):
        tr = simulate_exact(F, line, _law(name, "exact"), z0, t, integrals=False)
        assert fleet_norm(tr.errors[-1]) < 1e-8
