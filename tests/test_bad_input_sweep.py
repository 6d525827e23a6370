"""``formtrack sweep`` at the edges: bad grids and schedulers, damaged folders, a real Ctrl-C.

Every case is one line on stderr, exit status 2 (130 for Ctrl-C), and no output of this run
left behind; a damaged chunk is run again and the table comes out as if nothing happened.
"""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time
import tracemalloc
from collections.abc import Callable
from itertools import product
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml
from hypothesis import given, settings
from hypothesis import strategies as st

from formtrack.cli import main
from formtrack.errors import FormtrackError, ScenarioError
from formtrack.scenario import Scenario, parse_scenario
from formtrack.workflows.sweep import (
    MANIFEST_FILE,
    MAX_COMBINATIONS,
    Param,
    combination,
    grid_size,
    parse_param,
    parse_values,
    run_sweep,
)

BASE: dict[str, Any] = {
    "name": "edge",
    "robots": {"initial": [[-0.7, 2.1], [1.3, 2.9], [2.2, 4.4]]},
    "formation": {"offsets": [[0.4, -1.1], [-0.9, 0.6]]},
    "path": {"type": "circle", "center": [1.5, 2.5], "radius": 1.3, "omega": 0.35},
    "control": {"law": "gamma1", "velocities": "approximate", "k": 1.9, "km": 0.7, "tau": 0.23},
    "simulation": {"mode": "sampled", "t_final": 1.5, "dt": 0.01},
}


def scenario(**sim: Any) -> Scenario:
    return parse_scenario({**BASE, "simulation": {**BASE["simulation"], **sim}})


@pytest.fixture
def base_file(tmp_path: Path) -> Path:
    path = tmp_path / "edge.yaml"
    path.write_text(yaml.safe_dump(BASE))
    return path


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


# --- the command line: bad grids and schedulers are one line, and nothing is created ------

CLI_ERRORS = [
    (["--param", "control.tau=0.1:0.5:1e10"],
     "--param control.tau: num must be <= 10000000 (the most variants of one sweep), got 1e10"),
    (["--param", "control.tau=0.1:0.5:10000001"], "num must be <= 10000000"),
    (["--param", "control.tau=0.1:0.5:3000", "--param", "control.k=1:2:3000",
      "--param", "control.km=0.5,0.6"], "the sweep has 18000000 combinations; at most 10000000"),
    (["--param", "control.k=-1.7e308:1.7e308:3"],
     "--param control.k: the range '-1.7e308:1.7e308:3' does not fit in a float"),
    (["--param", "control.tau=0.1", "--scheduler", "not a url"],
     "--scheduler must be a Dask scheduler address like tcp://host:8786, got 'not a url'"),
    (["--param", "control.tau=0.1", "--scheduler", "tcp://"], "--scheduler must be a Dask"),
    (["--param", "control.tau=0.1", "--scheduler", "tcp://a\nb:1"], r"got 'tcp://a\\nb:1'"),
    (["--param", "control.tau=0.1", "--scheduler", "http://host:8786"], "--scheduler must be"),
    (["--param", "control.tau=0.1,-0.2"],
     "--param control.tau=-0.2: control.tau must be > 0, got -0.2"),
    (["--param", "simulation.t_final=2,1", "--param", "simulation.dt=5,0.01"],
     "--param simulation.t_final=2, simulation.dt=5: simulation.dt must be <= "),
]  # fmt: skip


