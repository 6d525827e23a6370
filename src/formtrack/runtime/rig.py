"""Putting a live run together from a validated scenario: hardware, or its emulation.

* :func:`controller_config`, :func:`loop_settings`: the controller and the loop settings of
  a scenario's ``live`` section (defaults when it has none);
* :func:`hardware_rig`: the configured camera, the calibration and one Create link per
  serial port;
* :func:`emulated_rig` (``--emulate``): emulated Creates on pseudo-terminals driven through
  the real serial driver, filmed by the synthetic camera through the real tracker; in real
  time the emulated hardware runs in a process of its own
  (:class:`~formtrack.runtime.emulation.testbed.Testbed`), as a lab's camera and robots would.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt
import yaml

from formtrack._types import BoolArray, FloatArray
from formtrack.errors import FormtrackError, OutputError
from formtrack.files import atomic_write_text, os_error_line
from formtrack.models import UnicycleModel
from formtrack.runtime.camera.calibration import Calibration
from formtrack.runtime.camera.sources import open_camera
from formtrack.runtime.camera.tracker import Tracker, TrackerParams
from formtrack.runtime.clock import Clock, RealClock, VirtualClock
from formtrack.runtime.controller import ControllerConfig
from formtrack.runtime.emulation.emulator import EmulatedFleet
from formtrack.runtime.emulation.synthetic import CameraGeometry, SyntheticCamera
from formtrack.runtime.emulation.testbed import Testbed, TestbedSpec
from formtrack.runtime.emulation.world import World
from formtrack.runtime.guard import SafetyLimits
from formtrack.runtime.interfaces import PoseSource, RobotLink
from formtrack.runtime.loop import LoopSettings
from formtrack.runtime.robots.serial_link import SerialFleet
from formtrack.runtime.source import CameraPoseSource
from formtrack.runtime.timing import Deadlines
from formtrack.safety import Avoidance
from formtrack.scenario import LiveSpec, Scenario, UnicycleRobotsSpec

#: Margin around the planned run that the emulated camera also films (m).
VIEW_MARGIN = 0.35


def live_spec(scenario: Scenario) -> LiveSpec:
    """The scenario's ``live`` section, or the defaults."""
    return scenario.live if scenario.live is not None else LiveSpec()


def frame_rate(scenario: Scenario) -> float:
    """Frames per second: ``live.camera.fps``, else 1 / ``simulation.dt``."""
    fps = live_spec(scenario).camera.fps
    return float(fps) if fps is not None else 1.0 / scenario.simulation.dt


def live_model(scenario: Scenario) -> UnicycleModel:
    """The unicycles as driven live: the stricter of the scenario's and ``live.safety``'s
    wheel limits, and wheel speeds in whole mm/s (what Drive Direct takes)."""
    r = scenario.robots
    if not isinstance(r, UnicycleRobotsSpec):
        raise FormtrackError(
            f"a live run needs unicycle robots (robots.model 'unicycle'), got '{r.model}'"
        )
    limit = live_spec(scenario).safety.max_wheel_speed / r.wheel_radius
    if r.max_wheel_speed is not None:
        limit = min(limit, r.max_wheel_speed)
    return UnicycleModel(r.offset_distance, r.wheel_radius, r.axle_length, limit, True)


def controller_config(scenario: Scenario) -> ControllerConfig:
    """The per-frame controller of a live run of ``scenario``."""
    return ControllerConfig(
        formation=scenario.build_formation(),
        path=scenario.build_path(),
        law=scenario.build_law(),
        model=live_model(scenario),
        period=1.0 / frame_rate(scenario),
        avoidance=Avoidance(scenario.safety.avoidance_radius, scenario.safety.avoidance_gain),
    )


def loop_settings(scenario: Scenario, duration: float | None = None) -> LoopSettings:
    """Duration (default ``simulation.t_final``), limits and deadlines of ``live``."""
    live = live_spec(scenario)
    s = live.safety
    return LoopSettings(
        duration=scenario.simulation.t_final if duration is None else duration,
        limits=SafetyLimits(
            watchdog_timeout=s.watchdog_timeout,
            stall_timeout=s.stall_timeout,
            first_frame_timeout=s.first_frame_timeout,
            arena=None if s.arena is None else np.asarray(s.arena, dtype=np.float64),
            min_distance=s.min_distance,
        ),
        deadlines=Deadlines.from_spec(live.deadlines),
        flush_interval=live.log_flush,
        start_timeout=max(LoopSettings.start_timeout, s.watchdog_timeout),
    )


def tracker_params(scenario: Scenario) -> TrackerParams:
    """The tracker's knowledge of the marks, from ``live.tracker`` and ``robots``."""
    tr = live_spec(scenario).tracker
    return TrackerParams(
        offset=live_model(scenario).l,
        rear_diameter=tr.rear_diameter,
        front_diameter=tr.front_diameter,
        threshold=tr.threshold,
        pair_tolerance=tr.pair_tolerance,
        gate=tr.gate,
        acquire_gate=tr.acquire_gate,
    )


