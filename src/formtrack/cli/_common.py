"""What every ``formtrack`` command shares: the one-line-error parser, argument types, the
progress bar, and the one error handler that turns a failure into one line and exit status 2."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable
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
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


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


def run_command(args: argparse.Namespace) -> int:
    """Run the command ``args.func``; a :class:`FormtrackError` becomes one line and status 2."""
    try:
        return int(args.func(args))
    except FormtrackError as exc:
        print(f"formtrack: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("formtrack: interrupted", file=sys.stderr)
        return 130
