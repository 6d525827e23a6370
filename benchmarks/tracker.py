"""Benchmark of the live platform: tracker accuracy and cost, and the loop's latency.

Run ``python benchmarks/tracker.py`` (add ``--no-write`` to only print). It measures, on
synthetic 1024 x 768 frames at about 2.5 mm per pixel:

* accuracy: position and heading errors of the tracker against the rendered truth, for a
  clean frame, blur + noise, and perspective (12 degree tilt) + lens distortion + blur + noise;
* cost per frame with one thread, for 3 and 50 robots: the steady state (every robot found
  in its tracking windows) and the whole-frame search (acquiring robots);
* the emulated live loop (3 robots, Experiment 1, ``--duration`` s in real time, ``--runs``
  runs of each set-up): frame-to-command latency percentiles and the per-stage times, with
  the emulated hardware in the loop's process, in its own process (the default), and in its
  own process with the loop at real-time priority (if the system allows it).

The results replace the block between the benchmark markers in ``docs/live.md``. Timings
are best-of-repeats (the machine's quietest moments) and medians; they depend on the machine
and on what else runs on it (the load average is printed with them).
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse
import dataclasses
import json
import platform
import shutil
import statistics
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import cv2
import numpy as np

from formtrack.runtime.camera.tracker import Tracker, TrackerParams
from formtrack.runtime.clock import VirtualClock
from formtrack.runtime.emulation.synthetic import CameraGeometry, SyntheticCamera
from formtrack.runtime.emulation.world import World

DOC = Path(__file__).resolve().parents[1] / "docs" / "live.md"
START, END = "<!-- benchmark:start -->", "<!-- benchmark:end -->"
VIEW = [[-0.13, -0.21], [2.43, 1.71]]  # 2.56 x 1.92 m on 1024 x 768: 2.5 mm per pixel
L = 0.15
CASES = {
    "clean": (0.0, None, 0.0, 0.0),
    "blur 0.8 px + noise 2": (0.0, None, 0.8, 2.0),
    "tilt 12 deg + distortion + blur 1.2 px + noise 3": (12.0, [-0.08, 0.02, 0, 0, 0], 1.2, 3.0),
}


def camera(
    n: int, tilt: float, dist: list[float] | None, blur: float, noise: float
) -> SyntheticCamera:
    geo = CameraGeometry.overhead(VIEW, (1024, 768), 2.5, tilt, dist)
    return SyntheticCamera(
        World(np.zeros((n, 3)), 0.25),
        VirtualClock(),
        geo,
        117.0,
        offset=L,
        blur=blur,
        noise=noise,
        seed=7,
    )


def accuracy(frames: int = 300) -> dict[str, dict[str, float]]:
    rng = np.random.default_rng(3)
    out = {}
    for name, (tilt, dist, blur, noise) in CASES.items():
        cam = camera(3, tilt, dist, blur, noise)
        tracker = Tracker(cam.calibration, TrackerParams(L), 3)
        pos, head = [], []
        for _ in range(frames):
            x = np.linspace(0.2, 2.0, 3) + rng.uniform(-0.1, 0.1, 3)
            truth = np.column_stack([x, rng.uniform(0.1, 1.4, 3), rng.uniform(-np.pi, np.pi, 3)])
            state = tracker.initial_state(truth + np.array([0.03, -0.02, 0.0]))
            _, res = tracker.step(state, cam.render(truth), 0.0)
            pos.append(np.hypot(*(res.poses[:, :2] - truth[:, :2]).T))
            head.append(np.abs(np.angle(np.exp(1j * (res.poses[:, 2] - truth[:, 2])))))
        p, h = np.concatenate(pos) * 1e3, np.degrees(np.concatenate(head))
        out[name] = {
            "pixel_mm": float(cam.calibration.pixel_size([[512, 384]])[0] * 1e3),
            "pos_mm_mean": float(p.mean()),
            "pos_mm_p99": float(np.quantile(p, 0.99)),
            "pos_mm_max": float(p.max()),
            "head_deg_mean": float(h.mean()),
            "head_deg_p99": float(np.quantile(h, 0.99)),
            "head_deg_max": float(h.max()),
        }
    return out


def timed(
    cases: dict[str, tuple[Callable[[], object], int]], repeat: int = 40
) -> dict[str, tuple[float, float]]:
    """(best, median) milliseconds per call of each case over ``repeat`` batches of its
    ``number`` calls, the cases' batches taken in turn (so that a busy second of a shared
    machine spoils one batch of each, not every batch of one).

    The thread's CPU time (``time.thread_time``), not the wall clock: on a shared machine
    the time other programs hold the CPU is not the tracker's cost.
    """
    runs: dict[str, list[float]] = {name: [] for name in cases}
    for f, _ in cases.values():
        f()
    for _ in range(repeat):
        for name, (f, number) in cases.items():
            t = time.thread_time()
            for _ in range(number):
                f()
            runs[name].append((time.thread_time() - t) / number * 1e3)
    return {name: (min(r), statistics.median(r)) for name, r in runs.items()}


def fleet(n: int) -> np.ndarray:
    if n <= 3:
        return np.array([[0.4, 0.5, 0.3], [1.2, 1.0, 2.0], [2.0, 0.6, -1.0]])[:n]
    cols, rows = 10, (n + 9) // 10
    x, y = np.meshgrid(0.05 + 0.25 * np.arange(cols), 0.05 + 0.33 * np.arange(rows))
    heading = np.where(np.arange(x.size) % 2 == 0, np.pi / 2, -np.pi / 2) + 0.2
    return np.column_stack([x.ravel(), y.ravel(), heading])[:n]


def cost() -> dict[str, dict[str, float]]:
    cv2.setNumThreads(1)
    cases: dict[str, tuple[Callable[[], object], int]] = {}
    for n in (3, 50):
        cam = camera(n, 0.0, None, 0.8, 2.0)
        poses = fleet(n)
        image = cam.render(poses)
        tracker = Tracker(cam.calibration, TrackerParams(L), n)
        fresh = tracker.initial_state(poses)
        tracked, res = tracker.step(fresh, image, 0.0)
        if not res.seen.all():
            raise RuntimeError(f"benchmark fleet of {n}: {int((~res.seen).sum())} robots not found")
        cases[f"{n} steady"] = (lambda tr=tracker, st=tracked, im=image: tr.step(st, im, 0.01), 100)
        cases[f"{n} search"] = (lambda tr=tracker, st=fresh, im=image: tr.step(st, im, 0.01), 20)
    # Plain arithmetic in the same batches: how much the machine itself slowed down while they
    # ran (a virtual machine's host, a busy neighbour), to read the medians by.
    sines = np.linspace(0.0, 1.0, 100_000)
    cases["reference"] = (lambda: np.sin(sines), 5)
    times = timed(cases)
    out = {
        str(n): {
            "steady_best": times[f"{n} steady"][0],
            "steady_median": times[f"{n} steady"][1],
            "search_best": times[f"{n} search"][0],
            "search_median": times[f"{n} search"][1],
        }
        for n in (3, 50)
    }
    out["reference"] = {"best": times["reference"][0], "median": times["reference"][1]}
    return out


#: The loop's set-ups: (label, emulated hardware in its own process, real-time priority).
SETUPS = [
    ("emulation in the loop's process", False, None),
    ("emulation in its own process (default)", True, None),
    ("own process, loop at --priority 50", True, 50),
]


def latency(duration: float, separate: bool, priority: int | None) -> dict[str, float]:
    from formtrack.runtime.loop import run_live
    from formtrack.runtime.rig import controller_config, emulated_rig, loop_settings
    from formtrack.scenario import load_scenario

    s = load_scenario("paper-exp1-sampled")
    settings = dataclasses.replace(loop_settings(s, duration), priority=priority)
    folder = Path(tempfile.mkdtemp(prefix="formtrack-bench-"))
    try:
        rig = emulated_rig(s, folder, separate_process=separate)
        try:
            res = run_live(controller_config(s), rig.source, rig.link, folder, settings)
        finally:
            rig.close()
    finally:
        shutil.rmtree(folder, ignore_errors=True)
    if res.error is not None or res.stop_reason != "completed":
        raise RuntimeError(f"benchmark run stopped: {res.stop_reason}")
    return {k: v for k, v in res.timing.items() if isinstance(v, int | float)}


def priority_allowed() -> bool:
    if not hasattr(os, "sched_setscheduler"):
        return False
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(1))
    except PermissionError:
        return False
    os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
    return True


def latencies(duration: float, runs: int) -> dict[str, list[dict[str, float]]]:
    """``runs`` runs of each set-up, interleaved (so a busy minute hits every set-up)."""
    setups = [x for x in SETUPS if x[2] is None or priority_allowed()]
    out: dict[str, list[dict[str, float]]] = {label: [] for label, _, _ in setups}
    for _ in range(runs):
        for label, separate, priority in setups:
            out[label].append(latency(duration, separate, priority))
    return out


def table(
    acc: dict[str, dict[str, float]],
    cst: dict[str, dict[str, float]],
    lat: dict[str, list[dict[str, float]]],
    duration: float,
    load: tuple[float, float, float],
) -> str:
    lines = [
        "Measured by `python benchmarks/tracker.py` on "
        f"{platform.processor() or platform.machine()}"
        f" ({os.cpu_count()} cores), Python {platform.python_version()}, OpenCV {cv2.__version__}"
        f", {time.strftime('%Y-%m-%d')}; load average {load[0]:.2f} / {load[1]:.2f} / "
        f"{load[2]:.2f} (1 / 5 / 15 min) when it started.",
        "",
        "**Accuracy** (3 robots, 300 random frames each, errors against the rendered truth):",
        "",
        "| frames | mm / pixel | position mean / p99 / max (mm) | heading mean / p99 / max (deg) |",
        "|---|---|---|---|",
    ]
    for name, a in acc.items():
        lines.append(
            f"| {name} | {a['pixel_mm']:.2f} | {a['pos_mm_mean']:.3f} / {a['pos_mm_p99']:.3f} / "
            f"{a['pos_mm_max']:.3f} | {a['head_deg_mean']:.3f} / {a['head_deg_p99']:.3f} / "
            f"{a['head_deg_max']:.3f} |"
        )
    lines += [
        "",
        "Targets: <= 1 mm and <= 0.5 degree.",
        "",
        "**Tracker cost per 1024 x 768 frame, one thread** (CPU time, best / median of 40 "
        "batches taken in turn, ms):",
        "",
        "| robots | steady state (tracking windows) | whole-frame search (acquisition) |",
        "|---|---|---|",
    ]
    for n, c in cst.items():
        if n == "reference":
            continue
        lines.append(
            f"| {n} | {c['steady_best']:.3f} / {c['steady_median']:.3f} | "
            f"{c['search_best']:.3f} / {c['search_median']:.3f} |"
        )
    ref = cst["reference"]
    lines += [
        "",
        "Targets: <= 0.3 ms (3 robots) and <= 0.8 ms (50 robots). A reference kernel in the same "
        f"batches (np.sin of 100 000 doubles) took {ref['best']:.3f} / {ref['median']:.3f} ms "
        f"(median {ref['median'] / ref['best']:.2f} x best: how much the machine itself slowed "
        "down meanwhile).",
        "",
        f"**Emulated live loop**, Experiment 1, 3 robots, 125 fps, {duration:g} s in real time "
        "per run (latency: frame available -> wheel commands written to the three ptys; "
        "stages in ms):",
        "",
        "| set-up | run | frames | latency p50 / p99 / max | track p50 / p99 | "
        "control p50 / p99 | send p50 / p99 | deadline misses | dropped frames |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for label, runs in lat.items():
        for i, r in enumerate(runs):
            lines.append(
                f"| {label if i == 0 else ''} | {i + 1} | {r['frames']:.0f} | "
                f"{r['latency_ms_p50']:.3f} / {r['latency_ms_p99']:.3f} / "
                f"{r['latency_ms_max']:.3f} | {r['track_ms_p50']:.3f} / {r['track_ms_p99']:.3f} "
                f"| {r['control_ms_p50']:.3f} / {r['control_ms_p99']:.3f} | "
                f"{r['send_ms_p50']:.3f} / {r['send_ms_p99']:.3f} | {r['deadline_misses']:.0f} "
                f"| {r['dropped_frames']:.0f} |"
            )
    lines += ["", "Target: latency p99 <= 1 ms. Median over the runs (p50 / p99):", ""]
    for label, runs in lat.items():
        p50 = statistics.median(r["latency_ms_p50"] for r in runs)
        p99 = statistics.median(r["latency_ms_p99"] for r in runs)
        worst = max(r["latency_ms_p99"] for r in runs)
        lines.append(f"* {label}: {p50:.3f} / {p99:.3f} ms (worst run's p99 {worst:.3f} ms)")
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--no-write", action="store_true", help="print only")
    parser.add_argument("--runs", type=int, default=3, help="runs of each loop set-up")
    parser.add_argument("--duration", type=float, default=10.0, help="seconds per loop run")
    args = parser.parse_args()
    load = os.getloadavg()
    acc, cst = accuracy(), cost()
    lat = latencies(args.duration, args.runs)
    print(json.dumps({"accuracy": acc, "cost_ms": cst, "latency": lat}, indent=1))
    text = table(acc, cst, lat, args.duration, load)
    print(text)
    if not args.no_write:
        doc = DOC.read_text(encoding="utf-8")
        a, b = doc.index(START) + len(START), doc.index(END)
        DOC.write_text(doc[:a] + "\n" + text + "\n" + doc[b:], encoding="utf-8")
        print(f"wrote {DOC}")


if __name__ == "__main__":
    main()
