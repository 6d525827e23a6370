"""Safe path formulas in ``t`` with exact first and second time derivatives.

A marching path coordinate may be written as text, e.g. ``"3 + cos(0.2*t)"``.
The text is parsed with :func:`ast.parse` (which only builds a syntax tree),
checked against a strict whitelist and turned into a small immutable node tree.
Nothing the user wrote ever reaches ``eval``/``exec``.

Derivatives come from second-order forward-mode differentiation: every node
evaluates to a *jet* ``(value, d/dt, d2/dt2)``, so they are exact to rounding
rather than finite-difference approximations. ``t`` is time in seconds.
"""

from __future__ import annotations

import ast
import difflib
import math
import warnings
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import NoReturn

import numpy as np
from numpy.typing import ArrayLike, NDArray

from formtrack.errors import ExpressionError

__all__ = [
    "MAX_DEPTH",
    "MAX_LENGTH",
    "MAX_NODES",
    "MAX_TOWER",
    "Expression",
    "ExpressionError",
    "parse_expression",
]

MAX_LENGTH = 1000  # characters
MAX_DEPTH = 100  # nesting of operations, calls or brackets
MAX_NODES = 500  # operations, numbers and names after constant folding
#: exp, sinh, cosh and powers with t in the exponent nested in each other at most this deep:
#: exp(exp(t)) is allowed, exp(exp(exp(t))) leaves the float range for t > 1.6.
MAX_TOWER = 2
_GROWTH = ("exp", "sinh", "cosh")
_BOUNDED = ("sin", "cos", "tanh", "atan", "atan2", "asin", "acos")

FloatArray = NDArray[np.float64]
Jet = tuple[FloatArray, FloatArray, FloatArray]
_Ufunc = Callable[[FloatArray], FloatArray]
_Deriv = Callable[[FloatArray, FloatArray], FloatArray]


# --- function rules: g(u), then g'(u) and g''(u) from (u, g(u)) ----------------------------

_LN10 = math.log(10.0)
_FUNCTIONS: dict[str, tuple[_Ufunc, _Deriv, _Deriv]] = {
    "abs": (np.abs, lambda u, v: np.sign(u), lambda u, v: np.zeros_like(u)),
    "acos": (np.arccos, lambda u, v: -((1 - u * u) ** -0.5), lambda u, v: -u * (1 - u * u) ** -1.5),
    "asin": (np.arcsin, lambda u, v: (1 - u * u) ** -0.5, lambda u, v: u * (1 - u * u) ** -1.5),
    "atan": (np.arctan, lambda u, v: 1 / (1 + u * u), lambda u, v: -2 * u / (1 + u * u) ** 2),
    "cos": (np.cos, lambda u, v: -np.sin(u), lambda u, v: -v),
    "cosh": (np.cosh, lambda u, v: np.sinh(u), lambda u, v: v),
    "exp": (np.exp, lambda u, v: v, lambda u, v: v),
    "log": (np.log, lambda u, v: 1 / u, lambda u, v: -1 / (u * u)),
    "log10": (np.log10, lambda u, v: 1 / (u * _LN10), lambda u, v: -1 / (u * u * _LN10)),
    "sin": (np.sin, lambda u, v: np.cos(u), lambda u, v: -v),
    "sinh": (np.sinh, lambda u, v: np.cosh(u), lambda u, v: v),
    "sqrt": (np.sqrt, lambda u, v: 0.5 / v, lambda u, v: -0.25 / (u * v)),
    "tan": (np.tan, lambda u, v: 1 + v * v, lambda u, v: 2 * v * (1 + v * v)),
    "tanh": (np.tanh, lambda u, v: 1 - v * v, lambda u, v: -2 * v * (1 - v * v)),
}
_ARITY: dict[str, int] = {**dict.fromkeys(_FUNCTIONS, 1), "atan2": 2}
_CONSTANTS: dict[str, float] = {"pi": math.pi, "e": math.e}
_NAMES = ("t", "pi", "e")
_ALIASES = {"ln": "log"}


def _chain(g: FloatArray, g1: FloatArray, g2: FloatArray, u1: FloatArray, u2: FloatArray) -> Jet:
    # Outside the domain the value is nan; the derivative formulas may still be finite there
    # (e.g. 1/u for log of a negative u), which would be a misleading answer.
    bad = np.isnan(g)
    d1 = np.where(bad, np.nan, g1 * u1)
    d2 = np.where(bad, np.nan, g2 * u1 * u1 + g1 * u2)
    return g, d1, d2


# --- node tree -----------------------------------------------------------------------------


