"""Safe files: never half-written outputs, one run per folder, bounded reading of user files.

Every writer in formtrack (run folders, reports, figures, calibrations, poses, sweeps) goes
through :func:`atomic_output` or :func:`atomic_write_text`: the data goes to a temporary name
beside the target and is renamed into place only when complete, so a full disk, a signal or a
crash leaves the old file or nothing, never a partial one. :func:`check_writable` runs before
the work, so a read-only or missing target fails in one line before minutes of simulation.

Output folders are taken with :func:`claim_folder` (a lock for the whole command, staged
writes, whole-folder replacement; :mod:`formtrack.files.folders`); user files are read with
:func:`read_user_text` (regular files only, bounded; :mod:`formtrack.files.reading`); YAML
with :mod:`formtrack.files.yaml12` (YAML 1.2 numbers; imported on use, it needs PyYAML);
native libraries' stderr noise is held back with :func:`quiet_native_stderr`.
"""

from formtrack.files.atomic import (
    atomic_output,
    atomic_write_bytes,
    atomic_write_text,
    check_writable,
    os_error_line,
)
from formtrack.files.folders import claim_folder, folder_in_use, hold_folder
from formtrack.files.reading import MAX_USER_FILE_BYTES, read_user_bytes, read_user_text
from formtrack.files.signals import Terminated, signals_as_exceptions
from formtrack.files.streams import one_line, quiet_native_stderr

__all__ = [
    "MAX_USER_FILE_BYTES",
    "Terminated",
    "atomic_output",
    "atomic_write_bytes",
    "atomic_write_text",
    "check_writable",
    "claim_folder",
    "folder_in_use",
    "hold_folder",
    "one_line",
    "os_error_line",
    "quiet_native_stderr",
    "read_user_bytes",
    "read_user_text",
    "signals_as_exceptions",
]
