"""Shared, deliberately non-unit test parameters (style guide: no k = km = tau = 1 tests).

Robots are rows, 0-based: the paper's R_i is row ``i - 1`` and the leader R_n is the last row.
"""

from __future__ import annotations

import os
import sys
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from background import Background
from formtrack.formation import Formation
from formtrack.paths import Circle, Lemniscate, Line

_background: list[Background] = []  # the run's background jobs (background.py), once started


def pytest_sessionstart(session: pytest.Session) -> None:
    """Start the first background job (background.py) if the run may have tests that need one
    (collection runs meanwhile)."""
    import importlib.util

    if session.config.option.collectonly:
        return
    background = Background(numba=importlib.util.find_spec("numba") is not None)
    if any(background.might_run(Path(a.split("::")[0]).resolve()) for a in session.config.args):
        background.advance()
        _background.append(background)
    else:
        background.close()


def pytest_collection_finish(session: pytest.Session) -> None:
    """Keep the jobs whose tests were selected, unless one would be the first test."""
    if _background:
        _background[0].select([(item.path, item.name) for item in session.items])


def pytest_runtest_setup(item: pytest.Item) -> None:
    if _background:
        _background[0].advance()
        _background[0].wait_for(item.path, item.name)


@pytest.fixture(scope="session")
def background() -> Background | None:
    """The run's background jobs (None when none were started)."""
    return _background[0] if _background else None


def pytest_terminal_summary(terminalreporter: pytest.TerminalReporter) -> None:
    if _background:
        for line in _background.pop().close():
            terminalreporter.write_line(line)


@dataclass(frozen=True)
class Params:
    k: float = 1.7
    km: float = 0.6
    tau: float = 0.3
    n: int = 5


P = Params()

# c_21, c_32, c_43, c_54: all different, none axis-aligned, none unit.
OFFSETS = np.array([[0.5, -0.3], [-0.4, 0.7], [0.9, 0.2], [-0.6, -0.8]])

# Initial positions of R_1..R_5 (leader last), far from the formation and from the path.
Z0 = np.array([[1.9, -2.2], [-1.3, 0.4], [2.6, 1.7], [-0.8, -1.5], [0.35, 2.45]])


@pytest.fixture
def params() -> Params:
    return P


@pytest.fixture
def offsets() -> np.ndarray:
    return OFFSETS.copy()


@pytest.fixture
def chain5() -> Formation:
    return Formation.chain(OFFSETS)


@pytest.fixture
def z0() -> np.ndarray:
    return Z0.copy()


@pytest.fixture
def circle() -> Circle:
    return Circle(center=np.array([2.1, -0.7]), radius=1.3, omega=0.37, phase=0.4)


@pytest.fixture
def line() -> Line:
    return Line(start=np.array([0.3, -1.1]), velocity=np.array([0.45, -0.25]))


@pytest.fixture
def lemniscate() -> Lemniscate:
    return Lemniscate(center=np.array([-0.5, 1.2]), size=1.6, omega=0.29)


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(20240611)


#: ``live.safety`` stall timeouts (s) for real-time test runs whose claim is not about stalls:
#: a loaded machine pausing a run's process for a moment must not end it with a stall (the
#: stall watchdog's own tests use injected clocks; the tests' waits keep their safety nets).
PATIENT = {"stall_timeout": 60.0, "first_frame_timeout": 60.0}


def patient_live_scenario(folder: Path, preset: str) -> Path:
    """``preset`` written to ``folder`` as a scenario file with the :data:`PATIENT` stall
    timeouts (everything else as the preset has it); returns the file."""
    from formtrack.scenario import load_scenario, parse_scenario

    data = load_scenario(preset).to_dict()
    live = dict(data.get("live") or {})
    live["safety"] = {**(live.get("safety") or {}), **PATIENT}
    data["live"] = live
    path = folder / f"{preset}.yaml"
    path.write_text(parse_scenario(data).to_yaml())
    return path


@dataclass(frozen=True)
class Ran:
    """What one ``formtrack`` command run in this process did (the fields of
    ``subprocess.CompletedProcess`` a test reads)."""

    returncode: int
    stdout: str
    stderr: str


def _exit_status(code: object) -> int:
    """The status the interpreter would exit with after ``SystemExit(code)``."""
    if code is None:
        return 0
    if isinstance(code, int):
        return code
    print(code, file=sys.stderr)
    return 1


@pytest.fixture
def formtrack_main(capsys: pytest.CaptureFixture[str]) -> Callable[..., Ran]:
    """``formtrack ARGS`` through :func:`formtrack.cli.main` in this process, with its output.

    The exit status is the return value of ``main`` or the code of the ``SystemExit`` argparse
    raises; ``umask`` is set for the command only. Output printed before the call is dropped.
    Tests whose claim needs a second process, signals, the console script or the interpreter's
    exit keep a subprocess.
    """
    from formtrack.cli import main

    def run(*args: str, umask: int | None = None) -> Ran:
        capsys.readouterr()
        old = os.umask(umask) if umask is not None else None
        try:
            status = main(list(args))
        except SystemExit as exc:
            status = _exit_status(exc.code)
        finally:
            if old is not None:
                os.umask(old)
        out, err = capsys.readouterr()
        return Ran(status, out, err)

    return run


# The console fixtures (console_server, console_factory), shared by the protocol and browser tests.
from console_fixtures import console_factory, console_server  # noqa: E402, F401
