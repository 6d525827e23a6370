"""Parameter sweeps: value specs, the cartesian product, results.csv, resuming, workers."""

from __future__ import annotations

import argparse
import csv
import math
import multiprocessing
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml

from formtrack.cli.sweep import add_sweep_parser
from formtrack.errors import FormtrackError, ScenarioError
from formtrack.metrics import compute_metrics
from formtrack.scenario import Scenario, parse_scenario
from formtrack.sim import simulate
from formtrack.workflows.sweep import (
    RESULT_COLUMNS,
    Param,
    SweepAborted,
    apply,
    combinations,
    parse_param,
    parse_values,
    run_sweep,
)

BASE: dict[str, Any] = {
    "name": "sw",
    "robots": {"initial": [[-1.0, 3.0], [2.0, 2.0], [2.0, 5.0]]},
    "formation": {"offsets": [[0.0, -4.0], [-3.0, 2.0]]},
    "path": {"type": "circle", "center": [3.0, 3.0], "radius": 1.0, "omega": 0.2},
    "control": {"law": "gamma1", "velocities": "approximate", "k": 1.7, "km": 0.6, "tau": 0.3},
    "simulation": {"mode": "sampled", "t_final": 2.0, "dt": 0.01},
}


def scenario() -> Scenario:
    return parse_scenario(BASE)


def test_value_lists_ranges_and_log_ranges() -> None:
    assert parse_values("0.1,0.5, 2") == (0.1, 0.5, 2)
    assert parse_values("gamma1,gamma2") == ("gamma1", "gamma2")
    assert parse_values("true,false") == (True, False)
    assert parse_values("0:1:5") == (0, 0.25, 0.5, 0.75, 1)
    assert parse_values("10:100:3:log") == pytest.approx((10, 10**1.5, 100))
    assert parse_values("3:3:1") == (3,)
    assert parse_values("1e-3,2e-3") == (0.001, 0.002)
    assert isinstance(parse_values("10:30:3")[1], int)  # whole numbers fit integer keys


VALUE_ERRORS = [
    ("", "--param control.tau: no values given (expected v1,v2,... or start:stop:num)"),
    ("1:2", "--param control.tau: a range is start:stop:num or start:stop:num:log, got '1:2'"),
    ("1:2:3:4:5", "a range is start:stop:num or start:stop:num:log, got '1:2:3:4:5'"),
    ("a:2:3", "--param control.tau: 'a' is not a number"),
    ("1:2:2.5", "--param control.tau: num must be a whole number >= 1, got 2.5"),
    ("1:2:0", "num must be a whole number >= 1, got 0"),
    ("1:2:3:lin", "--param control.tau: unknown spacing 'lin'; expected 'log'"),
    ("0:1:3:log", "--param control.tau: log spacing needs start and stop > 0, got 0:1"),
    ("1:inf:3", "--param control.tau: values must be finite, got inf"),
    ("0.1,,0.2", "--param control.tau: empty value in the list '0.1,,0.2'"),
]


@pytest.mark.parametrize(
    ("text", "message"), VALUE_ERRORS, ids=[v[0] or "empty" for v in VALUE_ERRORS]
)
def test_bad_value_specs_name_the_rule_and_the_text(text: str, message: str) -> None:
    with pytest.raises(ScenarioError) as info:
        parse_values(text, "--param control.tau")
    assert message in str(info.value)


PARAM_ERRORS = [
    ("control.tau", "--param needs PATH=VALUES (e.g. control.tau=0.1,0.5), got 'control.tau'"),
    ("=0.1", "--param needs PATH=VALUES"),
    ("control..tau=1", "--param control..tau: PATH must be a dotted scenario key like control.tau"),
    ("control.tau=x:1:2", "--param control.tau: 'x' is not a number"),
]


@pytest.mark.parametrize(("text", "message"), PARAM_ERRORS)
def test_bad_params_are_one_line_errors(text: str, message: str) -> None:
    with pytest.raises(ScenarioError) as info:
        parse_param(text)
    assert message in str(info.value)


def test_the_product_varies_the_last_parameter_fastest() -> None:
    combos = combinations([Param("a.x", (1, 2)), Param("b.y", ("p", "q", "r"))])
    assert [tuple(c.values()) for c in combos] == [
        (1, "p"), (1, "q"), (1, "r"), (2, "p"), (2, "q"), (2, "r"),
    ]  # fmt: skip
    with pytest.raises(ScenarioError, match=r"^--param a.x is given twice; give each key once$"):
        combinations([Param("a.x", (1,)), Param("a.x", (2,))])