@dataclass(frozen=True)
class _Node:
    """One operation: ``op`` is "const" (number ``value``), "t", "neg", "+", "-", "*", "/",
    "pow" (constant exponent ``value``), "atan2" or a name from ``_FUNCTIONS``."""

    op: str
    args: tuple[_Node, ...] = ()
    value: float = 0.0


def _power(u: FloatArray, u1: FloatArray, u2: FloatArray, c: float) -> Jet:
    if c == 1.0:
        return u, u1, u2
    g = u**c
    # Special cases keep 0 * inf (e.g. 0 * u**-1 at u == 0) out of the result.
    if c == 0.0:
        g1 = g2 = np.zeros(())
    elif c == 2.0:
        g1, g2 = 2.0 * u, np.full((), 2.0)
    else:
        g1, g2 = c * u ** (c - 1.0), c * (c - 1.0) * u ** (c - 2.0)
    return _chain(g, g1, g2, u1, u2)


def _jet(node: _Node, t: FloatArray) -> Jet:
    op = node.op
    if op == "const":
        return np.full((), node.value), np.zeros(()), np.zeros(())
    if op == "t":
        return t, np.ones(()), np.zeros(())
    a, a1, a2 = _jet(node.args[0], t)
    if op == "neg":
        return -a, -a1, -a2
    if op == "pow":
        return _power(a, a1, a2, node.value)
    if op in _FUNCTIONS:
        f, df, d2f = _FUNCTIONS[op]
        g = f(a)
        return _chain(g, df(a, g), d2f(a, g), a1, a2)
    b, b1, b2 = _jet(node.args[1], t)
    if op == "+":
        return a + b, a1 + b1, a2 + b2
    if op == "-":
        return a - b, a1 - b1, a2 - b2
    if op == "*":
        return a * b, a1 * b + a * b1, a2 * b + 2.0 * a1 * b1 + a * b2
    if op == "/":
        # Equal to a * (1/b) mathematically, but derived from q*b = a so that the value is
        # rounded exactly like a/b.
        q = a / b
        q1 = (a1 - q * b1) / b
        return q, q1, (a2 - 2.0 * q1 * b1 - q * b2) / b
    # atan2(y=a, x=b)
    r2 = a * a + b * b
    v1 = (b * a1 - a * b1) / r2
    return np.arctan2(a, b), v1, (b * a2 - a * b2 - 2.0 * v1 * (a * a1 + b * b1)) / r2


def _fold(node: _Node) -> _Node:
    """Replace ``node`` by its value when all its arguments are constants."""
    if not node.args or not all(arg.op == "const" for arg in node.args):
        return node
    with np.errstate(all="ignore"):
        return _Node("const", value=float(_jet(node, np.zeros(()))[0]))


# --- AST -> node tree ----------------------------------------------------------------------

_BINOPS: dict[type[ast.operator], str] = {
    ast.Add: "+", ast.Sub: "-", ast.Mult: "*", ast.Div: "/", ast.Pow: "**",
    ast.FloorDiv: "//", ast.Mod: "%", ast.MatMult: "@", ast.LShift: "<<", ast.RShift: ">>",
    ast.BitOr: "|", ast.BitAnd: "&", ast.BitXor: "^",
}  # fmt: skip
_KINDS: dict[type[ast.AST], str] = {
    ast.Attribute: "attribute access", ast.Subscript: "subscript", ast.Compare: "comparison",
    ast.Lambda: "lambda", ast.IfExp: "conditional expression", ast.BoolOp: "boolean operator",
    ast.List: "list", ast.Tuple: "tuple", ast.Set: "set", ast.Dict: "dict",
    ast.ListComp: "comprehension", ast.SetComp: "comprehension", ast.DictComp: "comprehension",
    ast.GeneratorExp: "generator", ast.NamedExpr: "assignment expression",
    ast.JoinedStr: "f-string", ast.Starred: "starred argument", ast.Await: "await",
    ast.Yield: "yield", ast.YieldFrom: "yield", ast.Slice: "slice",
}  # fmt: skip


def _hint(name: str, choices: tuple[str, ...] | list[str]) -> str:
    match = _ALIASES.get(name.lower())
    if match is None:
        close = difflib.get_close_matches(name.lower(), choices, n=1)
        match = close[0] if close else None
    if match is not None:
        return f"; did you mean {match!r}?"
    return f" (allowed: {', '.join(choices)})"


def _tower(node: _Node) -> int:
    """How deep exponentials of t nest in ``node`` (exp(t) is 1, exp(exp(t)) is 2); a bounded
    function in between (sin, cos, tanh, ...) starts the count again."""
    if node.op in _BOUNDED:
        return 0
    below = max((_tower(a) for a in node.args), default=0)
    return below + (node.op in _GROWTH)


