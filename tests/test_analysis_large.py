"""Large chains: the sparse forward substitution, the link recurrence and the sampled transfer
against dense solves; peaks, bounds and the report for chains far beyond the dense limit."""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
import yaml

import formtrack.analysis.bounds as bounds_module
import formtrack.analysis.errors as errors_module
import formtrack.analysis.frequency as frequency_module
from conftest import Ran
from formtrack.analysis import (
    analyze,
    chain_gains,
    characteristic_polynomial,
    characteristic_polynomial_factors,
    characteristic_polynomial_finite,
    circle_amplitudes,
    discrete_loop,
    error_dynamics,
    gamma2_link_gain,
    link_transfer,
    sampled_transfer,
    steady_state,
    ultimate_bounds,
)
from formtrack.analysis.bounds import impulse_l1_norms, link_power_l1
from formtrack.analysis.discrete import sampled_law
from formtrack.analysis.frequency import transfer
from formtrack.analysis.links import input_column
from formtrack.analysis.report import NUMERICAL_CHECK_MAX_STATES
from formtrack.analysis.string_stability import gamma2_link_peak
from formtrack.analysis.tree import ancestors, depths, level_order, top
from formtrack.errors import ScenarioError
from formtrack.formation import Formation
from formtrack.laws import Law
from formtrack.paths import Circle, Lemniscate, PolyHarmonic
from formtrack.scenario import load_scenario

K, KM, TAU = 1.7, 0.6, 0.3
LAWS = [(a, b) for a in ("gamma1", "gamma2", "none") for b in ("exact", "approximate")]
KEYS = {"eigenvalues", "hurwitz", "steady_state_amplitude", "delta_bound", "max_stable_dt"}
CIRCLE = Circle(center=np.array([2.1, -0.7]), radius=1.3, omega=0.37, phase=0.4)
PRESET = (
    Path(__file__).resolve().parents[1] / "src/formtrack/scenario/presets/fleet-10k-gamma2.yaml"
)


def _law(name, vel, k=K, km=KM, tau=TAU):
    return Law(name, vel, k, km, tau if vel == "approximate" else None)


def _chain(n, seed=0):
    return Formation.chain(np.random.default_rng(seed).normal(scale=0.7, size=(n - 1, 2)))


def _star(children):
    """A leader with many children: its triangular order has a wide band (SuperLU path)."""
    parents = np.r_[np.full(children, children), -1]
    return Formation(parents, np.r_[np.full((children, 2), 0.3), [[0.0, 0.0]]])


TREE = Formation(np.array([3, 0, 3, -1, 2, 4, 4]), np.r_[np.full((3, 2), 0.2), [[0, 0]], np.full((3, 2), -0.1)])  # fmt: skip
FORMATIONS = [_chain(1), _chain(2), _chain(5), _chain(40), TREE, _star(30)]
IDS = ["n1", "n2", "n5", "n40", "tree", "star30"]
SHIFTS = np.array([0.0, 0.37j, 1.9j, 23j, 0.8 + 0.5j])


def _rel(a, b):
    return np.abs(a - b).max() / max(np.abs(b).max(), 1e-300)


@pytest.mark.parametrize("formation", FORMATIONS, ids=IDS)
@pytest.mark.parametrize(("name", "vel"), LAWS)
def test_forward_substitution_is_the_dense_solve(name, vel, formation):
    law = _law(name, vel)
    dyn = error_dynamics(formation, law)
    E = dyn.E
    rhs = np.random.default_rng(3).normal(size=(dyn.size, SHIFTS.size)) + 0j
    got = dyn.resolvent(SHIFTS, rhs)
    want = np.stack(
        [np.linalg.solve(s * np.eye(dyn.size) - E, rhs[:, j]) for j, s in enumerate(SHIFTS)], 1
    )
    assert _rel(got, want) < 1e-10
    H = transfer(dyn, 1j * np.array([0.37, 4.0]))
    for j, w in enumerate([0.37, 4.0]):
        s = 1j * w
        b = dyn.F[:, 0] + s * dyn.F[:, 1] + s * s * dyn.F[:, 2]
        x = np.linalg.solve(s * np.eye(dyn.size) - E, b)
        np.testing.assert_allclose(H[:, j], x, rtol=0, atol=1e-10 * max(np.abs(x).max(), 1e-12))
    line = PolyHarmonic(
        np.zeros(2), np.array([0.45, -0.25]), np.zeros(0), np.zeros((0, 2), complex)
    )
    constant = steady_state(formation, law, line).constant
    np.testing.assert_allclose(
        constant, -np.linalg.solve(E, np.outer(dyn.F[:, 1], line.slope)), atol=1e-12
    )


