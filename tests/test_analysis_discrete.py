"""The sampled-data loop: the linear recursion of formtrack.analysis.discrete against a plain
reference loop (laws.control + estimators.filter_step) and the sampled engine; the stability
limit dt < 2 / max(k, km) just above and just below; stability maps; sampled steady states."""

from __future__ import annotations

import importlib.util

import numpy as np
import pytest

from formtrack.analysis import (
    circle_amplitudes,
    discrete_loop,
    discrete_spectrum,
    max_stable_dt,
    max_stable_dt_bisection,
    sampled_circle_amplitudes,
    sampled_response,
    spectral_radius,
    spectral_radius_numerical,
    stability_map,
)
from formtrack.estimators import filter_step, initial_filter_state, velocity_estimate_errors
from formtrack.formation import Formation
from formtrack.geometry import row_norms
from formtrack.laws import Law, control
from formtrack.paths import Circle
from formtrack.scenario import load_scenario

K, KM, TAU = 1.7, 0.6, 0.3
LAWS = [(a, b) for a in ("gamma1", "gamma2", "none") for b in ("exact", "approximate")]
CIRCLE = Circle(center=np.array([2.1, -0.7]), radius=1.3, omega=0.37, phase=0.4)
HAS_SAMPLED_ENGINE = importlib.util.find_spec("formtrack.sim.sampled") is not None


def _law(name, vel, k=K, km=KM, tau=TAU, init="zero"):
    return Law(name, vel, k, km, tau if vel == "approximate" else None, init)


def _chain(n):
    return Formation.chain(np.random.default_rng(n).normal(scale=0.7, size=(n - 1, 2)))


def _z0(n):
    return np.random.default_rng(50 + n).normal(scale=1.5, size=(n, 2))


def reference_loop(formation, path, law, z0, dt, steps):
    """The sampled engine's semantics written out plainly: sample, filter, control, hold."""
    est = law.estimated_robots(formation)
    z = np.array(z0, dtype=float)
    eta = initial_filter_state(z[est], law.filter_init)
    eta_m = initial_filter_state(path.jet(0.0)[0], law.filter_init)
    tau = law.tau or 0.0
    zs, es, ds = [], [], []
    for k in range(steps + 1):
        m, dm, _ = path.jet(k * dt)
        phi_m, phi, v_robots = None, None, None
        if law.approximate:
            eta, phi_est = filter_step(eta, z[est], dt, tau)
            eta_m, phi_m = filter_step(eta_m, m, dt, tau)
            phi = np.full_like(z, np.nan)
            phi[est] = phi_est
            if law.name == "gamma2":
                v_robots = np.nan_to_num(phi)
        u = control(law, formation, z, m, phi_m if law.approximate else dm, v_robots)
        zs.append(z.copy())
        es.append(formation.errors(z, m))
        if law.approximate:
            ds.append(velocity_estimate_errors(formation, phi, phi_m, dm, est))
        z = z + dt * u
    return np.array(zs), np.array(es), (np.array(ds) if ds else None)


@pytest.mark.parametrize("init", ["zero", "measured"])
@pytest.mark.parametrize("n", [1, 3, 5])
@pytest.mark.parametrize(("name", "vel"), LAWS)
def test_recursion_is_the_reference_loop(name, vel, n, init):
    F, law, dt, steps = _chain(n), _law(name, vel, init=init), 0.05, 240
    z_ref, e_ref, d_ref = reference_loop(F, CIRCLE, law, _z0(n), dt, steps)
    x, errors, deltas = sampled_response(F, law, CIRCLE, _z0(n), dt, steps)
    np.testing.assert_allclose(x[:, :n], z_ref, atol=1e-11)
    np.testing.assert_allclose(errors, e_ref, atol=1e-11)
    if vel == "approximate":
        # the recursion's delta at t_k uses the state at t_k; the reference's estimate too
        np.testing.assert_allclose(deltas, d_ref, atol=1e-10, equal_nan=True)
    else:
        assert deltas is None and d_ref is None


