"""The emulated test bed in a process of its own: emulated Creates and the synthetic camera.

On a lab rig the camera and the robots are hardware of their own: the loop's process only
waits for a frame, tracks it, computes and writes the commands. Emulated inside that process,
the robots' pty threads and the renderer compete with the loop for its core and its GIL, and
the loop's latency measures the emulation, not the loop. So in real time ``--emulate`` runs
them in a child process (:class:`Testbed`):

* the child owns the :class:`~formtrack.runtime.emulation.world.World`, the
  :class:`~formtrack.runtime.emulation.emulator.EmulatedFleet` (ptys, ``link.log``) and the
  :class:`~formtrack.runtime.emulation.synthetic.SyntheticCamera`; the loop opens the ptys with the
  real serial driver, as before;
* frames go through a ring of shared-memory slots, as a frame grabber's DMA buffers: the
  child renders each frame straight into the next slot and announces it (frame number and
  slot) on a pipe; the loop's :class:`SharedFrameCamera` takes the newest frame announced,
  copies it out (the capture step) and checks that the slot was not rewritten meanwhile (a
  sequence lock);
* each slot's header carries the frame's time and the robots' true poses (``truth.csv``);
* with two CPUs or more, the child runs on the last one and the loop's thread on the others
  (:func:`split_cpus`): woken by the loop's writes to their ptys, the emulated Creates would
  otherwise run on the loop's CPU (Linux places a woken thread near its waker) and hold the
  loop up in the middle of sending, which a lab's robots, on radios of their own, never do.

The child (``python -m formtrack.runtime.emulation.testbed_child``) renders nothing until the
loop's first read (so fault times count from the run's first frame, as in one process),
ignores Ctrl-C and SIGTERM (the loop stops the robots first, then tells it to exit), and
exits when told to or when the loop's process is gone (its pipe breaks).

The frame ring has no name while anyone uses it: it is a ``memfd`` (or a ``/dev/shm`` file
unlinked at once, where there is no ``memfd_create``) handed to the child as a descriptor, so
no exit, however abrupt (SIGKILL included), can leave a ``/dev/shm/formtrack-frames-*``
segment behind.
"""

from __future__ import annotations

import contextlib
import dataclasses
import mmap
import os
import pickle
import struct
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from multiprocessing.connection import Connection
from pathlib import Path

import numpy as np

from formtrack._types import FloatArray
from formtrack.errors import FormtrackError
from formtrack.runtime.emulation.emulator import UPDATE_PERIOD
from formtrack.runtime.emulation.synthetic import CameraGeometry
from formtrack.runtime.interfaces import Frame
from formtrack.runtime.process import PinnedThread, split_cpus
from formtrack.runtime.runlog import FLUSH_INTERVAL

#: Frames the ring holds: the child rewrites a slot SLOTS frames after filling it.
SLOTS = 8
HEADER = 2  # float64s before the truth: frame index, frame time
ANNOUNCE = struct.Struct("<qq")  # frame index, slot
_START_TIMEOUT = 30.0


@dataclass(frozen=True, eq=False)
class TestbedSpec:
    """What the child process emulates (plain, picklable data).

    Parameters
    ----------
    poses : (n, 3) initial poses of the robots
    axle_length : wheel separation L (m)
    geometry : the synthetic camera's optics and placement
    fps : frame rate (Hz)
    offset : l, rear-to-front mark distance (m)
    folder : the run folder (``link.log`` goes there)
    rear_diameter, front_diameter, blur, noise, exposure, seed : the synthetic camera's
    model, update_period, flush_interval : the emulated Creates'
    hide : ``(robot, at, until)`` occlusions (0-based robot; run times in s; until None: on)
    unplug : ``(robot, at)`` links pulled at run time ``at`` (s)
    cpus : the CPUs the child runs on, the loop's thread keeping to the others; None: as
        :func:`split_cpus` says
    """

    poses: FloatArray
    axle_length: float
    geometry: CameraGeometry
    fps: float
    offset: float
    folder: Path
    rear_diameter: float = 0.06
    front_diameter: float = 0.04
    blur: float = 0.7
    noise: float = 1.5
    exposure: float = 1.0
    seed: int = 0
    model: str = "create"
    update_period: float = UPDATE_PERIOD
    flush_interval: float = FLUSH_INTERVAL
    hide: list[tuple[int, float, float | None]] = field(default_factory=list)
    unplug: list[tuple[int, float]] = field(default_factory=list)
    cpus: tuple[int, ...] | None = None

    @property
    def n(self) -> int:
        """Number of robots."""
        return int(self.poses.shape[0])


