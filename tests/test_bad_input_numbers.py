"""Results that must never look good when they are not (issue 10, items 1 and 2).

Non-finite runs stop with one line naming the time, the robot and the cause; metrics never
skip a NaN that is not a by-design delta; gains, rates, sizes and sampled periods are bounded
where physics gives a bound; paths are validated over [0, t_final] before a run; path
expressions are bounded in size and exponent towers; the adaptive solver has a budget.
"""

from __future__ import annotations

import copy
import math
from typing import Any

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from formtrack import analysis
from formtrack._types import Trajectory
from formtrack.cli import main
from formtrack.errors import (
    ExpressionError,
    FormtrackError,
    NonFiniteError,
    ScenarioError,
    SolverBudgetError,
)
from formtrack.formation import Formation
from formtrack.geometry import fleet_norm, unused_rows
from formtrack.laws import Law
from formtrack.metrics import compute_metrics
from formtrack.paths import Circle, Formula, Lemniscate, Line, Waypoints
from formtrack.paths.check import MAX_PATH_VALUE, path_problem
from formtrack.paths.expression import MAX_NODES, MAX_TOWER, parse_expression
from formtrack.scenario import parse_scenario
from formtrack.scenario.checks import max_stable_dt
from formtrack.sim import simulate
from formtrack.sim.compiled import engine as compiled
from formtrack.sim.continuous import simulate_continuous
from formtrack.sim.exact import simulate_exact
from formtrack.sim.sampled import simulate_sampled

OFFSETS = np.array([[0.5, -0.3], [-0.4, 0.7]])
Z0 = np.array([[1.9, -2.2], [-1.3, 0.4], [2.6, 1.7]])
CIRCLE = Circle(np.array([0.3, -0.2]), 1.4, 0.35)

BASE: dict[str, Any] = {
    "robots": {"model": "point", "initial": Z0.tolist()},
    "formation": {"offsets": OFFSETS.tolist()},
    "path": {"type": "circle", "center": [0.3, -0.2], "radius": 1.4, "omega": 0.35},
    "control": {"law": "gamma1", "k": 1.3, "km": 0.7},
    "simulation": {"t_final": 6.0},
}


def _scenario(**sections: dict[str, Any]) -> dict[str, Any]:
    d = copy.deepcopy(BASE)
    for key, value in sections.items():
        d[key] = {**d.get(key, {}), **value} if key != "path" else value
    return d


def _formation() -> Formation:
    return Formation.chain(OFFSETS)


# --- scenario bounds: refused up front with the limit ---------------------------------------

BOUNDS = [
    ({"control": {"k": 1e308}}, "control.k must be <= 1000000000, got 1e+308"),
    ({"control": {"km": 2e9}}, "control.km must be <= 1000000000"),
    ({"control": {"velocities": "approximate", "tau": 1e20}}, "control.tau must be <= 1000000000"),
    ({"control": {"velocities": "approximate", "tau": 1e-12}}, "control.tau must be >= 1e-09 s"),
    ({"simulation": {"t_final": 1e12}}, "simulation.t_final must be <= 1000000000"),
    (
        {"robots": {"model": "point", "count": 10**12, "layout": {"spacing": [1.0, 0.0]}},
         "formation": {"repeat": [-0.5, 0.0]}},
        "robots.count must be <= 2000000, got 1000000000000",
    ),
    (
        {"simulation": {"mode": "sampled", "t_final": 40.0, "dt": 2.5}},
        r"simulation.dt must be < 2 / max(control.k, control.km) = 1.53846 s",
    ),
    (
        {"control": {"k": 0.4, "km": 3.1}, "simulation": {"mode": "sampled", "t_final": 4.0,
                                                          "dt": 1.0}},
        "= 0.645161 s (the largest stable sampling period, as formtrack analyze predicts)",
    ),
    (
        {"simulation": {"mode": "sampled", "t_final": 1e5, "dt": 1e-4}},
        "simulation.dt gives 1e+09 samples over t_final 100000 s; at most 1e+08",
    ),
]  # fmt: skip


