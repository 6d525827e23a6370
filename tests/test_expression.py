"""Tests for formtrack.paths.expression: exact jets of user formulas and the whitelist."""

from __future__ import annotations

import ast
import builtins
import dataclasses
import math
import os
import random
import re
import warnings
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from formtrack.paths import expression as expression_module
from formtrack.paths.expression import Expression, ExpressionError, parse_expression

Arr = np.ndarray
Closed = Callable[[Arr], tuple[Arr, Arr, Arr]]

T = np.linspace(0.1, 9.9, 157)


def _cos_form(t: Arr) -> tuple[Arr, Arr, Arr]:
    c, s = np.cos(0.2 * t), np.sin(0.2 * t)
    return 3 + 1.7 * c, -0.34 * s, -0.068 * c


def _damped(t: Arr) -> tuple[Arr, Arr, Arr]:
    E, s, c = np.exp(-0.3 * t), np.sin(1.3 * t), np.cos(1.3 * t)
    return E * s, E * (-0.3 * s + 1.3 * c), E * (-1.6 * s - 0.78 * c)


def _brief(t: Arr) -> tuple[Arr, Arr, Arr]:
    E, s, c = np.exp(-t / 3), np.sin(np.pi * t), np.cos(np.pi * t)
    return (
        0.5 * t**2 - E * s,
        t - E * (-s / 3 + np.pi * c),
        1 - E * ((1 / 9 - np.pi**2) * s - 2 * np.pi / 3 * c),
    )


def _t_to_t(t: Arr) -> tuple[Arr, Arr, Arr]:
    v, L = t**t, np.log(t) + 1
    return v, v * L, v * (L**2 + 1 / t)


def _atan2_form(t: Arr) -> tuple[Arr, Arr, Arr]:
    s, c = np.sin(t), np.cos(t)
    D = 3.25 + 3 * c
    return np.arctan2(s, 1.5 + c), (1 + 1.5 * c) / D, -1.875 * s / D**2


def _sqrt_form(t: Arr) -> tuple[Arr, Arr, Arr]:
    v = np.sqrt(1 + t**2)
    return v, t / v, 1 / v**3


def _log_ratio(t: Arr) -> tuple[Arr, Arr, Arr]:
    L, D, P = np.log(2 + t), 1 + t, 2 + t
    return L / D, 1 / (P * D) - L / D**2, -1 / (P**2 * D) - 2 / (P * D**2) + 2 * L / D**3


def _tanh_form(t: Arr) -> tuple[Arr, Arr, Arr]:
    v = np.tanh(0.4 * t)
    return v, 0.4 * (1 - v**2), -0.32 * v * (1 - v**2)


def _exp_form(t: Arr) -> tuple[Arr, Arr, Arr]:
    v = np.exp(0.1 * t)
    return v, 0.1 * v, 0.01 * v


CLOSED_FORMS: list[tuple[str, Closed]] = [
    ("3 + 1.7*cos(0.2*t)", _cos_form),
    ("2.5*t**3 - 4*t", lambda t: (2.5 * t**3 - 4 * t, 7.5 * t**2 - 4, 15 * t)),
    ("exp(-0.3*t)*sin(1.3*t)", _damped),
    ("0.5*t**2 - exp(-t/3)*sin(pi*t)", _brief),
    ("(t-5)**2", lambda t: ((t - 5) ** 2, 2 * (t - 5), np.full_like(t, 2.0))),
    ("(2 - t)**3", lambda t: ((2 - t) ** 3, -3 * (2 - t) ** 2, 6 * (2 - t))),
    ("t**t", _t_to_t),
    ("atan2(sin(t), 1.5+cos(t))", _atan2_form),
    ("sqrt(1+t**2)", _sqrt_form),
    ("log(2+t)/ (1+t)", _log_ratio),
    ("tanh(0.4*t)", _tanh_form),
    ("e**(0.1*t)", _exp_form),
    ("pi*t", lambda t: (np.pi * t, np.full_like(t, np.pi), np.zeros_like(t))),
    ("t**-1.5", lambda t: (t**-1.5, -1.5 * t**-2.5, 3.75 * t**-3.5)),
    ("log10(3*t)", lambda t: (np.log10(3 * t), 1 / (t * np.log(10)), -1 / (t**2 * np.log(10)))),
    (
        "atan(0.7*t) + asin(0.09*t)",
        lambda t: (
            np.arctan(0.7 * t) + np.arcsin(0.09 * t),
            0.7 / (1 + 0.49 * t**2) + 0.09 / np.sqrt(1 - 0.0081 * t**2),
            -2 * 0.343 * t / (1 + 0.49 * t**2) ** 2 + 0.09**3 * t / (1 - 0.0081 * t**2) ** 1.5,
        ),
    ),
    (
        "cosh(0.5*t) - 2*sinh(0.25*t)",
        lambda t: (
            np.cosh(0.5 * t) - 2 * np.sinh(0.25 * t),
            0.5 * np.sinh(0.5 * t) - 0.5 * np.cosh(0.25 * t),
            0.25 * np.cosh(0.5 * t) - 0.125 * np.sinh(0.25 * t),
        ),
    ),
    (
        "tan(0.1*t) * acos(0.05*t)",
        lambda t: (
            np.tan(0.1 * t) * np.arccos(0.05 * t),
            0.1 / np.cos(0.1 * t) ** 2 * np.arccos(0.05 * t)
            - np.tan(0.1 * t) * 0.05 / np.sqrt(1 - 0.0025 * t**2),
            0.02 * np.tan(0.1 * t) / np.cos(0.1 * t) ** 2 * np.arccos(0.05 * t)
            - 2 * 0.1 / np.cos(0.1 * t) ** 2 * 0.05 / np.sqrt(1 - 0.0025 * t**2)
            - np.tan(0.1 * t) * 0.05**3 * t / (1 - 0.0025 * t**2) ** 1.5,
        ),
    ),
]


