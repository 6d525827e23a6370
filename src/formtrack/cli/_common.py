"""What every ``formtrack`` command shares: the one-line-error parser, argument types, the
progress bar, and the one error handler that turns a failure into one line and exit status 2."""

from __future__ import annotations

import argparse
import logging
import sys
import warnings
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import NoReturn

from formtrack.errors import FormtrackError


def positive(text: str) -> float:
    """argparse type: a finite number > 0."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a number, got {text!r}") from None
    if not (value > 0 and value < float("inf")):
        raise argparse.ArgumentTypeError(f"must be > 0, got {text}")
    return value


class Parser(argparse.ArgumentParser):
    """argparse with one-line errors."""

    def error(self, message: str) -> NoReturn:
        line = message.replace("\r", "\\r").replace("\n", "\\n")  # an argument may hold one
        self.exit(2, f"{self.prog}: error: {line} (see {self.prog} --help)\n")


def progress_bar(total: float, label: str) -> tuple[Callable[[float], None], Callable[[], None]]:
    """A tqdm bar over simulated seconds (silent when stderr is not a terminal)."""
    from tqdm import tqdm

    bar = tqdm(
        total=total,
        desc=label,
        unit="s sim",
        delay=1.0,
        disable=None,
        leave=False,
        bar_format="{desc}: {percentage:3.0f}%|{bar}| {n:.1f}/{total:g} s [{elapsed}<{remaining}]",
    )

    def update(t: float) -> None:
        bar.update(min(t, total) - bar.n)

    return update, bar.close


@contextmanager
def compile_notices(args: argparse.Namespace) -> Iterator[None]:
    """The ``formtrack.compile`` logger's messages (the compiled engine's "compiling the fast
    engine once" line, :mod:`formtrack.sim.compiled.warmup`) printed on stderr while a command
    runs, unless it runs with ``--quiet``."""
    if getattr(args, "quiet", False):
        yield
        return
    logger = logging.getLogger("formtrack.compile")
    handler = logging.StreamHandler(sys.stderr)
    handler.setFormatter(logging.Formatter("%(message)s"))
    handler.setLevel(logging.INFO)
    level = logger.level
    logger.addHandler(handler)
    logger.setLevel(logging.INFO)
    try:
        yield
    finally:
        logger.removeHandler(handler)
        logger.setLevel(level)


def run_command(args: argparse.Namespace) -> int:
    """Run the command ``args.func``; any failure a user can cause becomes ONE line on stderr.

    * :class:`FormtrackError` -> ``formtrack: error: <message>``, status 2;
    * any other ``OSError`` (a last resort; writers raise ``OutputError`` at the source) ->
      ``formtrack: error: <path>: <reason>``, status 2;
    * Ctrl-C -> ``formtrack: interrupted``, 130; SIGTERM/SIGHUP while a run folder was being
      staged -> ``formtrack: terminated by SIGTERM``, 128 + the signal.

    Newlines in messages (a file name may hold one) are escaped. Python warnings raised during
    the command (numpy RuntimeWarnings and the like) are held back: dropped when the command
    fails (the error says what went wrong), and summed up in one line after a command that
    succeeds (``formtrack: warning: <first> (and N more)``). A bug (any other exception) still
    gives its traceback, after the warnings.
    """
    from formtrack.files import Terminated, one_line
    from formtrack.files.folders import release_held_folders

    bug: BaseException | None = None
    with warnings.catch_warnings(record=True) as caught, compile_notices(args):
        try:
            try:
                status = int(args.func(args))
            finally:
                release_held_folders()
        except FormtrackError as exc:
            return _fail(one_line(str(exc)))
        except OSError as exc:
            return _fail(_os_line(exc))
        except KeyboardInterrupt:
            print("formtrack: interrupted", file=sys.stderr)
            return 130
        except Terminated as exc:
            print(f"formtrack: {exc}", file=sys.stderr)
            return 128 + exc.signum
        except BaseException as exc:
            bug = exc
    if bug is not None:
        for w in caught:
            warnings.showwarning(w.message, w.category, w.filename, w.lineno)
        raise bug
    if caught:
        first = caught[0]
        more = f" (and {len(caught) - 1} more)" if len(caught) > 1 else ""
        text = one_line(f"{first.category.__name__}: {first.message}")
        print(f"formtrack: warning: {text}{more}", file=sys.stderr)
    return status


def _fail(line: str) -> int:
    print(f"formtrack: error: {line}", file=sys.stderr)
    return 2


def _os_line(exc: OSError) -> str:
    """``path: reason`` of an ``OSError`` nobody turned into an ``OutputError``."""
    from formtrack.files import one_line

    reason = one_line(exc.strerror or str(exc) or exc.__class__.__name__).lower()
    names = [one_line(str(f)) for f in (exc.filename, exc.filename2) if f is not None]
    return f"{' -> '.join(names)}: {reason}" if names else reason


def priority_level(text: str) -> int:
    """``--priority N``: a SCHED_FIFO priority, 1-99."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a whole number, got {text!r}") from None
    if not 1 <= value <= 99:
        raise argparse.ArgumentTypeError(f"must be 1-99 (SCHED_FIFO priorities), got {value}")
    return value