SIZES = [
    ({"robots": {"model": "point", "initial": [[0.0, 0.0], [1e300, 1.0], [2.0, 2.0]]}},
     "robots.initial[1] must lie within 1e+09 m of the origin, got [1e+300, 1]"),
    ({"robots": {"model": "point", "count": 3, "layout": {"spacing": [1e308, 0.0]}},
      "formation": {"repeat": [-0.5, 0.0]}},
     "robots.layout: R3 must lie within 1e+09 m of the origin, got [inf, 0]"),
    ({"formation": {"offsets": [[1e308, 0.0], [1e308, 0.0]]}},
     "formation.offsets must keep every robot within 1e+09 m of the leader"),
    ({"robots": {"model": "point", "count": 3000, "layout": {"spacing": [0.5, 0.0]}},
      "formation": {"repeat": [-4e5, 3e5]}},
     "formation.repeat must keep every robot within 1e+09 m of the leader (the sum of the "
     "offsets down the chain), got 1.2e+09 m"),
]  # fmt: skip


@pytest.mark.filterwarnings("error")
@pytest.mark.parametrize(("sections", "message"), SIZES)
def test_positions_and_formations_are_bounded(sections: dict[str, Any], message: str) -> None:
    d = copy.deepcopy(BASE)
    d.update(copy.deepcopy(sections))
    with pytest.raises(ScenarioError) as info:
        parse_scenario(d)
    assert message in str(info.value)


@pytest.mark.parametrize(("sections", "message"), BOUNDS)
def test_bounds_are_refused_with_the_limit(sections: dict[str, Any], message: str) -> None:
    d = copy.deepcopy(BASE)
    for key, value in sections.items():
        d[key] = value if key in ("robots", "formation") else {**d.get(key, {}), **value}
    if "robots" in sections:
        d["robots"].pop("initial", None)
    with pytest.raises(ScenarioError) as info:
        parse_scenario(d, "s.yaml")
    text = str(info.value)
    assert "\n" not in text
    assert message in text


def test_one_robot_limit_is_2_over_km() -> None:
    d = _scenario(simulation={"mode": "sampled", "t_final": 4.0, "dt": 0.5})
    d["robots"]["initial"] = [[0.2, 0.1]]
    d["formation"] = {"offsets": []}
    d["control"] = {"k": 9.0, "km": 3.1}  # k does not act on a lone leader
    assert max_stable_dt(parse_scenario(d)) == pytest.approx(2 / 3.1)
    d["simulation"]["dt"] = 0.8
    with pytest.raises(ScenarioError, match=r"2 / control.km = 0.645161 s"):
        parse_scenario(d)


def test_allow_unstable_runs_and_is_written_only_when_set() -> None:
    stable = parse_scenario(_scenario(simulation={"mode": "sampled", "t_final": 4.0, "dt": 0.5}))
    assert "allow_unstable" not in stable.to_yaml()  # ordinary scenario files unchanged
    d = _scenario(
        simulation={"mode": "sampled", "t_final": 40.0, "dt": 2.5, "allow_unstable": True}
    )
    s = parse_scenario(d)
    again = parse_scenario(s.to_dict())  # round trip keeps the explicit request
    assert again.simulation.allow_unstable
    assert "allow_unstable: true" in s.to_yaml()


@given(
    k=st.floats(1e-9, 1e9),
    km=st.floats(1e-9, 1e9),
    n=st.integers(1, 6),
)
def test_the_scenario_limit_is_the_analysis_limit(k: float, km: float, n: int) -> None:
    d = _scenario()
    d["robots"]["initial"] = [[float(i), 0.5 * i] for i in range(n)]
    d["formation"] = {"offsets": [[-0.5, 0.1]] * (n - 1)}
    d["control"] = {"k": k, "km": km}
    s = parse_scenario(d)
    assert max_stable_dt(s) == analysis.max_stable_dt(s.build_formation(), s.build_law())


# --- engines: the first non-finite state is one line with time, robot and cause --------------


