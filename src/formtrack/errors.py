"""The exception tree of formtrack.

Every error a user can cause is a :class:`FormtrackError`; the CLI turns one into a single line
on stderr and exit status 2. Each subclass also derives from the builtin that fits it, so code
that catches ``ValueError`` or ``OSError`` keeps working.
"""

from __future__ import annotations


class FormtrackError(Exception):
    """Base class of every error formtrack raises on purpose."""


class ScenarioError(FormtrackError, ValueError):
    """A scenario (file, preset or object) is malformed or invalid.

    The message names the field path, the rule and the bad value, e.g.
    ``control.k must be > 0, got -0.5``.
    """


class FormationError(FormtrackError, ValueError):
    """A formation's parent map or offsets are not a leader-rooted tree (one leader, no
    cycle, parents inside the formation, a zero offset row for the leader)."""


class LawError(FormtrackError, ValueError):
    """A control law was built with a bad name, velocity mode, gain or filter constant, or
    evaluated without the velocities it needs.

    The message names the parameter, the rule and the value, e.g.
    ``approximate velocities need tau > 0, got -0.3``.
    """


class SafetyStop(FormtrackError):
    """A safety rule stopped a run (watchdog, boundary, collision)."""


class RobotLinkError(FormtrackError, OSError):
    """A robot link (serial port, emulator, network) failed."""


class TransportError(FormtrackError, OSError):
    """The agents' middleware failed: a session that cannot open (a port in use, an endpoint
    Zenoh refuses), an agent that died or went silent past its timeout."""


class OutputError(FormtrackError, OSError):
    """A file or folder could not be written (read-only, missing, full disk, not a folder).

    The message names the path and the reason on one line.
    """


class ExpressionError(FormtrackError, ValueError):
    """A path formula was rejected (syntax, a name or construct not allowed, too large).

    Parameters
    ----------
    reason : str
        One-line explanation that shows the offending piece of the formula.
    """

    def __init__(self, reason: str) -> None:
        super().__init__(reason)
        self.reason = reason


class NonFiniteError(FormtrackError, ArithmeticError):
    """A run's state or a metric became NaN or infinite (a diverging or overflowing loop).

    The message names the time, the robot and the likely cause (a sampling period beyond the
    stability limit, a path that is not finite, gains too large).
    """


class ConsoleInputError(FormtrackError, ValueError):
    """An operator console input or command was refused (unknown field, a value out of its
    bounds, a path that cannot be driven). The message names the field, the rule and the value."""


class SolverBudgetError(FormtrackError, RuntimeError):
    """The adaptive solver used up its budget of right-hand-side evaluations."""
