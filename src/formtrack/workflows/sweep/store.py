"""The sweep folder: the manifest ``sweep.json``, the chunk files and ``results.csv``.

``sweep.json`` holds the sweep's definition (scenario, parameters, chunk size) and, under
``"chunks"``, the row count and SHA-256 of every chunk file written. A resumed sweep trusts a
chunk file only if both match; a missing, empty, truncated or altered chunk is run again. A
manifest that is not the JSON formtrack wrote is refused in one line (``--force`` starts
over). Every file is written through :func:`formtrack.files.atomic_output`.
"""

from __future__ import annotations

import csv
import hashlib
import io
import json
import shutil
from collections.abc import Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any

from formtrack.errors import FormtrackError
from formtrack.files import atomic_write_bytes, atomic_write_text, check_writable, os_error_line

RESULTS_FILE = "results.csv"
PLOT_FILE = "results.png"
MANIFEST_FILE = "sweep.json"
CHUNKS_DIR = "chunks"
#: Keys of the manifest that define the sweep (the rest records its progress).
DEFINITION = ("version", "scenario", "params", "chunk_size")


def chunk_file(folder: Path, index: int) -> Path:
    """The file of chunk ``index``."""
    return folder / CHUNKS_DIR / f"chunk-{index:06d}.csv"


def csv_bytes(header: Sequence[str], rows: Sequence[Sequence[Any]]) -> bytes:
    """``rows`` under ``header`` as CSV (floats with ``repr``, so doubles come back exactly)."""
    buf = io.StringIO(newline="")
    w = csv.writer(buf)
    w.writerow(header)
    for row in rows:
        w.writerow([repr(v) if isinstance(v, float) else v for v in row])
    return buf.getvalue().encode("utf-8")


def digest(data: bytes) -> str:
    """SHA-256 of ``data`` (hex)."""
    return hashlib.sha256(data).hexdigest()


class Store:
    """A sweep folder being written: its manifest, and the chunks verified so far.

    Parameters
    ----------
    folder : the sweep's folder
    definition : the manifest's definition keys (:data:`DEFINITION`)
    """

    def __init__(self, folder: Path, definition: Mapping[str, Any]) -> None:
        self.folder = folder
        self.definition = dict(definition)
        self.chunks: dict[str, list[Any]] = {}
        self.created: list[Path] = []  # what this run made, removed if it fails to start
        self._unsaved = 0

    def open(self, force: bool) -> None:
        """Check the folder and take it: resume the same sweep, or start one.

        Raises
        ------
        FormtrackError
            The folder is not a folder, holds another sweep or something else (without
            ``force``), its manifest is corrupt (without ``force``), or it cannot be written.
        """
        folder = self.folder
        mf = folder / MANIFEST_FILE
        if folder.exists() and not folder.is_dir():
            raise FormtrackError(f"--out {folder}: exists and is not a folder")
        check_writable(folder, what="--out")
        if mf.exists() and not force:
            old = self._read_manifest(mf)
            if {k: old.get(k) for k in DEFINITION} != self.definition:
                raise FormtrackError(
                    f"--out {folder}: holds a different sweep (scenario, parameters or chunk "
                    "size); use another folder, or pass --force to start over"
                )
            recorded = old.get("chunks", {})
            if not isinstance(recorded, dict):
                raise FormtrackError(f"--out {mf}: corrupt manifest ('chunks' is not a table); "
                                     "pass --force to start over")  # fmt: skip
            self.chunks = recorded
        elif mf.exists():  # --force: start over, leaving nothing of the other sweep
            self._remove(folder / CHUNKS_DIR)
            for name in (RESULTS_FILE, PLOT_FILE):
                try:
                    (folder / name).unlink(missing_ok=True)
                except OSError as exc:
                    raise FormtrackError(f"--out {os_error_line(folder / name, exc)}") from None
        elif folder.is_dir() and any(folder.iterdir()) and not force:
            raise FormtrackError(
                f"--out {folder}: folder exists and is not a sweep; pass --force to use it anyway"
            )
        for path in (folder, folder / CHUNKS_DIR):
            if not path.exists():
                try:
                    path.mkdir()
                except OSError as exc:
                    raise FormtrackError(f"--out {os_error_line(path, exc)}") from None
                self.created.append(path)
        if not mf.exists():
            self.created.append(mf)
        self.save()

    def _read_manifest(self, mf: Path) -> dict[str, Any]:
        try:
            data = json.loads(mf.read_bytes().decode("utf-8"))
        except OSError as exc:
            raise FormtrackError(f"--out {os_error_line(mf, exc)}") from None
        except (UnicodeDecodeError, ValueError) as exc:
            reason = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
            raise FormtrackError(
                f"--out {mf}: corrupt manifest ({reason}); pass --force to start over"
            ) from None
        if not isinstance(data, dict):
            raise FormtrackError(
                f"--out {mf}: corrupt manifest (not a JSON object); pass --force to start over"
            )
        return data

    def _remove(self, path: Path) -> None:
        try:
            shutil.rmtree(path)
        except FileNotFoundError:
            pass
        except OSError as exc:
            raise FormtrackError(f"--out {os_error_line(path, exc)}") from None

    def abandon(self) -> None:
        """Remove what :meth:`open` created (the run failed before any chunk was written)."""
        for path in reversed(self.created):
            if path.is_dir():
                shutil.rmtree(path, ignore_errors=True)
            else:
                path.unlink(missing_ok=True)
        self.created = []

    def save(self) -> None:
        """Write the manifest (definition and the chunks recorded so far)."""
        text = json.dumps({**self.definition, "chunks": self.chunks}, indent=1)
        atomic_write_text(self.folder / MANIFEST_FILE, text)
        self._unsaved = 0

    def verified(self, index: int, rows: int) -> bool:
        """Whether chunk ``index`` is on disk with ``rows`` rows and its recorded checksum."""
        entry = self.chunks.get(str(index))
        if not (isinstance(entry, list) and len(entry) == 2 and entry[0] == rows):
            return False
        try:
            data = chunk_file(self.folder, index).read_bytes()
        except OSError:
            return False
        return digest(data) == entry[1] and _count_rows(data) == rows

    def write_chunk(self, index: int, data: bytes, rows: int, save_every: int = 1) -> None:
        """Write chunk ``index`` and record it; the manifest is rewritten every
        ``save_every`` chunks (and by :meth:`save`), so a chunk written but not yet recorded
        is simply run again on resume."""
        atomic_write_bytes(chunk_file(self.folder, index), data)
        self.chunks[str(index)] = [rows, digest(data)]
        self.created = []  # from now on the folder holds results worth keeping
        self._unsaved += 1
        if self._unsaved >= save_every:
            self.save()

    def rows(self, index: int) -> Iterator[list[str]]:
        """The data rows of verified chunk ``index``."""
        data = chunk_file(self.folder, index).read_bytes()
        reader = csv.reader(io.StringIO(data.decode("utf-8"), newline=""))
        next(reader)
        yield from reader


def _count_rows(data: bytes) -> int:
    try:
        rows = list(csv.reader(io.StringIO(data.decode("utf-8"), newline="")))
    except (UnicodeDecodeError, csv.Error):
        return -1
    return len(rows) - 1
