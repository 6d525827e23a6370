"""The compiled engine's cold start: the "compiling" line and ``formtrack warmup``.

Nothing here compiles a kernel: the "is it cached" answer, the warmup's runs and the cache folder
are injected (the real runs are the background job's, ``background.py``).
"""

from __future__ import annotations

import logging
import re
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest

from conftest import Ran
from formtrack.errors import FormtrackError
from formtrack.sim.compiled import warmup

NOTICE = "compiling the fast engine once (about "


@pytest.fixture
def fresh(monkeypatch: pytest.MonkeyPatch) -> None:
    """A process that has not announced yet."""
    monkeypatch.setattr(warmup, "_announced", [])


def test_the_cache_check_looks_for_kernel_indexes_beside_or_under(tmp_path: Path) -> None:
    assert not warmup.kernels_cached(tmp_path / "missing")
    assert not warmup.kernels_cached(tmp_path)
    (tmp_path / "other.f-3.py311.nbi").write_bytes(b"")  # another package's kernel
    assert not warmup.kernels_cached(tmp_path)
    sub = tmp_path / "home_u_site_formtrack_sim_compiled_kernels"
    sub.mkdir()
    (sub / "pipeline.advance-22.py311.nbi").write_bytes(b"")  # NUMBA_CACHE_DIR's layout
    assert warmup.kernels_cached(tmp_path)


@pytest.mark.usefixtures("fresh")
def test_the_notice_is_logged_once_when_not_cached(caplog: pytest.LogCaptureFixture) -> None:
    asked: list[str] = []

    def empty(folder: str) -> bool:
        asked.append(folder)
        return False

    with caplog.at_level(logging.INFO, logger="formtrack.compile"):
        assert warmup.announce_compile("/cache/a", empty)
        assert not warmup.announce_compile("/cache/a", empty)
    assert asked == ["/cache/a"]
    assert [r.getMessage() for r in caplog.records] == [warmup.COMPILE_NOTICE]
    assert caplog.records[0].name == "formtrack.compile"
    assert re.fullmatch(
        r"compiling the fast engine once \(about \d+ s\); later runs start at once",
        warmup.COMPILE_NOTICE,
    )


@pytest.mark.usefixtures("fresh")
def test_the_notice_is_never_logged_when_cached(caplog: pytest.LogCaptureFixture) -> None:
    with caplog.at_level(logging.INFO, logger="formtrack.compile"):
        for _ in range(3):
            assert not warmup.announce_compile("/cache/b", lambda folder: True)
    assert caplog.records == []


def _stub_metrics(monkeypatch: pytest.MonkeyPatch, cached: bool) -> list[str]:
    """``run --metrics-only`` reaches the engine's kernel import twice, then stops with a user
    error (no run, no compile); the injected check answers ``cached``."""
    pytest.importorskip("numba")
    from formtrack.sim.compiled import engine

    folders: list[str] = []

    def check(folder: str) -> bool:
        folders.append(folder)
        return cached

    monkeypatch.setattr(warmup, "kernels_cached", check)

    def run_metrics(*args: Any, **kwargs: Any) -> None:
        engine._kernels()
        engine._kernels()
        raise FormtrackError("stub: stopped before the run")

    monkeypatch.setattr("formtrack.workflows.runs.run_metrics", run_metrics)
    return folders


@pytest.mark.usefixtures("fresh")
@pytest.mark.parametrize("cached", [False, True])
def test_run_prints_the_line_once_iff_not_cached(
    monkeypatch: pytest.MonkeyPatch, formtrack_main: Callable[..., Ran], tmp_path: Path,
    cached: bool,
) -> None:  # fmt: skip
    folders = _stub_metrics(monkeypatch, cached)
    ran = formtrack_main("run", "paper-fig5a", "--metrics-only", "--out", str(tmp_path / "o"))
    assert ran.returncode == 2
    assert len(folders) == 1
    lines = ran.stderr.splitlines()
    assert lines[-1] == "formtrack: error: stub: stopped before the run"
    assert lines[:-1] == ([] if cached else [warmup.COMPILE_NOTICE])
    assert NOTICE not in ran.stdout


@pytest.mark.usefixtures("fresh")
def test_quiet_runs_stay_quiet(
    monkeypatch: pytest.MonkeyPatch, formtrack_main: Callable[..., Ran], tmp_path: Path
) -> None:
    _stub_metrics(monkeypatch, cached=False)
    out = str(tmp_path / "o")
    ran = formtrack_main("run", "paper-fig5a", "--metrics-only", "--out", out, "--quiet")
    assert ran.stderr.splitlines() == ["formtrack: error: stub: stopped before the run"]


def test_warmup_help(formtrack_main: Callable[..., Ran]) -> None:
    ran = formtrack_main("warmup", "--help")
    assert ran.returncode == 0
    assert "usage: formtrack warmup" in ran.stdout
    assert "numba's" in ran.stdout