@pytest.mark.parametrize(("args", "message"), CLI_ERRORS, ids=[str(i) for i in range(10)])
def test_bad_grids_and_schedulers_are_one_line_and_create_nothing(
    args: list[str], message: str, base_file: Path, tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
) -> None:  # fmt: skip
    out = tmp_path / "out"
    assert main(["sweep", str(base_file), *args, "--out", str(out), "--workers", "1"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and message in err, err
    assert not out.exists()


def test_an_unreachable_scheduler_is_refused_before_the_folder_is_made(tmp_path: Path) -> None:
    out = tmp_path / "out"
    address = f"tcp://127.0.0.1:{free_port()}"
    with pytest.raises(FormtrackError, match=rf"^--scheduler {address}: cannot connect \(") as e:
        run_sweep(scenario(), [parse_param("control.tau=0.1")], out, scheduler=address,
                  connect_timeout=0.5)  # fmt: skip
    assert "\n" not in str(e.value) and not out.exists()


OUT_ERRORS: list[tuple[Callable[[Path], Path], str]] = [
    (lambda d: d / "file.txt", "exists and is not a folder"),
    (lambda d: d / "file.txt" / "sub", "is not a folder"),
    (lambda d: Path("/proc/formtrack-sweep"), "/proc"),
]


@pytest.mark.parametrize(("target", "message"), OUT_ERRORS, ids=["file", "under-file", "proc"])
def test_an_unusable_out_is_one_line_before_any_work(
    target: Callable[[Path], Path], message: str, tmp_path: Path
) -> None:
    (tmp_path / "file.txt").write_text("x")
    calls: list[int] = []
    with pytest.raises(FormtrackError, match=message) as info:
        run_sweep(scenario(), [parse_param("control.tau=0.1")], target(tmp_path), workers=1,
                  progress=lambda d, t: calls.append(d))  # fmt: skip
    assert "\n" not in str(info.value) and calls == []


# --- resuming: damaged chunks run again, a corrupt manifest is refused -----------------------

PARAMS = [parse_param("control.tau=0.05:0.45:4")]


def first_run(out: Path) -> bytes:
    res = run_sweep(scenario(), PARAMS, out, workers=1, chunk_size=1, plot=False)
    assert (res.chunks_run, res.chunks_reused) == (4, 0)
    return res.results.read_bytes()


def _edit(path: Path, change: Callable[[str], str]) -> None:
    path.write_text(change(path.read_text()))


CHUNK_DAMAGE: list[tuple[str, Callable[[Path], None]]] = [
    ("zero-byte", lambda p: p.write_bytes(b"")),
    ("garbage", lambda p: p.write_bytes(b"\x00\xffnot,a\ncsv\"\n")),
    ("header-only", lambda p: _edit(p, lambda t: t.splitlines(keepends=True)[0])),
    ("extra-row", lambda p: _edit(p, lambda t: t + t.splitlines(keepends=True)[1])),
    ("one-digit-changed", lambda p: _edit(p, lambda t: t[:-4] + ("1" if t[-4] != "1" else "2")
                                          + t[-3:])),
    ("deleted", lambda p: p.unlink()),
]  # fmt: skip


@pytest.mark.parametrize(("kind", "damage"), CHUNK_DAMAGE, ids=[c[0] for c in CHUNK_DAMAGE])
def test_a_damaged_chunk_is_run_again_and_the_table_is_whole(
    kind: str, damage: Callable[[Path], None], tmp_path: Path
) -> None:
    out = tmp_path / "s"
    table = first_run(out)
    damage(out / "chunks" / "chunk-000002.csv")
    res = run_sweep(scenario(), PARAMS, out, workers=1, chunk_size=1, plot=False)
    assert (res.chunks_run, res.chunks_reused, res.rows) == (1, 3, 4)
    assert res.results.read_bytes() == table


def test_chunks_a_manifest_does_not_record_are_run_again(tmp_path: Path) -> None:
    out = tmp_path / "s"
    table = first_run(out)
    manifest = json.loads((out / MANIFEST_FILE).read_text())
    del manifest["chunks"]["1"], manifest["chunks"]["3"]
    (out / MANIFEST_FILE).write_text(json.dumps(manifest))
    res = run_sweep(scenario(), PARAMS, out, workers=1, chunk_size=1, plot=False)
    assert (res.chunks_run, res.chunks_reused) == (2, 2) and res.results.read_bytes() == table


MANIFEST_DAMAGE: list[tuple[str, bytes, str]] = [
    ("truncated", b'{"version": 1, "scen', "corrupt manifest (Unterminated string"),
    ("zero-byte", b"", "corrupt manifest (Expecting value"),
    ("not-an-object", b"[1, 2]", "corrupt manifest (not a JSON object)"),
    ("binary", b"\xff\xfe\x00garbage", "corrupt manifest ("),
    ("nan", b"NaN", "corrupt manifest (not a JSON object)"),
]


@pytest.mark.parametrize(("kind", "text", "message"), MANIFEST_DAMAGE,
                         ids=[m[0] for m in MANIFEST_DAMAGE])  # fmt: skip
def test_a_corrupt_manifest_is_refused_in_one_line_and_force_starts_over(
    kind: str, text: bytes, message: str, tmp_path: Path
) -> None:
    out = tmp_path / "s"
    table = first_run(out)
    (out / MANIFEST_FILE).write_bytes(text)
    (out / "results.csv").unlink()
    with pytest.raises(FormtrackError, match=r"sweep.json: corrupt manifest") as info:
        run_sweep(scenario(), PARAMS, out, workers=1, chunk_size=1, plot=False)
    assert message in str(info.value) and "\n" not in str(info.value)
    assert str(info.value).endswith("; pass --force to start over")
    assert not (out / "results.csv").exists()  # nothing written after the refusal
    res = run_sweep(scenario(), PARAMS, out, workers=1, chunk_size=1, plot=False, force=True)
    assert res.chunks_run == 4 and res.results.read_bytes() == table


def test_force_leaves_nothing_of_the_other_sweep_even_if_interrupted(tmp_path: Path) -> None:
    out = tmp_path / "s"
    run_sweep(scenario(), PARAMS, out, workers=1, chunk_size=2)
    assert (out / "results.csv").exists() and (out / "results.png").exists()

    def stop(done: int, total: int) -> None:
        if done:
            raise Stop

    with pytest.raises(Stop):
        run_sweep(scenario(), [parse_param("control.k=1.1,2.3,3.7")], out, workers=1,
                  chunk_size=1, force=True, progress=stop)  # fmt: skip
    assert sorted(p.name for p in out.iterdir()) == ["chunks", "sweep.json"]
    assert [p.name for p in (out / "chunks").iterdir()] == ["chunk-000000.csv"]


def test_a_manifest_whose_chunk_table_is_not_a_table_is_refused(tmp_path: Path) -> None:
    out = tmp_path / "s"
    first_run(out)
    manifest = json.loads((out / MANIFEST_FILE).read_text())
    (out / MANIFEST_FILE).write_text(json.dumps({**manifest, "chunks": [1, 2]}))
    with pytest.raises(FormtrackError, match=r"corrupt manifest \('chunks' is not a table\)"):
        run_sweep(scenario(), PARAMS, out, workers=1, chunk_size=1, plot=False)


def test_a_combination_invalid_only_with_another_stops_with_the_chunks_before_kept(
    tmp_path: Path,
) -> None:
    # Each value is valid alone (dt = 1 s is inside the stability limit 2 / k); t_final = 0.5
    # with dt = 1 is not, and it is the last variant.
    params = [parse_param("simulation.t_final=10,0.5"), parse_param("simulation.dt=0.01,1")]
    out = tmp_path / "s"
    with pytest.raises(
        ScenarioError, match=r"^--param simulation.t_final=0.5, simulation.dt=1: simulation.dt "
    ):
        run_sweep(scenario(), params, out, workers=1, chunk_size=1, plot=False)
    manifest = json.loads((out / MANIFEST_FILE).read_text())
    assert sorted(manifest["chunks"]) == ["0", "1", "2"] and not (out / "results.csv").exists()


# --- streaming: a large grid does not build every variant first ------------------------------


class Stop(Exception):
    pass


def test_a_3000_by_3000_grid_starts_without_building_its_variants(tmp_path: Path) -> None:
    params = [parse_param("control.tau=0.1:0.5:3000"), parse_param("control.k=1:2:3000")]

    def stop(done: int, total: int) -> None:
        assert total == 9_000_000
        if done:
            raise Stop

    tracemalloc.start()
    try:
        with pytest.raises(Stop):
            run_sweep(scenario(t_final=0.2), params, tmp_path / "s", workers=1, chunk_size=3,
                      plot=False, progress=stop)  # fmt: skip
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak < 64e6  # all 9e6 scenario dicts were ~2.8 GB
    assert len(list((tmp_path / "s" / "chunks").iterdir())) == 1


# --- a real Ctrl-C to the process group --------------------------------------------------------


def test_ctrl_c_to_the_process_group_prints_one_line_and_leaves_no_worker(
    tmp_path: Path, base_file: Path
) -> None:
    data = {**BASE, "simulation": {**BASE["simulation"], "t_final": 40.0, "engine": "reference"}}
    base_file.write_text(yaml.safe_dump(data))
    out = tmp_path / "s"
    env = {**os.environ, "PYTHONPATH": str(Path(__file__).parents[1] / "src")}
    cmd = [sys.executable, "-m", "formtrack", "sweep", str(base_file), "--param",
           "control.tau=0.05:0.5:24", "--out", str(out), "--workers", "2", "--chunk-size", "1"]  # fmt: skip
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env=env, start_new_session=True)  # fmt: skip
    try:
        while not list((out / "chunks").glob("chunk-*.csv")):
            assert proc.poll() is None, proc.communicate()
            time.sleep(0.05)
        os.killpg(proc.pid, signal.SIGINT)  # the driver and both workers get it
        _, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    assert proc.returncode == 130
    assert err.count("\n") == 1 and err.startswith("formtrack: interrupted; "), err
    assert "variants are kept in" in err and err.endswith("run the same sweep again to resume\n")
    for _ in range(200):  # the group empties as the workers are reaped
        try:
            os.killpg(proc.pid, 0)
        except ProcessLookupError:
            break
        time.sleep(0.05)
    else:
        pytest.fail("a worker of the interrupted sweep is still running")
    kept = json.loads((out / MANIFEST_FILE).read_text())["chunks"]
    assert 1 <= len(kept) < 24 and not (out / "results.csv").exists()


# --- the value grammar, for all inputs ---------------------------------------------------------

finite = st.floats(-1e6, 1e6, allow_nan=False, allow_infinity=False)
positive = st.floats(1e-6, 1e6, allow_nan=False, allow_infinity=False)


@given(a=finite, b=finite, n=st.integers(1, 400))
@settings(max_examples=200, deadline=None)
def test_a_range_gives_n_values_from_a_to_b_in_order(a: float, b: float, n: int) -> None:
    values = np.array(parse_values(f"{a!r}:{b!r}:{n}"), dtype=float)
    assert values.shape == (n,)
    assert values[0] == pytest.approx(a, abs=1e-9)
    if n > 1:
        assert values[-1] == pytest.approx(b, abs=1e-9)
    steps = np.diff(values) * np.sign(b - a)
    assert np.all(steps >= -1e-9 * max(abs(a), abs(b), 1.0))


@given(a=positive, b=positive, n=st.integers(2, 300))
@settings(max_examples=200, deadline=None)
def test_a_log_range_is_a_geometric_sequence(a: float, b: float, n: int) -> None:
    values = np.array(parse_values(f"{a!r}:{b!r}:{n}:log"), dtype=float)
    assert values.shape == (n,)
    assert values[0] == pytest.approx(a, rel=1e-9) and values[-1] == pytest.approx(b, rel=1e-9)
    ratios = values[1:] / values[:-1]
    assert ratios == pytest.approx(np.full(n - 1, (b / a) ** (1 / (n - 1))), rel=1e-7)


@given(xs=st.lists(finite, min_size=1, max_size=30))
@settings(max_examples=200, deadline=None)
def test_a_list_of_floats_comes_back_exactly(xs: list[float]) -> None:
    assert parse_values(",".join(repr(float(x)) for x in xs)) == tuple(float(x) for x in xs)


@given(sizes=st.lists(st.integers(1, 5), min_size=1, max_size=4))
@settings(max_examples=100, deadline=None)
def test_combination_numbers_the_product_with_the_last_parameter_fastest(
    sizes: list[int],
) -> None:
    params = [Param(f"p.k{i}", tuple(range(10 * i, 10 * i + s))) for i, s in enumerate(sizes)]
    expected = list(product(*[p.values for p in params]))
    assert grid_size(params) == len(expected)
    assert [tuple(combination(params, j).values()) for j in range(len(expected))] == expected


def test_the_limit_is_the_documented_one() -> None:
    assert MAX_COMBINATIONS == 10_000_000
    with pytest.raises(ScenarioError, match="at most 10000000 values, got 10000001"):
        parse_values(",".join(["1"] * (MAX_COMBINATIONS + 1)))


# --- a full disk ---------------------------------------------------------------------------------


@pytest.fixture
def small_disk(tmp_path: Path) -> Any:
    """A 256 kB tmpfs (skipped where this process may not mount one)."""
    mnt = tmp_path / "disk"
    mnt.mkdir()
    done = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=256k", "tmpfs", str(mnt)],
                          capture_output=True, check=False)  # fmt: skip
    if done.returncode != 0:
        pytest.skip("cannot mount a small tmpfs here (needs root and CAP_SYS_ADMIN)")
    try:
        yield mnt
    finally:
        subprocess.run(["umount", "-l", str(mnt)], check=False)


def test_a_full_disk_mid_sweep_is_one_line_and_the_sweep_resumes(
    small_disk: Path, tmp_path: Path, base_file: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = small_disk / "s"
    filler = small_disk / "filler"
    free = os.statvfs(small_disk).f_bavail * os.statvfs(small_disk).f_frsize
    filler.write_bytes(b"\0" * (free - 6 * 4096))  # room for the manifest and a chunk or two
    args = ["sweep", str(base_file), "--param", "control.tau=0.05:0.45:12", "--out", str(out),
            "--workers", "1", "--chunk-size", "1", "--no-plot"]  # fmt: skip
    assert main(args) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "no space left on device" in err, err
    assert not (out / "results.csv").exists()
    assert not list(out.rglob("*.part"))  # no temporary file left behind
    filler.unlink()
    assert main(args) == 0
    reference = tmp_path / "ref"
    assert main([str(reference) if a == str(out) else a for a in args]) == 0
    assert (out / "results.csv").read_bytes() == (reference / "results.csv").read_bytes()
