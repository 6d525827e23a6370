"""``formtrack analyze``: what the theory predicts for a scenario.

Registered on the main parser by :func:`add_analyze_parser`; a bad scenario raises
:class:`~formtrack.errors.ScenarioError`, which ``formtrack.cli.main`` turns into one line on
stderr and exit status 2.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

from formtrack.errors import FormtrackError, OutputError
from formtrack.files import check_writable, os_error_line


def add_analyze_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Add the ``analyze`` subcommand to the ``subparsers`` of the main parser."""
    a: argparse.ArgumentParser = subparsers.add_parser(
        "analyze",
        help="predict spectra, steady states, bounds and sampled-data limits of a scenario",
    )
    a.add_argument("scenario", help="scenario YAML file or preset name")
    a.add_argument("--json", action="store_true", help="print one JSON object on stdout")
    a.add_argument(
        "--plot", type=Path, metavar="DIR", default=None,
        help="write Bode, string-stability and stability-map figures into DIR",
    )  # fmt: skip
    a.add_argument(
        "--force", action="store_true",
        help="with --plot: write into DIR even if it is not empty (the figures are replaced)",
    )  # fmt: skip
    a.set_defaults(func=_cmd_analyze)
    return a


def _cmd_analyze(args: argparse.Namespace) -> int:
    from formtrack.analysis.report import analyze
    from formtrack.scenario import load_scenario

    scenario = load_scenario(args.scenario)
    if args.plot is not None:
        check_plot_folder(args.plot, args.force)
    result = analyze(scenario)
    written: list[Path] = []
    if args.plot is not None:
        from formtrack.plotting.analysis import write_analysis_plots

        try:
            written = write_analysis_plots(scenario, args.plot)
        except OutputError:
            raise
        except OSError as exc:
            raise OutputError(f"--plot {os_error_line(args.plot, exc)}") from None
    if args.json:
        if written:
            result["plots"] = [str(p) for p in written]
        print(json.dumps(result, allow_nan=False))
    else:
        print(summary(result, written))
    return 0


def check_plot_folder(folder: Path, force: bool) -> None:
    """Refuse, before the work, a ``--plot`` folder that is a file, holds anything (unless
    ``force``) or cannot be written."""
    if folder.exists() and not folder.is_dir():
        raise OutputError(f"--plot {folder}: exists and is not a folder")
    if folder.is_dir() and any(folder.iterdir()) and not force:
        raise FormtrackError(
            f"--plot {folder}: folder exists and is not empty; pass --force to replace its figures"
        )
    check_writable(folder, what="--plot")


#: Per-robot values printed in full up to this many; beyond, the first and last few.
SUMMARY_MAX_VALUES = 10


def _vec(v: list[Any] | None, digits: int = 4, prefix: str = "R", skip_none: bool = False) -> str:
    if v is None:
        return "-"
    rows = [i for i, x in enumerate(v) if not (skip_none and x is None)]
    cut = len(rows) > SUMMARY_MAX_VALUES
    if cut:
        rows = rows[:4] + rows[-3:]
    items = [f"{prefix}{i + 1} " + ("-" if v[i] is None else f"{v[i]:.{digits}g}") for i in rows]
    if cut:
        items[4:4] = ["..."]
        items.append(f"({len(v)} values; --json for all)")
    return "  ".join(items)


def summary(result: dict[str, Any], written: list[Path] | None = None) -> str:
    """A short human table of an :func:`~formtrack.analysis.report.analyze` result."""
    spec = ", ".join(
        f"{m['value']:.4g} x{m['multiplicity']}"
        + (
            f" (Jordan {'+'.join(map(str, m['jordan_blocks']))})"
            if max(m["jordan_blocks"]) > 1
            else ""
        )
        for m in result["spectrum"]
    )
    deltas = result["steady_state_delta_amplitude"]
    n = result["n_robots"]
    ss = result["string_stability"]
    sampled = result["sampled"]
    rows = [
        ("scenario", f"{result['scenario'] or '(unnamed)'}: {result['law']}, n = {n}"),
        ("spectrum (one axis)", spec),
        ("hurwitz", "yes" if result["hurwitz"] else "NO"),
        ("slowest decay", f"t^{result['decay']['power']} exp(-{result['decay']['rate']:.4g} t)"),
        ("steady ||e_i|| (circle)", _vec(result["steady_state_amplitude"])),
        ("steady ||delta_j||", _vec(deltas, prefix="d", skip_none=True)),
        ("delta bound (27)", "-" if result["delta_bound"] is None else
            f"{result['delta_bound']:.4g} m/s (actual {result['delta_amplitude'] or 0:.4g})"),
        ("ultimate bound ||e_i||", _vec(result["ultimate_bound"]["errors"])),
        ("string stability", f"peak follower ratio {ss['follower_peak']:.4g} ({ss['excitation']})"
            if ss["follower_peak"] is not None else "-"),
        ("max stable dt", f"{result['max_stable_dt']:.6g} s (sampled engine)"),
        ("at simulation.dt", f"dt = {sampled['dt']:g} s: spectral radius "
            f"{sampled['spectral_radius']:.6g}, {'stable' if sampled['stable'] else 'UNSTABLE'}"),
    ]  # fmt: skip
    rows.append(("numerical checks", result["numerical_checks"]))
    if result["overflow"] is not None:
        keys = ", ".join(result["overflow"]["keys"])
        rows.append(("overflow", f"{keys}: some entries beyond the float range (null in --json)"))
    for note in result["model_notes"]:
        rows.append(("note", note))
    if written:
        rows.append(("wrote", ", ".join(str(p) for p in written)))
    width = max(len(k) for k, _ in rows)
    return "\n".join(f"{k:<{width}}  {v}" for k, v in rows)
