"""Benchmark of the console page: frames drawn per second and input latency in headless Chromium.

Run ``python benchmarks/console_fps.py`` (add ``--no-write`` to only print; ``--seconds`` to
change the 10 s measurement). It serves a console (the real server) of the tests'
:class:`FakeSession` with ``--robots`` robots (1000) publishing at ``--rate`` Hz (60), the run
started and the leader driven towards a far target, and opens the page in the system chromium
(``/usr/bin/chromium``, headless, 1280 x 800):

* frames/s: ``window.formtrackConsole.frames`` over the measurement (and per second: min,
  median), the states decoded per second, the page's drawing time per frame (``drawMs``, the
  JavaScript side), and the full cost of one frame, rasterised (``benchDraw``: 60 frames drawn
  at once, each forced to pixels; min and median ms) — the figure that least depends on what
  else the machine runs;
* input latency, with 3 robots and with the big fleet: for mouse drags and arrow keys, the
  page's event-to-``WebSocket.send`` time, and event-to-session time: the browser event's time
  (``performance.timeOrigin + event.timeStamp``) to the session's call, as the server makes it
  (``time.time()``; both are the machine's wall clock).

The figures go to ``docs/console-benchmarks.json`` (the "Measured" section of docs/console.md
is written from it). They depend on the machine and on what else runs on it (the load average
is recorded with them); headless Chromium rasterises the canvas in software.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import sys
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np
from playwright.sync_api import Page, sync_playwright

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))  # the FakeSession of the tests

from console_fakes import FakeSession  # noqa: E402
from formtrack.console.server import ConsoleServer  # noqa: E402
from formtrack.files import atomic_write_text  # noqa: E402

OUT = ROOT / "docs" / "console-benchmarks.json"
CHROMIUM = "/usr/bin/chromium"
VIEWPORT = {"width": 1280, "height": 800}


class TimedSession(FakeSession):
    """A FakeSession whose fleet is a grid on the canvas (5 x 4 m around m(t), the leader at
    m), and that records the wall-clock time of each target/velocity call."""

    def __init__(self, n: int, **kwargs: Any) -> None:
        super().__init__(n, **kwargs)
        cols = int(np.ceil(np.sqrt(n * 5 / 4)))
        rows = int(np.ceil(n / cols))
        gx, gy = np.meshgrid(np.linspace(-2.5, 2.5, cols), np.linspace(-2.0, 2.0, rows))
        grid = np.column_stack([gx.ravel(), gy.ravel()])[: n - 1] if n > 1 else np.zeros((0, 2))
        self.offsets = np.vstack([grid, np.zeros((1, 2))])
        self.arrivals: list[tuple[float, tuple[Any, ...]]] = []

    def target(self, x: float, y: float) -> None:
        self.arrivals.append((time.time(), ("target", x, y)))
        super().target(x, y)

    def velocity(self, vx: float, vy: float) -> None:
        self.arrivals.append((time.time(), ("velocity", vx, vy)))
        super().velocity(vx, vy)


def serve(session: FakeSession) -> tuple[ConsoleServer, threading.Thread, str]:
    server = ConsoleServer(session)
    ready = threading.Event()
    thread = threading.Thread(
        target=server.serve, kwargs={"ready": lambda _: ready.set()}, daemon=True
    )
    thread.start()
    if not ready.wait(20):
        raise SystemExit("console_fps: the console did not listen within 20 s")
    return server, thread, server.url


def pct(values: list[float], q: float) -> float:
    return float(np.percentile(values, q)) if values else float("nan")


def measure_fps(page: Page, seconds: float) -> dict[str, Any]:
    probe = "() => [formtrackConsole.frames, formtrackConsole.states, performance.now()]"
    page.wait_for_timeout(2000)  # warm-up: plots built, trails filling
    f0, s0, t0 = page.evaluate(probe)
    per_second: list[float] = []
    last_f, last_t = f0, t0
    for _ in range(int(seconds)):
        page.wait_for_timeout(1000)
        f, _, t = page.evaluate(probe)
        per_second.append((f - last_f) * 1000 / (t - last_t))
        last_f, last_t = f, t
    f1, s1, t1 = page.evaluate(probe)
    span = (t1 - t0) / 1000
    return {
        "seconds": round(span, 2),
        "fps": round((f1 - f0) / span, 1),
        "fps_min_per_second": round(min(per_second), 1),
        "fps_median_per_second": round(statistics.median(per_second), 1),
        "states_per_s": round((s1 - s0) / span, 1),
        "draw_ms": round(page.evaluate("() => window.formtrackConsole.drawMs"), 2),
        # The drawing cost without the frame clock: 60 frames drawn at once, each rasterised.
        "raster_ms": {
            k: round(v, 2) for k, v in page.evaluate("() => formtrackConsole.benchDraw(60)").items()
        },
    }


def drive(page: Page, drags: int, keys: int) -> None:
    box = page.locator("#arena").bounding_box()
    assert box is not None
    cx, cy = box["x"] + box["width"] / 2, box["y"] + box["height"] / 2
    for j in range(drags):
        page.mouse.move(cx, cy)
        page.mouse.down()
        for k in range(10):
            page.mouse.move(cx + 12 * k + j % 7, cy - 9 * k)
            page.wait_for_timeout(20)
        page.mouse.up()
    page.locator("#arena").focus()
    for j in range(keys):
        key = ("ArrowUp", "ArrowLeft", "ArrowDown", "ArrowRight")[j % 4]
        page.keyboard.down(key)
        page.wait_for_timeout(30)
        page.keyboard.up(key)
        page.wait_for_timeout(30)


def summary(values: list[float]) -> dict[str, float | int]:
    return {
        "n": len(values),
        "p50": round(pct(values, 50), 2),
        "p99": round(pct(values, 99), 2),
        "max": round(max(values, default=float("nan")), 2),
    }


def measure_input(page: Page, session: TimedSession) -> dict[str, Any]:
    """Drags (target) and arrow keys (velocity): event-to-send and event-to-session (ms)."""
    page.evaluate("() => { window.formtrackConsole.inputLog.length = 0; }")
    session.arrivals.clear()
    drive(page, drags=12, keys=40)
    page.wait_for_timeout(300)
    log = page.evaluate("() => window.formtrackConsole.inputLog")
    # Match each sent target/velocity with its arrival: the same op and numbers, in order.
    pending = list(session.arrivals)
    found: dict[str, tuple[list[float], list[float]]] = {"target": ([], []), "velocity": ([], [])}
    for msg, event_ms, send_ms in log:
        op = msg["op"]
        if op not in found:
            continue
        key = (op, msg["x"], msg["y"]) if op == "target" else (op, msg["vx"], msg["vy"])
        for i, (arrived, call) in enumerate(pending):
            if call == key:
                found[op][0].append(send_ms - event_ms)
                found[op][1].append(arrived * 1000 - event_ms)
                del pending[: i + 1]
                break
    return {
        f"{source} ({op})": {
            "event_to_send_ms": summary(sent),
            "event_to_session_ms": summary(arrived),
        }
        for op, source in (("target", "drag"), ("velocity", "keys"))
        for sent, arrived in [found[op]]
    }


def shuttle(session: TimedSession, done: threading.Event) -> None:
    """Drive the leader back and forth (trails and plots move; the fleet stays in view)."""
    ends = ((-0.4, -0.2), (0.4, 0.2))
    k = 0
    while not done.wait(3.0 if k else 0.0):
        session.target(*ends[k % 2])
        k += 1


def run_case(
    browser: Any, robots: int, rate: float, seconds: float, fps: bool, shot: Path | None = None
) -> dict[str, Any]:
    session = TimedSession(robots, dt=1 / rate)
    session.start()
    session.tick_every(1 / rate)
    done = threading.Event()
    driver = threading.Thread(target=shuttle, args=(session, done), daemon=True)
    driver.start()
    server, thread, url = serve(session)
    try:
        context = browser.new_context(viewport=VIEWPORT, device_scale_factor=1)
        page = context.new_page()
        page.goto(url)
        page.wait_for_function(f"() => window.formtrackConsole?.lastState?.n === {robots}")
        result: dict[str, Any] = {"robots": robots, "rate_hz": rate}
        if fps:
            result["page"] = measure_fps(page, seconds)
        if shot is not None:
            page.screenshot(path=str(shot))
        result["input"] = measure_input(page, session)
        context.close()
        return result
    finally:
        done.set()
        driver.join(10)
        session.stop_ticking()
        server.shutdown()
        thread.join(10)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--robots", type=int, default=1000)
    parser.add_argument("--rate", type=float, default=60.0)
    parser.add_argument("--seconds", type=float, default=10.0)
    parser.add_argument("--no-write", action="store_true")
    parser.add_argument("--screenshot", type=Path, default=None, help="PNG of the big fleet's page")
    args = parser.parse_args()
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, args=["--no-sandbox"])
        big = run_case(browser, args.robots, args.rate, args.seconds, True, args.screenshot)
        small = run_case(browser, 3, args.rate, args.seconds, fps=True)
        version = browser.version
        browser.close()
    report = {
        "benchmark": "benchmarks/console_fps.py",
        "date": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        "machine": {
            "cpus": os.cpu_count(),
            "platform": platform.platform(),
            "python": platform.python_version(),
            "chromium": version,
            "headless": True,
            "viewport": VIEWPORT,
        },
        "load_average_1min": round(os.getloadavg()[0], 2),
        "cases": [big, small],
    }
    print(f"{'robots':>6} {'fps':>5} {'min/s':>5} {'states/s':>8} {'raster ms':>9}  input")
    for case in report["cases"]:
        pg = case["page"]
        line = f"{case['robots']:>6} {pg['fps']:>5} {pg['fps_min_per_second']:>5}"
        line += f" {pg['states_per_s']:>8} {pg['raster_ms']['min']:>9}"
        for name, lat in case["input"].items():
            s, q = lat["event_to_send_ms"], lat["event_to_session_ms"]
            line += f"  {name}: send p50/p99 {s['p50']}/{s['p99']}"
            line += f", session {q['p50']}/{q['p99']} ms"
        print(line)
    load = report["load_average_1min"]
    print(f"load average (1 min): {load} on {os.cpu_count()} CPUs; chromium {version}")
    if not args.no_write:
        atomic_write_text(OUT, json.dumps(report, indent=2) + "\n")
        print(f"wrote {OUT.relative_to(ROOT)}")


if __name__ == "__main__":
    main()