@pytest.mark.parametrize("dt", [0.008, 0.3, 1.1])
@pytest.mark.parametrize(("name", "vel"), LAWS)
def test_discrete_spectrum_closed_form(name, vel, dt):
    F, law = _chain(5), _law(name, vel)
    Phi = discrete_loop(F, law, dt).Phi
    roots = np.concatenate(
        [np.full(m.multiplicity, m.value) for m in discrete_spectrum(F, law, dt)]
    )
    np.testing.assert_allclose(np.poly(Phi), np.poly(roots), atol=1e-10)
    want = {1 - K * dt, 1 - KM * dt} | ({TAU / (TAU + dt)} if vel == "approximate" else set())
    assert {round(m.value, 12) for m in discrete_spectrum(F, law, dt)} == {
        round(v, 12) for v in want
    }
    assert spectral_radius(F, law, dt) == pytest.approx(max(abs(v) for v in want))
    assert spectral_radius_numerical(F, law, dt) == pytest.approx(
        spectral_radius(F, law, dt), abs=2e-3
    )


@pytest.mark.parametrize(("k", "km"), [(K, KM), (KM, K), (2.4, 2.4)])
def test_max_stable_dt_closed_form_and_bisection(k, km):
    for n in (1, 2, 5):
        for name, vel in LAWS:
            F, law = _chain(n), _law(name, vel, k, km)
            want = 2.0 / (max(k, km) if n > 1 else km)
            assert max_stable_dt(F, law) == pytest.approx(want)
            assert max_stable_dt_bisection(F, law) == pytest.approx(want, rel=1e-3)


@pytest.mark.parametrize(("name", "vel", "k", "km", "tau"), [
    ("gamma1", "approximate", K, KM, TAU), ("gamma2", "approximate", K, KM, TAU),
    ("gamma2", "exact", K, KM, None), ("gamma1", "approximate", KM, K, 0.02),
    ("gamma2", "approximate", KM, K, 2.5), ("none", "exact", K, KM, None),
])  # fmt: skip
def test_reference_loop_diverges_just_above_and_converges_just_below(name, vel, k, km, tau, line):
    """dt = 0.99 and 1.01 times 2 / max(k, km): |1 - g dt| = 0.98 and 1.02 per sample."""
    F, law = _chain(5), _law(name, vel, k, km, tau)
    dt_max = max_stable_dt(F, law)
    steps = 2000
    size = {}
    for factor in (0.99, 1.01):
        _, e, _ = reference_loop(F, line, law, _z0(5), factor * dt_max, steps)
        # errors relative to the steady state (a line leaves none, except R_(n-1) of 'none')
        dev = np.linalg.norm((e - e[-1] if factor < 1 else e).reshape(e.shape[0], -1), axis=1)
        size[factor] = dev[-200:].max() / dev[0]
    assert size[0.99] < 1e-4
    assert size[1.01] > 1e4


def test_stability_map_matches_the_closed_form_boundary():
    F = _chain(4)
    law = _law("gamma2", "approximate")
    ks = np.linspace(0.2, 4.0, 12)
    dts = np.linspace(0.05, 3.0, 15)
    rho = stability_map(F, law, "k", ks, dts)
    limit = 2.0 / np.maximum(ks, KM)
    for a, kv in enumerate(ks):
        for b, dt in enumerate(dts):
            if abs(dt - limit[a]) > 0.02:
                assert (rho[a, b] < 1.0) == (dt < limit[a]), (kv, dt)
    taus = np.geomspace(0.005, 5.0, 9)
    rho_tau = stability_map(F, law, "tau", taus, dts)
    stable = dts < 2.0 / K
    assert np.all((rho_tau < 1.0) == stable[None, :])  # the filter never limits dt


def test_sampled_circle_amplitudes_against_the_reference_loop():
    F = _chain(5)
    for name, vel in [("gamma1", "approximate"), ("gamma2", "approximate"), ("gamma2", "exact")]:
        law = _law(name, vel)
        dt = 0.05
        steps = round(70.0 / dt)
        _, e, d = reference_loop(F, CIRCLE, law, _z0(5), dt, steps)
        late = slice(int(0.75 * steps), None)
        pred = sampled_circle_amplitudes(F, law, CIRCLE, dt)
        np.testing.assert_allclose(row_norms(e[late]).max(0), pred.errors, rtol=1e-6, atol=1e-12)
        np.testing.assert_allclose(row_norms(e[late]).min(0), pred.errors, rtol=1e-6, atol=1e-12)
        if d is not None:
            cols = ~np.isnan(pred.deltas)
            np.testing.assert_allclose(
                row_norms(d[late]).max(0)[cols], pred.deltas[cols], rtol=1e-6
            )