def test_sampled_unstable_run_names_time_robot_and_the_stable_limit() -> None:
    law = Law("gamma1", "exact", 1.3, 0.7)
    with np.errstate(over="ignore", invalid="ignore"), pytest.raises(NonFiniteError) as info:
        simulate_sampled(_formation(), CIRCLE, law, Z0, 3800.0, 1.9)
    text = str(info.value)
    assert "\n" not in text
    assert "of R1 is not finite at t = " in text
    assert (
        "simulation.dt = 1.9 s is at or beyond the largest stable sampling period, 1.53846 s"
        in (text)
    )


def test_sampled_path_not_finite_names_the_path() -> None:
    law = Law("gamma1", "exact", 1.3, 0.7)
    path = Formula.parse("1/(t - 1)", "0.5")  # a pole the sample at t = 1 s hits exactly
    with (
        np.errstate(all="ignore"),
        pytest.raises(
            NonFiniteError, match=r"at t = 1\.25 s .*the path is not usable: \|d2x/dt2\| reaches"
        ),
    ):
        simulate_sampled(_formation(), path, law, Z0, 3.0, 0.25)


@pytest.mark.parametrize("engine", ["continuous", "exact"])
def test_huge_gains_overflow_is_named(engine: str) -> None:
    law = Law("gamma1", "exact", 1e308, 0.7)
    t = np.linspace(0.0, 2.0, 21)
    with (
        np.errstate(all="ignore"),
        pytest.raises(
            NonFiniteError, match=r"R\d is not finite at t = .*gains too large \(k = 1e\+308"
        ),
    ):
        if engine == "continuous":
            simulate_continuous(_formation(), CIRCLE, law, Z0, t)
        else:
            simulate_exact(_formation(), CIRCLE, law, Z0, t)


def test_front_door_has_no_numpy_warnings(recwarn: pytest.WarningsRecorder) -> None:
    d = _scenario(
        simulation={"mode": "sampled", "t_final": 3800.0, "dt": 1.9, "allow_unstable": True,
                    "engine": "reference"},
    )  # fmt: skip
    with pytest.raises(NonFiniteError, match=r"1\.53846 s"):
        simulate(parse_scenario(d))
    assert not [w for w in recwarn if issubclass(w.category, RuntimeWarning)]


@pytest.mark.skipif(not compiled.available(), reason="numba is not installed")
@pytest.mark.parametrize(("record", "when"), [(True, "at t = "), (False, "by t = 3800 s")])
def test_compiled_engine_checks_its_results(record: bool, when: str) -> None:
    d = _scenario(
        simulation={"mode": "sampled", "t_final": 3800.0, "dt": 1.9, "allow_unstable": True,
                    "engine": "compiled"},
    )  # fmt: skip
    with pytest.raises(NonFiniteError) as info:
        compiled.simulate_scenarios([parse_scenario(d)], record=record)
    assert when in str(info.value)
    assert "1.53846 s = 2 / max(k, km)" in str(info.value)


def test_solver_budget_is_one_line() -> None:
    law = Law("gamma1", "exact", 1.3, 0.7)
    with pytest.raises(SolverBudgetError, match=r"more than 40 right-hand-side evaluations"):
        simulate_continuous(_formation(), CIRCLE, law, Z0, np.linspace(0.0, 6.0, 7), budget=40)


def test_presets_run_within_the_budget() -> None:
    law = Law("gamma2", "approximate", 1.7, 0.6, 0.3)
    traj = simulate_continuous(_formation(), CIRCLE, law, Z0, np.linspace(0.0, 40.0, 41))
    assert traj.metadata["rhs_evaluations"] < 50_000


# --- metrics: NaN never ignored, except the deltas a law does not estimate -----------------


def _traj(errors: np.ndarray, deltas: np.ndarray | None = None) -> Trajectory:
    T, n = errors.shape[:2]
    z = np.zeros((T, n, 2))
    t = np.linspace(0.0, 2.0, T)
    return Trajectory(t, np.zeros((T, 2)), np.zeros((T, 2)), z, z, z, errors, deltas)


