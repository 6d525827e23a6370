"""The ``live:`` section and calibration files: what a real or emulated run needs."""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import Field

from formtrack.scenario.specs import Count, NonNegative, Num, Pixels, Positive, Row3, Vec2, _Spec


class CameraSpec(_Spec):
    """``live.camera``: where the live loop's frames come from (``--emulate`` films its own)."""

    source: Literal["opencv", "genicam", "folder"] = "opencv"
    device: Annotated[int, Field(strict=True, ge=0)] | str = 0
    serial: str | None = None
    fps: Positive | None = None
    resolution: list[Pixels] | None = None
    exposure_us: Positive | None = None


class TrackerSpec(_Spec):
    """``live.tracker``: the two white marks of each robot and how they are followed."""

    threshold: Annotated[int, Field(strict=True, ge=1, le=254)] = 100
    rear_diameter: Positive = 0.06
    front_diameter: Positive = 0.04
    pair_tolerance: Annotated[float, Field(strict=True, gt=0, lt=1)] = 0.3
    gate: Positive = 0.05
    acquire_gate: Positive = 0.3


class LinkSpec(_Spec):
    """``live.robots``: one serial port per robot (the paper's Bluetooth links)."""

    model: Literal["create", "create2"] = "create"
    ports: list[str] = Field(default_factory=list)
    baud: Annotated[int, Field(strict=True, gt=0)] | None = None
    mode: Literal["safe", "full"] = "safe"
    command_interval: Annotated[float, Field(strict=True, ge=0.015)] = 0.015
    reply_timeout: Positive = 1.0


class LiveSafetySpec(_Spec):
    """``live.safety``: the watchdog, the arena and the limits of a live run."""

    watchdog_timeout: Positive = 0.25
    stall_timeout: Positive = 0.25
    first_frame_timeout: Positive = 3.0
    arena: list[Vec2] | None = None
    max_wheel_speed: Annotated[float, Field(strict=True, gt=0, le=0.5)] = 0.5
    min_distance: NonNegative = 0.35
    saturation_allowed_s: NonNegative = 5.0


class DeadlinesSpec(_Spec):
    """``live.deadlines``: per-stage budgets of one frame (ms); a frame over one is a miss."""

    track_ms: Positive = 2.0
    control_ms: Positive = 1.0
    send_ms: Positive = 2.0
    total_ms: Positive = 4.0


class FaultSpec(_Spec):
    """``live.emulate.faults[i]``: hide a robot from the camera, or unplug its link."""

    type: Literal["hide", "unplug"]
    robot: Annotated[int, Field(strict=True, ge=1)]
    at: NonNegative
    until: Positive | None = None


class EmulateSpec(_Spec):
    """``live.emulate``: the synthetic camera and the emulated Creates of ``--emulate``."""

    resolution: list[Pixels] = Field(default_factory=lambda: [1024, 768])
    view: list[Vec2] | None = None
    height: Positive = 2.5
    tilt: Annotated[float, Field(strict=True, ge=0, le=30)] = 0.0
    distortion: Annotated[list[Num], Field(min_length=5, max_length=5)] | None = None
    blur: NonNegative = 0.7
    noise: NonNegative = 1.5
    exposure: Positive = 1.0
    update_period: NonNegative = 0.015
    seed: Count = 0
    faults: list[FaultSpec] = Field(default_factory=list)


class LiveSpec(_Spec):
    """``live``: the real-time platform of Section 6 (``formtrack live``)."""

    camera: CameraSpec = CameraSpec()
    calibration: str | None = None
    tracker: TrackerSpec = TrackerSpec()
    robots: LinkSpec = LinkSpec()
    safety: LiveSafetySpec = LiveSafetySpec()
    deadlines: DeadlinesSpec = DeadlinesSpec()
    emulate: EmulateSpec = EmulateSpec()
    log_flush: Annotated[float, Field(strict=True, gt=0, le=1)] = 0.2


class CalibrationSpec(_Spec):
    """A camera calibration file: floor points seen in the image (``formtrack calibrate``)."""

    image_points: list[Vec2] = Field(min_length=4)
    world_points: list[Vec2] = Field(min_length=4)
    camera_matrix: Annotated[list[Row3], Field(min_length=3, max_length=3)] | None = None
    distortion: Annotated[list[Num], Field(min_length=4, max_length=8)] | None = None
    resolution: list[Pixels] | None = None
