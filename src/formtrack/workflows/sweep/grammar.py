"""The value grammar of ``--param PATH=VALUES`` and the grid it spans.

``VALUES`` is a list ``v1,v2,...``, a range ``start:stop:num`` (``numpy.linspace``) or a log
range ``start:stop:num:log`` (``numpy.geomspace``). The grid is the cartesian product of the
parameters' values, the last parameter varying fastest; it is never built as a whole
(:func:`combination` gives one by its index), and its size is checked before any value list
is: ``control.tau=0.1:0.5:1e10`` is refused in one line, not a ``MemoryError``.
"""

from __future__ import annotations

import math
from collections.abc import Iterator, Sequence
from dataclasses import dataclass

import numpy as np

from formtrack.errors import ScenarioError

#: Most combinations one sweep may ask for (and so most values one range may have).
MAX_COMBINATIONS = 10_000_000

Value = float | int | str | bool


@dataclass(frozen=True)
class Param:
    """One ``--param PATH=VALUES``: a dotted scenario key and the values it takes."""

    path: str
    values: tuple[Value, ...]


def _number(text: str, where: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise ScenarioError(f"{where}: {text!r} is not a number") from None
    if not math.isfinite(value):
        raise ScenarioError(f"{where}: values must be finite, got {text}")
    return value


def _scalar(text: str) -> Value:
    t = text.strip()
    low = t.lower()
    if low in ("true", "false"):
        return low == "true"
    try:
        return int(t)
    except ValueError:
        pass
    try:
        value = float(t)
    except ValueError:
        return t
    return int(value) if value.is_integer() and "e" not in low and "." not in t else value


def _tidy(value: float) -> Value:
    # Whole numbers become ints so strict integer fields (robots.count) accept them.
    return int(value) if float(value).is_integer() and abs(value) < 2**53 else float(value)


def _range(parts: list[str], text: str, where: str) -> tuple[Value, ...]:
    start, stop = _number(parts[0], where), _number(parts[1], where)
    num = _number(parts[2], where)
    if not num.is_integer() or num < 1:
        raise ScenarioError(f"{where}: num must be a whole number >= 1, got {parts[2]}")
    if num > MAX_COMBINATIONS:
        raise ScenarioError(
            f"{where}: num must be <= {MAX_COMBINATIONS} (the most variants of one sweep), "
            f"got {parts[2]}"
        )
    if len(parts) == 4:
        if parts[3].strip() != "log":
            raise ScenarioError(f"{where}: unknown spacing {parts[3]!r}; expected 'log'")
        if start <= 0 or stop <= 0:
            raise ScenarioError(
                f"{where}: log spacing needs start and stop > 0, got {parts[0]}:{parts[1]}"
            )
        with np.errstate(all="ignore"):  # an overflow is refused below, in one line
            grid = np.geomspace(start, stop, int(num))
    else:
        with np.errstate(all="ignore"):
            grid = np.linspace(start, stop, int(num))
    if not np.all(np.isfinite(grid)):  # start and stop near the float limits overflow
        raise ScenarioError(f"{where}: the range {text!r} does not fit in a float")
    return tuple(_tidy(float(v)) for v in grid)


def parse_values(text: str, where: str = "--param") -> tuple[Value, ...]:
    """The values of ``v1,v2,...``, ``start:stop:num`` or ``start:stop:num:log``.

    ``start:stop:num`` is ``numpy.linspace(start, stop, num)``; with ``:log`` it is
    ``numpy.geomspace`` (start and stop > 0). Whole numbers come back as ints. ``num`` is at
    most :data:`MAX_COMBINATIONS`.

    Raises
    ------
    ScenarioError
        One line naming ``where``, the rule and the bad text.
    """
    t = text.strip()
    if not t:
        raise ScenarioError(f"{where}: no values given (expected v1,v2,... or start:stop:num)")
    if ":" in t:
        parts = t.split(":")
        if len(parts) not in (3, 4):
            raise ScenarioError(
                f"{where}: a range is start:stop:num or start:stop:num:log, got {text!r}"
            )
        return _range(parts, text, where)
    items = [p.strip() for p in t.split(",")]
    if any(not p for p in items):
        raise ScenarioError(f"{where}: empty value in the list {text!r}")
    if len(items) > MAX_COMBINATIONS:
        raise ScenarioError(f"{where}: at most {MAX_COMBINATIONS} values, got {len(items)}")
    return tuple(_scalar(p) for p in items)


def parse_param(text: str) -> Param:
    """A :class:`Param` from ``PATH=VALUES`` (``control.tau=0.1,0.2``)."""
    path, sep, values = text.partition("=")
    path = path.strip()
    if not sep or not path:
        raise ScenarioError(f"--param needs PATH=VALUES (e.g. control.tau=0.1,0.5), got {text!r}")
    if any(not part.isidentifier() for part in path.split(".")):
        raise ScenarioError(
            f"--param {path}: PATH must be a dotted scenario key like control.tau, got {path!r}"
        )
    return Param(path, parse_values(values, f"--param {path}"))


def grid_size(params: Sequence[Param]) -> int:
    """The number of combinations of ``params``, checked: no key twice, at most
    :data:`MAX_COMBINATIONS`.

    Raises
    ------
    ScenarioError
        A key given twice, or too many combinations (with the limit).
    """
    seen: set[str] = set()
    for p in params:
        if p.path in seen:
            raise ScenarioError(f"--param {p.path} is given twice; give each key once")
        seen.add(p.path)
    total = math.prod(len(p.values) for p in params)
    if total > MAX_COMBINATIONS:
        raise ScenarioError(f"the sweep has {total} combinations; at most {MAX_COMBINATIONS}")
    return total


def combination(params: Sequence[Param], index: int) -> dict[str, Value]:
    """Combination number ``index`` of the product (the last parameter varying fastest)."""
    out: dict[str, Value] = {}
    for p in reversed(params):
        index, j = divmod(index, len(p.values))
        out[p.path] = p.values[j]
    return {p.path: out[p.path] for p in params}


def iter_combinations(params: Sequence[Param], indices: range) -> Iterator[dict[str, Value]]:
    """The combinations numbered ``indices`` (see :func:`combination`), one at a time."""
    for i in indices:
        yield combination(params, i)


def combinations(params: Sequence[Param]) -> list[dict[str, Value]]:
    """The whole product as a list (for small grids; :func:`iter_combinations` streams)."""
    return list(iter_combinations(params, range(grid_size(params))))
