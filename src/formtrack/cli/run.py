"""``formtrack run``, ``scenarios``, ``validate``, ``animate`` and ``reproduce``."""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from formtrack.cli._common import positive, progress_bar
from formtrack.cli.export import foxglove_address

DEFAULT_SCENARIO = "paper-fig5a"


def _cmd_run(args: argparse.Namespace) -> int:
    from formtrack.scenario import load_scenario
    from formtrack.workflows.runs import check_output_folder, run_scenario

    for flag, given in (("--mcap", args.mcap), ("--foxglove", args.foxglove is not None)):
        if given and args.metrics_only:
            from formtrack.errors import FormtrackError

            raise FormtrackError(f"{flag} needs the trajectory; it cannot go with --metrics-only")
    if args.foxglove is not None:
        from formtrack.formats import require

        require("foxglove", "--foxglove")
    scenario = load_scenario(args.scenario)
    if args.out is not None:
        check_output_folder(args.out, args.force)
    update, close = progress_bar(scenario.simulation.t_final, scenario.name or "run")
    if args.metrics_only:
        from formtrack.workflows.runs import run_metrics

        try:
            done = run_metrics(scenario, args.out, force=args.force, progress=update)
        finally:
            close()
        if not args.quiet:
            m = done.metrics
            print(
                f"{done.scenario.name or '(unnamed)'}: n = {m.n_robots}, engine {done.engine}, "
                f"{done.wall_time:.2f} s; e_tilde {m.e_tilde:.6g}, final_error_norm "
                f"{m.final_error_norm:.6g}; wrote {done.folder}"
            )
        return 0
    try:
        result = run_scenario(
            scenario,
            args.out,
            figures=not args.no_figures,
            force=args.force,
            progress=update,
            mcap=args.mcap,
        )
    finally:
        close()
    if not args.quiet:
        print(_summary(result))
    if args.foxglove is not None:
        host, port = args.foxglove
        _play(result, host, port, args.speed)
    return 0


def _play(result: Any, host: str, port: int, speed: float) -> None:
    """Play the run to Foxglove (``--foxglove``), telling on stderr where to connect."""
    import sys

    from formtrack.workflows.export import run_data, stream_run

    def announce(url: str) -> None:
        print(
            f"formtrack: Foxglove: open {url} (plays once a client subscribes; Ctrl-C stops)",
            file=sys.stderr,
            flush=True,
        )

    run = run_data(result.trajectory, result.scenario, metrics=result.metrics.to_dict())
    stream_run(run, host, port, speed, announce)


def _summary(result: Any) -> str:
    m, traj = result.metrics, result.trajectory
    rows = [
        (
            "scenario",
            f"{result.scenario.name or '(unnamed)'}: {traj.metadata.get('law')}, "
            f"n = {m.n_robots}, t_f = {m.t_final:g} s",
        ),
        (
            "engine",
            f"{traj.metadata.get('engine')} ({traj.metadata.get('solver', '-')}), "
            f"{result.wall_time:.2f} s",
        ),
        ("e_tilde", f"{m.e_tilde:.6g}"),
        ("delta_tilde", "-" if m.delta_tilde is None else f"{m.delta_tilde:.6g}"),
        ("final_error_norm", f"{m.final_error_norm:.6g}"),
        ("steady_state_amplitude", _amplitudes(m.steady_state_amplitude)),
        ("wrote", str(result.folder)),
    ]
    width = max(len(k) for k, _ in rows)
    return "\n".join(f"{k:<{width}}  {v}" for k, v in rows)


def _amplitudes(amp: Sequence[float], most: int = 10) -> str:
    """Per-robot amplitudes for the summary: every robot up to ``most``, else the largest,
    R1 and the leader (the full list is in metrics.json)."""
    if len(amp) <= most:
        return "  ".join(f"R{i + 1} {a:.4g}" for i, a in enumerate(amp))
    worst = max(range(len(amp)), key=amp.__getitem__)
    return (
        f"largest R{worst + 1} {amp[worst]:.4g}  R1 {amp[0]:.4g}  leader R{len(amp)} "
        f"{amp[-1]:.4g}  (all {len(amp)} in metrics.json)"
    )


def _cmd_scenarios(args: argparse.Namespace) -> int:
    from formtrack.scenario import load_scenario
    from formtrack.scenario.presets import preset_descriptions, preset_path

    if args.show:
        load_scenario(args.show)  # validates, and names close presets on a typo
        if Path(args.show).is_file():  # a scenario file: its YAML as written
            from formtrack.files import read_user_text

            print(read_user_text(Path(args.show), ""), end="")
        else:
            print(preset_path(args.show).read_text(encoding="utf-8"), end="")
        return 0
    items = preset_descriptions()
    width = max(len(k) for k in items)
    for name, text in items.items():
        print(f"{name:<{width}}  {text}")
    return 0