@pytest.mark.parametrize(("text", "closed"), CLOSED_FORMS, ids=[c[0] for c in CLOSED_FORMS])
def test_jet_matches_closed_form(text: str, closed: Closed) -> None:
    got = parse_expression(text).jet(T)
    for g, want in zip(got, closed(T), strict=True):
        np.testing.assert_allclose(g, want, rtol=1e-12)


def test_abs_away_from_kink() -> None:
    t = T[np.abs(T - 2) > 0.05]
    v, d1, d2 = parse_expression("abs(t-2)").jet(t)
    np.testing.assert_allclose(v, np.abs(t - 2), rtol=1e-12)
    np.testing.assert_array_equal(d1, np.sign(t - 2))
    np.testing.assert_array_equal(d2, 0.0)


@pytest.mark.parametrize(
    ("text", "t", "want"),
    [
        ("(t-5)**2", 1.0, (16.0, -8.0, 2.0)),
        ("(t-5)**3", 1.0, (-64.0, 48.0, -24.0)),
        ("t**0", 0.0, (1.0, 0.0, 0.0)),
        ("t**1", 0.0, (0.0, 1.0, 0.0)),
        ("t**2", 0.0, (0.0, 0.0, 2.0)),
        ("t**-1", -2.0, (-0.5, -0.25, -0.25)),
        ("t**0.5", 4.0, (2.0, 0.25, -1 / 32)),
        ("2**t", 1.0, (2.0, 2 * math.log(2), 2 * math.log(2) ** 2)),
        ("-t", 3.0, (-3.0, -1.0, 0.0)),
        ("+t / 4", 3.0, (0.75, 0.25, 0.0)),
    ],
)
def test_power_and_sign_special_cases(text: str, t: float, want: tuple[float, ...]) -> None:
    got = parse_expression(text).jet(t)
    np.testing.assert_allclose(np.array(got), np.array(want), rtol=1e-14, atol=0)


# --- finite-difference cross-check on random smooth formulas -------------------------------


def _leaf(rng: random.Random) -> str:
    return rng.choice(["t", f"{rng.uniform(0.2, 1.2):.3f}", f"{rng.uniform(0.2, 1.2):.3f}*t"])


def _random_formula(rng: random.Random, depth: int) -> str:
    """A random formula that is smooth and finite for all real t."""
    if depth == 0 or rng.random() < 0.2:
        return _leaf(rng)
    a = _random_formula(rng, depth - 1)
    b = _random_formula(rng, depth - 1)
    return rng.choice(
        [
            f"{rng.choice(['sin', 'cos', 'atan', 'tanh'])}({a})",
            f"({a}) {rng.choice('+-*')} ({b})",
            f"({a}) / (2 + ({b})**2)",
            f"sqrt(1 + ({a})**2)",
            f"log(2 + ({a})**2)",
            f"exp(-({a})**2/4)",
            f"({a})**3",
            f"atan2({a}, 2 + sin({b}))",
            f"(1.5 + sin({a}))**cos({b})",
            f"cosh(0.3*sin({a}))",
        ]
    )


def _central(f: Callable[[Arr], Arr], t: Arr, h: float, order: int) -> Arr:
    """Richardson-extrapolated central difference (error O(h**4)) of order 1 or 2."""

    def diff(k: float) -> Arr:
        if order == 1:
            return np.asarray((f(t + k) - f(t - k)) / (2 * k))
        return np.asarray((f(t + k) - 2 * f(t) + f(t - k)) / k**2)

    return np.asarray((4 * diff(h / 2) - diff(h)) / 3)


