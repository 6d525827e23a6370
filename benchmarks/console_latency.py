"""Benchmark of the console end to end: an input's way to the command, and the console's cost
to the live loop.

Run ``python benchmarks/console_latency.py`` (``--no-write`` to only print). Two measurements,
both with the real server, the real page in the system chromium (headless) and real sessions:

* **input to command**: the browser event (``performance.timeOrigin + event.timeStamp``, from
  the page's ``inputLog``) to the end of the controller sample that first used it (the
  session's sample, ``time.time()``; both the machine's wall clock), for mouse drags on the
  arena. The simulated session runs ``operator-points`` in real time with a 5 ms period (the
  paper's platform runs at 8 ms): the wait for the next sample is part of the latency, as it is
  on a robot.
* **the console's cost to the live loop**: ``formtrack live operator-exp1 --emulate`` (no
  console) against the same run behind the console with the page open and driving, each for
  ``--seconds``; the loop's p50/p99 latency and deadline misses from ``metrics.json``.

The figures go to ``docs/console-latency.json``; docs/console.md's "Measured" is written from
them. They depend on the machine and its load (recorded with them).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

import formtrack as ft
from formtrack.console.run import prefer_the_loop
from formtrack.console.server import ConsoleServer
from formtrack.console.simulated import SimSession
from formtrack.sim.sampled import Sample

ROOT = Path(__file__).resolve().parents[1]
CHROMIUM = "/usr/bin/chromium"
FIRST_STATE = "() => window.formtrackConsole && window.formtrackConsole.states > 0"


class TimedSession(SimSession):
    """A SimSession that notes when each new operator input was first used by a sample."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.used: list[tuple[tuple[float, float], float]] = []
        self._seen: object = None
        self._read: object = None
        shape = self.path.advance

        def advance(t: float) -> None:  # the input this sample's shaper step reads
            self._read = self.path.input  # type: ignore[attr-defined]
            shape(t)

        self.path.advance = advance  # type: ignore[method-assign]
        self.arrived: list[tuple[tuple[float, float], float]] = []

    def target(self, x: float, y: float) -> None:
        self.arrived.append(((x, y), time.time()))
        super().target(x, y)

    def _publish(self, smp: Sample) -> None:
        super()._publish(smp)  # the sample's command exists: it was computed in run.sample()
        cmd = self._read
        if cmd is not self._seen:
            self._seen = cmd
            if getattr(cmd, "kind", None) == "target":
                self.used.append((cmd.value, time.time()))  # type: ignore[attr-defined]


def serve_timed(out: Path, priority: int | None = None) -> None:
    """The console of a TimedSession in this process (a child of the benchmark, so that the
    browser's driver shares no interpreter with it); at its end, the inputs' use times go to
    ``out`` as JSON."""
    prefer_the_loop()  # as formtrack console does
    data = ft.load_scenario("operator-points").to_dict()
    data["simulation"] |= {"dt": 0.005, "t_final": 60.0}
    data["path"] |= {"max_speed": 1.0, "max_accel": 5.0}
    scenario = ft.load_scenario(data)
    with tempfile.TemporaryDirectory() as tmp:
        session = TimedSession(scenario, Path(tmp) / "run", None, 1.0, priority=priority)
        loop = threading.Thread(target=session.run_loop, daemon=True)
        loop.start()
        server = ConsoleServer(session, "127.0.0.1", 0)
        server.serve(ready=lambda url: print(url, flush=True))
        loop.join(10)
    out.write_text(json.dumps({"used": session.used, "arrived": session.arrived}))


