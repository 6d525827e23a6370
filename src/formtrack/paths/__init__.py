"""Marching paths m(t) with exact first and second derivatives.

Every path is a :class:`Path`: ``m, dm, ddm = path.jet(t)``. Paths that are constants plus
a ramp plus sinusoids also give their :class:`PolyHarmonic` form, which the exact engine and
the frequency-domain analysis use.
"""

from formtrack.paths.analytic import Circle, Lemniscate, Line
from formtrack.paths.base import Path, PolyHarmonic
from formtrack.paths.formula import Formula
from formtrack.paths.operator import OperatorPath, Recorded
from formtrack.paths.spline import Waypoints

__all__ = [
    "Circle",
    "Formula",
    "Lemniscate",
    "Line",
    "OperatorPath",
    "Path",
    "PolyHarmonic",
    "Recorded",
    "Waypoints",
]