@pytest.mark.parametrize("seed", range(60))
def test_finite_differences_on_random_formulas(seed: int) -> None:
    rng = random.Random(seed)
    text = _random_formula(rng, 4)
    ex = parse_expression(text)
    t = np.linspace(-1.0, 1.0, 41)
    v, d1, d2 = ex.jet(t)
    assert np.all(np.isfinite(v) & np.isfinite(d1) & np.isfinite(d2)), text
    scale = 1 + np.max(np.abs(v)) + np.max(np.abs(d1)) + np.max(np.abs(d2))
    checks = [
        (d1, _central(ex, t, 1e-4, 1)),
        (d2, _central(lambda s: ex.jet(s)[1], t, 1e-4, 1)),
        (d2, _central(ex, t, 2e-3, 2)),
    ]
    for exact, approx in checks:
        np.testing.assert_allclose(exact, approx, rtol=1e-6, atol=1e-6 * scale, err_msg=text)


# --- shapes, API -------------------------------------------------------------------------


def test_scalar_gives_0d_arrays() -> None:
    ex = parse_expression("3*t")
    v = ex(2.0)
    assert isinstance(v, np.ndarray)
    assert v.shape == ()
    assert float(v) == 6.0
    assert all(part.shape == () for part in ex.jet(2.0))


def test_shape_is_kept_and_constants_broadcast() -> None:
    t = np.arange(12.0).reshape(3, 4)
    for text in ("t**2", "2*pi", "log(2)"):
        for part in parse_expression(text).jet(t):
            assert part.shape == (3, 4)
            assert part.dtype == np.float64
    v, d1, d2 = parse_expression("2*pi + e").jet([0.0, 1.0, 5.0])
    np.testing.assert_array_equal(v, 2 * math.pi + math.e)
    np.testing.assert_array_equal(d1, 0.0)
    np.testing.assert_array_equal(d2, 0.0)


def test_results_are_fresh_arrays() -> None:
    t = np.array([1.0, 2.0])
    v, d1, _ = parse_expression("t").jet(t)
    v[0] = 99.0
    d1[0] = 99.0
    assert t[0] == 1.0
    assert parse_expression("t").jet(t)[1][0] == 1.0


def test_depends_on_t() -> None:
    assert parse_expression("t").depends_on_t
    assert parse_expression("0*t + 1").depends_on_t
    assert not parse_expression("2*pi**2 - sin(e)").depends_on_t
    assert not parse_expression("3").depends_on_t


def test_expression_value_semantics() -> None:
    a = parse_expression(" 1 + t ")
    assert a.text == " 1 + t "
    assert a == Expression(" 1 + t ")
    assert hash(a) == hash(Expression(" 1 + t "))
    assert a != Expression("t + 1")
    assert "1 + t" in repr(a)
    with pytest.raises(dataclasses.FrozenInstanceError):
        a.text = "t"  # type: ignore[misc]
    with pytest.raises(ExpressionError, match="unknown name 'x'"):
        Expression("x")


def test_domain_errors_give_nan_without_warnings() -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        for text in ("sqrt(t - 5)", "log(t - 5)", "asin(t)", "(t - 5)**0.5", "log10(-t)"):
            for part in parse_expression(text).jet(np.array([1.5, 2.0])):
                assert np.all(np.isnan(part)), text
        v, _, _ = parse_expression("1/t").jet(0.0)
        assert np.isinf(v)


def test_non_string_is_type_error() -> None:
    with pytest.raises(TypeError, match="must be a str"):
        parse_expression(3)  # type: ignore[arg-type]


def test_limits_boundaries_are_accepted() -> None:
    assert float(parse_expression("t" + " " * 999)(2.0)) == 2.0
    assert float(parse_expression("(" * 100 + "t" + ")" * 100)(2.0)) == 2.0
    assert float(parse_expression("-" * 51 + "t")(2.0)) == -2.0
    long_sum = "+".join(["t"] * 60)
    assert float(parse_expression(long_sum)(1.0)) == 60.0


# --- rejections ----------------------------------------------------------------------------

