"""Error dynamics (9), (10), (23)-(26) of formtrack.analysis.errors, against the paper's
printed matrices (corrected), the closed loops (similarity) and simulated trajectories."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from formtrack.analysis import error_dynamics
from formtrack.analysis.spectrum import closed_form_eigenvalues
from formtrack.closedloop import closed_loop
from formtrack.formation import Formation
from formtrack.laws import Law
from formtrack.sim import simulate_continuous

K, KM, TAU = 1.7, 0.6, 0.3
LAWS = [(a, b) for a in ("gamma1", "gamma2", "none") for b in ("exact", "approximate")]


def _law(name, vel, k=K, km=KM, tau=TAU, init="zero"):
    return Law(name, vel, k, km, tau if vel == "approximate" else None, init)


def _chain(n, seed=0):
    return Formation.chain(np.random.default_rng(seed).normal(size=(n - 1, 2)))


def _b1(n, k, km):
    """Eq. (9)'s B1 (= Lambda~_11 of eq. (24))."""
    B = np.diag(np.r_[[-k] * (n - 1), -km])
    for i in range(n - 1):
        B[i, i + 1] = k
    if n > 1:
        B[n - 2, n - 1] = km
    return B


def _paper_matrix(name, vel, n, k, km, tau):
    """The paper's matrices written out, in the paper's state order [e, delta_2..delta_(n+1)].

    gamma1: eq. (24) with Lambda~_22 = -1/tau (printed 0); gamma2: eq. (26) as printed,
    Upsilon~_12 = I (e_i' holds delta_(i+1), the i-th entry of [delta_2..delta_(n+1)]),
    Upsilon~_21 = (1/tau) x (the e' rows of e_2..e_n), Upsilon~_22 = (1/tau)(-I + superdiagonal);
    Remark 2 for 'none'.
    """
    B1 = _b1(n, k, km)
    if vel == "exact":
        return np.diag(np.diag(B1)) if name == "gamma2" else B1
    if name in ("gamma1", "none"):
        L = np.zeros((n + 1, n + 1))
        L[:n, :n] = B1
        L[n - 1, n] = 1.0
        if name == "none" and n > 1:
            L[n - 2, n] = -1.0  # R_(n-1) adds nothing: e_(n-1)' = ... + km e_n - phi_m
        L[n, n] = -1.0 / tau
        return L
    U = np.zeros((2 * n, 2 * n))
    U[:n, :n] = B1
    for i in range(n):  # e_i' += delta_(i+1), state column n + i
        U[i, n + i] = 1.0
    for j in range(n - 1):  # delta_(j+2)' = (e_(j+2)' - delta_(j+2)) / tau
        U[n + j] = U[j + 1] / tau
        U[n + j, n + j] -= 1.0 / tau
    U[2 * n - 1, 2 * n - 1] = -1.0 / tau
    return U


@pytest.mark.parametrize("n", [2, 3, 5, 7])
@pytest.mark.parametrize(("name", "vel"), LAWS)
def test_matrices_are_the_papers(name, vel, n):
    dyn = error_dynamics(_chain(n), _law(name, vel))
    np.testing.assert_allclose(dyn.E, _paper_matrix(name, vel, n, K, KM, TAU), atol=1e-14)
    # inputs: -d2m/dt2 on delta_(n+1) (eqs. (24), (26)); -dm/dt on R_(n-1) without feed-forward
    F = np.zeros((dyn.size, 3))
    if vel == "approximate":
        F[-1, 2] = -1.0
    if name == "none":
        F[n - 2, 1] = -1.0  # Remark 2 prints +S; e_(n-1)' = u_(n-1) - z_n' holds -dm/dt
    np.testing.assert_array_equal(dyn.F, F)


def test_labels_and_record_columns():
    dyn = error_dynamics(_chain(4), _law("gamma2", "approximate"))
    assert dyn.labels == ("e1", "e2", "e3", "e4", "delta2", "delta3", "delta4", "delta5")
    np.testing.assert_array_equal(dyn.delta_columns, [1, 2, 3, 4])
    assert [dyn.labels[i] for i in dyn.order] == [
        "delta5",
        "e4",
        "delta4",
        "e3",
        "delta3",
        "e2",
        "delta2",
        "e1",
    ]
    assert error_dynamics(_chain(4), _law("gamma1", "approximate")).labels[-1] == "delta5"
    assert error_dynamics(_chain(4), _law("gamma2", "exact")).labels == ("e1", "e2", "e3", "e4")


