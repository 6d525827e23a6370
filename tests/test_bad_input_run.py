"""A run folder holds exactly one run (issue 10, item 5), with real processes and real signals:
a second writer is refused naming the first one's pid, ``--force`` replaces the whole folder,
SIGTERM/SIGINT/SIGHUP remove the staging folder, run folders honour the umask.

Ordering comes from events, never from the clock: a process is known to hold a folder when its
pid is in the lock file, and to be staging when the staging folder exists; SIGSTOP freezes it
there while the other writer runs.

The first writer, every signalled run and the umask runs (the umask is read once per process)
are real processes; a second writer, ``--force`` and leftovers need no second process and call
:func:`formtrack.cli.main` here (``formtrack_main``).
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

import pytest

from conftest import Ran
from formtrack.errors import OutputError
from formtrack.files import claim_folder, folder_in_use
from formtrack.files.folders import lock_path
from formtrack.files.signals import Terminated, signals_as_exceptions

SRC = str(Path(__file__).resolve().parents[1] / "src")
ENV = {**os.environ, "PYTHONPATH": SRC, "MPLBACKEND": "Agg"}


def scenario(t_final: float, name: str = "short") -> str:
    return f"""name: {name}
robots: {{model: point, initial: [[-1.2, 3.1], [2.4, 1.7], [0.3, -0.8], [2.2, 5.3]]}}
formation: {{offsets: [[0, -1.5], [-1.1, 0.6], [0.4, 0.9]]}}
path: {{type: circle, center: [1.1, -0.4], radius: 1.3, omega: 0.37, phase: 0.4}}
control: {{law: gamma2, velocities: approximate, k: 1.7, km: 0.6, tau: 3e-1, filter_init: zero}}
simulation: {{mode: continuous, t_final: {t_final}, output_dt: 0.5}}
"""


@pytest.fixture
def short(tmp_path: Path) -> Path:
    f = tmp_path / "short.yaml"
    f.write_text(scenario(4))
    return f


@pytest.fixture
def slow(tmp_path: Path) -> Path:
    """A run of many seconds (killed or frozen long before it ends)."""
    f = tmp_path / "slow.yaml"
    f.write_text(scenario(20000, "slow"))
    return f


def _start(*args: str, umask: int | None = None) -> subprocess.Popen[str]:
    def setup() -> None:
        if umask is not None:
            os.umask(umask)

    return subprocess.Popen(
        [sys.executable, "-m", "formtrack", *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=ENV,
        preexec_fn=setup,
    )


def _wait_for(ready: Callable[[], bool], proc: subprocess.Popen[str], what: str) -> None:
    """Poll until ``ready()`` (an event of ``proc``), failing if ``proc`` ends first."""
    deadline = time.monotonic() + 120  # a safety net for a broken build, not a measurement
    while not ready():
        if proc.poll() is not None:
            pytest.fail(f"process ended before {what}: {proc.communicate()}")
        if time.monotonic() > deadline:
            proc.kill()
            pytest.fail(f"no {what} within 120 s")
        time.sleep(0.01)


def _holds(folder: Path, proc: subprocess.Popen[str]) -> Callable[[], bool]:
    def ready() -> bool:
        try:
            return lock_path(folder).read_text().strip() == str(proc.pid)
        except OSError:
            return False

    return ready


def _staging(folder: Path) -> list[Path]:
    return sorted(folder.parent.glob(f".{folder.name}.staging-*"))


def _one_line(err: str) -> str:
    assert err.count("\n") == 1, err
    return err


# --- one writer at a time -------------------------------------------------------------------

SECOND_WRITERS = [
    ("run", ["run", "{short}", "--out", "{out}", "--no-figures"]),
    ("run --force", ["run", "{short}", "--out", "{out}", "--force", "--no-figures"]),
    ("metrics-only", ["run", "{short}", "--out", "{out}", "--metrics-only", "--force"]),
    ("reproduce", ["reproduce", "--out", "{out}", "--force"]),
]


def test_a_second_writer_is_refused_naming_the_first(
    tmp_path: Path, short: Path, formtrack_main: Callable[..., Ran]
) -> None:
    # Every kind of second writer meets the same frozen first run: each is refused, and the
    # first run, woken up after all of them, still finishes with its own result.
    out = tmp_path / "X"
    first = tmp_path / "first.yaml"
    first.write_text(scenario(60, "first"))  # busy for seconds after it takes the lock
    a = _start("run", str(first), "--out", str(out), "--no-figures")
    try:
        _wait_for(_holds(out, a), a, "the first run's lock")
        os.kill(a.pid, signal.SIGSTOP)  # frozen while it holds the folder
        for what, second in SECOND_WRITERS:
            b = formtrack_main(*(s.format(short=short, out=out) for s in second))
            assert b.returncode == 2, what
            assert _one_line(b.stderr) == (
                f"formtrack: error: --out {out}: in use by another formtrack run (pid {a.pid}); "
                "wait for it to finish or choose another folder\n"
            ), what
    finally:
        os.kill(a.pid, signal.SIGCONT)
    assert a.wait(timeout=300) == 0, a.communicate()
    assert json.loads((out / "metrics.json").read_text())["scenario"] == "first"
    assert not lock_path(out).exists() and not _staging(out)


def test_two_live_runs_into_one_folder(tmp_path: Path, formtrack_main: Callable[..., Ran]) -> None:
    out = tmp_path / "live"
    args = ("live", "paper-exp1-sampled", "--emulate", "--duration", "2", "--out", str(out))
    a = _start(*args, "--quiet")
    try:
        _wait_for(_holds(out, a), a, "the live run's lock")
        os.kill(a.pid, signal.SIGSTOP)
        b = formtrack_main(*args)
        assert b.returncode == 2
        assert f"in use by another formtrack run (pid {a.pid})" in _one_line(b.stderr)
    finally:
        os.kill(a.pid, signal.SIGCONT)
    a.communicate(timeout=300)  # the frozen run may stop on its watchdog: either way it ends
    assert (out / "scenario.yaml").exists()
    assert not lock_path(out).exists()


def test_claims_in_one_process_exclude_each_other(tmp_path: Path) -> None:
    out = tmp_path / "X"
    with claim_folder(out) as staging:
        assert folder_in_use(out) == os.getpid()
        busy = rf"in use by another formtrack run \(pid {os.getpid()}\)"
        with pytest.raises(OutputError, match=busy), claim_folder(out, force=True):
            pass
        (staging / "a.txt").write_text("1")
    assert folder_in_use(out) is None
    assert [p.name for p in out.iterdir()] == ["a.txt"]


# --- --force replaces the whole folder ------------------------------------------------------

REPLACEMENTS = [
    (["run", "{short}", "--out", "{out}"], ["--metrics-only"], ["metrics.json"]),
    (
        ["run", "{short}", "--out", "{out}", "--metrics-only"],
        ["--no-figures"],
        ["metrics.json", "scenario.yaml", "trajectory.csv"],
    ),
    (
        ["run", "{short}", "--out", "{out}"],
        ["--no-figures"],
        ["metrics.json", "scenario.yaml", "trajectory.csv"],
    ),
]


@pytest.mark.parametrize(("first", "flags", "files"), REPLACEMENTS)
def test_force_replaces_the_whole_folder(
    tmp_path: Path,
    short: Path,
    first: list[str],
    flags: list[str],
    files: list[str],
    formtrack_main: Callable[..., Ran],
) -> None:
    out = tmp_path / "X"
    first_run = formtrack_main(*(s.format(short=short, out=out) for s in first), "--quiet")
    assert first_run.returncode == 0, first_run.stderr
    (out / "notes.txt").write_text("a stray file")
    refused = formtrack_main("run", str(short), "--out", str(out), *flags)
    assert refused.returncode == 2
    assert "folder exists and is not empty; pass --force" in _one_line(refused.stderr)
    done = formtrack_main("run", str(short), "--out", str(out), *flags, "--force", "--quiet")
    assert done.returncode == 0, done.stderr
    assert sorted(p.name for p in out.iterdir()) == files
    assert sorted(p.name for p in tmp_path.iterdir() if p.name.startswith(".")) == []


def test_force_never_replaces_the_current_folder(
    tmp_path: Path, short: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    (tmp_path / "keep.txt").write_text("mine")
    monkeypatch.chdir(tmp_path)
    here = "holds the current folder; it cannot be replaced"
    with pytest.raises(OutputError, match=here), claim_folder(Path("."), force=True):
        pass
    with pytest.raises(OutputError, match=here), claim_folder(tmp_path, force=True):
        pass
    assert (tmp_path / "keep.txt").read_text() == "mine"


def test_leftovers_of_a_killed_run_are_removed(
    tmp_path: Path, short: Path, formtrack_main: Callable[..., Ran]
) -> None:
    out = tmp_path / "X"
    (tmp_path / ".X.old-thing.staging-deadbeef").mkdir()  # another folder's: kept
    for leftover in (".X.staging-deadbeef", ".X.old-0123abcd"):
        (tmp_path / leftover).mkdir()
        (tmp_path / leftover / "trajectory.csv").write_text("t\n")
    (tmp_path / ".X.lock").write_text("999999\n")  # a stale lock file: nobody holds it
    done = formtrack_main("run", str(short), "--out", str(out), "--no-figures", "--quiet")
    assert done.returncode == 0, done.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == [
        ".X.old-thing.staging-deadbeef",
        "X",
        "short.yaml",
    ]


@pytest.mark.parametrize(
    ("umask", "folder_mode", "file_mode"), [(0o022, 0o755, 0o644), (0o027, 0o750, 0o640)]
)
def test_run_folders_honour_the_umask(
    tmp_path: Path, short: Path, umask: int, folder_mode: int, file_mode: int
) -> None:
    # A real process: formtrack reads the umask once per process (files.atomic._umask).
    out = tmp_path / "X"
    proc = _start("run", str(short), "--out", str(out), "--quiet", umask=umask)
    _, err = proc.communicate(timeout=300)
    assert proc.returncode == 0, err
    assert out.stat().st_mode & 0o777 == folder_mode
    assert (out / "figures").stat().st_mode & 0o777 == folder_mode
    for name in ("metrics.json", "trajectory.csv", "scenario.yaml"):
        assert (out / name).stat().st_mode & 0o777 == file_mode


# --- signals remove the staging folder ------------------------------------------------------

LINES = {
    signal.SIGTERM: (143, "formtrack: terminated by SIGTERM\n"),
    signal.SIGHUP: (129, "formtrack: terminated by SIGHUP\n"),
    signal.SIGINT: (130, "formtrack: interrupted\n"),
}
COMMANDS = {
    "run": ["run", "{slow}", "--out", "{out}"],
    "metrics-only": ["run", "{slow}", "--out", "{out}", "--metrics-only"],
    "reproduce": ["reproduce", "--out", "{out}", "--quiet"],
}
CASES = [  # (command, signal, over an existing folder with --force)
    ("run", signal.SIGTERM, False),
    ("run", signal.SIGTERM, True),
    ("run", signal.SIGHUP, False),
    ("run", signal.SIGINT, True),
    ("metrics-only", signal.SIGTERM, True),
    ("metrics-only", signal.SIGINT, False),
    ("reproduce", signal.SIGTERM, False),
    ("reproduce", signal.SIGTERM, True),
]


@pytest.mark.parametrize(
    ("command", "sig", "existing"),
    CASES,
    ids=[f"{c}-{s.name}-{'old' if e else 'new'}" for c, s, e in CASES],
)
def test_a_signal_leaves_no_staging_and_the_old_run(
    tmp_path: Path, slow: Path, command: str, sig: signal.Signals, existing: bool
) -> None:
    out = tmp_path / "X"
    status, line = LINES[sig]
    args = [s.format(slow=slow, out=out) for s in COMMANDS[command]]
    if existing:
        out.mkdir()
        (out / "metrics.json").write_text('{"old": true}\n')
        args.append("--force")
    proc = _start(*args)
    _wait_for(lambda: bool(_staging(out)), proc, "a staging folder")
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=300)
    assert proc.returncode == status
    assert err == line
    assert _staging(out) == [] and not lock_path(out).exists()
    if existing:
        assert sorted(p.name for p in out.iterdir()) == ["metrics.json"]
        assert json.loads((out / "metrics.json").read_text()) == {"old": True}
    else:
        assert not out.exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(
        ["slow.yaml", *(["X"] if existing else [])]
    )


class _SignalsInItsFinalizer:
    """An object whose ``__del__`` receives SIGTERM (Python drops exceptions raised there)."""

    def __del__(self) -> None:
        os.kill(os.getpid(), signal.SIGTERM)
        total = 0
        for i in range(10_000):  # the handler runs in here
            total += i


def test_a_signal_inside_a_finalizer_is_not_lost() -> None:
    with pytest.raises(Terminated, match="terminated by SIGTERM"), signals_as_exceptions():
        _SignalsInItsFinalizer()
        for _ in range(10**9):  # raised again, out here, long before this ends
            pass
    assert signal.getsignal(signal.SIGTERM) is signal.SIG_DFL