def test_sampled_amplitudes_converge_to_the_continuous_ones_at_first_order():
    F = _chain(5)
    for name, vel in [("gamma1", "approximate"), ("gamma2", "approximate")]:
        law = _law(name, vel)
        cont = circle_amplitudes(F, law, CIRCLE).errors
        gaps = [np.abs(sampled_circle_amplitudes(F, law, CIRCLE, dt).errors - cont).max()
                for dt in (0.02, 0.01, 0.005)]  # fmt: skip
        assert gaps[0] / gaps[1] == pytest.approx(2.0, rel=0.05)
        assert gaps[1] / gaps[2] == pytest.approx(2.0, rel=0.05)
    # exact velocities: zero in continuous time, O(dt) when sampled
    exact = [sampled_circle_amplitudes(F, _law("gamma1", "exact"), CIRCLE, dt).errors.max()
             for dt in (0.02, 0.01)]  # fmt: skip
    assert exact[0] / exact[1] == pytest.approx(2.0, rel=0.05)


def _scenario(name, vel, dt, t_final, path=None, k=K, km=KM, tau=TAU):
    n = 5
    ctrl = {"law": name, "velocities": vel, "k": k, "km": km}
    if vel == "approximate":
        ctrl["tau"] = tau
    return load_scenario({
        "robots": {"initial": _z0(n).tolist()},
        "formation": {"offsets": _chain(n).offsets[:-1].tolist()},
        "path": path or {"type": "circle", "center": [2.1, -0.7], "radius": 1.3, "omega": 0.37, "phase": 0.4},
        "control": ctrl,
        # beyond the limit only on request (issue 10): these tests watch the loop diverge
        "simulation": {"mode": "sampled", "t_final": t_final, "dt": dt, "allow_unstable": True},
    })  # fmt: skip


@pytest.mark.skipif(not HAS_SAMPLED_ENGINE, reason="formtrack.sim.sampled not there yet")
@pytest.mark.parametrize(("name", "vel"), [("gamma1", "approximate"), ("gamma2", "approximate"),
                                           ("gamma2", "exact"), ("none", "approximate")])  # fmt: skip
def test_recursion_is_the_sampled_engine(name, vel):
    from formtrack.sim import simulate

    dt = 0.05
    s = _scenario(name, vel, dt, 60.0)
    traj = simulate(s)
    steps = round(60.0 / dt)
    F, law = s.build_formation(), s.build_law()
    _, errors, deltas = sampled_response(F, law, s.build_path(), s.initial_positions(), dt, steps)
    np.testing.assert_allclose(traj.errors, errors, atol=1e-10)
    if deltas is not None:
        np.testing.assert_allclose(traj.deltas, deltas, atol=1e-10, equal_nan=True)
    late = traj.t >= 45.0
    pred = sampled_circle_amplitudes(F, law, s.build_path(), dt)
    np.testing.assert_allclose(
        row_norms(traj.errors[late]).max(0), pred.errors, rtol=1e-6, atol=1e-12
    )


@pytest.mark.skipif(not HAS_SAMPLED_ENGINE, reason="formtrack.sim.sampled not there yet")
def test_sampled_engine_just_above_and_below_the_limit():
    from formtrack.sim import simulate

    dt_max = 2.0 / K
    line = {"type": "line", "start": [0.3, -1.1], "velocity": [0.45, -0.25]}
    for factor, check in ((0.99, lambda r: r < 1e-4), (1.01, lambda r: r > 1e4)):
        dt = factor * dt_max
        s = _scenario("gamma2", "approximate", dt, round(2000 * dt, 9), path=line)
        traj = simulate(s)
        e = np.linalg.norm(traj.errors.reshape(traj.t.size, -1), axis=1)
        assert check(e[-200:].max() / e[0]), factor
