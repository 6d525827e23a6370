"""Animations of a run: robots as oriented bodies with their two marks, the path, the formation
links and fading trails, with a time stamp. GIF through Pillow (always there with matplotlib),
MP4 through ffmpeg when it is installed.

Works on any :class:`~formtrack.Trajectory`, so a logged hardware run animates like a
simulated one; :func:`animate_run` reads a run folder (``trajectory.csv`` and
``scenario.yaml``).
"""

from __future__ import annotations

import shutil
from collections.abc import Callable
from pathlib import Path

import numpy as np
from matplotlib.animation import FFMpegWriter, FuncAnimation, PillowWriter
from matplotlib.axes import Axes
from matplotlib.collections import LineCollection
from matplotlib.figure import Figure
from matplotlib.patches import Circle as Disc

from formtrack._types import FloatArray, Trajectory
from formtrack.errors import FormtrackError, OutputError
from formtrack.files import atomic_output, check_writable, os_error_line
from formtrack.plotting.figures import drawn_robots, robot_label

#: Most frames one animation may have (10^4: over 8 minutes at 20 fps).
MAX_FRAMES = 10_000
#: Radius of an iRobot Create's round body (m).
CREATE_RADIUS = 0.17
REAR_MARK, FRONT_MARK = 0.06, 0.04  # mark diameters (m), as on the paper's robots


def _disc(ax: Axes, disc: Disc) -> Disc:
    ax.add_patch(disc)
    return disc


def frame_count(t: np.ndarray, fps: float, speed: float) -> int:
    """Frames of a run with times ``t (T,)`` (s) at ``fps`` frames/s, ``speed`` run s per s.

    Raises
    ------
    FormtrackError
        More than :data:`MAX_FRAMES` frames (named with the options and the limit).
    """
    step = speed / fps
    with np.errstate(all="ignore"):
        count = np.floor((t[-1] - t[0]) / step + 1e-9) + 1 if step > 0 else np.inf
    if not count <= MAX_FRAMES:
        shown = f"{float(count):.0f}" if count < 1e12 else f"{float(count):.3g}"
        raise FormtrackError(
            f"--fps {fps:g} with --speed {speed:g} gives {shown} frames for "
            f"{t[-1] - t[0]:g} s of run; at most {MAX_FRAMES} (lower --fps or raise --speed)"
        )
    return int(count)


def _frames(t: np.ndarray, fps: float, speed: float) -> np.ndarray:
    """Row indices of the frames: the row nearest to every ``speed / fps`` seconds of the run."""
    step = speed / fps
    times = t[0] + step * np.arange(frame_count(t, fps, speed))
    right = np.clip(np.searchsorted(t, times), 1, t.shape[0] - 1)
    nearer_left = (times - t[right - 1]) <= (t[right] - times)
    return (
        np.unique(np.where(nearer_left, right - 1, right)) if t.shape[0] > 1 else np.zeros(1, int)
    )


def check_output(out: Path) -> None:
    """Refuse, before any work, an animation output that cannot be written: a folder, a
    suffix other than ``.gif`` or ``.mp4``, MP4 without ffmpeg, an unwritable place."""
    suffix = out.suffix.lower()
    if out.is_dir():
        raise FormtrackError(f"--out {out}: is a folder; give a .gif or .mp4 file name")
    if suffix not in (".gif", ".mp4"):
        raise FormtrackError(f"--out {out}: use a .gif or .mp4 file name")
    if suffix == ".mp4" and shutil.which("ffmpeg") is None:
        raise FormtrackError("MP4 needs ffmpeg on the PATH; install it or write a .gif")
    check_writable(out, what="--out")


def _arena(
    traj: Trajectory, z: FloatArray, rear: FloatArray, unicycle: bool
) -> tuple[Figure, Axes]:
    """The figure and its axes, framed on every finite point of the run."""
    fig = Figure(figsize=(7.0, 6.0), layout="constrained")
    ax = fig.add_subplot()
    pts = np.concatenate([z.reshape(-1, 2), rear.reshape(-1, 2), traj.reference])
    pts = pts[np.isfinite(pts).all(axis=1)]  # a lost robot (NaN) is not drawn
    if pts.shape[0] == 0:
        raise FormtrackError("the run has no finite position to draw (every sample is NaN)")
    pad = (CREATE_RADIUS if unicycle else 0.05) + 0.05 * np.ptp(pts, axis=0).max()
    lo, hi = pts.min(axis=0) - pad, pts.max(axis=0) + pad
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.grid(True, alpha=0.3)
    title = " — ".join(str(traj.metadata[k]) for k in ("scenario", "law") if traj.metadata.get(k))
    ax.set_title(title, fontsize="medium")
    return fig, ax


