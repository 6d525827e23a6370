"""Benchmark of the live platform: tracker accuracy and cost, and the loop's latency.

Run ``python benchmarks/tracker.py`` (add ``--no-write`` to only print). It measures, on
synthetic 1024 x 768 frames at about 2.5 mm per pixel:

* accuracy: position and heading errors of the tracker against the rendered truth, for a
  clean frame, blur + noise, and perspective (12 degree tilt) + lens distortion + blur + noise;
* cost per frame with one thread, for 3 and 50 robots: the steady state (every robot found
  in its tracking windows) and the whole-frame search (acquiring robots);
* the emulated live loop (3 robots, Experiment 1, 10 s in real time): frame-to-command
  latency percentiles and the per-stage times.

The results replace the block between the benchmark markers in ``docs/live.md``. Timings
are best-of-repeats (the machine's quietest moments) and medians; they depend on the machine.
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse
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

from formtrack.runtime.clock import VirtualClock
from formtrack.runtime.synthetic import CameraGeometry, SyntheticCamera
from formtrack.runtime.tracker import Tracker, TrackerParams
from formtrack.runtime.world import World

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


def timed(f: Callable[[], object], number: int, repeat: int = 15) -> tuple[float, float]:
    """(best, median) milliseconds per call over ``repeat`` batches of ``number`` calls."""
    f()
    runs = []
    for _ in range(repeat):
        t = time.perf_counter()
        for _ in range(number):
            f()
        runs.append((time.perf_counter() - t) / number * 1e3)
    return min(runs), statistics.median(runs)


def fleet(n: int) -> np.ndarray:
    if n <= 3:
        return np.array([[0.4, 0.5, 0.3], [1.2, 1.0, 2.0], [2.0, 0.6, -1.0]])[:n]
    cols, rows = 10, (n + 9) // 10
    x, y = np.meshgrid(0.05 + 0.25 * np.arange(cols), 0.05 + 0.33 * np.arange(rows))
    heading = np.where(np.arange(x.size) % 2 == 0, np.pi / 2, -np.pi / 2) + 0.2
    return np.column_stack([x.ravel(), y.ravel(), heading])[:n]


def cost() -> dict[str, dict[str, float]]:
    cv2.setNumThreads(1)
    out = {}
    for n in (3, 50):
        cam = camera(n, 0.0, None, 0.8, 2.0)
        poses = fleet(n)
        image = cam.render(poses)
        tracker = Tracker(cam.calibration, TrackerParams(L), n)
        fresh = tracker.initial_state(poses)
        tracked, res = tracker.step(fresh, image, 0.0)
        if not res.seen.all():
            raise RuntimeError(f"benchmark fleet of {n}: {int((~res.seen).sum())} robots not found")
        steady = timed(lambda tr=tracker, st=tracked, im=image: tr.step(st, im, 0.01), 200)
        search = timed(lambda tr=tracker, st=fresh, im=image: tr.step(st, im, 0.01), 30)
        out[str(n)] = {
            "steady_best": steady[0],
            "steady_median": steady[1],
            "search_best": search[0],
            "search_median": search[1],
        }
    return out


def latency(duration: float = 10.0) -> dict[str, float]:
    from formtrack.runtime.loop import run_live
    from formtrack.runtime.rig import controller_config, emulated_rig, loop_settings
    from formtrack.scenario import load_scenario

    s = load_scenario("paper-exp1-sampled")
    folder = Path(tempfile.mkdtemp(prefix="formtrack-bench-"))
    try:
        rig = emulated_rig(s, folder)
        try:
            res = run_live(
                controller_config(s), rig.source, rig.link, folder, loop_settings(s, duration)
            )
        finally:
            rig.close()
    finally:
        shutil.rmtree(folder, ignore_errors=True)
    return {k: v for k, v in res.timing.items() if isinstance(v, int | float)}


def table(
    acc: dict[str, dict[str, float]], cst: dict[str, dict[str, float]], lat: dict[str, float]
) -> str:
    lines = [
        "Measured by `python benchmarks/tracker.py` on "
        f"{platform.processor() or platform.machine()}"
        f" ({os.cpu_count()} cores), Python {platform.python_version()}, OpenCV {cv2.__version__}"
        f", {time.strftime('%Y-%m-%d')}.",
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
        "**Tracker cost per 1024 x 768 frame, one thread** (best / median of 15 batches, ms):",
        "",
        "| robots | steady state (tracking windows) | whole-frame search (acquisition) |",
        "|---|---|---|",
    ]
    for n, c in cst.items():
        lines.append(
            f"| {n} | {c['steady_best']:.3f} / {c['steady_median']:.3f} | "
            f"{c['search_best']:.3f} / {c['search_median']:.3f} |"
        )
    lines += [
        "",
        "Targets: <= 0.3 ms (3 robots) and <= 0.8 ms (50 robots).",
        "",
        "**Emulated live loop**, Experiment 1, 3 robots, 125 fps, 10 s in real time "
        "(frame available -> wheel commands written to the three ptys):",
        "",
        "| frames | latency p50 / p99 / max (ms) | track p50 / p99 | control p50 / p99 | "
        "send p50 / p99 | deadline misses | dropped frames |",
        "|---|---|---|---|---|---|---|",
        f"| {lat['frames']:.0f} | {lat['latency_ms_p50']:.3f} / {lat['latency_ms_p99']:.3f} / "
        f"{lat['latency_ms_max']:.3f} | {lat['track_ms_p50']:.3f} / {lat['track_ms_p99']:.3f} | "
        f"{lat['control_ms_p50']:.3f} / {lat['control_ms_p99']:.3f} | {lat['send_ms_p50']:.3f} / "
        f"{lat['send_ms_p99']:.3f} | {lat['deadline_misses']:.0f} | {lat['dropped_frames']:.0f} |",
        "",
        "Target: latency p99 <= 1 ms.",
    ]
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--no-write", action="store_true", help="print only")
    args = parser.parse_args()
    acc, cst, lat = accuracy(), cost(), latency()
    print(json.dumps({"accuracy": acc, "cost_ms": cst, "latency": lat}, indent=1))
    text = table(acc, cst, lat)
    print(text)
    if not args.no_write:
        doc = DOC.read_text(encoding="utf-8")
        a, b = doc.index(START) + len(START), doc.index(END)
        DOC.write_text(doc[:a] + "\n" + text + "\n" + doc[b:], encoding="utf-8")
        print(f"wrote {DOC}")


if __name__ == "__main__":
    main()
