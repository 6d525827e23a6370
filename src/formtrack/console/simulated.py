"""Simulated robots behind the console: the sampled engine's loop paced by the clock."""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path as FsPath

import numpy as np

from formtrack._types import FloatArray, Trajectory
from formtrack.console.base import BaseSession, _poses
from formtrack.console.session import Frame
from formtrack.controller import ControllerConfig
from formtrack.errors import FormtrackError
from formtrack.geometry import fleet_norm
from formtrack.models import UnicycleModel
from formtrack.paths.operator import OperatorPath
from formtrack.runtime.process import real_time_priority
from formtrack.safety import Avoidance
from formtrack.scenario import Scenario
from formtrack.scenario.changes import SETTABLE as SETTABLE
from formtrack.sim.sampled import Sample, SampledRun


class SimSession(BaseSession):
    """Simulated robots in real time: the sampled engine's loop (:class:`SampledRun`, the
    same code as ``formtrack run``), one sample per ``dt / speed`` seconds of the clock.

    Parameters
    ----------
    scenario, folder, duration : as :class:`Session`'s
    speed : simulated seconds per second of the clock (1: real time)
    clock, sleep : the pacing clock (s) and how to wait on it (injectable for tests)
    priority : run the loop's thread at this real-time (``SCHED_FIFO``) priority, or None
    """

    def __init__(
        self,
        scenario: Scenario,
        folder: FsPath,
        duration: float | None = None,
        speed: float = 1.0,
        clock: Callable[[], float] = time.monotonic,
        sleep: Callable[[float], None] = time.sleep,
        priority: int | None = None,
    ) -> None:
        super().__init__(scenario, folder, duration, "simulated")
        self.speed = speed
        self.priority = priority
        self._clock, self._sleep = clock, sleep
        self.current = scenario
        self.config = self._config(scenario)
        steps = round(duration / scenario.simulation.dt) if duration is not None else 0
        self.run = SampledRun(
            self.config, scenario.initial_states(), scenario.build_sensing(), 1, steps
        )
        self.late = 0
        self.changes = 0
        self.trajectory: Trajectory | None = None
        self._seq = 0
        self._publish_initial()

    def _config(self, s: Scenario) -> ControllerConfig:
        return ControllerConfig(
            s.build_formation(), self.path, s.build_law(), s.build_model(), s.simulation.dt,
            Avoidance(s.safety.avoidance_radius, s.safety.avoidance_gain),
            s.sensing.comm_delay_steps,
        )  # fmt: skip

    def _publish_initial(self) -> None:
        cfg = self.config
        states = self.run.states
        m, dm, _ = self.path.jet(0.0)
        z = cfg.model.outputs(states)
        n = cfg.formation.n
        self._latest = Frame(
            0, 0.0, "ready", np.asarray(m), np.asarray(dm), self._target(), _poses(states),
            cfg.formation.desired(z, m), cfg.formation.errors(z, m), None,
            np.zeros(n, dtype=bool), 0.0, None, self._timing(),
        )  # fmt: skip

    def _target(self) -> FloatArray | None:
        return self.path.target if isinstance(self.path, OperatorPath) else None

    def _timing(self) -> dict[str, float | int | None]:
        return {
            "frames": self.run.k,
            "latency_ms_p50": None,
            "latency_ms_p99": None,
            "deadline_misses": self.late,
            "dropped_frames": self.run.dropped,
        }

    def _publish(self, smp: Sample) -> None:
        cfg = self.config
        model = cfg.model
        z = model.outputs(smp.states)
        norm = float(fleet_norm(smp.errors))
        e_tilde = self._account(smp.t, norm)
        delta = None
        if smp.deltas is not None:
            skip = ~np.append(cfg.estimated, True)
            delta = float(fleet_norm(smp.deltas, skip=skip))
        wheels = None
        if smp.wheels is not None and isinstance(model, UnicycleModel):
            wheels = smp.wheels * model.wheel_radius
        self._seq += 1
        self._latest = Frame(
            self._seq, smp.t, self._state, np.asarray(smp.m), np.asarray(smp.dm),
            self._target(), _poses(smp.states), cfg.formation.desired(z, smp.m), smp.errors,
            wheels, np.asarray(smp.saturated, dtype=bool), e_tilde, delta, self._timing(),
            self._events[-1] if self._events else None,
        )  # fmt: skip

    def run_loop(self) -> None:
        """Run until finish, stop or the duration (call in the session's thread)."""
        try:
            self._wait_for_start(self._sleep)
            with real_time_priority(self.priority):
                self._paced()
        except FormtrackError as exc:  # a diverging run: its robots stop where they are
            self.error = exc
            self.stop_request.set(f"error: {exc}")
        finally:
            self.trajectory = self.run.trajectory() if self.run.k > 0 else None
            stop = self.stop_request.reason
            if stop is not None:
                self.exit_status = 2 if self.error is not None else 0
                self._end("stopped", stop)
            else:
                self._end("finished", self.end_reason or "completed")

    def _paced(self) -> None:
        start = self._clock()
        run = self.run
        while not self.stop_request.requested() and self.end_reason is None:
            t = run.t
            changed, made = self._drain(t)
            if changed is not None:
                self.current = changed
                self.config = self._config(changed)
                run.retune(self.config)
                self.changes += len(made)
            if self.stop_request.requested() or self.end_reason is not None:
                break
            smp = run.sample()
            self._publish(smp)
            if self.duration is not None and smp.t >= self.duration - 1e-9:
                self.end_reason = "completed"
                break
            run.move()
            due = start + run.t / self.speed
            now = self._clock()
            if now < due:
                self._sleep(due - now)
            else:
                self.late += 1