def _save(anim: FuncAnimation, out: Path, fps: float) -> None:
    """Render ``anim`` to ``out`` atomically (the suffix picks GIF or MP4)."""
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OutputError(f"--out {os_error_line(out.parent, exc)}") from None
    rate = max(1, round(fps))
    writer = PillowWriter(fps=rate) if out.suffix.lower() == ".gif" else FFMpegWriter(fps=rate)
    with atomic_output(out) as part:
        # The writers pick the format from the name: render beside the temporary file.
        tmp = part.with_name(f"{part.name}{out.suffix}")
        try:
            anim.save(str(tmp), writer=writer, dpi=90)
            tmp.replace(part)
        finally:
            tmp.unlink(missing_ok=True)


def animate(
    traj: Trajectory,
    out: Path,
    *,
    parents: np.ndarray | None = None,
    l: float | None = None,
    fps: float = 20.0,
    speed: float = 4.0,
    trail: float = 8.0,
    progress: Callable[[int, int], None] | None = None,
) -> Path:
    """Render ``traj`` to ``out`` (``.gif`` or ``.mp4``).

    Parameters
    ----------
    traj : the run
    out : output file; the suffix picks the format
    parents : (n,) parent rows for the formation links (default: the paper's chain)
    l : offset of the controlled point for unicycles (m); default from the record
    fps : frames per second of the animation
    speed : seconds of the run per second of animation
    trail : length of the trails (s of the run)
    progress : called with (frame, frames) while rendering
    """
    check_output(out)
    n = traj.n_robots
    chain = np.append(np.arange(1, n), -1) if parents is None else np.asarray(parents)
    unicycle = traj.states.shape[-1] == 3
    drawn = drawn_robots(
        traj
    )  # every robot of a small fleet; R1, the leader and a few of a large one
    z = traj.outputs
    rear = traj.states[..., :2]
    idx = _frames(traj.t, fps, speed)

    fig, ax = _arena(traj, z, rear, unicycle)
    ax.plot(traj.reference[:, 0], traj.reference[:, 1], "--", color="0.4", lw=1.0, label="m(t)")
    (m_dot,) = ax.plot([], [], "x", color="black", ms=8, mew=2)
    links = LineCollection([], colors="0.3", linewidths=1.0, zorder=2)
    ax.add_collection(links)
    crowd = None
    if len(drawn) < n:  # the robots not drawn one by one: one small grey dot each
        crowd = ax.scatter(z[0, :, 0], z[0, :, 1], s=2, color="0.5", zorder=2, label=f"all {n}")
    trails = [LineCollection([], colors=[c], linewidths=1.6, zorder=1) for _, c in drawn]
    for tr in trails:
        ax.add_collection(tr)
    bodies: list[Disc] = []
    fronts: list[Disc] = []
    rears: list[Disc] = []
    dots = []
    for i, c in drawn:
        if unicycle:
            bodies.append(
                _disc(ax, Disc((0, 0), CREATE_RADIUS, fc=c, ec="black", alpha=0.35, zorder=3))
            )
            rears.append(
                _disc(ax, Disc((0, 0), REAR_MARK / 2, fc="white", ec="black", lw=0.6, zorder=4))
            )
            fronts.append(
                _disc(ax, Disc((0, 0), FRONT_MARK / 2, fc="white", ec="black", lw=0.6, zorder=4))
            )
        (dot,) = ax.plot(
            [], [], "o", color=c, ms=4 if unicycle else 8, zorder=5, label=robot_label(i, n)
        )
        dots.append(dot)
    stamp = ax.text(0.02, 0.97, "", transform=ax.transAxes, va="top", family="monospace")
    ax.legend(loc="upper right", fontsize="small", framealpha=0.85)
    followers = np.flatnonzero(chain >= 0)

    def draw(frame: int) -> None:
        k = idx[frame]
        t = traj.t[k]
        first = np.searchsorted(traj.t, t - trail)
        for j, (i, color) in enumerate(drawn):
            seg = z[first : k + 1, i]
            if len(seg) > 150:  # a fading trail needs no more points than this
                seg = np.concatenate([seg[:-1][:: len(seg) // 150], seg[-1:]])
            pairs = np.stack([seg[:-1], seg[1:]], axis=1) if len(seg) > 1 else np.zeros((0, 2, 2))
            trails[j].set_segments(list(pairs))
            alpha = np.linspace(0.05, 0.9, max(len(pairs), 1))[: len(pairs)]
            trails[j].set_alpha(None)
            trails[j].set_color([(*color[:3], a) for a in alpha])
            dots[j].set_data([z[k, i, 0]], [z[k, i, 1]])
            if unicycle:
                bodies[j].center = tuple(rear[k, i])
                rears[j].center = tuple(rear[k, i])
                fronts[j].center = tuple(z[k, i])
        if crowd is not None:
            crowd.set_offsets(z[k])
        links.set_segments(list(np.stack([z[k, followers], z[k, chain[followers]]], axis=1)))
        m_dot.set_data([traj.reference[k, 0]], [traj.reference[k, 1]])
        stamp.set_text(f"t = {t:6.2f} s")
        if progress is not None:
            progress(frame + 1, len(idx))

    anim = FuncAnimation(fig, draw, frames=len(idx), interval=1000 / fps, blit=False)
    _save(anim, out, fps)
    return out
