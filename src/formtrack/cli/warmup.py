"""``formtrack warmup``: compile the fast engine's kernels ahead of time."""

from __future__ import annotations

import argparse
from typing import Any


def _cmd_warmup(args: argparse.Namespace) -> int:
    from formtrack.sim.compiled.warmup import warm_kernels

    line = warm_kernels(None if args.quiet else lambda s: print(f"warmup: {s}", flush=True))
    print(line)
    return 0


def add_warmup_parser(sub: Any) -> None:
    """Add ``warmup`` to ``sub``."""
    w = sub.add_parser(
        "warmup",
        help="compile every kernel of the compiled engine into numba's cache ahead of time",
        description="Compile every specialisation of the compiled engine's kernels into numba's "
        "on-disk cache (where runs look for them), so that the first compiled run starts at "
        "once. One line per step, then 'compiled N kernels in S s into CACHE'.",
    )
    w.add_argument("--quiet", action="store_true", help="print only the summary line")
    w.set_defaults(func=_cmd_warmup)
