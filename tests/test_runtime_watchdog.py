"""The stall watchdog: a loop without frames is stopped (every robot at zero), with a longer
grace for the first frame, which carries a camera's start-up and the loop's first pass."""

from __future__ import annotations

import threading
import time
from pathlib import Path

import numpy as np

from formtrack.runtime.clock import VirtualClock
from formtrack.runtime.emulation.world import World
from formtrack.runtime.guard import SafetyLimits, StallWatchdog
from formtrack.runtime.loop import LoopSettings, run_live
from formtrack.runtime.rig import controller_config
from formtrack.runtime.robots.sim_link import SimulatedLink
from formtrack.runtime.source import WorldPoseSource
from formtrack.scenario import load_scenario


def _watch(timeout: float, first: float) -> tuple[StallWatchdog, threading.Event, list[str]]:
    fired = threading.Event()
    reasons: list[str] = []

    def on_stall(reason: str) -> None:
        reasons.append(reason)
        fired.set()

    dog = StallWatchdog(timeout, on_stall, first)
    return dog, fired, reasons


def test_the_first_frame_has_its_own_grace_then_the_stall_timeout_rules() -> None:
    dog, fired, reasons = _watch(0.05, 0.4)
    dog.start()
    try:
        dog.kick()  # the first frame: still inside the grace until the second one
        assert not fired.wait(0.2)  # 4 x the stall timeout, half the grace: no stall
        assert fired.wait(5.0)
    finally:
        dog.close()
    assert reasons[0].startswith("stall: the loop got no frame for 0.")
    assert " s while starting " in reasons[0]
    assert reasons[0].endswith("(live.safety.first_frame_timeout 0.4 s)")
    dog, fired, reasons = _watch(0.05, 0.4)
    dog.start()
    try:
        dog.kick()
        dog.kick()  # running: the stall timeout applies
        assert fired.wait(5.0)
    finally:
        dog.close()
    assert reasons[0].startswith("stall: the loop got no frame for 0.")
    assert reasons[0].endswith("(live.safety.stall_timeout 0.05 s)")
    assert len(reasons) == 1


class _FreezingSource(WorldPoseSource):
    """A camera that stops delivering (blocks in real time) after ``frames`` frames."""

    def __init__(self, *args: object, frames: int, **kw: object) -> None:
        super().__init__(*args, **kw)  # type: ignore[arg-type]
        self.frames = frames
        self.reads = 0

    def read(self) -> tuple[float, np.ndarray]:
        self.reads += 1
        if self.reads > self.frames:
            time.sleep(1.0)
        return super().read()


def test_a_loop_whose_camera_freezes_stops_every_robot(tmp_path: Path) -> None:
    s = load_scenario("paper-exp1-sampled")
    cfg = controller_config(s)
    clock = VirtualClock()
    world = World(s.initial_states(), cfg.model.axle_length, clock.now())
    source = _FreezingSource(world, clock, 125.0, cfg.model.l, frames=20)
    link = SimulatedLink(world, clock)
    limits = SafetyLimits(stall_timeout=0.1, first_frame_timeout=5.0)
    result = run_live(cfg, source, link, tmp_path, LoopSettings(duration=5.0, limits=limits))
    assert result.stop_reason.startswith("stall: the loop got no frame for 0.1")
    assert link.halted
    t = clock.now()
    assert np.all(world.poses_at(t + 1.0) == world.poses_at(t))  # nobody moves any more
    assert result.trajectory is not None and result.trajectory.t.size == 20
    assert '"reason": "stall: the loop got no frame' in (tmp_path / "events.jsonl").read_text()
