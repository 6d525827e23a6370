"""The stall watchdog: a loop without frames is stopped (every robot at zero), with a longer
grace for the first frame, which carries a camera's start-up and the loop's first pass.

The watchdog reads an injected clock, so every case below is a statement about times, not
about how fast the machine runs: a virtual clock jumps, and the watchdog's decision
(:meth:`StallWatchdog.check`) or its thread is asked what it makes of that.
"""

from __future__ import annotations

import threading
from pathlib import Path

import numpy as np
import pytest

from formtrack.runtime.clock import VirtualClock
from formtrack.runtime.emulation.world import World
from formtrack.runtime.guard import SafetyLimits, StallWatchdog
from formtrack.runtime.loop import LoopSettings, run_live
from formtrack.runtime.rig import controller_config
from formtrack.runtime.robots.sim_link import SimulatedLink
from formtrack.runtime.source import WorldPoseSource
from formtrack.scenario import load_scenario

TIMEOUT, FIRST = 0.05, 0.4  # non-round on purpose: the grace is 8 stall timeouts


def _watch(clock: VirtualClock) -> tuple[StallWatchdog, list[str]]:
    reasons: list[str] = []
    return StallWatchdog(TIMEOUT, reasons.append, FIRST, clock=clock), reasons


@pytest.mark.parametrize(
    ("kicks", "quiet", "reason"),
    [
        (0, 0.2, None),  # not a frame yet: inside the first-frame grace
        (1, 0.2, None),  # 4 x the stall timeout, half the grace: still starting
        (1, 0.4, None),  # exactly the grace: not more than it
        (
            1,
            0.41,
            "stall: the loop got no frame for 0.410 s while starting "
            "(live.safety.first_frame_timeout 0.4 s)",
        ),
        (2, 0.05, None),  # running: exactly the stall timeout
        (2, 0.06, "stall: the loop got no frame for 0.060 s (live.safety.stall_timeout 0.05 s)"),
        (7, 1.5, "stall: the loop got no frame for 1.500 s (live.safety.stall_timeout 0.05 s)"),
    ],
)
def test_the_first_frame_has_its_own_grace_then_the_stall_timeout_rules(
    kicks: int, quiet: float, reason: str | None
) -> None:
    clock = VirtualClock(3.25)
    dog, reasons = _watch(clock)
    for _ in range(kicks):
        clock.sleep_until(clock.now() + 0.01)
        dog.kick()
    clock.sleep_until(clock.now() + quiet)
    assert dog.check() == reason
    assert dog.check() == reason  # asking again changes nothing ...
    assert reasons == ([] if reason is None else [reason])  # ... and stops only once


def test_the_watchdog_thread_stops_the_loop_when_its_clock_says_so() -> None:
    clock = VirtualClock(0.0)
    fired = threading.Event()
    reasons: list[str] = []

    def on_stall(reason: str) -> None:
        reasons.append(reason)
        fired.set()

    dog = StallWatchdog(TIMEOUT, on_stall, FIRST, clock=clock)
    dog.start()
    try:
        dog.kick()
        dog.kick()
        clock.sleep_until(0.25)
        assert fired.wait(10.0)  # a safety net only: the thread looks every TIMEOUT / 4
    finally:
        dog.close()
    assert reasons == [
        "stall: the loop got no frame for 0.250 s (live.safety.stall_timeout 0.05 s)"
    ]


class _HaltedLink(SimulatedLink):
    """A simulated link that tells who waits when it was stopped."""

    def __init__(self, *args: object) -> None:
        super().__init__(*args)  # type: ignore[arg-type]
        self.stopped = threading.Event()

    def stop(self) -> None:
        super().stop()
        self.stopped.set()


class _FreezingSource(WorldPoseSource):
    """A camera that stops delivering after ``frames`` frames: its next read lets the
    watchdog's clock run on by ``frozen`` seconds, then blocks until the robots are stopped."""

    def __init__(
        self, *args: object, frames: int, watch: VirtualClock, frozen: float, link: _HaltedLink
    ) -> None:
        super().__init__(*args)  # type: ignore[arg-type]
        self.frames, self.watch, self.frozen, self.link = frames, watch, frozen, link
        self.reads = 0

    def read(self) -> tuple[float, np.ndarray]:
        self.reads += 1
        if self.reads > self.frames:
            self.watch.sleep_until(self.watch.now() + self.frozen)
            assert self.link.stopped.wait(10.0)  # a safety net only
        return super().read()


@pytest.mark.parametrize(("frames", "frozen"), [(20, 0.25), (3, 0.125)])
def test_a_loop_whose_camera_freezes_stops_every_robot(
    tmp_path: Path, frames: int, frozen: float
) -> None:
    s = load_scenario("paper-exp1-sampled")
    cfg = controller_config(s)
    clock, watch = VirtualClock(), VirtualClock(100.0)
    world = World(s.initial_states(), cfg.model.axle_length, clock.now())
    link = _HaltedLink(world, clock)
    source = _FreezingSource(
        world, clock, 125.0, cfg.model.l, frames=frames, watch=watch, frozen=frozen, link=link
    )
    limits = SafetyLimits(stall_timeout=0.1, first_frame_timeout=5.0)
    settings = LoopSettings(duration=5.0, limits=limits)
    result = run_live(cfg, source, link, tmp_path, settings, watch_clock=watch)
    assert result.stop_reason == (
        f"stall: the loop got no frame for {frozen:.3f} s (live.safety.stall_timeout 0.1 s)"
    )
    assert link.halted
    t = clock.now()
    assert np.all(world.poses_at(t + 1.0) == world.poses_at(t))  # nobody moves any more
    assert result.trajectory is not None and result.trajectory.t.size == frames
    assert '"reason": "stall: the loop got no frame' in (tmp_path / "events.jsonl").read_text()
