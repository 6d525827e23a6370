"""I/O faults (issue 10, items 6 and 16) on real file systems: a read-only mount, an immutable
folder, a parent that is a file, ``/proc``, a full disk. Each is one line on stderr, exit 2,
found before the work (the simulation is never reached), and leaves no partial output. And the
one error handler: warnings held back, newlines escaped, native stderr noise contained.

Runs as root (CI does): chmod does not stop root, so read-only means a read-only tmpfs mount
and immutable means ``chattr +i``; each fixture skips with a reason where the machine does not
allow it.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import warnings
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest

from formtrack.cli import main
from formtrack.cli._common import run_command
from formtrack.errors import FormtrackError, OutputError
from formtrack.files import (
    atomic_write_text,
    check_writable,
    claim_folder,
    quiet_native_stderr,
)
from formtrack.files.folders import lock_path
from formtrack.workflows.records import write_json

SHORT = """name: short
robots: {model: point, initial: [[-1.2, 3.1], [2.4, 1.7], [0.3, -0.8], [2.2, 5.3]]}
formation: {offsets: [[0, -1.5], [-1.1, 0.6], [0.4, 0.9]]}
path: {type: circle, center: [1.1, -0.4], radius: 1.3, omega: 0.37, phase: 0.4}
control: {law: gamma2, velocities: approximate, k: 1.7, km: 0.6, tau: 0.3, filter_init: zero}
simulation: {mode: continuous, t_final: 4, output_dt: OUTPUT_DT}
"""


def _mount(target: Path, options: str) -> None:
    target.mkdir()
    proc = subprocess.run(
        ["mount", "-t", "tmpfs", "-o", options, "tmpfs", str(target)],
        capture_output=True,
        text=True,
    )
    if proc.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here ({proc.stderr.strip() or 'not root'})")


@pytest.fixture
def read_only(tmp_path: Path) -> Iterator[Path]:
    target = tmp_path / "ro"
    _mount(target, "ro,size=64k")
    yield target
    subprocess.run(["umount", str(target)], check=True)


@pytest.fixture
def full(tmp_path: Path) -> Iterator[Path]:
    target = tmp_path / "full"
    _mount(target, "size=256k")
    yield target
    subprocess.run(["umount", str(target)], check=True)


@pytest.fixture
def immutable(tmp_path: Path) -> Iterator[Path]:
    target = tmp_path / "frozen"
    target.mkdir()
    proc = subprocess.run(["chattr", "+i", str(target)], capture_output=True, text=True)
    if proc.returncode != 0:
        pytest.skip(f"chattr +i is not supported here ({proc.stderr.strip()})")
    yield target
    subprocess.run(["chattr", "-i", str(target)], check=True)


@pytest.fixture
def scenario_file(tmp_path: Path) -> Path:
    f = tmp_path / "short.yaml"
    f.write_text(SHORT.replace("OUTPUT_DT", "0.5"))
    return f


@pytest.fixture
def run_folder(tmp_path: Path, scenario_file: Path) -> Path:
    out = tmp_path / "done"
    assert main(["run", str(scenario_file), "--out", str(out), "--no-figures", "--quiet"]) == 0
    return out


class Reached(Exception):
    """The work started: the output was not checked first."""


def _never(*args: object, **kwargs: object) -> None:
    raise Reached


# (name, target folder under the fault, monkeypatched work, argv)
COMMANDS: list[tuple[str, str, list[str]]] = [
    ("run", "formtrack.workflows.runs.simulate", ["run", "{scenario}", "--out", "{out}"]),
    (
        "metrics-only",
        "formtrack.workflows.runs.scenario_metrics",
        ["run", "{scenario}", "--metrics-only", "--out", "{out}"],
    ),
    ("reproduce", "formtrack.workflows.reproduce.simulate", ["reproduce", "--out", "{out}"]),
    (
        "animate",
        "formtrack.workflows.animate.read_trajectory_csv",
        ["animate", "{run}", "--out", "{out}.gif"],
    ),
]


def _read_only(tmp_path: Path, request: pytest.FixtureRequest) -> tuple[Path, str]:
    return request.getfixturevalue("read_only") / "X", "is not writable (read-only file system)"


def _immutable(tmp_path: Path, request: pytest.FixtureRequest) -> tuple[Path, str]:
    return request.getfixturevalue("immutable") / "X", "is not writable (operation not permitted)"


def _parent_is_file(tmp_path: Path, request: pytest.FixtureRequest) -> tuple[Path, str]:
    (tmp_path / "plain").write_text("a file")
    return tmp_path / "plain" / "sub" / "X", f"{tmp_path / 'plain'} is not a folder"


def _proc(tmp_path: Path, request: pytest.FixtureRequest) -> tuple[Path, str]:
    return Path("/proc/formtrack-test/X"), "/proc is not writable"


def _newline_in_read_only(tmp_path: Path, request: pytest.FixtureRequest) -> tuple[Path, str]:
    return request.getfixturevalue("read_only") / "a\nb", "a\\nb"


FAULTS: list[tuple[str, Callable[[Path, pytest.FixtureRequest], tuple[Path, str]]]] = [
    ("read-only mount", _read_only),
    ("immutable", _immutable),
    ("parent is a file", _parent_is_file),
    ("proc", _proc),
    ("newline in a read-only name", _newline_in_read_only),
]


@pytest.mark.parametrize("fault", [f[1] for f in FAULTS], ids=[f[0] for f in FAULTS])
@pytest.mark.parametrize(("work", "argv"), [c[1:] for c in COMMANDS], ids=[c[0] for c in COMMANDS])
def test_unwritable_outputs_fail_before_the_work(
    tmp_path: Path,
    request: pytest.FixtureRequest,
    monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
    scenario_file: Path,
    fault: Callable[[Path, pytest.FixtureRequest], tuple[Path, str]],
    work: str,
    argv: list[str],
) -> None:
    run = request.getfixturevalue("run_folder") if "{run}" in argv else None
    out, reason = fault(tmp_path, request)
    monkeypatch.setattr(work, _never)
    args = [a.format(scenario=scenario_file, out=out, run=run) for a in argv]
    assert main(args) == 2  # Reached would propagate: the work must not start
    captured = capsys.readouterr()
    assert captured.out == "" and captured.err.count("\n") == 1, captured.err
    assert captured.err.startswith("formtrack: error: --out ") and reason in captured.err


def test_live_refuses_a_read_only_out_before_starting(
    read_only: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.setattr("formtrack.runtime.rig.emulated_rig", _never)
    out = read_only / "live"
    assert main(["live", "paper-exp1-sampled", "--emulate", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "is not writable (read-only file system)" in err


@pytest.mark.parametrize("flags", [[], ["--force"], ["--metrics-only"]])
def test_an_immutable_empty_out_fails_before_the_work(
    immutable: Path,
    scenario_file: Path,
    monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
    flags: list[str],
) -> None:
    monkeypatch.setattr("formtrack.workflows.runs.simulate", _never)
    monkeypatch.setattr("formtrack.workflows.runs.scenario_metrics", _never)
    assert main(["run", str(scenario_file), "--out", str(immutable), *flags]) == 2
    err = capsys.readouterr().err
    assert (
        err
        == f"formtrack: error: --out {immutable}: {immutable} is not writable (operation not permitted)\n"
    )


def test_force_over_a_read_only_run_folder(
    tmp_path: Path, scenario_file: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """A run folder that is itself a read-only mount: its old run could not be removed."""
    out = tmp_path / "X"
    _mount(out, "ro,size=64k")
    try:
        assert main(["run", str(scenario_file), "--out", str(out), "--force"]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and "is a mount point and cannot be replaced" in err
    finally:
        subprocess.run(["umount", str(out)], check=True)


# --- a full disk: one line, nothing partial ---------------------------------------------------


def _fill(folder: Path, leave: int) -> None:
    """Fill ``folder``'s file system up to ``leave`` free bytes."""
    st = os.statvfs(folder)
    free = st.f_bavail * st.f_frsize
    with open(folder / "filler", "wb") as fh:
        fh.write(b"\0" * max(0, free - leave))


