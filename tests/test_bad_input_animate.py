"""``formtrack animate`` at the edges: damaged trajectories, mismatched folders, frame counts
that would not fit in memory, and outputs that cannot be written. Each is one line on stderr,
exit status 2, and no animation file (not even a partial one)."""

from __future__ import annotations

import csv
import shutil
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
import yaml
from PIL import Image

from formtrack.cli import main
from formtrack.errors import FormtrackError
from formtrack.plotting.animation import MAX_FRAMES, frame_count

SCENARIO = {
    "name": "edge-animate",
    "robots": {"initial": [[-0.7, 2.1], [1.3, 2.9], [2.2, 4.4]]},
    "formation": {"offsets": [[0.4, -1.1], [-0.9, 0.6]]},
    "path": {"type": "circle", "center": [1.5, 2.5], "radius": 1.3, "omega": 0.35},
    "control": {"law": "gamma1", "velocities": "approximate", "k": 1.9, "km": 0.7, "tau": 0.23},
    "simulation": {"mode": "sampled", "t_final": 1.2, "dt": 0.01},
}


@pytest.fixture(scope="module")
def run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("animate")
    f = root / "s.yaml"
    f.write_text(yaml.safe_dump(SCENARIO))
    out = root / "run"
    assert main(["run", str(f), "--out", str(out), "--no-figures", "--quiet"]) == 0
    return out


def rows(folder: Path) -> list[list[str]]:
    with (folder / "trajectory.csv").open() as fh:
        return list(csv.reader(fh))


def write_rows(folder: Path, table: list[list[str]]) -> None:
    with (folder / "trajectory.csv").open("w", newline="") as fh:
        csv.writer(fh).writerows(table)


def _nan_positions(t: list[list[str]]) -> list[list[str]]:
    return [t[0]] + [[r[0], *(["nan"] * (len(r) - 1))] for r in t[1:]]


def _more_robots(folder: Path) -> None:
    data = yaml.safe_load((folder / "scenario.yaml").read_text())
    data["robots"]["initial"].append([3.1, 3.3])
    data["formation"]["offsets"].append([0.5, 0.7])
    (folder / "scenario.yaml").write_text(yaml.safe_dump(data))


def _rewrite(change: Callable[[list[list[str]]], list[list[str]]]) -> Callable[[Path], None]:
    return lambda folder: write_rows(folder, change(rows(folder)))


def _swap_rows(t: list[list[str]]) -> list[list[str]]:
    return [t[0], t[2], t[1], *t[3:]]


def _bytes(data: bytes) -> Callable[[Path], None]:
    return lambda folder: (folder / "trajectory.csv").write_bytes(data)


FOLDER_ERRORS: list[tuple[str, Callable[[Path], None], str]] = [
    ("header-only", _rewrite(lambda t: t[:1]), "trajectory.csv: holds a header but no rows"),
    ("zero-byte", _bytes(b""), "missing the columns t, mx, my, x1, y1, ex1, ey1"),
    ("binary", _bytes(b"\xff\xfe\x00\x01"), "not a readable trajectory.csv ('utf-8' codec"),
    ("short-row", _rewrite(lambda t: [*t[:3], t[3][:-1], *t[4:]]), "not a readable trajectory"),
    ("all-rows-short", _rewrite(lambda t: [t[0]] + [r[:-2] for r in t[1:]]),
     "the header has "),
    ("nan-time", _rewrite(lambda t: [t[0], ["nan", *t[1][1:]], *t[2:]]),
     "t must be finite, got nan in row 1"),
    ("time-backwards", _rewrite(_swap_rows), "t must increase, got "),
    ("repeated-time", _rewrite(lambda t: [t[0], t[1], t[1], *t[2:]]), "t must increase"),
    ("words", _rewrite(lambda t: [t[0], ["x"] * len(t[1]), *t[2:]]), "not a readable"),
    ("nan-run", _rewrite(_nan_positions),
     "the run has no finite position to draw (every sample is NaN)"),
    ("n-differs", _more_robots,
     "scenario.yaml has 4 robots but trajectory.csv has 3; animate a folder of one run"),
    ("no-trajectory", lambda folder: (folder / "trajectory.csv").unlink(),
     "not a run folder (no trajectory.csv)"),
    ("trajectory-is-a-folder", lambda folder: ((folder / "trajectory.csv").unlink(),
                                               (folder / "trajectory.csv").mkdir()),
     "not a run folder (no trajectory.csv)"),
]  # fmt: skip


@pytest.mark.parametrize(("kind", "damage", "message"), FOLDER_ERRORS,
                         ids=[c[0] for c in FOLDER_ERRORS])  # fmt: skip