def test_banded_and_sparse_solvers_are_both_used():
    assert error_dynamics(_chain(40), _law("gamma2", "approximate"))._band is not None
    assert error_dynamics(_star(30), _law("gamma2", "approximate"))._band is None


@pytest.mark.parametrize("formation", FORMATIONS, ids=IDS)
@pytest.mark.parametrize(("name", "vel"), LAWS)
@pytest.mark.parametrize("kind", ["path", "leader"])
def test_link_recurrence_is_the_dense_solve(name, vel, kind, formation):
    """e_i = L(s)^(d-1) e_a below the leader's children, for chains and trees: the responses,
    the ratios and their peaks equal those of (s I - E)^-1 b on the whole system."""
    law = _law(name, vel)
    w = np.geomspace(0.01, 80.0, 23)
    g = chain_gains(formation, law, w, kind)
    dyn = error_dynamics(formation, law)
    n = formation.n
    resp = np.empty((n, w.size), complex)
    for j, wj in enumerate(w):
        s = 1j * wj
        b = input_column(dyn, formation.leader, s, kind)
        resp[:, j] = np.linalg.solve(s * np.eye(dyn.size) - dyn.E, b)[:n]
    scale = np.abs(resp).max(axis=0, keepdims=True)
    np.testing.assert_allclose(g.responses, resp, rtol=0, atol=1e-10 * scale.max() + 1e-300)
    f = formation.followers
    parent = np.abs(resp[formation.parents[f]])
    ok = parent > 1e-9 * scale
    want = np.abs(resp[f]) / np.where(ok, parent, 1.0)
    np.testing.assert_allclose(g.ratios[f][ok], want[ok], rtol=1e-9)
    assert np.all(np.isnan(g.ratios[formation.leader]))
    dense_peaks = np.where(np.isnan(g.ratios), -np.inf, g.ratios).max(axis=1)
    np.testing.assert_array_equal(
        g.peaks(), np.where(np.isfinite(dense_peaks), dense_peaks, np.nan)
    )


def test_link_transfer_closed_forms():
    s = 1j * np.geomspace(0.01, 100, 11)
    np.testing.assert_allclose(link_transfer(_law("gamma1", "exact"), s), K / (s + K))
    np.testing.assert_allclose(link_transfer(_law("none", "approximate"), s), K / (s + K))
    np.testing.assert_array_equal(link_transfer(_law("gamma2", "exact"), s), 0.0)
    np.testing.assert_allclose(
        np.abs(link_transfer(_law("gamma2", "approximate"), s)),
        gamma2_link_gain(K, TAU, s.imag),
        rtol=1e-12,
    )


def test_ratios_stay_exact_where_the_responses_leave_the_float_range():
    """n = 6000 at gamma2's peak frequency: |T|^5998 = 1.141^5998 ~ 10^344 overflows, the
    ratio is |T| all the same."""
    w_peak, peak = gamma2_link_peak(K, TAU)
    F = Formation.chain(np.zeros((5999, 2)))
    g = chain_gains(F, _law("gamma2", "approximate"), [w_peak])
    assert not np.isfinite(g.responses[0, 0])
    np.testing.assert_allclose(g.ratios[: F.n - 2, 0], peak, rtol=1e-12)
    np.testing.assert_allclose(g.peaks()[: F.n - 2], peak, rtol=1e-12)