class Ring:
    """The shared frame slots: ``header (SLOTS, 2 + 3 n)`` float64 and ``images (SLOTS, h, w)``."""

    def __init__(self, buffer: mmap.mmap, n: int, shape: tuple[int, int]) -> None:
        width = HEADER + 3 * n
        head_bytes = SLOTS * width * 8
        self.header = np.frombuffer(buffer, np.float64, SLOTS * width).reshape(SLOTS, width)
        self.images = np.frombuffer(buffer, np.uint8, SLOTS * shape[0] * shape[1], head_bytes)
        self.images = self.images.reshape(SLOTS, *shape)

    @staticmethod
    def size(n: int, shape: tuple[int, int]) -> int:
        return SLOTS * ((HEADER + 3 * n) * 8 + shape[0] * shape[1])


def _shm_dir() -> str | None:
    return "/dev/shm" if Path("/dev/shm").is_dir() else None


def _anonymous_memory(size: int) -> int:
    """A descriptor of ``size`` bytes of shared memory that has no name (nothing to unlink)."""
    if hasattr(os, "memfd_create"):
        fd = os.memfd_create("formtrack-frames", os.MFD_CLOEXEC)
    else:
        fd, path = tempfile.mkstemp(prefix="formtrack-frames-", dir=_shm_dir())
        os.unlink(path)  # at once: the descriptor keeps the memory, the name goes
    try:
        os.ftruncate(fd, size)
    except BaseException:
        os.close(fd)
        raise
    return fd


class Testbed:
    """The emulated robots and camera of ``spec``, running in a child process.

    Parameters
    ----------
    spec : what to emulate
    """

    def __init__(self, spec: TestbedSpec) -> None:
        self._loop_cpus: set[int] | None = None
        self._pinned: PinnedThread | None = None  # the loop's thread and its CPUs
        self._proc: subprocess.Popen[bytes] | None = None
        if spec.cpus is None:
            split = split_cpus()
            if split is not None:
                self._loop_cpus = split[0]
                spec = dataclasses.replace(spec, cpus=tuple(sorted(split[1])))
        elif hasattr(os, "sched_getaffinity"):
            self._loop_cpus = os.sched_getaffinity(0) - set(spec.cpus) or None
        self.spec = spec
        w, h = spec.geometry.resolution
        self.shape = (h, w)
        memory = _anonymous_memory(Ring.size(spec.n, self.shape))
        try:
            self._map = mmap.mmap(memory, 0)
            frames_r, frames_w = os.pipe()
            control_r, control_w = os.pipe()
            self._frames = Connection(frames_r, writable=False)
            self._control = Connection(control_w, readable=False)
            self._start_child(spec, frames_w, control_r, memory)
            self.ports = self._handshake()
        except BaseException:
            self.close()
            raise
        finally:
            os.close(memory)  # both processes have it mapped: freed when both are gone
        self.ring = Ring(self._map, spec.n, self.shape)
        self.camera = SharedFrameCamera(self)
        self._truth = np.array(spec.poses, dtype=np.float64)

    def _start_child(self, spec: TestbedSpec, frames_w: int, control_r: int, memory: int) -> None:
        """Start ``python -m formtrack.runtime.emulation.testbed_child`` with its pipes and
        the frame memory (a fresh interpreter: not fork, the loop's process may hold threads
        and locks; not multiprocessing's spawn, it would re-run the caller's main script)."""
        cpus = ",".join(str(c) for c in spec.cpus or ())
        fds = (frames_w, control_r, memory)
        try:
            self._proc = subprocess.Popen(
                [sys.executable, "-m", CHILD_MODULE, *(str(fd) for fd in fds), cpus],
                stdin=subprocess.PIPE,
                pass_fds=fds,
            )
        finally:
            os.close(frames_w)
            os.close(control_r)
        stdin = self._proc.stdin
        if stdin is not None:
            with contextlib.suppress(BrokenPipeError):  # it died: the handshake says why
                stdin.write(pickle.dumps(spec))
                stdin.close()

    def _handshake(self) -> list[str]:
        if not self._frames.poll(_START_TIMEOUT):
            raise FormtrackError(f"the emulated test bed did not start in {_START_TIMEOUT:g} s")
        try:
            kind, data = self._frames.recv()
        except EOFError:
            raise FormtrackError("the emulated test bed exited while starting") from None
        if kind != "ready":
            raise FormtrackError(f"the emulated test bed failed to start: {data}")
        return list(data)

    def truth(self, t: float) -> FloatArray:
        """The robots' true poses in the last frame read (``t`` is that frame's time)."""
        return self._truth

    def keep_loop_apart(self) -> None:
        """Keep the calling thread (the loop's) off the child's CPUs until :meth:`close`."""
        if self._loop_cpus is None or self._pinned is not None:
            return
        self._pinned = PinnedThread(self._loop_cpus)  # only a speed-up: may not pin

    def send(self, message: str) -> None:
        """Tell the child ``"start"`` (render frames from now) or ``"stop"``."""
        with contextlib.suppress(OSError):
            self._control.send_bytes(message.encode())

    def close(self) -> None:
        """Stop the child (it closes the ptys and ``link.log``) and release the frame ring."""
        proc = getattr(self, "_proc", None)
        if proc is not None:
            self.send("stop")
            try:
                proc.wait(5.0)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait(1.0)
            self._proc = None
        for conn in (getattr(self, "_frames", None), getattr(self, "_control", None)):
            if conn is not None:
                conn.close()
        pinned, self._pinned = getattr(self, "_pinned", None), None
        if pinned is not None:
            pinned.restore()
        self.ring = None  # type: ignore[assignment]
        self.camera = None  # type: ignore[assignment]
        if getattr(self, "_map", None) is not None:
            with contextlib.suppress(BufferError):
                self._map.close()