def _cmd_validate(args: argparse.Namespace) -> int:
    from formtrack.scenario import load_scenario

    s = load_scenario(args.scenario)
    law = s.build_law()
    print(
        f"ok: {s.name or args.scenario}: {s.n_robots} {s.robots.model} robots, {law.label}, "
        f"{s.path.type} path, {s.simulation.mode} t_f = {s.simulation.t_final:g} s"
    )
    return 0


def _cmd_reproduce(args: argparse.Namespace) -> int:
    from formtrack.workflows.reproduce import reproduce
    from formtrack.workflows.runs import check_output_folder

    check_output_folder(args.out, args.force)
    report = reproduce(args.out, progress=not args.quiet, force=args.force)
    if not args.quiet:
        print(f"wrote {report}")
    return 0


def _cmd_animate(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from formtrack.workflows.animate import animate_run

    bar = tqdm(desc="animate", unit="frame", disable=None, leave=False)

    def update(done: int, total: int) -> None:
        bar.total = total
        bar.update(done - bar.n)

    try:
        out = animate_run(
            args.run_dir,
            args.out,
            fps=args.fps,
            speed=args.speed,
            trail=args.trail,
            progress=update,
        )
    finally:
        bar.close()
    if not args.quiet:
        print(f"wrote {out}")
    return 0


def add_run_parsers(sub: Any) -> None:
    """Add ``run``, ``scenarios``, ``validate``, ``animate`` and ``reproduce`` to ``sub``."""

    r = sub.add_parser("run", help="simulate a scenario file or preset and write a run folder")
    r.add_argument(
        "scenario",
        nargs="?",
        default=DEFAULT_SCENARIO,
        help=f"scenario YAML file or preset name (default: {DEFAULT_SCENARIO})",
    )
    r.add_argument(
        "--out", type=Path, default=None, help="output folder (default: a new folder under runs/)"
    )
    r.add_argument(
        "--force", action="store_true", help="replace a non-empty --out (the whole folder)"
    )
    r.add_argument("--no-figures", action="store_true", help="skip figures/")
    r.add_argument(
        "--metrics-only",
        action="store_true",
        help="write only metrics.json (no trajectory, no figures): for very large runs",
    )
    r.add_argument(
        "--mcap",
        action="store_true",
        help="also write run.mcap (Foxglove; docs/formats.md; the formats extra)",
    )
    r.add_argument(
        "--foxglove",
        type=foxglove_address,
        default=None,
        metavar="[HOST:]PORT",
        help="then play the run to Foxglove over a WebSocket server (loopback unless HOST)",
    )
    r.add_argument(
        "--speed", type=positive, default=1.0, help="--foxglove: times real time (default 1)"
    )
    r.add_argument("--quiet", action="store_true", help="print nothing on success")
    r.set_defaults(func=_cmd_run)

    s = sub.add_parser("scenarios", help="list the bundled presets")
    s.add_argument("--show", metavar="PRESET|FILE", help="print one preset's (or file's) YAML")
    s.set_defaults(func=_cmd_scenarios)

    v = sub.add_parser("validate", help="check a scenario file without running it")
    v.add_argument("scenario")
    v.set_defaults(func=_cmd_validate)

    a = sub.add_parser("animate", help="render a run folder as a GIF or MP4")
    a.add_argument("run_dir", type=Path, help="a folder written by formtrack run (or a live run)")
    a.add_argument(
        "--out", type=Path, default=None, help="output .gif or .mp4 (default RUN_DIR/animation.gif)"
    )
    a.add_argument("--fps", type=positive, default=20.0, help="frames per second (default 20)")
    a.add_argument(
        "--speed", type=positive, default=4.0, help="run seconds per animation second (default 4)"
    )
    a.add_argument(
        "--trail", type=positive, default=8.0, help="trail length in run seconds (default 8)"
    )
    a.add_argument("--quiet", action="store_true")
    a.set_defaults(func=_cmd_animate)

    rp = sub.add_parser(
        "reproduce", help="regenerate the paper's figures and Table 1 with a report"
    )
    rp.add_argument("--out", type=Path, default=Path("reproduction"), help="output folder")
    rp.add_argument(
        "--force", action="store_true", help="replace a non-empty --out (the whole folder)"
    )
    rp.add_argument("--quiet", action="store_true")
    rp.set_defaults(func=_cmd_reproduce)