@pytest.mark.parametrize("n", [1, 2, 5, 40])
@pytest.mark.parametrize(("name", "vel"), LAWS)
@pytest.mark.parametrize("dt", [0.05, 0.3])
def test_sampled_transfer_is_the_loop_recursion(name, vel, n, dt):
    """H in error coordinates equals T (z I - Phi)^-1 Gamma jet + Tw jet of the sampled loop."""
    law = _law(name, vel)
    dloop = discrete_loop(_chain(n), law, dt)
    w = np.array([0.37, 2.3])
    got = sampled_transfer(error_dynamics(_chain(n), sampled_law(law, dt)), dt, w)
    out = dloop.outputs
    for j, wj in enumerate(w):
        z = np.exp(1j * wj * dt)
        jet = np.array([1.0, 1j * wj, -wj * wj])
        x = np.linalg.solve(z * np.eye(dloop.n_states) - dloop.Phi, dloop.Gamma @ jet)
        want = out.T @ x + out.Tw @ jet
        # the loop route subtracts O(1) terms to get the O(dt) exact-law errors: its own
        # rounding (~1e-13 of the states) sets the tolerance
        scale = max(np.abs(x).max(), np.abs(want).max())
        np.testing.assert_allclose(got[:, j], want, rtol=0, atol=1e-11 * scale)


def _brute_peaks(st, samples=400_001):
    t = np.linspace(0.0, st.period(), samples, endpoint=False)
    best = np.zeros(st.amplitudes.shape[1])
    for chunk in np.array_split(t, 40):
        best = np.maximum(best, np.linalg.norm(st.at(chunk), axis=-1).max(axis=0))
    return best


@pytest.mark.parametrize(("name", "vel"), [("gamma1", "approximate"), ("gamma2", "approximate"),
                                           ("none", "approximate")])  # fmt: skip
def test_peaks_of_several_harmonics_sampled_and_polished(name, vel, monkeypatch):
    """A lemniscate (w, 2w) and a circle on a line (a constant plus one harmonic): the peaks
    equal a 400001-sample search; with few samples (a large chain's budget) the Newton polish
    still finds them."""
    F = _chain(5)
    law = _law(name, vel)
    circle_on_line = PolyHarmonic(
        np.zeros(2), np.array([0.45, -0.25]), np.array([0.37]),
        np.array([[1.3, -1.3j]]) * np.exp(0.4j),
    )  # fmt: skip
    for path in (Lemniscate(np.array([-0.5, 1.2]), 1.6, 0.29).harmonics(), circle_on_line):
        st = steady_state(F, law, path)
        brute = _brute_peaks(st)
        assert np.all(brute > 0)
        sizes = st._sampled_peaks(st.period(), 4096)
        np.testing.assert_allclose(sizes, brute, rtol=1e-9)
        monkeypatch.setattr(frequency_module, "PEAK_BUDGET", 1)  # the fewest samples allowed
        few = st._sampled_peaks(st.period(), 4096)
        monkeypatch.undo()
        np.testing.assert_allclose(few, brute, rtol=1e-9)


def test_single_harmonic_peak_is_the_ellipse_radius():
    """No constant and one harmonic: max ||Re(X e^{i theta})|| is the largest singular value of
    [Re X, Im X], here for an ellipse (not a circle) and for values near the float limit."""
    X = np.array([[1.3 + 0.2j, -0.4 + 0.9j], [0.0 + 1.0j, 2.0 + 0.0j], [3e200 + 1e200j, 1e200j]])
    theta = np.linspace(0, 2 * np.pi, 200001)
    for x in X[:2]:
        brute = np.hypot(*np.real(x[:, None] * np.exp(1j * theta))).max()
        assert frequency_module._ellipse_radius(x[None])[0] == pytest.approx(brute, rel=1e-9)
    big = frequency_module._ellipse_radius(X[2:])[0]
    assert np.isfinite(big)
    assert big == pytest.approx(1e200 * frequency_module._ellipse_radius(X[2:] / 1e200)[0])


def test_link_l1_norm_closed_form():
    """J = 1: t(t) = e^{-t/tau} / (tau (1 - tau k)) - tau k^2 / (1 - tau k) e^{-k t} changes sign
    once, at t0 = 2 ln(1 / (tau k)) / (1/tau - k), so ||t||_1 = 2 F(t0) - T(0), F its integral."""
    for k, tau in ((K, TAU), (1.0, 0.05), (1.7, 2.5)):
        t0 = 2.0 * np.log(1.0 / (tau * k)) / (1.0 / tau - k)
        F0 = ((1 - np.exp(-t0 / tau)) - tau * k * (1 - np.exp(-k * t0))) / (1 - tau * k)
        law = _law("gamma2", "approximate", k=k, tau=tau)
        assert link_power_l1(law, 1) == pytest.approx(2 * F0 - 1, rel=1e-6)
        # Young: ||l^{*j}||_1 >= max |T^j| = peak^j, and the per-link rate decreases with j
        peak = gamma2_link_peak(k, tau)[1]
        rates = [link_power_l1(law, j) ** (1.0 / j) for j in (1, 4, 16)]
        assert all(r >= peak * (1 - 1e-9) for r in rates)
        assert rates[0] > rates[1] > rates[2]
    assert link_power_l1(_law("gamma1", "approximate"), 7) == 1.0
    assert link_power_l1(_law("gamma2", "exact"), 7) == 0.0