def test_apply_sets_dotted_keys_on_a_copy() -> None:
    out = apply(BASE, {"control.tau": 0.7, "robots.count": 5, "new.key": 1})
    assert out["control"]["tau"] == 0.7 and out["new"] == {"key": 1}
    assert "initial" not in out["robots"] and "initial" in BASE["robots"]


def test_an_invalid_combination_names_itself(tmp_path: Path) -> None:
    with pytest.raises(
        ScenarioError, match=r"^--param control.k=-1: control.k must be > 0, got -1$"
    ):
        run_sweep(scenario(), [parse_param("control.k=1,-1")], tmp_path / "s", workers=1)
    with pytest.raises(
        ScenarioError,
        match=r"^--param control.tua=1: unknown key 'tua' in control; did you mean 'tau'\?$",
    ):
        run_sweep(scenario(), [parse_param("control.tua=1")], tmp_path / "s", workers=1)


def read(path: Path) -> tuple[list[str], list[list[str]]]:
    with path.open() as fh:
        rows = list(csv.reader(fh))
    return rows[0], rows[1:]


def test_results_csv_has_the_parameters_then_the_metrics(tmp_path: Path) -> None:
    params = [parse_param("control.tau=0.1,0.4"), parse_param("control.law=gamma1,gamma2,none")]
    res = run_sweep(scenario(), params, tmp_path / "s", workers=1, chunk_size=4)
    header, rows = read(res.results)
    assert header == ["control.tau", "control.law", *RESULT_COLUMNS]
    assert len(rows) == 6 and res.chunks_run == 2
    assert [r[:2] for r in rows] == [
        [t, law] for t in ("0.1", "0.4") for law in ("gamma1", "gamma2", "none")
    ]
    assert res.plot is not None and res.plot.stat().st_size > 0
    # Each row is the metrics of that scenario run alone on the reference engine.
    for row in (rows[1], rows[5]):
        data = apply(BASE, {"control.tau": float(row[0]), "control.law": row[1]})
        data["simulation"]["engine"] = "reference"
        m = compute_metrics(simulate(parse_scenario(data)))
        got = dict(zip(RESULT_COLUMNS, map(float, row[2:]), strict=True))
        assert got["e_tilde"] == pytest.approx(m.e_tilde, abs=1e-12)
        assert got["delta_tilde"] == pytest.approx(m.delta_tilde, abs=1e-12)
        assert got["final_error_norm"] == pytest.approx(m.final_error_norm, abs=1e-12)
        assert got["steady_state_amplitude_max"] == pytest.approx(
            max(m.steady_state_amplitude), abs=1e-12
        )
        assert got["min_inter_robot_distance"] == pytest.approx(
            m.extra["min_inter_robot_distance"], abs=1e-12
        )


def test_exact_velocities_leave_delta_tilde_empty(tmp_path: Path) -> None:
    params = [parse_param("control.velocities=exact"), parse_param("control.k=1,2")]
    _, rows = read(run_sweep(scenario(), params, tmp_path / "s", workers=1, plot=False).results)
    assert all(math.isnan(float(r[3])) for r in rows)


class Stop(Exception):
    pass


def test_an_interrupted_sweep_resumes_without_recomputing(tmp_path: Path) -> None:
    params = [parse_param("control.tau=0.05:0.5:6")]
    out = tmp_path / "s"
    calls: list[int] = []

    def interrupt(done: int, total: int) -> None:
        calls.append(done)
        if done >= 2:
            raise Stop

    with pytest.raises(Stop):
        run_sweep(scenario(), params, out, workers=1, chunk_size=1, progress=interrupt)
    written = sorted((out / "chunks").iterdir())
    assert len(written) == 2 and not (out / "results.csv").exists()
    stamps = {p.name: p.stat().st_mtime_ns for p in written}
    seen: list[int] = []
    res = run_sweep(
        scenario(), params, out, workers=1, chunk_size=1, progress=lambda d, t: seen.append(d)
    )
    assert (res.chunks_run, res.chunks_reused) == (4, 2)
    assert seen[0] == 2  # the first report already counts the chunks on disk
    assert {p.name: p.stat().st_mtime_ns for p in written} == stamps
    _, rows = read(res.results)
    assert [float(r[0]) for r in rows] == pytest.approx(list(np.linspace(0.05, 0.5, 6)))
    again = run_sweep(scenario(), params, out, workers=1, chunk_size=1)
    assert (again.chunks_run, again.chunks_reused) == (0, 6)


