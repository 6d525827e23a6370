"""Emulated or real robots behind the console: the live loop with the console's changes."""

from __future__ import annotations

import dataclasses
import time
from collections import deque
from pathlib import Path as FsPath
from typing import Any

import numpy as np

from formtrack._types import FloatArray
from formtrack.console.base import BaseSession
from formtrack.console.session import Frame
from formtrack.errors import FormtrackError
from formtrack.estimators import velocity_estimate_errors
from formtrack.geometry import fleet_norm
from formtrack.paths.operator import OperatorPath
from formtrack.runtime.controller import ControllerConfig as RtControllerConfig
from formtrack.runtime.loop import LiveFrame, LiveResult, LoopSettings, run_live
from formtrack.runtime.rig import Rig, controller_config
from formtrack.scenario import Scenario
from formtrack.scenario.changes import SETTABLE as SETTABLE


class LiveSession(BaseSession):
    """Emulated or real robots: the live loop (:func:`formtrack.runtime.loop.run_live`, the
    same code as ``formtrack live``), with the console's changes put in force between frames.

    Parameters
    ----------
    scenario, folder, duration : as :class:`Session`'s
    rig : the pose source and the robot link (emulated or hardware)
    settings : the loop's settings (its duration is the console's, or unbounded)
    mode : "emulated" or "hardware"
    metadata : facts for ``metrics.json``
    """

    def __init__(
        self,
        scenario: Scenario,
        folder: FsPath,
        duration: float | None,
        rig: Rig,
        settings: LoopSettings,
        mode: str,
        metadata: dict[str, Any] | None = None,
    ) -> None:
        super().__init__(scenario, folder, duration, mode)
        self.rig = rig
        self.settings = settings
        self.metadata = dict(metadata or {})
        self.config = dataclasses.replace(controller_config(scenario), path=self.path)
        self.result: LiveResult | None = None
        self._seq = 0
        self._window: deque[float] = deque(maxlen=512)
        self._timing: tuple[float, float] | None = None
        states = scenario.initial_states()
        m, dm, _ = self.path.jet(0.0)
        z = self.config.model.outputs(states)
        f = self.config.formation
        self._latest = Frame(
            0, 0.0, "ready", np.asarray(m), np.asarray(dm), self._target(), states,
            f.desired(z, m), f.errors(z, m), None, np.zeros(f.n, dtype=bool), 0.0, None, {},
        )  # fmt: skip

    def _period(self) -> float:
        from formtrack.runtime.rig import frame_rate

        return 1.0 / frame_rate(self.original)

    def _target(self) -> FloatArray | None:
        return self.path.target if isinstance(self.path, OperatorPath) else None

    def _retune(
        self, t: float, config: RtControllerConfig
    ) -> tuple[RtControllerConfig, dict[str, Any]] | None:
        before = len(self._events)
        changed, made = self._drain(t)
        if self.end_reason is not None:
            self.stop_request.set(self.end_reason)
        if changed is not None:
            new = dataclasses.replace(controller_config(changed), path=self.path)
            path, value = made[-1]
            return new, {"path": path, "value": value}
        news = self._events[before:]
        if news:
            data = {k: v for k, v in news[-1].items() if k not in ("t", "wall_time")}
            return config, data
        return None

    def _watch(self, fr: LiveFrame) -> None:
        cfg = fr.config
        z = cfg.model.outputs(fr.poses)
        errors = cfg.formation.errors(z, fr.m)
        e_tilde = self._account(fr.t, float(fleet_norm(errors)))
        self._window.append(fr.latency * 1e3)
        if fr.k % 16 == 0 or self._timing is None:  # percentiles now and then: the loop's time
            lat = np.asarray(self._window)
            self._timing = (float(np.percentile(lat, 50)), float(np.percentile(lat, 99)))
        p50, p99 = self._timing
        delta = None
        if cfg.law.approximate:
            deltas = velocity_estimate_errors(cfg.formation, fr.phi, fr.phi_m, fr.dm, cfg.estimated)
            delta = float(fleet_norm(deltas, skip=~np.append(cfg.estimated, True)))
        self._seq += 1
        self._latest = Frame(
            self._seq, fr.t, self._state, fr.m, fr.dm, self._target(), fr.poses.copy(),
            cfg.formation.desired(z, fr.m), errors, fr.wheels.copy(), fr.saturated.copy(),
            e_tilde, delta,
            {"frames": fr.frames, "latency_ms_p50": p50, "latency_ms_p99": p99,
             "deadline_misses": fr.misses, "dropped_frames": fr.dropped},
            self._events[-1] if self._events else None,
        )  # fmt: skip

    def run_loop(self) -> None:
        """Wait for start, run the live loop until finish, stop, a fault or the duration."""
        try:
            self._wait_for_start(time.sleep)
            if self._state == "running":
                self.result = run_live(
                    self.config, self.rig.source, self.rig.link, self.folder, self.settings,
                    stop=self.stop_request,
                    truth=self.rig.truth if self.mode == "emulated" else None,
                    metadata=self.metadata, retune=self._retune, watch=self._watch,
                )  # fmt: skip
        finally:
            try:
                self.rig.link.stop()
            except FormtrackError as exc:
                self._event("stop_failed", self._last_t, error=str(exc))
            result = self.result
            reason = result.stop_reason if result is not None else self.stop_request.reason
            if result is not None and result.error is not None:
                self.error = result.error
                self.exit_status = 2
            finished = reason is not None and (
                reason == "completed" or reason.startswith("finished")
            )
            self._end("finished" if finished else "stopped", reason or "stopped before start")