@pytest.mark.parametrize(("name", "vel"), [("gamma1", "approximate"), ("gamma2", "approximate"),
                                           ("none", "exact"), ("none", "approximate")])  # fmt: skip
def test_ultimate_bounds_beyond_the_exact_limit(name, vel, monkeypatch):
    """With the exact limit lowered to 24 states a 30-robot chain takes the large-chain route:
    the top block is exact, deeper robots get bounds no smaller than the exact L1 norms, equal
    to them for positive lags (gamma1, dm/dt without feed-forward)."""
    F, law = _chain(30), _law(name, vel)
    exact = ultimate_bounds(F, law, 0.5, 0.21)
    monkeypatch.setattr(bounds_module, "L1_EXACT_MAX_STATES", 24)
    big = ultimate_bounds(F, law, 0.5, 0.21)
    D = 9  # the top block holds depths <= D + 1 = 10: 2 * 11 + 1 <= 24 states
    depth = depths(F)
    near = depth <= D
    np.testing.assert_allclose(big.errors[near], exact.errors[near], rtol=1e-12)
    assert np.all(big.errors >= exact.errors * (1 - 1e-6))
    if name == "gamma1" or (name, vel) == ("none", "exact"):
        np.testing.assert_allclose(big.errors, exact.errors, rtol=1e-6)
    if exact.deltas is not None:
        cols = ~np.isnan(exact.deltas)
        np.testing.assert_array_equal(cols, ~np.isnan(big.deltas))
        assert np.all(big.deltas[cols] >= exact.deltas[cols] * (1 - 1e-6))
        assert big.deltas[-1] == pytest.approx(TAU * 0.21, rel=1e-6)


def test_exact_l1_norms_in_the_triangular_order_are_the_dense_ones():
    """impulse_l1_norms steps the permuted (triangular) E; the norms of gamma1's followers are
    the DC gains tau A / k of positive lags (closed form)."""
    F, law = _chain(6), _law("gamma1", "approximate")
    l1 = impulse_l1_norms(error_dynamics(F, law), F, law)
    np.testing.assert_allclose(l1[:5, 1], TAU / K, rtol=1e-6)
    assert l1[5, 1] == pytest.approx(TAU / KM, rel=1e-6)
    np.testing.assert_array_equal(l1[:, 0], 0.0)


def test_tree_helpers_against_plain_loops():
    rng = np.random.default_rng(7)
    n = 60
    parents = np.r_[[rng.integers(i + 1, n) for i in range(n - 1)], -1]
    F = Formation(parents, np.r_[np.zeros((n - 1, 2)) + 0.1, [[0.0, 0.0]]])
    d = depths(F)
    for i in range(n):
        j, count = i, 0
        while parents[j] >= 0:
            j, count = parents[j], count + 1
        assert d[i] == count
    np.testing.assert_array_equal(level_order(F), np.concatenate(F.levels))
    steps = rng.integers(0, d + 1)
    anc = ancestors(F, steps)
    for i in range(n):
        j = i
        for _ in range(steps[i]):
            j = parents[j]
        assert anc[i] == j
    sub, rows = top(F, 2)
    np.testing.assert_array_equal(rows, np.flatnonzero(d <= 2))
    assert sub.n == rows.size and np.all(depths(sub) == d[rows])
    with pytest.raises(ValueError, match="steps must be >= 0"):
        ancestors(F, -1)


