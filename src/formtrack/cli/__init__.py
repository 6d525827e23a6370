"""The ``formtrack`` command: a thin layer over the Python API.

Every user error (bad scenario, missing file, unknown preset, bad option) ends with one line
on stderr and exit status 2, and nothing written.

* :func:`main`: the entry point (the ``formtrack`` console script);
* :mod:`~formtrack.cli._common`: the parser, argument types, progress bar and error handler;
* :mod:`~formtrack.cli.run`: ``run``, ``scenarios``, ``validate``, ``animate``, ``reproduce``;
* :mod:`~formtrack.cli.analyze`: ``analyze``;
* :mod:`~formtrack.cli.sweep`: ``sweep``;
* :mod:`~formtrack.cli.live`: ``live``, ``recover``, ``track``, ``calibrate``;
* :mod:`~formtrack.cli.agents`: ``agent`` and ``live --decentralised``;
* :mod:`~formtrack.cli.warmup`: ``warmup``.

Each command is a thin layer over a documented function of :mod:`formtrack.workflows`,
:mod:`formtrack.analysis` or :mod:`formtrack.runtime`; heavy imports are lazy.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from formtrack import __version__
from formtrack.cli._common import Parser, run_command

__all__ = ["build_parser", "main"]


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of ``formtrack``."""
    from formtrack.cli.agents import add_agent_parser
    from formtrack.cli.analyze import add_analyze_parser
    from formtrack.cli.console import add_console_parser
    from formtrack.cli.export import add_export_parser
    from formtrack.cli.live import add_live_parsers
    from formtrack.cli.run import add_run_parsers
    from formtrack.cli.sweep import add_sweep_parser
    from formtrack.cli.warmup import add_warmup_parser

    p = Parser(prog="formtrack", description=__doc__.splitlines()[0] if __doc__ else None)
    p.add_argument("--version", action="version", version=f"formtrack {__version__}")
    sub = p.add_subparsers(dest="command", required=True, parser_class=Parser)
    add_run_parsers(sub)
    add_analyze_parser(sub)
    add_sweep_parser(sub)
    add_live_parsers(sub)
    add_console_parser(sub)
    add_agent_parser(sub)
    add_export_parser(sub)
    add_warmup_parser(sub)
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``formtrack`` console script; returns the exit status."""
    return run_command(build_parser().parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