def test_a_damaged_run_folder_is_one_line_and_no_animation(
    kind: str, damage: Callable[[Path], None], message: str, run: Path, tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
) -> None:  # fmt: skip
    folder = tmp_path / "copy"
    shutil.copytree(run, folder)
    damage(folder)
    assert main(["animate", str(folder)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and message in err, err
    assert sorted(p.name for p in folder.iterdir() if "animation" in p.name) == []
    assert not list(folder.glob(".*"))


OPTION_ERRORS: list[tuple[list[str], str]] = [
    (["--fps", "1e9"], "--fps 1e+09 with --speed 4 gives 300000001 frames for 1.2 s of run; "
                       f"at most {MAX_FRAMES} (lower --fps or raise --speed)"),
    (["--speed", "1e-12"], "--fps 20 with --speed 1e-12 gives 2.4e+13 frames"),
    (["--speed", "1e-300", "--fps", "1e300"], "gives inf frames"),
    (["--fps", "40000", "--speed", "4"], "gives 12001 frames"),
]  # fmt: skip


@pytest.mark.parametrize(("args", "message"), OPTION_ERRORS, ids=["fps", "speed", "both", "edge"])
def test_too_many_frames_are_refused_with_the_limit(
    args: list[str], message: str, run: Path, tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
) -> None:  # fmt: skip
    out = tmp_path / "a.gif"
    assert main(["animate", str(run), *args, "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and message in err, err
    assert not out.exists()


def test_the_frame_count_is_exact_below_the_limit() -> None:
    t = np.linspace(0.0, 2.5, 251)
    assert frame_count(t, 4.0, 0.5) == 21  # one frame every 0.125 s, both ends included
    assert frame_count(t, fps=(MAX_FRAMES - 1) / 2.5, speed=1.0) == MAX_FRAMES
    with pytest.raises(FormtrackError, match=f"gives 10001 frames .* at most {MAX_FRAMES}"):
        frame_count(t, fps=MAX_FRAMES / 2.5, speed=1.0)


OUT_ERRORS: list[tuple[Callable[[Path, Path], Path], str]] = [
    (lambda run, d: run, "is a folder; give a .gif or .mp4 file name"),
    (lambda run, d: (d / "x.gif").mkdir() or d / "x.gif", "is a folder; give a .gif or .mp4"),
    (lambda run, d: (d / "f").write_text("x") and d / "f" / "a.gif", "is not a folder"),
    (lambda run, d: Path("/proc/formtrack-animate.gif"), "/proc"),
    (lambda run, d: d / "a.png", "use a .gif or .mp4 file name"),
]


@pytest.mark.parametrize(("target", "message"), OUT_ERRORS,
                         ids=["run-folder", "folder", "under-file", "proc", "png"])  # fmt: skip
def test_an_out_that_cannot_be_written_is_one_line(
    target: Callable[[Path, Path], Path], message: str, run: Path, tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
) -> None:  # fmt: skip
    out = target(run, tmp_path)
    assert main(["animate", str(run), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and message in err, err


def test_a_run_with_some_lost_samples_still_animates(run: Path, tmp_path: Path) -> None:
    folder = tmp_path / "lost"
    shutil.copytree(run, folder)
    table = rows(folder)
    write_rows(folder, [table[0]] + [
        [r[0], *(["nan"] * (len(r) - 1))] if i % 3 == 0 else r for i, r in enumerate(table[1:])
    ])  # fmt: skip
    assert main(["animate", str(folder), "--fps", "5", "--speed", "1", "--quiet"]) == 0
    with Image.open(folder / "animation.gif") as im:
        assert im.n_frames == 7  # 0, 0.2, ..., 1.2 s
    assert not list(folder.glob(".*"))


def test_a_full_disk_leaves_no_partial_animation(
    run: Path, tmp_path: Path, capfd: pytest.CaptureFixture[str]
) -> None:
    import subprocess

    mnt = tmp_path / "disk"
    mnt.mkdir()
    done = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=64k", "tmpfs", str(mnt)],
                          capture_output=True, check=False)  # fmt: skip
    if done.returncode != 0:
        pytest.skip("cannot mount a small tmpfs here (needs root and CAP_SYS_ADMIN)")
    try:
        out = mnt / "a.gif"
        assert main(["animate", str(run), "--fps", "5", "--speed", "1", "--out", str(out)]) == 2
        err = capfd.readouterr().err
        assert err.count("\n") == 1 and "no space left on device" in err, err
        assert list(mnt.iterdir()) == []
    finally:
        subprocess.run(["umount", "-l", str(mnt)], check=False)
