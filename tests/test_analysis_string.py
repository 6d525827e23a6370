"""String stability: error ratios down the chain, closed forms and simulations."""

from __future__ import annotations

import numpy as np
import pytest

from formtrack.analysis import chain_gains, circle_amplitudes, gamma2_link_gain
from formtrack.analysis.string_stability import gamma2_link_peak
from formtrack.formation import Formation
from formtrack.geometry import row_norms
from formtrack.laws import Law
from formtrack.paths import Circle
from formtrack.sim import simulate_continuous, simulate_exact

K, KM, TAU = 1.7, 0.6, 0.3
W = np.geomspace(1e-3, 1e3, 301)


def _law(name, vel, k=K, km=KM, tau=TAU):
    return Law(name, vel, k, km, tau if vel == "approximate" else None)


def _chain(n):
    return Formation.chain(np.random.default_rng(n).normal(size=(n - 1, 2)))


@pytest.mark.parametrize("n", [3, 5, 8])
def test_follower_links_closed_forms(n):
    F = _chain(n)
    s = 1j * W
    inner = np.arange(n - 2)  # followers whose parent is a follower
    lag = np.abs(K / (s + K))
    for name, vel, want in [
        ("gamma1", "exact", lag),
        ("gamma1", "approximate", lag),
        ("none", "exact", lag),
        ("none", "approximate", lag),
        ("gamma2", "approximate", gamma2_link_gain(K, TAU, W)),
    ]:
        g = chain_gains(F, _law(name, vel), W)
        for i in inner:
            np.testing.assert_allclose(g.ratios[i], want, rtol=1e-8, err_msg=f"{name} {vel}")
        assert np.all(np.isnan(g.ratios[n - 1]))  # the leader has no parent
    # the excitation does not matter for the follower links
    for name in ("gamma1", "gamma2"):
        a = chain_gains(F, _law(name, "approximate"), W, "path").ratios[inner]
        b = chain_gains(F, _law(name, "approximate"), W, "leader").ratios[inner]
        np.testing.assert_allclose(a, b, rtol=1e-7)
    # exact gamma2: the followers' errors are decoupled (eq. (10)); a leader disturbance
    # reaches R_(n-1) only: e_(n-1) = -d / (s + k), e_n = d / (s + km)
    g = chain_gains(F, _law("gamma2", "exact"), W)
    assert g.excitation == "leader"
    np.testing.assert_allclose(g.responses[: n - 2], 0.0, atol=1e-15)
    np.testing.assert_allclose(g.ratios[n - 2], np.abs((s + KM) / (s + K)), rtol=1e-10)


def test_gamma2_link_exceeds_one_below_sqrt_2k_over_tau():
    w_cross = np.sqrt(2 * K / TAU)
    assert np.all(gamma2_link_gain(K, TAU, W[0.999 * w_cross > W]) > 1.0)
    assert np.all(gamma2_link_gain(K, TAU, W[1.001 * w_cross < W]) < 1.0)
    w_peak, peak = gamma2_link_peak(K, TAU)
    dense = np.linspace(0.01, 20.0, 400001)
    g = gamma2_link_gain(K, TAU, dense)
    assert w_peak == pytest.approx(dense[np.argmax(g)], abs=1e-4)
    assert peak == pytest.approx(g.max(), rel=1e-10)
    assert peak > 1.0
    g2 = chain_gains(_chain(4), _law("gamma2", "approximate"), [w_peak])
    assert g2.peaks()[0] == pytest.approx(peak, rel=1e-10)


def test_leader_links():
    """The link R_(n-1) <- R_n on the path: km / (s + k) for gamma1, and for gamma2
    (km (tau s + 1) + s) / ((tau s + 1)(s + k))."""
    s = 1j * W
    F = _chain(4)
    g1 = chain_gains(F, _law("gamma1", "approximate"), W)
    np.testing.assert_allclose(g1.ratios[2], np.abs(KM / (s + K)), rtol=1e-9)
    g2 = chain_gains(F, _law("gamma2", "approximate"), W)
    np.testing.assert_allclose(
        g2.ratios[2], np.abs((KM * (TAU * s + 1) + s) / ((TAU * s + 1) * (s + K))), rtol=1e-9
    )


@pytest.mark.parametrize("n", [4, 8])
def test_simulated_errors_grow_down_the_chain_for_gamma2_and_shrink_for_gamma1(n):
    """On a circle, consecutive followers' steady amplitudes are in the predicted ratio:
    |T(i w)| > 1 for gamma2 (R_1 worst, as the paper observes), k / |i w + k| < 1 for gamma1."""
    F = _chain(n)
    circle = Circle(np.array([0.4, -0.2]), 1.3, 0.37)
    z0 = np.random.default_rng(n).normal(size=(n, 2))
    t = np.linspace(50.0, 50.0 + 2 * np.pi / 0.37, 200)
    amps = {}
    for name in ("gamma1", "gamma2"):
        law = _law(name, "approximate")
        e = row_norms(simulate_exact(F, circle, law, z0, t, integrals=False).errors).max(0)
        ratio = e[:-2] / e[1:-1]
        want = chain_gains(F, law, [0.37]).ratios[: n - 2, 0]
        np.testing.assert_allclose(ratio, want, rtol=1e-6)
        amps[name] = e
        np.testing.assert_allclose(e, circle_amplitudes(F, law, circle).errors, rtol=1e-6)
    assert np.all(np.diff(amps["gamma2"][:-1]) < 0)  # R_1 > R_2 > ... > R_(n-1)
    assert np.all(np.diff(amps["gamma1"][:-1]) > 0)  # R_1 < R_2 < ... < R_(n-1)
    assert np.all(amps["gamma2"][:-1] > amps["gamma1"][:-1])


def test_string_growth_in_the_continuous_engine(chain5, z0):
    """The same growth with the integrated loop (laws.control, filters), at a frequency where
    |T| is large (w near the peak of gamma2's link gain)."""
    w_peak, peak = gamma2_link_peak(K, TAU)
    circle = Circle(np.array([0.0, 0.0]), 0.5, w_peak)
    t = np.linspace(0.0, 60.0, 3001)
    law = _law("gamma2", "approximate")
    traj = simulate_continuous(chain5, circle, law, z0, t)
    e = row_norms(traj.errors)[t >= 45.0].max(0)
    np.testing.assert_allclose(e[:3] / e[1:4], peak, rtol=1e-5)
    assert e[0] / e[3] == pytest.approx(peak**3, rel=1e-5)