REJECTIONS: list[tuple[str, str]] = [
    ("__import__('os').system('x')", "not a plain formula: attribute access \"__import__('os')"),
    ("__import__('os')", "unknown function '__import__' (allowed: abs, acos,"),
    ("(lambda: 1)()", "not a plain formula: lambda 'lambda: 1' is not allowed"),
    ("t.real", "not a plain formula: attribute access 't.real' is not allowed"),
    ("[t][0]", "not a plain formula: subscript '[t][0]' is not allowed"),
    ("'a'", "not a plain formula: string \"'a'\" is not allowed"),
    ("t if t else 1", "not a plain formula: conditional expression 't if t else 1'"),
    ("1 < t", "not a plain formula: comparison '1 < t' is not allowed"),
    ("t ^ 2", "'^' is not allowed; use ** for powers (in 't ^ 2')"),
    ("x" * 5000, "expression longer than 1000 characters (got 5000)"),
    ("t" * 1001, "expression longer than 1000 characters"),
    ("(" * 300 + "t" + ")" * 300, "expression nested deeper than 100 levels"),
    ("(" * 101 + "t" + ")" * 101, "expression nested deeper than 100 levels"),
    ("-" * 300 + "t", "expression nested deeper than 100 levels"),
    ("-" * 999 + "t", "expression nested deeper than 100 levels"),
    ("+".join(["t"] * 200), "expression nested deeper than 100 levels"),
    ("x", "unknown name 'x' (allowed: t, pi, e)"),
    ("T + 1", "unknown name 'T'; did you mean 't'?"),
    ("foo(t)", "unknown function 'foo' (allowed: abs, acos, asin, atan, atan2, cos, cosh,"),
    ("sine(t)", "unknown function 'sine'; did you mean 'sin'?"),
    ("ln(t)", "unknown function 'ln'; did you mean 'log'?"),
    ("sin(t, 2)", "sin() takes 1 argument, got 2"),
    ("exp()", "exp() takes 1 argument, got 0"),
    ("atan2(t)", "atan2() takes 2 arguments, got 1"),
    ("sin(x=t)", "sin() takes no keyword arguments"),
    ("sin(*t)", "sin() takes no *-arguments"),
    ("sin", "'sin' is a function; call it like sin(t)"),
    ("t(2)", "'t' is not a function"),
    ("sin(t)(2)", "not a plain formula: 'sin(t)' is not a function"),
    ("3 + * t", "syntax error at column 5"),
    ("  1 + 2 +", "syntax error at column"),
    ("sin(t", "syntax error at column 4: '(' was never closed"),
    ("", "empty expression"),
    ("   \t ", "empty expression"),
    ("True", "not a plain formula: boolean 'True' is not allowed"),
    ("1j * t", "not a plain formula: complex number '1j' is not allowed"),
    ("None", "not a plain formula: constant 'None' is not allowed"),
    ("t // 2", "operator '//' is not allowed (in 't // 2')"),
    ("t % 2", "operator '%' is not allowed"),
    ("t @ t", "operator '@' is not allowed"),
    ("t & 1", "operator '&' is not allowed"),
    ("not t", "operator 'not' is not allowed"),
    ("~t", "operator '~' is not allowed"),
    ("t and 1", "not a plain formula: boolean operator 't and 1' is not allowed"),
    ("(x := 1)", "not a plain formula: assignment expression"),
    ("f'{t}'", "not a plain formula: f-string"),
    ("(t, 1)", "not a plain formula: tuple '(t, 1)' is not allowed"),
    ("{t: 1}", "not a plain formula: dict"),
    ("[x for x in t]", "not a plain formula: comprehension"),
    ("9" * 400, "is too large"),
    ("t\x00", "cannot contain null bytes"),
]


@pytest.mark.parametrize(("text", "message"), REJECTIONS, ids=[r[1][:40] for r in REJECTIONS])
def test_rejections(text: str, message: str) -> None:
    with pytest.raises(ExpressionError, match=re.escape(message)) as info:
        parse_expression(text)
    err = info.value
    assert isinstance(err, ValueError)
    assert err.reason == str(err)
    assert "\n" not in err.reason
    assert len(err.reason) < 200


def test_syntax_error_column_counts_leading_spaces() -> None:
    with pytest.raises(ExpressionError, match=r"^syntax error at column 7: .* near '\* t'$"):
        parse_expression("  3 + * t")


# --- the security rule ---------------------------------------------------------------------


def test_no_eval_or_exec_is_used(monkeypatch: pytest.MonkeyPatch) -> None:
    def forbidden(*args: object, **kwargs: object) -> None:
        raise AssertionError("eval/exec must not be called")

    monkeypatch.setattr(builtins, "eval", forbidden)
    monkeypatch.setattr(builtins, "exec", forbidden)
    for text, closed in CLOSED_FORMS:
        np.testing.assert_allclose(parse_expression(text)(T), closed(T)[0], rtol=1e-12)


def test_injection_is_not_run(monkeypatch: pytest.MonkeyPatch) -> None:
    calls: list[object] = []
    monkeypatch.setattr(os, "system", lambda *a: calls.append(a))
    for text in ("__import__('os').system('x')", "os.system('x')", "(lambda: os.system('x'))()"):
        with pytest.raises(ExpressionError):
            parse_expression(text)
    assert calls == []


def test_module_source_never_calls_eval_exec_or_sympy() -> None:
    source = Path(expression_module.__file__).read_text()
    banned = {"eval", "exec", "compile", "lambdify", "sympify", "__import__"}
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Call):
            func = node.func
            name = func.id if isinstance(func, ast.Name) else getattr(func, "attr", "")
            assert name not in banned, name
    assert "sympy" not in source
