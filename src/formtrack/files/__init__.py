"""Files that are never half-written, and OS errors as one line.

Every writer in formtrack (run folders, reports, figures, calibrations, poses, sweeps) goes
through :func:`atomic_output` or :func:`atomic_write_text`: the data goes to a temporary name
beside the target and is renamed into place only when complete, so a full disk, a signal or a
crash leaves the old file or nothing, never a partial one. :func:`check_writable` runs before
the work, so a read-only or missing target fails in one line before minutes of simulation.
"""

from formtrack.files.atomic import (
    atomic_output,
    atomic_write_bytes,
    atomic_write_text,
    check_writable,
    os_error_line,
)

__all__ = [
    "atomic_output",
    "atomic_write_bytes",
    "atomic_write_text",
    "check_writable",
    "os_error_line",
]