def _stub_warmup(monkeypatch: pytest.MonkeyPatch, folder: Path) -> list[str]:
    """Three runs that record their labels instead of compiling, into ``folder`` (and a
    process that has not announced: the warmup marks it announced)."""
    pytest.importorskip("numba")
    monkeypatch.setattr(warmup, "_announced", [])
    done: list[str] = []
    steps = [(label, lambda x=label: done.append(x)) for label in ("alpha", "beta", "gamma")]
    monkeypatch.setattr(warmup, "warmup_steps", lambda: steps)
    for k in range(17):
        (folder / f"chain.chain_tile-138.py311.{k}.nbc").write_bytes(b"")
    monkeypatch.setattr("formtrack.sim.compiled.cache.prepare_cache", lambda: str(folder))
    return done


def test_warmup_prints_a_line_per_step_and_the_summary(
    monkeypatch: pytest.MonkeyPatch, formtrack_main: Callable[..., Ran], tmp_path: Path
) -> None:
    done = _stub_warmup(monkeypatch, tmp_path)
    ran = formtrack_main("warmup")
    assert (ran.returncode, ran.stderr) == (0, "")
    assert done == ["alpha", "beta", "gamma"]
    lines = ran.stdout.splitlines()
    for i, (line, label) in enumerate(zip(lines, done, strict=False), 1):
        assert re.fullmatch(rf"warmup: \[{i}/3\] {label} \(\d+\.\d s\)", line), line
    assert re.fullmatch(rf"compiled 17 kernels in \d+\.\d s into {re.escape(str(tmp_path))}",
                        lines[3])  # fmt: skip
    assert len(lines) == 4
    quiet = formtrack_main("warmup", "--quiet").stdout.splitlines()
    assert len(quiet) == 1 and quiet[0].startswith("compiled 17 kernels in ")


@pytest.mark.usefixtures("fresh")
def test_warmup_times_with_the_injected_clock(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    _stub_warmup(monkeypatch, tmp_path)
    ticks = iter([10.0, 10.0, 12.5, 12.5, 13.0, 14.25])
    lines: list[str] = []
    summary = warmup.warm_kernels(
        lines.append, steps=[("a", lambda: None), ("b", lambda: None)], clock=lambda: next(ticks)
    )
    assert lines == ["[1/2] a (2.5 s)", "[2/2] b (0.5 s)"]
    assert summary == f"compiled 17 kernels in 4.2 s into {tmp_path}"


def test_warmup_without_numba_is_one_line_and_status_2(
    monkeypatch: pytest.MonkeyPatch, formtrack_main: Callable[..., Ran]
) -> None:
    monkeypatch.setattr("formtrack.sim.compiled.engine.available", lambda: False)
    ran = formtrack_main("warmup")
    assert ran.returncode == 2
    assert ran.stdout == ""
    assert re.fullmatch(r"formtrack: error: the compiled engine needs numba: .+\n", ran.stderr)


def test_module_entry_point(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from formtrack.sim.compiled.__main__ import main

    _stub_warmup(monkeypatch, tmp_path)
    assert main(["--warmup"]) == 0
    out = capsys.readouterr().out.splitlines()
    assert out[0].startswith("[1/3] alpha (") and out[-1].startswith("compiled 17 kernels in ")
    monkeypatch.setattr("formtrack.sim.compiled.engine.available", lambda: False)
    assert main(["--warmup"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "needs numba" in err
    with pytest.raises(SystemExit) as exc:
        main([])
    assert exc.value.code == 2


def test_the_steps_cover_every_layout_once() -> None:
    calls: list[tuple[Any, ...]] = []
    distances: list[int] = []

    def simulate(*args: Any, **kwargs: Any) -> None:
        calls.append((args, kwargs))

    steps = warmup.warmup_steps(simulate, lambda x, y: distances.append(len(x)))
    labels = [label for label, _ in steps]
    assert len(set(labels)) == len(labels) == 11
    for _, run in steps:
        run()
    assert len(calls) == 10 and distances == [3000]
    assert sum(kw.get("record", False) for _, kw in calls) == 4
    assert sum("tuning" in kw for _, kw in calls) == 5


def test_the_background_job_runs_the_warmup(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    import background

    seen: list[object] = []

    def warm(progress: Callable[[str], None]) -> str:
        seen.append(progress)
        progress("[1/1] x (0.0 s)")
        return "compiled 1 kernels in 0.0 s into /c"

    monkeypatch.setattr(warmup, "warm_kernels", warm)
    background.warm_kernels()
    assert len(seen) == 1
    assert capsys.readouterr().out.splitlines() == [
        "[1/1] x (0.0 s)",
        "compiled 1 kernels in 0.0 s into /c",
    ]