def input_to_command(seconds: float, priority: int | None = None) -> dict[str, Any]:
    """Browser event to the command that used it; the simulated robots' loop at an ordinary
    or a real-time ``priority`` (``formtrack console --priority``)."""
    from playwright.sync_api import sync_playwright

    with tempfile.TemporaryDirectory() as tmp:
        used_file = Path(tmp) / "used.json"
        proc = subprocess.Popen(
            [sys.executable, __file__, "--serve-timed", str(used_file)]
            + ([] if priority is None else ["--priority", str(priority)]),
            stdout=subprocess.PIPE, text=True,
        )  # fmt: skip
        assert proc.stdout is not None
        url = proc.stdout.readline().strip()
        with sync_playwright() as p:
            browser = p.chromium.launch(executable_path=CHROMIUM, args=["--no-sandbox"])
            page = browser.new_page(viewport={"width": 1280, "height": 800})
            page.goto(url)
            page.wait_for_function(FIRST_STATE)
            page.click("#btn-start")
            box = page.locator("#arena").bounding_box()
            assert box is not None
            cx, cy = box["x"] + box["width"] / 2, box["y"] + box["height"] / 2
            page.mouse.move(cx, cy)
            page.mouse.down()
            end = time.monotonic() + seconds
            k = 0
            while time.monotonic() < end:
                k += 1
                page.mouse.move(cx + 200 * np.cos(k / 15), cy + 150 * np.sin(k / 15))
                page.wait_for_timeout(16)
            page.mouse.up()
            log = page.evaluate("() => window.formtrackConsole.inputLog")
            page.click("#btn-finish")
            proc.wait(60)
            browser.close()
        times = json.loads(used_file.read_text())
    used = {tuple(np.round(v, 12)): t for v, t in times["used"]}
    arrived = {tuple(np.round(v, 12)): t for v, t in times["arrived"]}
    lat, wire, wait = [], [], []
    for msg, event_ms, send_ms in log:
        if msg.get("op") != "target":
            continue
        key = (round(msg["x"], 12), round(msg["y"], 12))
        if key in used:
            lat.append((used[key] - event_ms / 1e3) * 1e3)
            wire.append((arrived[key] - send_ms / 1e3) * 1e3)
            wait.append((used[key] - arrived[key]) * 1e3)
    a = np.array(lat)
    page_ms = np.array([send - event for msg, event, send in log if msg.get("op") == "target"])
    return {
        "inputs": len(log), "matched": int(a.size), "period_ms": 5.0,
        "page_event_to_send_ms": {
            "p50": float(np.percentile(page_ms, 50)), "p99": float(np.percentile(page_ms, 99)),
        },
        "send_to_session_ms": _percentiles(wire),
        "session_to_command_ms": _percentiles(wait),
        "p50_ms": float(np.percentile(a, 50)), "p99_ms": float(np.percentile(a, 99)),
        "max_ms": float(a.max()),
    }  # fmt: skip


def _percentiles(values: list[float]) -> dict[str, float]:
    return {"p50": float(np.percentile(values, 50)), "p99": float(np.percentile(values, 99))}


def _run(cmd: list[str], cwd: str) -> None:
    subprocess.run(cmd, cwd=cwd, check=True, stdout=subprocess.DEVNULL)


def live_overhead(seconds: float, priority: int | None = None) -> dict[str, Any]:
    """The live loop's latency without and with the console (page open and driving), at the
    loop's ordinary or real-time ``priority`` (``--priority``) in both."""
    from playwright.sync_api import sync_playwright

    out: dict[str, Any] = {}
    with tempfile.TemporaryDirectory() as tmp:
        fm = [sys.executable, "-m", "formtrack"]
        rt = [] if priority is None else ["--priority", str(priority)]
        plain = ["live", "operator-exp1", "--emulate", "--duration", str(seconds), "--out", "plain"]
        _run([*fm, *plain, *rt, "--quiet"], tmp)
        out["live"] = json.loads((Path(tmp) / "plain" / "metrics.json").read_text())["timing"]
        proc = subprocess.Popen(
            [*fm, "console", "operator-exp1", "--emulate", "--port", "0", "--out", "console",
             "--duration", str(seconds), *rt],
            cwd=tmp, stdout=subprocess.PIPE, text=True, env={**os.environ, "PYTHONUNBUFFERED": "1"},
        )  # fmt: skip
        assert proc.stdout is not None
        url = proc.stdout.readline().split()[1]
        with sync_playwright() as p:
            browser = p.chromium.launch(executable_path=CHROMIUM, args=["--no-sandbox"])
            page = browser.new_page(viewport={"width": 1280, "height": 800})
            page.goto(url)
            page.wait_for_function(FIRST_STATE)
            page.click("#btn-start")
            page.locator("#arena").focus()
            keys = ["ArrowUp", "ArrowLeft", "ArrowDown", "ArrowRight"]
            k = 0
            while proc.poll() is None:
                key = keys[k % 4]
                page.keyboard.down(key)
                page.wait_for_timeout(1500)
                page.keyboard.up(key)
                k += 1
            browser.close()
        out["console"] = json.loads((Path(tmp) / "console" / "metrics.json").read_text())["timing"]
    keep = ("frames", "latency_ms_p50", "latency_ms_p99", "deadline_misses", "stop_reason")
    return {k: {f: v.get(f) for f in keep} for k, v in out.items()}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seconds", type=float, default=20.0)
    ap.add_argument("--no-write", action="store_true")
    ap.add_argument("--serve-timed", type=Path, default=None, help=argparse.SUPPRESS)
    ap.add_argument("--priority", type=int, default=None, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.serve_timed is not None:
        serve_timed(args.serve_timed, args.priority)
        return
    prefer_the_loop()  # as formtrack console does
    result = {
        "load_average": os.getloadavg(),
        "input_to_command": input_to_command(args.seconds),
        "input_to_command_realtime": input_to_command(args.seconds, priority=50),
        "live_loop": live_overhead(args.seconds),
        "live_loop_realtime": live_overhead(args.seconds, priority=50),
    }
    print(json.dumps(result, indent=2))
    if not args.no_write:
        (ROOT / "docs" / "console-latency.json").write_text(json.dumps(result, indent=2) + "\n")


if __name__ == "__main__":
    main()