def test_characteristic_polynomial_is_expanded_only_while_representable():
    """Factors always; coefficients only while all are normal floats: gamma2 with tau = 0.05 and
    300 robots overflows (l + 20)^300, tiny gains underflow the constant term."""
    F = Formation.chain(np.zeros((299, 2)))
    law = Law("gamma2", "approximate", 1.0, 1.0, 0.05)
    assert characteristic_polynomial_factors(F, law) == ((-1.0, 300), (-20.0, 300))
    assert characteristic_polynomial_factors(F, law, planar=True) == ((-1.0, 600), (-20.0, 600))
    assert characteristic_polynomial_finite(F, law) is None
    with np.errstate(over="ignore", invalid="ignore"):
        assert not np.all(np.isfinite(characteristic_polynomial(F, law)))
    tiny = Law("gamma1", "exact", 1e-3, 1e-3)
    F200 = Formation.chain(np.zeros((199, 2)))
    assert characteristic_polynomial_finite(F200, tiny) is None
    assert np.any(characteristic_polynomial(F200, tiny) == 0.0)  # 1e-600 underflows
    small = _chain(5)
    for name, vel in LAWS:
        law5 = _law(name, vel)
        np.testing.assert_array_equal(
            characteristic_polynomial_finite(small, law5), characteristic_polynomial(small, law5)
        )


def test_bad_input_messages(monkeypatch):
    dyn = error_dynamics(_chain(4), _law("gamma2", "approximate"))
    with pytest.raises(ValueError, match=r"rhs must be \(8,\) or \(8, 2\), got \(3,\)"):
        dyn.resolvent([0.1j, 0.2j], np.zeros(3))
    with pytest.raises(ValueError, match="excitation must be 'auto', 'path' or 'leader', got 'x'"):
        chain_gains(_chain(4), _law("gamma1", "exact"), [0.3], "x")  # type: ignore[arg-type]
    monkeypatch.setattr(errors_module, "DENSE_VIEW_MAX_ENTRIES", 10)
    with pytest.raises(ValueError, match="a dense E of 8 x 8 entries is too large; use E_sparse"):
        dyn.E  # noqa: B018
    monkeypatch.undo()
    monkeypatch.setattr(bounds_module, "L1_EXACT_MAX_STATES", 20)
    with pytest.raises(ValueError, match="ultimate bounds of a formation with 31 robots within 3"):
        ultimate_bounds(_star(30), _law("gamma2", "approximate"), 0.5, 0.2)


def _fleet(n: int, **control) -> dict:
    d = yaml.safe_load(PRESET.read_text())
    d["robots"]["count"] = n
    d["robots"]["layout"]["origin"] = [0.0, 0.0]
    d["control"].update(control)
    return d


def test_a_large_chain_gives_plain_json_with_the_dense_checks_skipped():
    """2000 robots, gamma2-approximate (4000 states): every contract key, finite JSON, the
    dense cross-checks null and said to be skipped; amplitudes down the chain grow by |T(i w)|
    per link, and the overflow report is empty."""
    d = _fleet(2000, k=K, km=KM, tau=TAU)
    out = analyze(load_scenario(d))
    text = json.dumps(out, allow_nan=False)
    back = json.loads(text)
    assert set(back) >= KEYS
    assert out["error_state_count"] == 4000 > NUMERICAL_CHECK_MAX_STATES
    assert "skipped above 400 states" in out["numerical_checks"]
    assert out["eigenvalues_numerical"] is None and out["max_stable_dt_bisection"] is None
    assert out["hurwitz"] is True and out["hurwitz_numerical"] is None
    ev = np.array(out["eigenvalues"])
    assert ev.shape == (4000, 2)
    assert np.sum(ev[:, 0] == -K) == 1999 and np.sum(ev[:, 0] == -1 / TAU) == 2000
    assert out["characteristic_polynomial"] is None
    assert out["characteristic_polynomial_factors"] == [[-KM, 1], [-K, 1999], [-1 / TAU, 2000]]
    assert out["max_stable_dt"] == pytest.approx(2 / K)
    assert out["overflow"] is None
    amp = np.array(out["steady_state_amplitude"])
    w = float(d["path"]["omega"])
    np.testing.assert_allclose(amp[:-2] / amp[1:-1], gamma2_link_gain(K, TAU, w), rtol=1e-9)
    np.testing.assert_allclose(out["steady_state_peak"]["errors"], amp, rtol=1e-9)
    ratios = out["string_stability"]["ratios_at_path_frequency"]
    np.testing.assert_allclose(ratios[:-2], gamma2_link_gain(K, TAU, w), rtol=1e-12)
    peak = gamma2_link_peak(K, TAU)[1]
    follower_peak = out["string_stability"]["follower_peak"]
    assert peak * (1 - 1e-3) < follower_peak <= peak  # on the 400-point grid
    # the circle is one of the paths the ultimate bounds cover
    assert np.all(np.array(out["ultimate_bound"]["errors"]) >= amp * (1 - 1e-9))