def test_metrics_refuse_a_nan_error_naming_time_and_robot() -> None:
    e = np.full((5, 3, 2), 0.25)
    e[2, 1, 0] = np.nan
    with pytest.raises(NonFiniteError, match=r"error of R2 is not finite at t = 1 s"):
        compute_metrics(_traj(e))


def test_metrics_keep_by_design_nan_deltas_and_refuse_others() -> None:
    e = np.full((5, 3, 2), 0.25)
    d = np.full((5, 4, 2), np.nan)
    d[:, 3] = [0.3, 0.4]  # gamma1 estimates delta_(n+1) only: norm 0.5
    assert compute_metrics(_traj(e, d)).delta_tilde == pytest.approx(0.5)
    d[3, 3, 1] = np.inf
    with pytest.raises(NonFiniteError, match=r"delta_4 .* at t = 1.5 s"):
        compute_metrics(_traj(e, d))


def test_fleet_norm_propagates_nan_unless_skipped_by_design() -> None:
    x = np.array([[[3.0, 4.0], [np.nan, np.nan]]])
    assert np.isnan(fleet_norm(x)[0])
    assert fleet_norm(x, skip=np.array([False, True]))[0] == 5.0
    assert fleet_norm(x, skip=unused_rows(x))[0] == 5.0
    x[0, 0, 0] = np.nan
    assert np.isnan(fleet_norm(x, skip=np.array([False, True]))[0])


# --- paths validated over [0, t_final] -------------------------------------------------------

BAD_PATHS = [
    (Formula.parse("sqrt(t - 100)", "0"), 10.0, r"x\(t\) is not finite at t = 0 s \(got nan\)"),
    (Formula.parse("0", "log(t)"), 10.0, r"y\(t\) is not finite at t = 0 s \(got -inf\)"),
    (Formula.parse("1/(t - t)", "0"), 10.0, r"x\(t\) is not finite at t = 0 s"),
    (Formula.parse("exp(1000*t)", "0"), 10.0, r"\|d2x/dt2\| reaches .* at t = 0.00"),
    (Formula.parse("exp(exp(t))", "0"), 10.0, r"at t = 2.7\d* s"),
    (Formula.parse("1/(t - 3.70001)", "0"), 7.0, r"at t = 3.69\d* s"),  # a pole between samples
    (Formula.parse("2 + tan(0.5*t)", "0"), 8.0, r"at t = 3.14"),
    (Formula.parse("0.3*t**2", "0"), 1e5, r"\|x\(t\)\| reaches 1e\+09 m at t = 5773"),
    (Circle(np.array([3.0, 3.0]), 1.0, 1e155), 10.0, r"\|dy/dt\| reaches 1e\+155 m/s at t = 0 s"),
    (Circle(np.array([3.0, 3.0]), 2.0, 3e4), 1.0, r"\|d2x/dt2\| reaches 1.8e\+09 m/s\^2"),
    (Lemniscate(np.array([0.0, 0.0]), 3e9, 0.2), 5.0, r"\|x\(t\)\| reaches"),
    (Line(np.array([0.0, 0.0]), np.array([0.0, 2e9])), 5.0, r"\|dy/dt\| reaches 2e\+09 m/s"),
    (
        Waypoints(np.array([0.0, 1.0]), np.array([[0.0, 0.0], [0.0, 3e9]])),
        5.0,
        r"\|dy/dt\| reaches 3e\+09",
    ),
]


@pytest.mark.parametrize(("path", "t_final", "message"), BAD_PATHS)
def test_unusable_paths_are_named(path: Any, t_final: float, message: str) -> None:
    problem = path_problem(path, t_final)
    assert problem is not None
    assert "\n" not in problem
    assert problem == " ".join(problem.split())
    import re

    assert re.search(message, problem), problem


