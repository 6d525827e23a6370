"""``formtrack recover`` on damaged logs: bad lines are skipped and counted, the rest is kept;
a log that cannot be used is one line and exit status 2; a full disk leaves no partial file.

The logs come from a lock-step live run of 1.8 s (226 frames at 125 Hz), then are damaged
line by line as a crash, a bad disk or a hand edit would.
"""

from __future__ import annotations

import json
import re
import shutil
import subprocess
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from conftest import Ran
from formtrack.cli.live import main
from formtrack.runtime.clock import VirtualClock
from formtrack.runtime.emulation.world import World
from formtrack.runtime.lines import read_table
from formtrack.runtime.loop import run_live
from formtrack.runtime.recovery import events_of
from formtrack.runtime.rig import controller_config, loop_settings
from formtrack.runtime.robots.sim_link import SimulatedLink
from formtrack.runtime.source import WorldPoseSource
from formtrack.scenario import load_scenario

FRAMES = 226  # 1.8 s at 125 Hz, t = 0 included


@pytest.fixture(scope="module")
def logged(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The log folder of a finished 1.8 s lock-step run (no trajectory.csv, no metrics)."""
    folder = tmp_path_factory.mktemp("logged")
    s = load_scenario("paper-exp1-sampled")
    cfg = controller_config(s)
    clock = VirtualClock()
    world = World(s.initial_states(), cfg.model.axle_length, clock.now())
    link = SimulatedLink(world, clock)
    source = WorldPoseSource(world, clock, 125.0, cfg.model.l, s.build_sensing())
    result = run_live(cfg, source, link, folder, loop_settings(s, 1.8), watch_clock=VirtualClock())
    assert result.timing["frames"] == FRAMES
    (folder / "scenario.yaml").write_text(s.to_yaml())
    return folder


@pytest.fixture
def run(logged: Path, tmp_path: Path) -> Path:
    folder = tmp_path / "run"
    shutil.copytree(logged, folder)
    return folder


def _lines(path: Path) -> list[str]:
    return path.read_text(encoding="utf-8", errors="replace").split("\n")


def _insert(name: str, at: int, *lines: str) -> Callable[[Path], None]:
    """Insert ``lines`` before data line ``at`` of ``name``."""

    def damage(folder: Path) -> None:
        text = _lines(folder / name)
        text[1 + at : 1 + at] = list(lines)
        (folder / name).write_text("\n".join(text), encoding="utf-8")

    return damage


def _replace(name: str, at: int, line: str | bytes) -> Callable[[Path], None]:
    """Replace data line ``at`` of ``name``."""

    def damage(folder: Path) -> None:
        raw = (folder / name).read_bytes().split(b"\n")
        raw[1 + at] = line if isinstance(line, bytes) else line.encode()
        (folder / name).write_bytes(b"\n".join(raw))

    return damage


def _duplicate(name: str, at: int) -> Callable[[Path], None]:
    def damage(folder: Path) -> None:
        text = _lines(folder / name)
        text.insert(1 + at + 1, text[1 + at])
        (folder / name).write_text("\n".join(text), encoding="utf-8")

    return damage


def _drop_field(name: str, at: int) -> Callable[[Path], None]:
    def damage(folder: Path) -> None:
        text = _lines(folder / name)
        text[1 + at] = text[1 + at].rsplit(",", 1)[0]
        (folder / name).write_text("\n".join(text), encoding="utf-8")

    return damage


def _non_finite(name: str, at: int) -> Callable[[Path], None]:
    def damage(folder: Path) -> None:
        text = _lines(folder / name)
        fields = text[1 + at].split(",")
        fields[2] = "inf"
        text[1 + at] = ",".join(fields)
        (folder / name).write_text("\n".join(text), encoding="utf-8")

    return damage


# (damage, frames kept, skipped lines per file)
CASES = [
    pytest.param(
        _insert("events.jsonl", 1, "[1,2]"), FRAMES, {"events.jsonl": 1}, id="event-not-an-object"
    ),
    pytest.param(
        _insert("events.jsonl", 1, '"a string"', "42", "null", "{cut", ""),
        FRAMES,
        {"events.jsonl": 5},
        id="events-of-every-kind-of-bad",
    ),
    pytest.param(
        _replace("frames.csv", 57, "x7,garbage"),
        FRAMES,
        {"frames.csv": 1},
        id="frames-garbage-mid-file",
    ),
    pytest.param(
        _drop_field("frames.csv", 3), FRAMES, {"frames.csv": 1}, id="frames-field-missing"
    ),
    pytest.param(
        _replace("frames.csv", 100, b"\xff\xfe\x00,\x80"),
        FRAMES,
        {"frames.csv": 1},
        id="frames-not-utf8",
    ),
    pytest.param(_insert("frames.csv", 10, ""), FRAMES, {"frames.csv": 1}, id="frames-empty-line"),
    pytest.param(
        _replace("poses.csv", 120, "1.0,2.0"), FRAMES - 1, {"poses.csv": 1}, id="poses-short-line"
    ),
    pytest.param(_duplicate("poses.csv", 80), FRAMES, {"poses.csv": 1}, id="poses-time-repeats"),
    pytest.param(
        _non_finite("poses.csv", 150), FRAMES - 1, {"poses.csv": 1}, id="poses-infinite-value"
    ),
    pytest.param(
        _replace("commands.csv", 200, "#"), FRAMES, {"commands.csv": 1}, id="commands-bad-line"
    ),
    pytest.param(
        lambda f: [_replace(n, 30, "?")(f) for n in ("poses.csv", "frames.csv", "commands.csv")],
        FRAMES - 1,
        {"poses.csv": 1, "commands.csv": 1, "frames.csv": 1},
        id="one-bad-line-in-every-log",
    ),
]


@pytest.mark.parametrize(("damage", "kept", "skipped"), CASES)
def test_bad_lines_are_skipped_counted_and_the_rest_kept(
    run: Path,
    damage: Callable[[Path], None],
    kept: int,
    skipped: dict[str, int],
    capsys: pytest.CaptureFixture[str],
) -> None:
    damage(run)
    assert main(["recover", str(run), "--quiet"]) == 0
    err = capsys.readouterr().err
    total = sum(skipped.values())
    listed = ", ".join(f"{k} {v}" for k, v in skipped.items())
    plural = "s" if total > 1 else ""
    assert (
        err == f"formtrack: recover skipped {total} bad line{plural} ({listed}) and kept the rest\n"
    )
    metrics = json.loads((run / "metrics.json").read_text())
    assert metrics["recovered_skipped_lines"] == skipped
    assert metrics["timing"]["frames"] == kept
    assert metrics["stop_reason"] == "completed"  # from the stop event, still read
    # The replay is the run's controller: what it computes equals what was sent, up to the
    # last bit of a mm/s wheel step (bad command lines take the replayed command).
    assert metrics["recovered_command_mismatch"] <= 1e-3 / 0.25 + 1e-9
    traj = np.loadtxt(run / "trajectory.csv", delimiter=",", skiprows=1, ndmin=2)
    assert traj.shape[0] == kept
    assert traj[-1, 0] == pytest.approx(1.8, abs=1e-6)  # the log's end, not the bad line's


def test_a_clean_log_is_recovered_whole_and_says_nothing_on_stderr(
    run: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["recover", str(run), "--quiet"]) == 0
    assert capsys.readouterr().err == ""
    metrics = json.loads((run / "metrics.json").read_text())
    assert metrics["timing"]["frames"] == FRAMES and metrics["recovered_skipped_lines"] == {}


@pytest.mark.parametrize("name", ["poses.csv", "frames.csv", "commands.csv"])
def test_a_line_cut_by_the_kill_is_not_a_bad_line(
    run: Path, name: str, capsys: pytest.CaptureFixture[str]
) -> None:
    text = (run / name).read_text()
    (run / name).write_text(text[: text.rstrip("\n").rfind("\n") + 12])  # last line cut
    (run / "events.jsonl").write_text((run / "events.jsonl").read_text().splitlines()[0] + "\n")
    assert main(["recover", str(run), "--quiet"]) == 0
    assert capsys.readouterr().err == ""
    metrics = json.loads((run / "metrics.json").read_text())
    assert metrics["timing"]["frames"] == FRAMES - 1  # the other logs end where this one does
    assert (
        metrics["stop_reason"]
        == "killed: the log ends at t = 1.792 s (rebuilt by formtrack recover)"
    )


def _every_data_line_bad(folder: Path) -> None:
    text = _lines(folder / "poses.csv")
    (folder / "poses.csv").write_text("\n".join([text[0]] + ["bad"] * (len(text) - 2)) + "\n")


@pytest.mark.parametrize(
    ("damage", "message"),
    [
        pytest.param(
            _every_data_line_bad,
            r"the log holds no controlled frame; nothing to recover",
            id="no-good-line",
        ),
        pytest.param(
            lambda f: (f / "frames.csv").write_text("k,t\n0,0\n"),
            r"frames\.csv: the header has 2 columns, expected 11; not a log written by formtrack live",
            id="wrong-header",
        ),
        pytest.param(
            lambda f: (f / "poses.csv").unlink(),
            r"poses\.csv: missing; not the folder",
            id="log-missing",
        ),
        pytest.param(
            lambda f: (f / "scenario.yaml").unlink(), r"no scenario\.yaml", id="scenario-missing"
        ),
    ],
)
def test_an_unusable_log_is_one_line_and_writes_nothing(
    run: Path, damage: Callable[[Path], None], message: str, capsys: pytest.CaptureFixture[str]
) -> None:
    damage(run)
    assert main(["recover", str(run)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("formtrack: error: "), err
    assert re.search(message, err), err
    assert not (run / "metrics.json").exists() and not (run / "trajectory.csv").exists()


def test_without_events_the_run_counts_as_killed(run: Path) -> None:
    (run / "events.jsonl").unlink()
    assert main(["recover", str(run), "--quiet"]) == 0
    metrics = json.loads((run / "metrics.json").read_text())
    assert (
        metrics["stop_reason"]
        == "killed: the log ends at t = 1.800 s (rebuilt by formtrack recover)"
    )


def test_a_full_disk_leaves_no_partial_trajectory(
    logged: Path, tmp_path: Path, formtrack_main: Callable[..., Ran]
) -> None:
    mount = tmp_path / "small"
    mount.mkdir()
    size = sum(p.stat().st_size for p in logged.iterdir()) + 64 * 1024
    done = subprocess.run(
        ["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(mount)],
        capture_output=True,
        text=True,
    )
    if done.returncode != 0:
        pytest.skip(f"cannot mount a small tmpfs here: {done.stderr.strip() or 'not root'}")
    try:
        run = mount / "run"
        shutil.copytree(logged, run)
        with open(mount / "filler", "wb") as fh:  # the rest of the disk, but a few KiB
            free = shutil.disk_usage(mount).free
            fh.write(b"\0" * max(0, free - 8 * 1024))
        code = formtrack_main("recover", str(run))
        assert code.returncode == 2, code.stderr
        assert code.stderr.count("\n") == 1, code.stderr
        assert "trajectory.csv: no space left on device" in code.stderr, code.stderr
        assert not (run / "trajectory.csv").exists() and not (run / "metrics.json").exists()
        assert not [p for p in run.iterdir() if p.name.endswith(".part")]
    finally:
        subprocess.run(["umount", "-l", str(mount)], capture_output=True)


# --------------------------------------------------------------------------- properties

_good_row = st.lists(
    st.floats(-1e6, 1e6, allow_nan=False, allow_infinity=False), min_size=3, max_size=3
)
# A bad line always holds a character that no number has ('x', '#', ';', '"'), or the wrong
# number of fields.
_bad_line = st.one_of(
    st.text(st.characters(blacklist_characters="\n"), max_size=30).map(lambda s: s + "x"),
    st.sampled_from(
        ["#", ";;", '"1","2","3","4"', "", "1,2", "1,2,3,4,5", "nan,1,2,3", "1,inf,2,3"]
    ),
)


@settings(max_examples=200, deadline=None)
@given(
    st.lists(
        st.one_of(_good_row.map(lambda r: ("good", r)), _bad_line.map(lambda b: ("bad", b))),
        max_size=40,
    )
)
def test_the_line_reader_keeps_every_good_line_of_any_mix(
    mix: list[tuple[str, object]],
) -> None:
    lines, good = ["t,a,b,c"], []
    t = 0.0
    for kind, item in mix:
        if kind == "good":
            t += 0.125  # times increase (and print exactly with six decimals)
            row = [t, *item]  # type: ignore[misc]
            lines.append(",".join(f"{v:.6f}" for v in row))
            good.append([float(f"{v:.6f}") for v in row])
        else:
            lines.append(str(item))
    table = read_table("\n".join(lines) + "\n", 4)
    np.testing.assert_array_equal(table.rows, np.array(good).reshape(-1, 4))
    assert table.skipped == sum(kind == "bad" for kind, _ in mix) and not table.cut


_json_object = st.dictionaries(st.text(max_size=5), st.integers() | st.text(max_size=5), max_size=3)
_json_other = st.one_of(
    st.integers(),
    st.text(max_size=8),
    st.lists(st.integers(), max_size=3),
    st.none(),
    st.booleans(),
)


@settings(max_examples=200, deadline=None)
@given(
    st.lists(
        st.one_of(
            _json_object.map(lambda o: ("object", o)), _json_other.map(lambda o: ("other", o))
        ),
        max_size=30,
    )
)
def test_events_keep_every_json_object_of_any_mix(mix: list[tuple[str, object]]) -> None:
    text = "".join(json.dumps(item) + "\n" for _, item in mix)
    events, bad = events_of(text)
    assert events == [item for kind, item in mix if kind == "object"]
    assert bad == sum(kind == "other" for kind, _ in mix)


def test_a_read_only_run_folder_is_refused_before_the_replay(
    logged: Path, tmp_path: Path, formtrack_main: Callable[..., Ran]
) -> None:
    mount = tmp_path / "ro"
    mount.mkdir()
    done = subprocess.run(
        ["mount", "-t", "tmpfs", "-o", "size=4m", "tmpfs", str(mount)],
        capture_output=True,
        text=True,
    )
    if done.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here: {done.stderr.strip() or 'not root'}")
    try:
        shutil.copytree(logged, mount / "run")
        again = subprocess.run(["mount", "-o", "remount,ro", str(mount)], capture_output=True)
        if again.returncode != 0:
            pytest.skip("cannot remount the tmpfs read-only here")
        code = formtrack_main("recover", str(mount / "run"))
        assert code.returncode == 2 and code.stderr.count("\n") == 1, code.stderr
        assert code.stderr.startswith("formtrack: error: recover "), code.stderr
        assert "not writable" in code.stderr or "read-only" in code.stderr, code.stderr
    finally:
        subprocess.run(["umount", "-l", str(mount)], capture_output=True)