FULL_DISK = [
    ("trajectory", 0.002, None, ["--no-figures"], "trajectory.csv: no space left on device"),
    ("figures", 0.5, None, [], "no space left on device"),
    ("metrics-only", 0.5, 4096, ["--metrics-only"], "metrics.json: no space left on device"),
    ("lock file", 0.5, 0, ["--metrics-only"], "X: no space left on device"),
]


@pytest.mark.parametrize(
    ("output_dt", "leave", "flags", "message"),
    [c[1:] for c in FULL_DISK],
    ids=[c[0] for c in FULL_DISK],
)
def test_a_full_disk_is_one_line_and_leaves_nothing(
    full: Path,
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    output_dt: float,
    leave: int | None,
    flags: list[str],
    message: str,
) -> None:
    f = tmp_path / "s.yaml"
    f.write_text(SHORT.replace("OUTPUT_DT", str(output_dt)))
    if leave is not None:
        _fill(full, leave)
    before = sorted(p.name for p in full.iterdir())
    out = full / "X"
    assert main(["run", str(f), "--out", str(out), *flags]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and message in err, err
    assert str(out) in err and ".staging-" not in err
    assert sorted(p.name for p in full.iterdir()) == before  # no folder, staging or lock


def test_a_full_disk_keeps_the_old_run_under_force(
    full: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    small = tmp_path / "small.yaml"
    small.write_text(SHORT.replace("OUTPUT_DT", "0.5"))
    out = full / "X"
    assert main(["run", str(small), "--out", str(out), "--no-figures", "--quiet"]) == 0
    old = {p.name: p.read_bytes() for p in out.iterdir()}
    big = tmp_path / "big.yaml"
    big.write_text(SHORT.replace("OUTPUT_DT", "0.002").replace("name: short", "name: big"))
    assert main(["run", str(big), "--out", str(out), "--force", "--no-figures"]) == 2
    assert "no space left on device" in capsys.readouterr().err
    assert {p.name: p.read_bytes() for p in out.iterdir()} == old


def test_animate_on_a_full_disk(
    full: Path, run_folder: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    _fill(full, 4096)
    before = sorted(p.name for p in full.iterdir())
    out = full / "a.gif"
    assert main(["animate", str(run_folder), "--out", str(out), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "no space left on device" in err, err
    assert sorted(p.name for p in full.iterdir()) == before


def test_atomic_writers_keep_the_old_file(full: Path) -> None:
    target = full / "metrics.json"
    write_json({"e_tilde": 0.25}, target)
    old = target.read_bytes()
    _fill(full, 0)
    with pytest.raises(OutputError, match=r"metrics\.json: no space left on device"):
        write_json({"e_tilde": [0.5] * 10_000}, target)
    with pytest.raises(OutputError, match=r"metrics\.json: no space left on device"):
        atomic_write_text(target, "x" * 100_000)
    assert target.read_bytes() == old
    assert sorted(p.name for p in full.iterdir()) == ["filler", "metrics.json"]


# --- check_writable and claim_folder directly -------------------------------------------------

WRITABLE_CASES = [
    ("file target that is a folder", "folder", "file", "is a folder, not a file"),
    ("folder target that is a file", "file", "folder", "exists and is not a folder"),
]


@pytest.mark.parametrize(
    ("existing", "kind", "message"),
    [c[1:] for c in WRITABLE_CASES],
    ids=[c[0] for c in WRITABLE_CASES],
)
def test_check_writable_kinds(tmp_path: Path, existing: str, kind: str, message: str) -> None:
    target = tmp_path / "t"
    if existing == "folder":
        target.mkdir()
    else:
        target.write_text("x")
    with pytest.raises(OutputError, match=message):
        check_writable(target, what="--out", kind=kind)


@pytest.mark.parametrize("name", ["/", "..", "."])
def test_folders_that_cannot_be_run_folders(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, name: str
) -> None:
    (tmp_path / "sub").mkdir()
    monkeypatch.chdir(tmp_path / "sub")
    with (
        pytest.raises(
            OutputError, match=r"cannot be a run folder|holds the current folder|not empty"
        ),
        claim_folder(Path(name), force=name != "/"),
    ):
        pass


def test_a_symbolic_link_is_not_replaced(tmp_path: Path) -> None:
    (tmp_path / "real").mkdir()
    (tmp_path / "link").symlink_to(tmp_path / "real")
    link = "is a symbolic link; give the folder it points to"
    with pytest.raises(OutputError, match=link), claim_folder(tmp_path / "link", force=True):
        pass
    assert (tmp_path / "link").is_symlink()


def test_a_failing_body_leaves_nothing(tmp_path: Path) -> None:
    out = tmp_path / "X"
    with pytest.raises(FormtrackError, match="simulated failure"), claim_folder(out) as staging:
        (staging / "trajectory.csv").write_text("t\n")
        raise FormtrackError("simulated failure")
    assert sorted(tmp_path.iterdir()) == []
    assert not lock_path(out).exists()


# --- the one error handler: stderr stays one line (item 16) -----------------------------------


def _args(func: Callable[[argparse.Namespace], int]) -> argparse.Namespace:
    return argparse.Namespace(func=func)


def _noisy_failure(_: argparse.Namespace) -> int:
    for text in (
        "overflow encountered in exp",
        "invalid value encountered in log",
        "divide by zero",
    ):
        warnings.warn(text, RuntimeWarning, stacklevel=1)
    raise FormtrackError("path.x is not finite at t = 1.5 s:\nlog(t - 1.5)")


def _noisy_success(_: argparse.Namespace) -> int:
    warnings.warn("overflow encountered in exp", RuntimeWarning, stacklevel=1)
    warnings.warn("invalid value\nencountered", RuntimeWarning, stacklevel=1)
    return 0


def _os_failure(_: argparse.Namespace) -> int:
    raise PermissionError(13, "Permission denied", "/srv/a\nb.csv")


def _rename_failure(_: argparse.Namespace) -> int:
    raise OSError(18, "Invalid cross-device link", "/a", None, "/b")


def _bare_os_failure(_: argparse.Namespace) -> int:
    raise OSError(28, "No space left on device")


HANDLER = [
    (_noisy_failure, 2, "formtrack: error: path.x is not finite at t = 1.5 s:\\nlog(t - 1.5)\n"),
    (
        _noisy_success,
        0,
        "formtrack: warning: RuntimeWarning: overflow encountered in exp (and 1 more)\n",
    ),
    (_os_failure, 2, "formtrack: error: /srv/a\\nb.csv: permission denied\n"),
    (_rename_failure, 2, "formtrack: error: /a -> /b: invalid cross-device link\n"),
    (_bare_os_failure, 2, "formtrack: error: no space left on device\n"),
]


@pytest.mark.parametrize(("func", "status", "err"), HANDLER, ids=[h[0].__name__ for h in HANDLER])
def test_run_command_prints_one_line(
    capsys: pytest.CaptureFixture[str],
    func: Callable[[argparse.Namespace], int],
    status: int,
    err: str,
) -> None:
    assert run_command(_args(func)) == status
    captured = capsys.readouterr()
    assert captured.err == err and captured.out == ""


def test_a_bug_keeps_its_traceback_and_its_warnings() -> None:
    def buggy(_: argparse.Namespace) -> int:
        warnings.warn("context for the bug", UserWarning, stacklevel=1)
        raise ZeroDivisionError("a bug")

    with pytest.warns(UserWarning, match="context for the bug"), pytest.raises(ZeroDivisionError):
        run_command(_args(buggy))


def test_quiet_native_stderr_holds_fd2_back(capfd: pytest.CaptureFixture[str]) -> None:
    with quiet_native_stderr() as noise:
        os.write(2, b"libpng warning: iCCP: known incorrect sRGB profile\n")
        os.write(2, b"[ WARN:0@0.1] global loadsave.cpp:241 imread_('x'): can't open/read file\n")
    os.write(2, b"after\n")
    assert capfd.readouterr().err == "after\n"
    assert "libpng warning" in noise.text
    assert noise.last_line().endswith("can't open/read file")


def test_quiet_native_stderr_around_opencv(
    tmp_path: Path, capfd: pytest.CaptureFixture[str]
) -> None:
    cv2 = pytest.importorskip("cv2")
    corrupt = tmp_path / "corrupt.png"
    corrupt.write_bytes(b"\x89PNG\r\n\x1a\n" + b"\0" * 64)
    with quiet_native_stderr():
        image = cv2.imread(str(corrupt))
        missing = cv2.imread(str(tmp_path / "missing.png"))
    assert image is None and missing is None
    assert capfd.readouterr().err == ""