@settings(max_examples=30, suppress_health_check=[HealthCheck.too_slow], deadline=None)
@given(
    cx=st.floats(-1e6, 1e6),
    cy=st.floats(-1e6, 1e6),
    r=st.floats(1e-3, 1e3),
    w=st.floats(-30.0, 30.0),
    phase=st.floats(-7.0, 7.0),
    t_final=st.floats(0.01, 1e4),
)
def test_every_bounded_analytic_path_is_accepted(
    cx: float, cy: float, r: float, w: float, phase: float, t_final: float
) -> None:
    """|m| <= 1e6 + 1e3, |dm| <= 3e4, |ddm| <= 9e5: far inside MAX_PATH_VALUE."""
    c = np.array([cx, cy])
    for path in (
        Circle(c, r, w, phase),
        Lemniscate(c, r, w),
        Line(c, np.array([w, -w])),
        Formula.parse(f"{cx!r} + {r!r}*cos({w!r}*t + {phase!r})", f"{cy!r} + {r!r}*sin({w!r}*t)"),
    ):
        assert path_problem(path, t_final) is None
    assert MAX_PATH_VALUE >= 1e9


def test_scenario_validation_checks_the_path() -> None:
    d = _scenario(path={"type": "expression", "x": "log(t)", "y": "0"})
    with pytest.raises(
        ScenarioError, match=r"^s.yaml: path \(expression\) over \[0, 6\] s: x\(t\)"
    ):
        parse_scenario(d, "s.yaml")
    d = _scenario(path={"type": "circle", "center": [0, 0], "radius": 1.0, "omega": 1e155})
    with pytest.raises(ScenarioError, match=r"path \(circle\) over \[0, 6\] s: \|dy/dt\|"):
        parse_scenario(d)


# --- expressions: size and exponent towers ---------------------------------------------------

EXPRESSIONS_REFUSED = [
    ("exp(exp(exp(t)))", "exponentials nested 3 deep in 'exp(exp(exp(t)))'; at most 2"),
    ("t**t**t**t**t**t", "exponentials nested 3 deep in 't**t**t**t'"),
    ("cosh(sinh(exp(t)))", "exponentials nested 3 deep"),
    ("2**(3**(exp(t)))", "exponentials nested 3 deep"),
    ("log(0) + t", "'log(0)' is not a finite number (it is -inf)"),
    ("10**400 * t", "'10**400' is not a finite number (it is inf)"),
    ("sqrt(-1) + t", "'sqrt(-1)' is not a finite number (it is nan)"),
    # 90 terms of 7 nodes: 719 nodes in 719 characters, nested 94 deep (under MAX_DEPTH)
    ("+".join(["t*t*t*t"] * 90), f"more than {MAX_NODES} operations and numbers"),
]


@pytest.mark.parametrize(("text", "message"), EXPRESSIONS_REFUSED)
def test_expressions_too_large_are_refused(text: str, message: str) -> None:
    with pytest.raises(ExpressionError) as info:
        parse_expression(text)
    assert message in str(info.value)
    assert isinstance(info.value, FormtrackError)


@pytest.mark.parametrize(
    "text", ["exp(exp(t))", "t**t**t", "exp(sin(exp(exp(t))))", "cosh(tanh(cosh(cosh(t))))"]
)
def test_bounded_towers_are_allowed(text: str) -> None:
    assert parse_expression(text).depends_on_t
    assert MAX_TOWER == 2


# A grammar of smooth formulas on t in [0.5, 3]: bounded, so finite differences are accurate.
_LEAF = st.one_of(st.just("t"), st.floats(0.2, 3.0).map(lambda v: f"{v:.3f}"))


def _combine(children: st.SearchStrategy[str]) -> st.SearchStrategy[str]:
    unary = st.sampled_from(["sin", "cos", "tanh", "atan", "exp"])
    return st.one_of(
        st.tuples(unary, children).map(lambda p: f"{p[0]}(0.5*({p[1]}))"),
        st.tuples(children, st.sampled_from(["+", "-", "*"]), children).map(
            lambda p: f"({p[0]}) {p[1]} ({p[2]})"
        ),
        children.map(lambda c: f"({c}) / (2 + sin({c}))"),
        children.map(lambda c: f"sqrt(1.5 + cos({c}))"),
        children.map(lambda c: f"(1.2 + sin({c}))**1.7"),
    )