class _Builder:
    def __init__(self, src: str) -> None:
        self.src = src
        self.nodes = 0

    def piece(self, node: ast.AST) -> str:
        seg = " ".join((ast.get_source_segment(self.src, node) or type(node).__name__).split())
        return repr(seg if len(seg) <= 60 else seg[:57] + "...")

    def reject(self, node: ast.AST, kind: str) -> NoReturn:
        raise ExpressionError(f"not a plain formula: {kind} {self.piece(node)} is not allowed")

    def build(self, node: ast.expr, depth: int) -> _Node:
        if depth > MAX_DEPTH:
            raise ExpressionError(f"expression nested deeper than {MAX_DEPTH} levels")
        out = self.node(node, depth)
        self.nodes += 1
        if self.nodes > MAX_NODES:
            raise ExpressionError(f"expression has more than {MAX_NODES} operations and numbers")
        if out.op == "const" and not math.isfinite(out.value):
            raise ExpressionError(f"{self.piece(node)} is not a finite number (it is {out.value})")
        tower = _tower(out)
        if tower > MAX_TOWER:
            raise ExpressionError(
                f"exponentials nested {tower} deep in {self.piece(node)}; at most {MAX_TOWER} "
                "(exp, sinh, cosh and powers with t in the exponent)"
            )
        return out

    def node(self, node: ast.expr, depth: int) -> _Node:
        if isinstance(node, ast.Constant):
            return self.constant(node)
        if isinstance(node, ast.Name):
            return self.name(node)
        if isinstance(node, ast.UnaryOp):
            if isinstance(node.op, ast.Not | ast.Invert):
                sym = "not" if isinstance(node.op, ast.Not) else "~"
                raise ExpressionError(f"operator {sym!r} is not allowed (in {self.piece(node)})")
            arg = self.build(node.operand, depth + 1)
            return arg if isinstance(node.op, ast.UAdd) else _fold(_Node("neg", (arg,)))
        if isinstance(node, ast.BinOp):
            return self.binop(node, depth)
        if isinstance(node, ast.Call):
            return self.call(node, depth)
        self.reject(node, _KINDS.get(type(node), "construct"))

    def constant(self, node: ast.Constant) -> _Node:
        value = node.value
        if isinstance(value, bool) or not isinstance(value, int | float):
            kinds = {bool: "boolean", str: "string", bytes: "bytes", complex: "complex number"}
            self.reject(node, kinds.get(type(value), "constant"))
        try:
            return _Node("const", value=float(value))
        except OverflowError:
            raise ExpressionError(f"number {self.piece(node)} is too large") from None

    def name(self, node: ast.Name) -> _Node:
        if node.id == "t":
            return _Node("t")
        if node.id in _CONSTANTS:
            return _Node("const", value=_CONSTANTS[node.id])
        if node.id in _ARITY:
            raise ExpressionError(f"{node.id!r} is a function; call it like {node.id}(t)")
        raise ExpressionError(f"unknown name {node.id!r}" + _hint(node.id, _NAMES))

    def binop(self, node: ast.BinOp, depth: int) -> _Node:
        sym = _BINOPS.get(type(node.op), "?")
        if sym == "^":
            raise ExpressionError(f"'^' is not allowed; use ** for powers (in {self.piece(node)})")
        if sym not in ("+", "-", "*", "/", "**"):
            raise ExpressionError(f"operator {sym!r} is not allowed (in {self.piece(node)})")
        left = self.build(node.left, depth + 1)
        right = self.build(node.right, depth + 1)
        if sym != "**":
            return _fold(_Node(sym, (left, right)))
        if right.op == "const":
            return _fold(_Node("pow", (left,), right.value))
        # The exponent depends on t: a**b = exp(b*log(a)), defined for a > 0.
        return _Node("exp", (_Node("*", (right, _fold(_Node("log", (left,))))),))

    def call(self, node: ast.Call, depth: int) -> _Node:
        func = node.func
        if not isinstance(func, ast.Name):
            self.build(func, depth + 1)  # raises the specific message for lambdas, attributes...
            raise ExpressionError(f"not a plain formula: {self.piece(func)} is not a function")
        name = func.id
        if name in _NAMES:
            raise ExpressionError(f"{name!r} is not a function")
        if name not in _ARITY:
            raise ExpressionError(f"unknown function {name!r}" + _hint(name, sorted(_ARITY)))
        if node.keywords:
            raise ExpressionError(f"{name}() takes no keyword arguments (in {self.piece(node)})")
        if any(isinstance(a, ast.Starred) for a in node.args):
            raise ExpressionError(f"{name}() takes no *-arguments (in {self.piece(node)})")
        want, got = _ARITY[name], len(node.args)
        if got != want:
            plural = "argument" if want == 1 else "arguments"
            raise ExpressionError(f"{name}() takes {want} {plural}, got {got}")
        return _fold(_Node(name, tuple(self.build(a, depth + 1) for a in node.args)))