def test_errors_beyond_the_float_range_are_null_and_reported():
    """6000 robots on a circle at gamma2's peak frequency: |T|^5998 ~ 10^344 overflows. The
    robots near the leader keep their amplitudes, the others are null, overflow names them."""
    w_peak, peak = gamma2_link_peak(K, TAU)
    d = _fleet(6000, k=K, km=KM, tau=TAU)
    d["path"]["omega"] = w_peak
    s = load_scenario(d)
    out = analyze(s)
    json.dumps(out, allow_nan=False)
    assert "steady_state_amplitude" in out["overflow"]["keys"]
    amp = out["steady_state_amplitude"]
    assert amp[0] is None and amp[-1] is not None
    finite = np.array([a for a in amp if a is not None])
    assert finite.size < 6000
    np.testing.assert_allclose(finite[:-2] / finite[1:-1], peak, rtol=1e-9)
    direct = circle_amplitudes(s.build_formation(), s.build_law(), s.build_path()).errors
    np.testing.assert_allclose(finite, direct[-finite.size :], rtol=1e-12)


def test_cli_on_a_300_robot_chain(tmp_path: Path, formtrack_main: Callable[..., Ran]) -> None:
    # in this process: test_analysis_cli runs ``formtrack analyze --json`` as a console process
    f = tmp_path / "fleet300.yaml"
    f.write_text(yaml.safe_dump(_fleet(300)))
    proc = formtrack_main("analyze", str(f), "--json")
    assert proc.returncode == 0, proc.stderr
    out = json.loads(proc.stdout)
    assert set(out) >= KEYS and out["n_robots"] == 300
    assert len(out["eigenvalues"]) == 600 and len(out["steady_state_amplitude"]) == 300
    assert out["characteristic_polynomial"] is None  # (l + 20)^300 leaves the float range
    assert "skipped" in out["numerical_checks"]


def test_figures_of_a_large_chain_draw_a_handful_of_robots(tmp_path: Path) -> None:
    pytest.importorskip("matplotlib")
    from formtrack.plotting.analysis import figure_bode, write_analysis_plots
    from formtrack.plotting.figures import SHOWN_OF_MANY

    s = load_scenario(_fleet(2000))
    fig = figure_bode(s.build_formation(), s.build_law(), 0.2)
    mag = fig.axes[0]
    drawn = [ln for ln in mag.get_lines() if np.asarray(ln.get_xdata()).size > 2]
    # e of each robot drawn, delta of each but R1 (nobody follows it), and delta_(n+1)
    assert len(drawn) == SHOWN_OF_MANY + (SHOWN_OF_MANY - 1) + 1
    assert any("of 2000 robots" in t.get_text() for t in mag.get_legend().get_texts())
    written = write_analysis_plots(s, tmp_path)
    assert sorted(p.name for p in written) == [
        "bode.png", "stability_map.png", "string_stability.png",
    ]  # fmt: skip


def test_a_path_beyond_the_float_range_is_refused_before_the_analysis():
    """m = (e^t, 0.2 t) over 800 s: sup ||dm/dt|| = e^800 is inf in floats. Since issue 10
    every path is checked over [0, t_final] when the scenario is validated, so this is one
    line naming the quantity, the time and the value (it used to give nulls under overflow)."""
    base = load_scenario("paper-fig5b").to_dict()
    base["path"] = {"type": "expression", "x": "exp(t)", "y": "0.2*t"}
    base["simulation"]["t_final"] = 800
    with pytest.raises(ScenarioError, match=r"path \(expression\) over \[0, 800\] s: \|x\(t\)\|"):
        load_scenario(base)
    base["simulation"]["t_final"] = 20  # e^20 = 4.9e8 m: within the bound
    out = analyze(load_scenario(base))
    json.dumps(out, allow_nan=False)
    assert out["overflow"] is None and out["path"]["speed_max"] == pytest.approx(np.exp(20))
    assert out["hurwitz"] is True and out["max_stable_dt"] == pytest.approx(2.0)