FORMULAS = st.recursive(_LEAF, _combine, max_leaves=8)


@settings(max_examples=80, deadline=None)
@given(text=FORMULAS, t0=st.floats(0.5, 3.0))
def test_derivatives_equal_finite_differences(text: str, t0: float) -> None:
    ex = parse_expression(text)
    h = 1e-4
    t = np.array([t0 - 2 * h, t0 - h, t0, t0 + h, t0 + 2 * h])
    v, d1, d2 = ex.jet(t)
    fd1 = (-v[4] + 8 * v[3] - 8 * v[1] + v[0]) / (12 * h)
    fd2 = (-d1[4] + 8 * d1[3] - 8 * d1[1] + d1[0]) / (12 * h)
    scale = 1.0 + float(np.max(np.abs(v)))
    assert d1[2] == pytest.approx(fd1, abs=1e-6 * scale * (1 + abs(fd1)))
    assert d2[2] == pytest.approx(fd2, abs=1e-6 * scale * (1 + abs(fd2)))


# --- property: a finite scenario validation accepts gives finite metrics or one line --------


@settings(max_examples=25, suppress_health_check=[HealthCheck.too_slow], deadline=None)
@given(
    k=st.floats(0.05, 1e3),
    km=st.floats(0.05, 1e3),
    steps=st.integers(2, 150),
    dt=st.floats(1e-3, 3.0),
    unstable=st.booleans(),
    law=st.sampled_from(["gamma1", "gamma2"]),
    approximate=st.booleans(),
)
def test_accepted_scenarios_give_finite_metrics_or_one_line(
    k: float, km: float, steps: int, dt: float, unstable: bool, law: str, approximate: bool
) -> None:
    control: dict[str, Any] = {"law": law, "k": k, "km": km}
    if approximate:
        control |= {"velocities": "approximate", "tau": 0.05}
    sim = {"mode": "sampled", "t_final": steps * dt, "dt": dt, "allow_unstable": unstable,
           "engine": "reference"}  # fmt: skip
    d = _scenario(control=control, simulation=sim)
    try:
        s = parse_scenario(d)
    except ScenarioError as exc:
        assert "\n" not in str(exc)
        return
    try:
        m = compute_metrics(simulate(s))
    except NonFiniteError as exc:
        assert "\n" not in str(exc)
        assert unstable  # only an explicitly allowed unstable period may diverge
        return
    values = [m.e_tilde, m.final_error_norm, m.max_error_norm, *m.rms_error]
    values += m.steady_state_amplitude + ([] if m.delta_tilde is None else [m.delta_tilde])
    assert all(math.isfinite(v) for v in values)


# --- the command line: one line on stderr, exit 2, no numpy warnings -----------------------


@pytest.mark.filterwarnings("error")
@pytest.mark.parametrize(
    ("x", "message"),
    [
        ("log(t)", "x(t) is not finite at t = 0 s (got -inf)"),
        ("1/(t-t)", "x(t) is not finite at t = 0 s (got inf)"),
        ("exp(1000*t)", "|d2x/dt2| reaches"),
        ("sqrt(t-100)", "x(t) is not finite at t = 0 s (got nan)"),
        ("exp(exp(exp(t)))", "exponentials nested 3 deep"),
        ("t**t**t**t**t**t", "exponentials nested 3 deep"),
    ],
)
@pytest.mark.parametrize("command", ["run", "analyze", "validate"])
def test_cli_path_errors_are_one_line(
    tmp_path: Any, capsys: pytest.CaptureFixture[str], x: str, message: str, command: str
) -> None:
    import yaml

    scenario = tmp_path / "s.yaml"
    scenario.write_text(yaml.safe_dump(_scenario(path={"type": "expression", "x": x, "y": "0"})))
    argv = [command, str(scenario)]
    if command == "run":
        argv += ["--metrics-only", "--out", str(tmp_path / "out")]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1
    assert message in err
    assert not (tmp_path / "out").exists()