def _syntax_message(exc: SyntaxError, src: str, lead: str) -> str:
    lines = src.splitlines() or [""]
    line, col = exc.lineno or 1, exc.offset or 1
    near = lines[line - 1][col - 1 : col + 19].strip() if line <= len(lines) else ""
    # Report positions in the user's text, whose leading whitespace was stripped for parsing.
    if line == 1:
        col += len(lead) - (lead.rfind("\n") + 1)
    line += lead.count("\n")
    where = f"column {col}" if line == 1 else f"line {line}, column {col}"
    msg = f"syntax error at {where}: {exc.msg}" + (f" near {near!r}" if near else "")
    return " ".join(msg.split())


def _compile(text: str) -> _Node:
    if not isinstance(text, str):
        raise TypeError(f"expression must be a str, got {type(text).__name__}")
    if len(text) > MAX_LENGTH:
        raise ExpressionError(f"expression longer than {MAX_LENGTH} characters (got {len(text)})")
    src = text.strip()
    if not src:
        raise ExpressionError("empty expression")
    # Brackets leave no node in the AST, so count them here; this also keeps the parser
    # away from its own nesting limits.
    level = deepest = 0
    for ch in src:
        level += (ch in "([{") - (ch in ")]}")
        deepest = max(deepest, level)
    if deepest > MAX_DEPTH:
        raise ExpressionError(f"expression nested deeper than {MAX_DEPTH} levels")
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # e.g. SyntaxWarning for odd literals
            tree = ast.parse(src, mode="eval")
    except SyntaxError as exc:
        lead = text[: len(text) - len(text.lstrip())]
        raise ExpressionError(_syntax_message(exc, src, lead)) from None
    except RecursionError:
        raise ExpressionError(f"expression nested deeper than {MAX_DEPTH} levels") from None
    except (MemoryError, ValueError) as exc:
        raise ExpressionError(" ".join(f"cannot parse expression: {exc}".split())) from None
    return _Builder(src).build(tree.body, 1)


# --- public API ----------------------------------------------------------------------------


@dataclass(frozen=True)
class Expression:
    """A validated formula in ``t`` (time, seconds).

    Construct with :func:`parse_expression` or ``Expression(text)``; both validate the text
    and raise :class:`ExpressionError` if it is not an allowed formula. Equality and hashing
    use the text only.

    Parameters
    ----------
    text : str
        The formula as the user wrote it.
    """

    text: str
    _root: _Node = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "_root", _compile(self.text))

    def __call__(self, t: ArrayLike) -> FloatArray:
        """Evaluate the formula at times ``t`` (seconds).

        Returns a new float64 array of ``t``'s shape (0-d for scalar ``t``); nan outside a
        function's domain. Same as ``self.jet(t)[0]``.
        """
        return self.jet(t)[0]

    def jet(self, t: ArrayLike) -> Jet:
        """Evaluate the formula and its exact first and second time derivatives.

        Parameters
        ----------
        t : array_like
            Time in seconds.

        Returns
        -------
        value, first, second : numpy.ndarray
            ``f(t)``, ``df/dt`` (per second) and ``d2f/dt2`` (per second squared), each a new
            float64 array of ``t``'s shape (0-d for scalar ``t``); derivatives of a constant
            are zeros. nan where undefined.
        """
        tt = np.asarray(t, dtype=np.float64)
        with np.errstate(all="ignore"):
            v, d1, d2 = _jet(self._root, tt)
        full = [np.array(np.broadcast_to(a, tt.shape), dtype=np.float64) for a in (v, d1, d2)]
        return full[0], full[1], full[2]

    @property
    def depends_on_t(self) -> bool:
        """Whether ``t`` survives constant folding (syntactically, so ``0*t`` counts)."""
        return self._root.op != "const"


def parse_expression(text: str) -> Expression:
    """Parse and validate a formula in ``t`` (time, seconds).

    Parameters
    ----------
    text : str
        Formula using numbers, ``t``, ``pi``, ``e``, ``+ - * / **``, parentheses and the
        functions abs, acos, asin, atan, atan2, cos, cosh, exp, log, log10, sin, sinh, sqrt,
        tan, tanh.

    Returns
    -------
    Expression
        The validated formula.

    Raises
    ------
    ExpressionError
        If the text is empty, too long, too deeply nested, or uses anything else.
    """
    return Expression(text)