@dataclass
class Rig:
    """Everything a live run drives.

    Parameters
    ----------
    source, link : the loop's pose source and robot link
    clock : the clock they share
    calibration : the camera's calibration
    fleet : the emulated robots, in this process (None on hardware)
    world : the emulated robots' true state, in this process (None on hardware)
    testbed : the emulated robots and camera in their own process (None otherwise)
    """

    source: PoseSource
    link: RobotLink
    clock: Clock
    calibration: Calibration | None = None
    fleet: EmulatedFleet | None = None
    world: World | None = None
    testbed: Testbed | None = None

    def truth(self, t: float) -> FloatArray:
        """The emulated robots' true poses at clock time ``t`` (the last frame's time)."""
        if self.testbed is not None:
            return self.testbed.truth(t)
        if self.world is None:
            raise FormtrackError("only an emulated rig knows the true poses")
        return self.world.poses_at(t)

    def close(self) -> None:
        """Release everything (the link first: it stops the robots)."""
        try:
            self.link.close()
        finally:
            self.source.close()
            if self.fleet is not None:
                self.fleet.close()
            if self.testbed is not None:
                self.testbed.close()


def hardware_rig(scenario: Scenario, base: Path | None = None) -> Rig:
    """The configured camera, calibration and serial links of ``scenario``'s ``live`` section.

    ``base`` is the folder relative paths (calibration, image folders) are read from.
    """
    live = live_spec(scenario)
    if scenario.live is None:
        name = f"scenario '{scenario.name}'" if scenario.name else "the scenario"
        raise FormtrackError(
            f"{name} has no live section: give live.camera, live.calibration and "
            "live.robots.ports (or run with --emulate)"
        )
    if not live.robots.ports:
        raise FormtrackError(
            "live.robots.ports is empty: give one serial port per robot (or run with --emulate)"
        )
    if live.calibration is None:
        raise FormtrackError("live.calibration is missing: formtrack calibrate makes one")
    root = Path.cwd() if base is None else base
    calib_path = Path(live.calibration)
    calibration = Calibration.load(calib_path if calib_path.is_absolute() else root / calib_path)
    clock = RealClock()
    cam = live.camera
    device: int | str = cam.device
    if isinstance(device, str) and cam.source != "opencv" and not Path(device).is_absolute():
        device = str(root / device)
    camera = open_camera(
        cam.source,
        device,
        fps=cam.fps if cam.fps is not None else frame_rate(scenario),
        resolution=None if cam.resolution is None else tuple(cam.resolution),
        exposure_us=cam.exposure_us,
        serial=cam.serial,
    )
    try:
        tracker = Tracker(calibration, tracker_params(scenario), scenario.n_robots)
        source = CameraPoseSource(camera, tracker, scenario.initial_states())
        link = SerialFleet.open(
            live.robots.ports,
            model=live.robots.model,
            baud=live.robots.baud,
            mode=live.robots.mode,
            command_interval=live.robots.command_interval,
            reply_timeout=live.robots.reply_timeout,
            clock=clock,
        )
    except BaseException:
        camera.close()
        raise
    return Rig(source, link, clock, calibration)


def planned_view(scenario: Scenario, extent: npt.ArrayLike | None = None) -> FloatArray:
    """The floor rectangle the emulated camera films: ``live.emulate.view``, else ``extent``
    (the planned run's bounding box) or the initial poses and desired path, with a margin."""
    view = live_spec(scenario).emulate.view
    if view is not None:
        return np.asarray(view, dtype=np.float64)
    if extent is None:
        t = np.linspace(0.0, scenario.simulation.t_final, 400)
        m = scenario.build_path()(t)
        formation = scenario.build_formation()
        chain = formation.accumulate(formation.offsets)  # each robot's offset from the leader
        pts = np.concatenate(
            [(m[:, None, :] + chain[None]).reshape(-1, 2), scenario.initial_states()[:, :2]]
        )
        box = np.array([pts.min(axis=0), pts.max(axis=0)])
    else:
        box = np.asarray(extent, dtype=np.float64)
    return np.asarray(box + np.array([[-VIEW_MARGIN], [VIEW_MARGIN]]), dtype=np.float64)


