"""The emulated test bed's own process: ``python -m formtrack.runtime.emulation.testbed_child``.

Started by :class:`~formtrack.runtime.emulation.testbed.Testbed` with four arguments,
``FRAMES_FD CONTROL_FD MEMORY_FD CPUS`` (the announcement pipe, the control pipe, the frame
ring's shared memory, and the CPUs to run on, e.g. ``"1"`` or ``"2,3"``, ``""`` for any), and
the :class:`~formtrack.runtime.emulation.testbed.TestbedSpec` pickled on stdin.

It moves itself and every thread it has (the BLAS and OpenCV threads started on import) onto
its CPUs first; then emulates the robots and renders a frame per period into the ring until
told to stop. A failure is reported to the loop in one line: a pickled ``("error", text)``
while starting, the text itself once frames flow.
"""

from __future__ import annotations

import contextlib
import functools
import mmap
import os
import pickle
import signal
import sys
import traceback
from multiprocessing.connection import Connection
from pathlib import Path
from typing import Any

import numpy as np

from formtrack._types import BoolArray
from formtrack.runtime.clock import RealClock
from formtrack.runtime.emulation.emulator import EmulatedFleet
from formtrack.runtime.emulation.synthetic import SyntheticCamera
from formtrack.runtime.emulation.testbed import ANNOUNCE, HEADER, SLOTS, Ring, TestbedSpec
from formtrack.runtime.emulation.world import World


def _take_cpus(text: str) -> None:
    """Run this process and every thread it already has on the CPUs in ``text`` ("1,2")."""
    if not text or not hasattr(os, "sched_setaffinity"):
        return
    cpus = {int(c) for c in text.split(",")}
    tasks = Path("/proc/self/task")
    threads = [int(p.name) for p in tasks.iterdir()] if tasks.is_dir() else [0]
    for tid in threads:
        with contextlib.suppress(OSError):  # only a speed-up
            os.sched_setaffinity(tid, cpus)


def main(argv: list[str] | None = None) -> None:
    """Entry point: ``FRAMES_FD CONTROL_FD MEMORY_FD CPUS`` as arguments, the spec on stdin."""
    # Ctrl-C and SIGTERM are the loop's: it stops the robots through these ptys, then tells
    # this process to exit (and if the loop's process is gone, the pipe breaks).
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    args = sys.argv[1:] if argv is None else argv
    if len(args) != 4:
        sys.exit(
            f"usage: python -m {__spec__.name if __spec__ else __name__} "
            "FRAMES_FD CONTROL_FD MEMORY_FD CPUS (started by formtrack live --emulate)"
        )
    frames_fd, control_fd, memory_fd, cpus = args
    _take_cpus(cpus)
    frames = Connection(int(frames_fd), readable=False)
    control = Connection(int(control_fd), writable=False)
    try:
        spec = pickle.loads(sys.stdin.buffer.read())
        buffer = mmap.mmap(int(memory_fd), 0)
    except (OSError, EOFError, pickle.UnpicklingError) as exc:
        with contextlib.suppress(OSError):
            frames.send(("error", f"{type(exc).__name__}: {exc}"))
        return
    os.close(int(memory_fd))
    serve(spec, buffer, frames, control)


def _hidden(spec: TestbedSpec) -> Any:
    if not spec.hide:
        return None

    def hidden(t: float) -> BoolArray:
        mask = np.zeros(spec.n, dtype=bool)
        for robot, at, until in spec.hide:
            if t >= at and (until is None or t < until):
                mask[robot] = True
        return mask

    return hidden


def _one_line(exc: BaseException) -> str:
    """``Type: message (file:line)`` of the innermost frame, on one line."""
    where = traceback.extract_tb(exc.__traceback__)[-1:] if exc.__traceback__ else []
    at = f" ({Path(where[0].filename).name}:{where[0].lineno})" if where else ""
    return f"{type(exc).__name__}: {exc}{at}".replace("\n", " ")


def serve(spec: TestbedSpec, buffer: mmap.mmap, frames: Connection, control: Connection) -> None:
    """Emulate ``spec``, then render a frame per period into the ring until told to stop."""
    clock = RealClock()
    fleet: EmulatedFleet | None = None
    ready = False
    try:
        ring = Ring(buffer, spec.n, (spec.geometry.resolution[1], spec.geometry.resolution[0]))
        t0 = clock.now()
        world = World(spec.poses, spec.axle_length, t0)
        fleet = EmulatedFleet(
            world,
            clock,
            spec.folder,
            origin=t0,
            model=spec.model,
            update_period=spec.update_period,
            axle_length=spec.axle_length,
            flush_interval=spec.flush_interval,
        )
        camera = SyntheticCamera(
            world,
            clock,
            spec.geometry,
            spec.fps,
            offset=spec.offset,
            rear_diameter=spec.rear_diameter,
            front_diameter=spec.front_diameter,
            blur=spec.blur,
            noise=spec.noise,
            exposure=spec.exposure,
            seed=spec.seed,
            hidden=_hidden(spec),
            events=[(at, functools.partial(fleet.unplug, robot)) for robot, at in spec.unplug],
        )
        camera.render(np.asarray(spec.poses))  # OpenCV's first calls: not in frame 0
        frames.send(("ready", fleet.ports))
        ready = True
        if control.recv_bytes() != b"start":
            return
        slot = 0
        while not control.poll():
            ring.header[slot, 0] = -1.0  # the slot is being written
            frame = camera.read(ring.images[slot])  # rendered straight into the slot
            ring.header[slot, 1] = frame.t
            ring.header[slot, HEADER:] = camera.truth.ravel()
            ring.header[slot, 0] = frame.index
            frames.send_bytes(ANNOUNCE.pack(frame.index, slot))
            slot = (slot + 1) % SLOTS
    except (EOFError, BrokenPipeError, ConnectionResetError):
        pass  # the loop's process is gone, or closed the pipes
    except Exception as exc:  # report any failure to the loop, in one line
        text = _one_line(exc)
        with contextlib.suppress(OSError):
            if not ready:
                frames.send(("error", text))
            else:  # longer than an announcement, so never taken for one
                frames.send_bytes(text.ljust(ANNOUNCE.size + 1).encode())
    finally:
        if fleet is not None:
            fleet.close()


if __name__ == "__main__":
    main()
