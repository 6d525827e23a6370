"""``formtrack export``: a run folder as an MCAP file or a ROS 2 bag (hooked into
:mod:`formtrack.cli`; the work is :func:`formtrack.workflows.export.export_run`)."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any


def foxglove_address(text: str) -> tuple[str, int]:
    """argparse type of ``--foxglove [HOST:]PORT``: loopback (127.0.0.1) unless a host is
    given; port 0 takes any free port."""
    host, sep, port_text = text.rpartition(":")
    host = host.strip("[]") if sep else "127.0.0.1"
    try:
        port = int(port_text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be [HOST:]PORT, got {text!r}") from None
    if not 0 <= port <= 65535:
        raise argparse.ArgumentTypeError(f"the port must be 0-65535, got {port}")
    if sep and not host:
        raise argparse.ArgumentTypeError(
            f"must be [HOST:]PORT with a host before ':', got {text!r}"
        )
    return host, port


def _cmd_export(args: argparse.Namespace) -> int:
    from formtrack.workflows.export import export_run

    out = export_run(args.run_dir, args.to, args.out, storage=args.storage, force=args.force)
    if not args.quiet:
        print(f"wrote {out}")
    return 0


def add_export_parser(subparsers: Any) -> None:
    """Add ``export`` to the ``formtrack`` subcommands (``subparsers`` of argparse)."""
    ex = subparsers.add_parser(
        "export",
        help="write a run folder as an MCAP file (Foxglove) or a ROS 2 bag",
        description=(
            "Write the run in RUN_DIR (any folder with a trajectory.csv: simulated, sampled, "
            "live, console, recovered) as an MCAP file of Foxglove messages (--to mcap, "
            "default RUN_DIR/run.mcap) or a ROS 2 bag folder of standard ROS messages "
            "(--to rosbag2, default RUN_DIR/rosbag2). Topics: docs/formats.md. "
            "Needs the formats extra: pip install 'formtrack[formats]'."
        ),
    )
    ex.add_argument("run_dir", type=Path, metavar="RUN_DIR", help="the run folder")
    ex.add_argument("--to", required=True, choices=("mcap", "rosbag2"), help="the format")
    ex.add_argument("--out", type=Path, default=None, help="output file or bag folder")
    ex.add_argument(
        "--storage",
        choices=("mcap", "sqlite3"),
        default="mcap",
        help="a bag's storage (default mcap)",
    )
    ex.add_argument("--force", action="store_true", help="replace an existing output")
    ex.add_argument("--quiet", action="store_true", help="print nothing on success")
    ex.set_defaults(func=_cmd_export)
