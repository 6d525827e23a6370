"""``python -m formtrack.sim.compiled --warmup``: compile every kernel into numba's cache
(as ``formtrack warmup``; :func:`formtrack.sim.compiled.warmup.warm_kernels`)."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence


def main(argv: Sequence[str] | None = None) -> int:
    """Run the warmup; errors a user can cause are one line on stderr and status 2."""
    from formtrack.errors import FormtrackError
    from formtrack.sim.compiled.warmup import warm_kernels

    p = argparse.ArgumentParser(prog="python -m formtrack.sim.compiled")
    p.add_argument("--warmup", action="store_true", help="compile every kernel ahead of time")
    p.add_argument("--quiet", action="store_true", help="print only the summary line")
    args = p.parse_args(argv)
    if not args.warmup:
        p.error("nothing to do: pass --warmup")
    try:
        line = warm_kernels(None if args.quiet else lambda s: print(s, flush=True))
    except (FormtrackError, OSError) as exc:
        text = str(exc).replace("\r", "\\r").replace("\n", "\\n")
        print(f"{p.prog}: error: {text}", file=sys.stderr)
        return 2
    print(line)
    return 0


if __name__ == "__main__":
    sys.exit(main())