def test_a_folder_of_another_sweep_is_refused(tmp_path: Path) -> None:
    out = tmp_path / "s"
    run_sweep(scenario(), [parse_param("control.tau=0.1")], out, workers=1, plot=False)
    with pytest.raises(FormtrackError, match="holds a different sweep"):
        run_sweep(scenario(), [parse_param("control.tau=0.2")], out, workers=1)
    res = run_sweep(scenario(), [parse_param("control.tau=0.2")], out, workers=1, force=True)
    assert res.chunks_run == 1
    (tmp_path / "other").mkdir()
    (tmp_path / "other" / "x.txt").write_text("x")
    with pytest.raises(FormtrackError, match="folder exists and is not a sweep"):
        run_sweep(scenario(), [parse_param("control.tau=0.2")], tmp_path / "other", workers=1)


def test_two_worker_processes_give_the_same_table(tmp_path: Path) -> None:
    params = [parse_param("control.k=1:2:4"), parse_param("control.km=0.5,1.5")]
    one = run_sweep(scenario(), params, tmp_path / "a", workers=1, chunk_size=3, plot=False)
    two = run_sweep(scenario(), params, tmp_path / "b", workers=2, chunk_size=3)
    assert read(one.results) == read(two.results)
    assert two.plot is not None  # a heatmap for two parameters


def test_a_worker_that_dies_stops_the_sweep_with_a_one_line_error_and_it_resumes(
    tmp_path: Path,
) -> None:
    # A real death: once the first chunk is back, every pool process is killed (SIGKILL).
    params = [parse_param("control.tau=0.05:0.5:24")]
    out = tmp_path / "s"
    sim = {**BASE["simulation"], "t_final": 40.0, "engine": "reference"}  # ~0.2 s a chunk
    long = parse_scenario({**BASE, "simulation": sim})

    def kill(done: int, total: int) -> None:
        if done >= 1:
            for child in multiprocessing.active_children():
                child.kill()

    with pytest.raises(SweepAborted) as info:
        run_sweep(long, params, out, workers=2, chunk_size=1, plot=False, progress=kill)
    message = str(info.value)
    assert message.startswith("a worker process died (killed, or out of memory); ")
    assert f"of 24 variants are kept in {out}: run the same sweep again to resume" in message
    assert "\n" not in message
    kept = len(list((out / "chunks").glob("*.csv")))
    assert 1 <= kept < 24 and not (out / "results.csv").exists()
    res = run_sweep(long, params, out, workers=1, chunk_size=1, plot=False)
    assert (res.chunks_reused, res.chunks_run) == (kept, 24 - kept)
    assert len(read(res.results)[1]) == 24


def test_the_cli_subcommand_runs_a_sweep(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    p = argparse.ArgumentParser()
    add_sweep_parser(p.add_subparsers())
    out = tmp_path / "s"
    f = tmp_path / "sw.yaml"
    f.write_text(yaml.safe_dump(BASE))
    args = p.parse_args(["sweep", str(f), "--param", "simulation.t_final=2,4",
                         "--param", "simulation.dt=0.01,0.02", "--out", str(out), "--workers", "1"])  # fmt: skip
    assert args.func(args) == 0
    assert "4 variants in" in capsys.readouterr().out
    header, rows = read(out / "results.csv")
    assert header[:2] == ["simulation.t_final", "simulation.dt"] and len(rows) == 4


def test_a_dask_cluster_runs_the_chunks(tmp_path: Path) -> None:
    distributed = pytest.importorskip("dask.distributed")
    with distributed.LocalCluster(
        n_workers=1, threads_per_worker=1, processes=False, dashboard_address=None
    ) as cluster:
        params = [parse_param("control.tau=0.1,0.2,0.3")]
        res = run_sweep(scenario(), params, tmp_path / "d", scheduler=cluster.scheduler_address,
                        chunk_size=1, plot=False)  # fmt: skip
        local = run_sweep(scenario(), params, tmp_path / "l", workers=1, chunk_size=1, plot=False)
    assert read(res.results) == read(local.results)


def test_a_long_axis_labels_every_kth_value_and_a_short_one_all() -> None:
    from formtrack.plotting.sweep import MAX_TICKS, figure_sweep

    short = [list(np.linspace(0.1, 0.9, MAX_TICKS)), [1.7, 2.3]]
    long = [list(np.linspace(0.1, 0.9, 3 * MAX_TICKS + 7)), [1.7, 2.3]]
    for values, expected in ((short, MAX_TICKS), (long, 11)):
        e = {"e_tilde": np.arange(2.0 * len(values[0]))}
        ax = figure_sweep(["control.tau", "control.k"], values, e).axes[0]
        assert len(ax.get_yticks()) == expected
        assert ax.get_yticklabels()[-1].get_text() == "0.9"
