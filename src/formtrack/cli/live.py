"""The live commands of ``formtrack``: ``live``, ``recover``, ``track`` and ``calibrate``.

``cli.build_parser`` calls :func:`add_live_parsers`. Heavy imports (OpenCV, pyserial, the
runtime) happen inside the commands; every user error ends as one line and exit status 2.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from collections.abc import Sequence
from datetime import datetime
from pathlib import Path
from typing import Any

from formtrack.cli._common import Parser, positive, priority_level, run_command
from formtrack.cli.agents import add_decentralised_options, refuse_decentralised_options
from formtrack.errors import FormtrackError
from formtrack.workflows.live import write_live_run

__all__ = ["add_live_parsers", "main", "write_live_run"]


def _point(text: str) -> tuple[float, float]:
    try:
        x, y = (float(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be X,Y in metres, got {text!r}") from None
    return x, y


def _new_folder(out: Path | None, name: str) -> Path:
    """Create and claim a new or empty log folder until the process exits (a second live run,
    or any other formtrack writer, into it is refused in one line naming this pid)."""
    from formtrack.files import hold_folder

    if out is None:
        stamp = datetime.now().strftime("%Y%m%d-%H%M%S")
        out = Path("runs") / f"live-{name}-{stamp}"
    hold_folder(out, refusal="exists and is not an empty folder; a live log is never overwritten")
    return out


def _cmd_live(args: argparse.Namespace) -> int:
    if args.decentralised:
        from formtrack.cli.agents import run_decentralised

        return run_decentralised(args)
    refuse_decentralised_options(args)
    from formtrack.runtime.process import StartInterrupted, StopRequest, stop_on_signals

    # The stop signals are handled from the very start: one that arrives while the run is
    # starting (pre-flight, the test bed, the ports) unwinds the start-up, which releases
    # what it holds and leaves no half-made run folder; once the loop runs, it stops the
    # robots first.
    stop = StopRequest(starting=True)
    with stop_on_signals(stop):
        try:
            return _live(args, stop)
        except StartInterrupted as exc:
            print(f"formtrack: {exc.reason} while starting; no robot moved", file=sys.stderr)
            return 130


def _live(args: argparse.Namespace, stop: Any) -> int:
    from formtrack.errors import OutputError
    from formtrack.files import atomic_write_text, check_writable
    from formtrack.runtime.loop import run_live
    from formtrack.runtime.rig import controller_config, emulated_rig, hardware_rig, loop_settings
    from formtrack.scenario import load_scenario
    from formtrack.workflows.preflight import preflight

    scenario = load_scenario(args.scenario)
    duration = args.duration if args.duration is not None else scenario.simulation.t_final
    settings = dataclasses.replace(loop_settings(scenario, duration), priority=args.priority)
    report = preflight(scenario, duration)
    for issue in report.issues:
        print(f"pre-flight: {issue}")
    if not args.force:
        report.raise_for_issues()
    folder = _new_folder(args.out, scenario.name or "run")
    check_writable(folder, what="--out")
    made = _FolderMade(folder)
    base = Path(args.scenario).resolve().parent if Path(args.scenario).is_file() else None
    meta = {"scenario": scenario.name, "mode": "emulated" if args.emulate else "hardware"}
    result = None
    try:
        rig = (
            emulated_rig(scenario, folder, extent=report.extent)
            if args.emulate
            else hardware_rig(scenario, base)
        )
        try:
            folder.mkdir(parents=True, exist_ok=True)
            atomic_write_text(folder / "scenario.yaml", scenario.to_yaml())
            result = run_live(
                controller_config(scenario),
                rig.source,
                rig.link,
                folder,
                settings,
                stop=stop,
                truth=rig.truth if args.emulate else None,
                metadata=meta,
            )
        finally:
            rig.close()
    except BaseException:
        if result is None:  # the loop never took over: nothing worth keeping was written
            made.discard()
        raise
    try:
        metrics = write_live_run(result)
    except OutputError:
        if result.error is not None:
            raise result.error from None  # the first failure (a full disk) says it best
        raise
    if not args.quiet:
        print(_summary(metrics, folder))
    if result.error is not None:
        raise result.error
    return 130 if result.stop_reason.startswith(("interrupted", "terminated")) else 0


class _FolderMade:
    """What of a live run's folder this command made, to remove if the run never started.

    Parameters
    ----------
    folder : the run folder (absent, or an empty folder: see ``_new_folder``)
    """

    def __init__(self, folder: Path) -> None:
        self.folder = folder
        self.existed = folder.is_dir()

    def discard(self) -> None:
        """Remove the folder (or, if it existed before, what was put into it)."""
        import shutil

        if not self.folder.is_dir():
            return
        if not self.existed:
            shutil.rmtree(self.folder, ignore_errors=True)
            return
        for child in self.folder.iterdir():
            if child.is_dir() and not child.is_symlink():
                shutil.rmtree(child, ignore_errors=True)
            else:
                child.unlink(missing_ok=True)


def _summary(metrics: dict[str, Any], folder: Path) -> str:
    timing = metrics["timing"]

    def ms(key: str) -> str:
        v = timing.get(key)
        return "-" if v is None else f"{v:.3f} ms"

    rows = [
        ("stop_reason", str(metrics["stop_reason"])),
        ("frames", f"{timing['frames']} ({timing['dropped_frames']} dropped)"),
        ("latency p50 / p99", f"{ms('latency_ms_p50')} / {ms('latency_ms_p99')}"),
        ("deadline_misses", str(timing["deadline_misses"])),
        ("e_tilde", f"{metrics['e_tilde']:.6g}" if "e_tilde" in metrics else "-"),
        (
            "final_error_norm",
            f"{metrics['final_error_norm']:.6g}" if "final_error_norm" in metrics else "-",
        ),
        ("wrote", str(folder)),
    ]
    width = max(len(k) for k, _ in rows)
    return "\n".join(f"{k:<{width}}  {v}" for k, v in rows)


def _cmd_recover(args: argparse.Namespace) -> int:
    from formtrack.files import check_writable
    from formtrack.runtime.recovery import recover_run
    from formtrack.workflows.records import METRICS_FILE

    folder = Path(args.folder)
    if not folder.is_dir():
        raise FormtrackError(f"{folder}: no such run folder")
    if (folder / METRICS_FILE).exists() and not args.force:
        raise FormtrackError(
            f"{folder}: already has {METRICS_FILE} (the run finished); --force rebuilds it"
        )
    check_writable(folder / METRICS_FILE, what="recover")
    result = recover_run(folder)
    metrics = write_live_run(result)
    if not args.quiet:
        print(_summary(metrics, folder))
    skipped = result.metadata.get("recovered_skipped_lines") or {}
    if skipped:
        listed = ", ".join(f"{name} {count}" for name, count in skipped.items())
        total = sum(skipped.values())
        print(
            f"formtrack: recover skipped {total} bad line{'s' if total > 1 else ''} "
            f"({listed}) and kept the rest",
            file=sys.stderr,
        )
    return 0


def _count(low: int, high: int) -> Any:
    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"must be a whole number, got {text!r}") from None
        if not low <= value <= high:
            raise argparse.ArgumentTypeError(f"must be {low}-{high}, got {value}")
        return value

    return parse


def _poses_target(args: argparse.Namespace) -> Path:
    """``poses.csv`` of ``track``, checked before any work: an existing file is replaced only
    with ``--force`` (without ``--out`` it is ``./poses.csv``)."""
    from formtrack.files import check_writable

    if args.out is not None and not args.force:
        _new_folder(args.out, "track")
    target = (args.out if args.out is not None else Path(".")) / "poses.csv"
    if target.is_dir():
        raise FormtrackError(f"{target}: is a folder; give another --out")
    if target.exists() and not args.force:
        raise FormtrackError(f"{target}: exists; pass --force to replace it, or give --out")
    check_writable(target, what="--out")
    return target


def _cmd_track(args: argparse.Namespace) -> int:
    from formtrack.runtime.camera.calibration import Calibration
    from formtrack.runtime.camera.offline import track_recording
    from formtrack.runtime.camera.sources import open_camera
    from formtrack.runtime.camera.tracker import Tracker, TrackerParams
    from formtrack.runtime.rig import tracker_params

    target = _poses_target(args)
    calibration = Calibration.load(args.calib)
    initial = None
    if args.scenario is not None:
        from formtrack.scenario import load_scenario

        scenario = load_scenario(args.scenario)
        if scenario.n_robots != args.robots:
            raise FormtrackError(
                f"--robots {args.robots} but the scenario has {scenario.n_robots} robots"
            )
        params = tracker_params(scenario)
        initial = scenario.initial_states()
    else:
        params = TrackerParams(offset=args.offset, threshold=args.threshold)
    source = Path(args.source)
    if source.is_dir():
        camera = open_camera("folder", str(source), fps=args.fps)
    elif args.source.isdigit():
        camera = open_camera("opencv", int(args.source), fps=args.fps)
    else:
        if not source.exists():
            raise FormtrackError(f"{args.source}: no such video file or image folder")
        camera = open_camera("opencv", args.source, fps=args.fps)
    try:
        tracker = Tracker(calibration, params, args.robots)
    except BaseException:
        camera.close()
        raise
    summary = track_recording(camera, tracker, target.parent, initial, args.max_frames)
    if not args.quiet:
        seen = "  ".join(f"R{i + 1} {f:.0%}" for i, f in enumerate(summary.seen_fraction))
        skipped = (
            f"; skipped {len(summary.skipped)} unusable image(s), the first {summary.skipped[0]}"
            if summary.skipped
            else ""
        )
        print(f"tracked {summary.frames} frames; seen {seen}; wrote {summary.path}{skipped}")
    return 0


def _cmd_calibrate(args: argparse.Namespace) -> int:
    import yaml

    from formtrack.errors import ScenarioError
    from formtrack.files import atomic_output, check_writable
    from formtrack.runtime.camera.calibration import Calibration, cv2_module
    from formtrack.runtime.camera.offline import calibrate_image
    from formtrack.runtime.camera.sources import read_image

    if args.out.is_dir():
        raise FormtrackError(f"--out {args.out}: is a folder; give a file name")
    if args.out.exists() and not args.force:
        raise FormtrackError(f"--out {args.out}: exists; pass --force to replace it")
    check_writable(args.out, what="--out")
    image = read_image(args.image, cv2_module().IMREAD_GRAYSCALE)
    try:
        calibration, pixels, residuals = calibrate_image(image, args.world, args.threshold)
    except ScenarioError as exc:  # the world points, checked as track checks them
        raise ScenarioError(f"--world: {exc}") from None
    data = calibration.to_dict(pixels, args.world)
    text = (
        "# formtrack calibrate: floor marks matched to world points\n"
        f"# residuals (m): {', '.join(f'{r:.4f}' for r in residuals)}\n"
        + yaml.safe_dump(data, sort_keys=False, default_flow_style=None)
    )
    with atomic_output(args.out) as tmp:
        tmp.write_text(text, encoding="utf-8")
        try:  # the file as written, through the check track makes when it reads it
            Calibration.load(tmp)
        except ScenarioError as exc:
            reason = str(exc).removeprefix(f"{tmp}: ")
            raise ScenarioError(
                f"--out {args.out}: not written, track would refuse it: {reason}"
            ) from None
    if not args.quiet:
        print(
            f"matched {len(pixels)} marks; largest residual {residuals.max() * 1000:.2f} mm; "
            f"wrote {args.out}"
        )
    return 0


def add_live_parsers(sub: Any) -> None:
    """Add ``live``, ``recover``, ``track`` and ``calibrate`` to the ``formtrack`` sub-parsers."""
    lv = sub.add_parser("live", help="run a scenario on robots (or --emulate them) in real time")
    lv.add_argument("scenario", help="scenario YAML file (with a live: section) or preset name")
    lv.add_argument(
        "--emulate",
        action="store_true",
        help="emulated Creates on pseudo-terminals and a synthetic camera (no hardware)",
    )
    lv.add_argument("--duration", type=positive, default=None, help="seconds (default t_final)")
    lv.add_argument("--out", type=Path, default=None, help="run folder (default runs/live-...)")
    lv.add_argument("--force", action="store_true", help="start despite pre-flight issues")
    lv.add_argument(
        "--priority",
        type=priority_level,
        default=None,
        metavar="N",
        help="run the loop at real-time priority N, 1-99 (Linux SCHED_FIFO; needs root or "
        "an rtprio limit)",
    )
    lv.add_argument("--quiet", action="store_true")
    add_decentralised_options(lv)
    lv.set_defaults(func=_cmd_live)

    rc = sub.add_parser(
        "recover", help="rebuild trajectory.csv and metrics.json of a killed live run"
    )
    rc.add_argument("folder", help="the live run's folder (its crash-safe log)")
    rc.add_argument("--force", action="store_true", help="replace an existing metrics.json")
    rc.add_argument("--quiet", action="store_true")
    rc.set_defaults(func=_cmd_recover)

    tr = sub.add_parser("track", help="track a recording offline into poses.csv")
    tr.add_argument("source", help="video file, image folder, or camera index")
    tr.add_argument("--calib", type=Path, required=True, help="calibration YAML file")
    tr.add_argument("--robots", type=_count(1, 10_000), required=True, help="number of robots")
    tr.add_argument("--out", type=Path, default=None, help="output folder for poses.csv")
    tr.add_argument("--force", action="store_true", help="replace an existing poses.csv")
    tr.add_argument("--scenario", default=None, help="initial identities and marks from it")
    tr.add_argument("--fps", type=positive, default=None, help="frame rate if not in the file")
    tr.add_argument("--offset", type=positive, default=0.15, help="rear-to-front mark distance")
    tr.add_argument("--threshold", type=_count(1, 254), default=100, help="grey level of the marks")
    tr.add_argument("--max-frames", type=_count(1, 10**12), default=None)
    tr.add_argument("--quiet", action="store_true")
    tr.set_defaults(func=_cmd_track)

    ca = sub.add_parser("calibrate", help="make a calibration file from an image of floor marks")
    ca.add_argument("image", type=Path, help="image of white marks at known floor points")
    ca.add_argument(
        "--world", type=_point, nargs="+", required=True, metavar="X,Y", help="the marks (m)"
    )
    ca.add_argument("--out", type=Path, default=Path("calibration.yaml"))
    ca.add_argument("--threshold", type=_count(1, 254), default=100)
    ca.add_argument("--force", action="store_true", help="replace an existing --out")
    ca.add_argument("--quiet", action="store_true")
    ca.set_defaults(func=_cmd_calibrate)


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m formtrack.cli.live live|recover|track|calibrate ...``: the live commands."""
    parser = Parser(prog="formtrack", description="formtrack's live commands")
    add_live_parsers(parser.add_subparsers(dest="command", required=True, parser_class=Parser))
    return run_command(parser.parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