class SharedFrameCamera:
    """The loop's side of the test bed's camera: a :class:`~formtrack.runtime.interfaces.
    FrameSource` over the shared frame ring.

    ``read`` waits for the child's next frame, skips to the newest one if several are waiting
    (a late reader loses frames, which show up as gaps in the frame numbers), and copies it
    out of its slot: the returned image stays valid until the read after next.
    """

    def __init__(self, testbed: Testbed) -> None:
        self._bed = testbed
        self.fps = testbed.spec.fps
        self._buffers = [np.empty(testbed.shape, np.uint8) for _ in range(2)]
        self._turn = 0
        self._started = False
        self._read = False  # the first read takes frame 0: fault times count from it

    def read(self) -> Frame:
        """The newest frame (raises :class:`~formtrack.errors.FormtrackError` if the child
        stopped)."""
        bed = self._bed
        if not self._started:
            bed.keep_loop_apart()
            bed.send("start")
            self._started = True
        ring = bed.ring
        image = self._buffers[self._turn]
        while True:
            k, slot = self._next_frame(newest=self._read)
            if ring.header[slot, 0] != k:
                continue  # already overwritten: wait for a newer frame
            np.copyto(image, ring.images[slot])
            t = float(ring.header[slot, 1])
            truth = ring.header[slot, HEADER:].reshape(-1, 3).copy()
            if ring.header[slot, 0] == k:  # the slot did not change while copying
                break
        self._turn ^= 1
        self._read = True
        bed._truth = truth
        return Frame(t, image, k, time.monotonic())

    def _next_frame(self, newest: bool) -> tuple[int, int]:
        conn = self._bed._frames
        try:
            msg = conn.recv_bytes()
            while newest and conn.poll():
                msg = conn.recv_bytes()
        except (EOFError, OSError):
            raise FormtrackError("the emulated test bed stopped delivering frames") from None
        if len(msg) != ANNOUNCE.size:
            text = msg.decode(errors="replace").strip()
            raise FormtrackError(f"the emulated test bed failed: {text}")
        k, slot = ANNOUNCE.unpack(msg)
        return int(k), int(slot)

    def close(self) -> None:
        """Nothing to release (the test bed owns the ring)."""


#: The child's module: ``python -m`` it with FRAMES_FD CONTROL_FD MEMORY_FD CPUS, the spec
#: pickled on stdin.
CHILD_MODULE = "formtrack.runtime.emulation.testbed_child"
