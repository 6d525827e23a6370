"""``formtrack console``: drive the leader from a web page and watch the run live.

A thin layer over :func:`formtrack.console.run.run_console` (the Python API); the protocol
and the security model are in ``docs/console.md``.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from formtrack.cli._common import positive, priority_level
from formtrack.console import DEFAULT_HOST, DEFAULT_PORT


def _port(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a whole number, got {text!r}") from None
    if not 0 <= value <= 65535:
        raise argparse.ArgumentTypeError(f"must be 0-65535 (0: any free port), got {value}")
    return value


def _cmd_console(args: argparse.Namespace) -> int:
    from formtrack.console.run import run_console

    return run_console(
        args.scenario,
        emulate=args.emulate,
        host=args.host,
        port=args.port,
        out=args.out,
        duration=args.duration,
        speed=args.speed,
        token=args.token,
        open_browser=args.open,
        priority=args.priority,
    )


def add_console_parser(sub: Any) -> None:
    """Add ``console`` to the ``formtrack`` sub-parsers."""
    c = sub.add_parser(
        "console",
        help="serve the operator console: drive the leader online, watch the run live",
    )
    c.add_argument("scenario", help="scenario YAML file or preset name (e.g. operator-exp1)")
    c.add_argument(
        "--emulate",
        action="store_true",
        help="emulated Creates and the synthetic camera (the live loop, no hardware)",
    )
    c.add_argument(
        "--host", default=DEFAULT_HOST, help=f"address to listen on (default {DEFAULT_HOST})"
    )
    c.add_argument(
        "--port",
        type=_port,
        default=DEFAULT_PORT,
        help=f"port (default {DEFAULT_PORT}; 0: any free)",
    )
    c.add_argument("--out", type=Path, default=None, help="run folder (default runs/console-...)")
    c.add_argument(
        "--duration",
        type=positive,
        default=None,
        help="seconds after start (default: until finish)",
    )
    c.add_argument(
        "--speed",
        type=positive,
        default=1.0,
        help="simulated robots: simulated s per s (default 1)",
    )
    c.add_argument("--token", default=None, help="access token (default: random, in the URL)")
    c.add_argument("--open", action="store_true", help="open the console in a browser")
    c.add_argument(
        "--priority",
        type=priority_level,
        default=None,
        metavar="N",
        help="run the loop at real-time priority N, 1-99 (Linux SCHED_FIFO; needs root or "
        "an rtprio limit)",
    )
    c.set_defaults(func=_cmd_console)