FORMATIONS = [_chain(1), _chain(2), _chain(3, 1), _chain(5, 2), _chain(8, 3),
              Formation(np.array([3, 0, 3, -1, 2]), np.full((5, 2), 0.25) * [[1], [1], [1], [0], [1]])]  # fmt: skip


@pytest.mark.parametrize(
    "formation", FORMATIONS, ids=lambda f: f"n{f.n}-{'chain' if f.is_chain else 'tree'}"
)
@pytest.mark.parametrize(("name", "vel"), LAWS)
def test_error_coordinates_are_a_similarity_of_the_loop(name, vel, formation):
    """xi = T x + Tw w + h turns x' = A x + B w + f into xi' = E xi + F w exactly:
    E = T A T^-1, F = (T B - E Tw) + Tw shifted by one derivative, T f = E h."""
    law = _law(name, vel)
    loop = closed_loop(formation, law)
    dyn = error_dynamics(formation, law)
    assert dyn.T.shape == (loop.n_states, loop.n_states)
    Ti = np.linalg.inv(dyn.T)
    np.testing.assert_allclose(dyn.T @ loop.A @ Ti, dyn.E, atol=1e-12)
    M = dyn.T @ loop.B - dyn.E @ dyn.Tw
    M[:, 1] += dyn.Tw[:, 0]
    M[:, 2] += dyn.Tw[:, 1]
    np.testing.assert_allclose(M, dyn.F, atol=1e-12)
    assert not dyn.Tw[:, 2].any()  # xi never holds d2m/dt2, so no third derivative appears
    np.testing.assert_allclose(dyn.T @ loop.f, dyn.E @ dyn.h, atol=1e-12)  # offsets cancel


@pytest.mark.parametrize("formation", FORMATIONS, ids=lambda f: f"n{f.n}")
@pytest.mark.parametrize(("name", "vel"), LAWS)
def test_triangular_order(name, vel, formation):
    law = _law(name, vel)
    dyn = error_dynamics(formation, law)
    Eo = dyn.E[np.ix_(dyn.order, dyn.order)]
    assert np.array_equal(np.sort(dyn.order), np.arange(dyn.size))
    assert np.abs(np.triu(Eo, 1)).max(initial=0.0) == 0.0
    np.testing.assert_allclose(
        np.sort(np.diag(Eo)), np.sort(closed_form_eigenvalues(formation, law))
    )


@pytest.mark.parametrize(("name", "vel"), [("gamma1", "approximate"), ("gamma2", "approximate"),
                                           ("none", "approximate"), ("none", "exact"), ("gamma1", "exact")])  # fmt: skip
def test_error_dynamics_reproduce_simulated_errors_and_deltas(name, vel, lemniscate, chain5, z0):
    """Integrate xi' = E xi + F w(t) on its own and compare with the continuous engine's e and
    delta (which come from laws.control and the filters, not from these matrices)."""
    law = _law(name, vel, init="measured" if name == "gamma2" else "zero")
    t = np.linspace(0.0, 14.0, 281)
    traj = simulate_continuous(chain5, lemniscate, law, z0, t)
    dyn = error_dynamics(chain5, law)
    loop = closed_loop(chain5, law)
    jet0 = np.stack(lemniscate.jet(0.0), axis=0)
    xi0 = dyn.from_loop_state(loop.initial_state(z0, jet0[0], law), jet0)

    def rhs(s, y):
        w = np.stack(lemniscate.jet(s), axis=0)  # (3, 2)
        return (dyn.E @ y.reshape(-1, 2) + dyn.F @ w).ravel()

    sol = solve_ivp(
        rhs, (0.0, t[-1]), xi0.ravel(), t_eval=t, rtol=1e-11, atol=1e-13, method="DOP853"
    )
    xi = sol.y.T.reshape(t.size, -1, 2)
    errors, deltas = dyn.to_record(xi)
    scale = np.abs(traj.errors).max()
    np.testing.assert_allclose(errors, traj.errors, atol=2e-7 * scale)
    if vel == "approximate":
        np.testing.assert_allclose(
            deltas, traj.deltas, atol=2e-7 * np.nanmax(np.abs(traj.deltas)), equal_nan=True
        )
        assert np.nanmax(np.abs(traj.deltas[-50:])) > 1e-3  # the forcing keeps them alive
    else:
        assert deltas is None and traj.deltas is None