def emulated_rig(
    scenario: Scenario,
    folder: Path,
    *,
    extent: npt.ArrayLike | None = None,
    clock: Clock | None = None,
    separate_process: bool | None = None,
) -> Rig:
    """Emulated Creates on ptys (the real serial driver talks to them), the synthetic camera
    and the real tracker, for ``scenario`` (``live.emulate`` sets the camera and faults).

    Parameters
    ----------
    scenario : the planned run
    folder : the run folder (``link.log`` and ``calibration.yaml`` go there)
    extent : (2, 2) bounding box of the planned run, to frame the camera's view
    clock : default real time; a :class:`VirtualClock` gives a lock-step run
    separate_process : run the emulated robots and camera in a child process
        (:class:`~formtrack.runtime.emulation.testbed.Testbed`); default: yes in real time, and a
        lock-step run (which shares its virtual clock) always runs in this process
    """
    live = live_spec(scenario)
    emu = live.emulate
    live_model(scenario)  # unicycles only: refused before anything is made
    clock = RealClock() if clock is None else clock
    lockstep = isinstance(clock, VirtualClock)
    if separate_process is None:
        separate_process = not lockstep
    if separate_process and lockstep:
        raise FormtrackError("a lock-step (virtual clock) rig cannot run in a separate process")
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OutputError(f"run folder {os_error_line(folder, exc)}") from None
    geometry = CameraGeometry.overhead(
        planned_view(scenario, extent),
        (emu.resolution[0], emu.resolution[1]),
        emu.height,
        emu.tilt,
        emu.distortion,
    )
    testbed, fleet, world, camera, ports = _emulated_hardware(
        scenario, folder, geometry, clock, separate_process
    )
    try:
        calibration = geometry.calibration()
        image_points, world_points = geometry.calibration_points()
        atomic_write_text(
            folder / "calibration.yaml",
            yaml.safe_dump(calibration.to_dict(image_points, world_points), sort_keys=False),
        )
        tracker = Tracker(calibration, tracker_params(scenario), scenario.n_robots)
        source = CameraPoseSource(camera, tracker, scenario.initial_states())
        serial_fleet = SerialFleet.open(
            ports,
            model=live.robots.model,
            baud=live.robots.baud,
            mode=live.robots.mode,
            command_interval=live.robots.command_interval,
            reply_timeout=live.robots.reply_timeout,
            clock=clock,
        )
    except BaseException:
        if fleet is not None:
            fleet.close()
        if testbed is not None:
            testbed.close()
        raise
    if isinstance(clock, VirtualClock) and fleet is not None:
        for emulated, port_link in zip(fleet.robots, serial_fleet.links, strict=True):
            clock.add_sync(_sync(emulated, port_link))
    return Rig(source, serial_fleet, clock, calibration, fleet, world, testbed)


def _emulated_hardware(
    scenario: Scenario,
    folder: Path,
    geometry: CameraGeometry,
    clock: Clock,
    separate_process: bool,
) -> tuple[Testbed | None, EmulatedFleet | None, World | None, Any, list[str]]:
    """The emulated robots and camera of :func:`emulated_rig`: in a child process (the test
    bed) or in this one (fleet and world); returns them, the camera and the robots' ports."""
    live = live_spec(scenario)
    emu = live.emulate
    model = live_model(scenario)
    tr = live.tracker
    camera_options: dict[str, Any] = {
        "offset": model.l,
        "rear_diameter": tr.rear_diameter,
        "front_diameter": tr.front_diameter,
        "blur": emu.blur,
        "noise": emu.noise,
        "exposure": emu.exposure,
        "seed": emu.seed,
    }
    if separate_process:
        testbed = Testbed(
            TestbedSpec(
                poses=scenario.initial_states(),
                axle_length=model.axle_length,
                geometry=geometry,
                fps=frame_rate(scenario),
                folder=folder,
                model=live.robots.model,
                update_period=emu.update_period,
                flush_interval=live.log_flush,
                hide=[(f.robot - 1, f.at, f.until) for f in emu.faults if f.type == "hide"],
                unplug=[(f.robot - 1, f.at) for f in emu.faults if f.type == "unplug"],
                **camera_options,
            )
        )
        return testbed, None, None, testbed.camera, testbed.ports
    t0 = clock.now()
    world = World(scenario.initial_states(), model.axle_length, t0)
    fleet = EmulatedFleet(
        world,
        clock,
        folder,
        origin=t0,
        model=live.robots.model,
        update_period=emu.update_period,
        axle_length=model.axle_length,
        flush_interval=live.log_flush,
    )
    camera = SyntheticCamera(
        world,
        clock,
        geometry,
        frame_rate(scenario),
        hidden=_occlusions(scenario),
        events=[
            (f.at, functools.partial(fleet.unplug, f.robot - 1))
            for f in emu.faults
            if f.type == "unplug"
        ],
        **camera_options,
    )
    return None, fleet, world, camera, fleet.ports


def _sync(emulated: Any, port_link: Any) -> Any:
    return lambda: emulated.wait_for(port_link.bytes_written)


def _occlusions(scenario: Scenario) -> Any:
    faults = [f for f in live_spec(scenario).emulate.faults if f.type == "hide"]
    if not faults:
        return None
    n = scenario.n_robots

    def hidden(t: float) -> BoolArray:
        mask = np.zeros(n, dtype=bool)
        for f in faults:
            if t >= f.at and (f.until is None or t < f.until):
                mask[f.robot - 1] = True
        return mask

    return hidden
