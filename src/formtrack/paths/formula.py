"""Paths given as formulas in ``t``, e.g. ``x: "3 + cos(0.2*t)"``.

The formulas go through the restricted parser of :mod:`formtrack.paths.expression`: nothing a
user writes is ever passed to ``eval`` or ``exec``; derivatives are exact (forward-mode jets).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from formtrack._types import FloatArray
from formtrack.paths.base import Path
from formtrack.paths.expression import Expression, parse_expression


@dataclass(frozen=True, eq=False)
class Formula(Path):
    """m(t) = [x(t), y(t)] from two parsed expressions."""

    x: Expression
    y: Expression

    @classmethod
    def parse(cls, x: str, y: str) -> Formula:
        """Parse both coordinates; raises ``ExpressionError`` naming what is not allowed."""
        return cls(parse_expression(x), parse_expression(y))

    def jet(self, t: npt.ArrayLike) -> tuple[FloatArray, FloatArray, FloatArray]:
        tt = np.asarray(t, dtype=np.float64)
        jx, jy = self.x.jet(tt), self.y.jet(tt)
        m, dm, ddm = (np.stack([a, b], axis=-1) for a, b in zip(jx, jy, strict=True))
        return m, dm, ddm
