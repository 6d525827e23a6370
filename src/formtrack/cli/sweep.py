"""``formtrack sweep``: the parameter-sweep subcommand (hooked into :mod:`formtrack.cli`)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any


def _workers(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a whole number, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1, got {text}")
    return value


def _cmd_sweep(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from formtrack.scenario import load_scenario
    from formtrack.workflows.sweep import parse_param, run_sweep

    scenario = load_scenario(args.scenario)
    params = [parse_param(p) for p in args.param]
    out = args.out if args.out is not None else Path("sweeps") / (scenario.name or "sweep")
    bar: Any = tqdm(desc="sweep", unit="variant", disable=None, leave=False, delay=1.0)

    def update(done: int, total: int) -> None:
        bar.total = total
        bar.update(done - bar.n)

    try:
        result = run_sweep(
            scenario,
            params,
            out,
            workers=args.workers,
            scheduler=args.scheduler,
            chunk_size=args.chunk_size,
            force=args.force,
            plot=not args.no_plot,
            progress=update,
        )
    except KeyboardInterrupt as exc:  # the pool's workers ignore SIGINT: this is the one line
        bar.close()
        print(f"formtrack: {str(exc) or 'interrupted'}", file=sys.stderr)
        return 130
    finally:
        bar.close()
    if not args.quiet:
        reused = f", {result.chunks_reused} reused" if result.chunks_reused else ""
        print(
            f"{result.rows} variants in {result.chunks_run} chunks run{reused}; "
            f"wrote {result.results}" + (f" and {result.plot}" if result.plot else "")
        )
    return 0


def add_sweep_parser(subparsers: Any) -> None:
    """Add ``sweep`` to the ``formtrack`` subcommands (``subparsers`` of argparse)."""
    sw = subparsers.add_parser(
        "sweep",
        help="run a scenario over a grid of parameter values and tabulate the metrics",
        description=(
            "Run every combination of the --param values and write DIR/results.csv (one row "
            "per combination: the parameters, then e_tilde, delta_tilde, final_error_norm, "
            "steady_state_amplitude_max, min_inter_robot_distance) and DIR/results.png. "
            "An interrupted sweep resumes when run again with the same arguments."
        ),
    )
    sw.add_argument("scenario", help="scenario YAML file or preset name")
    sw.add_argument(
        "--param",
        action="append",
        required=True,
        metavar="PATH=VALUES",
        help="a dotted scenario key and its values: v1,v2,... or start:stop:num[:log] "
        "(repeat for a cartesian product)",
    )
    sw.add_argument("--out", type=Path, default=None, help="output folder (default sweeps/NAME)")
    sw.add_argument(
        "--workers", type=_workers, default=None, help="local worker processes (default: cores)"
    )
    sw.add_argument(
        "--scheduler", default=None, metavar="ADDRESS", help="run on a Dask cluster (tcp://...)"
    )
    sw.add_argument(
        "--chunk-size", type=_workers, default=None, help="variants per job (default: automatic)"
    )
    sw.add_argument("--force", action="store_true", help="start over in a folder of another sweep")
    sw.add_argument("--no-plot", action="store_true", help="skip results.png")
    sw.add_argument("--quiet", action="store_true", help="print nothing on success")
    sw.set_defaults(func=_cmd_sweep)
