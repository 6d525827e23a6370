"""The command line end to end, in a temporary folder.

``formtrack run`` runs once as a real console process (the run folder test); the table-driven
and bad-input cases call :func:`formtrack.cli.main` in this process (``formtrack_main``).
"""

from __future__ import annotations

import csv
import json
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
import yaml

from conftest import Ran
from formtrack.cli import main
from formtrack.scenario import load_scenario

SHORT = """
name: short
robots: {model: point, initial: [[-1.2, 3.1], [2.4, 1.7], [0.3, -0.8], [2.2, 5.3]]}
formation: {offsets: [[0, -1.5], [-1.1, 0.6], [0.4, 0.9]]}
path: {type: circle, center: [1.1, -0.4], radius: 1.3, omega: 0.37, phase: 0.4}
control: {law: gamma2, velocities: approximate, k: 1.7, km: 0.6, tau: 0.3, filter_init: zero}
simulation: {mode: continuous, t_final: 4, output_dt: 0.05}
"""


@pytest.fixture
def scenario_file(tmp_path: Path) -> Path:
    f = tmp_path / "short.yaml"
    f.write_text(SHORT)
    return f


def _run(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "formtrack", *args], capture_output=True, text=True, timeout=120
    )


def test_run_writes_the_run_folder(scenario_file: Path, tmp_path: Path) -> None:
    out = tmp_path / "out"
    proc = _run("run", str(scenario_file), "--out", str(out))
    assert proc.returncode == 0, proc.stderr
    assert "e_tilde" in proc.stdout and str(out) in proc.stdout
    assert sorted(p.name for p in out.iterdir()) == [
        "figures",
        "metrics.json",
        "scenario.yaml",
        "trajectory.csv",
    ]
    assert sorted(p.name for p in (out / "figures").iterdir()) == [
        "errors.png",
        "summary.png",
        "workspace.png",
    ]
    with open(out / "trajectory.csv") as fh:
        rows = list(csv.reader(fh))
    header = rows[0]
    expected = ["t", "mx", "my"]
    for i in range(1, 5):
        expected += [f"x{i}", f"y{i}", f"ex{i}", f"ey{i}"]
    assert header[: len(expected)] == expected
    table = np.array(rows[1:], dtype=float)
    assert table.shape[0] == 81  # 0 to 4 s every 0.05 s, both ends
    np.testing.assert_allclose(table[:, 0], np.linspace(0, 4, 81), rtol=0, atol=1e-15)
    # The circle, exactly; 17 significant digits give the doubles back.
    th = 0.37 * table[:, 0] + 0.4
    np.testing.assert_allclose(table[:, 1], 1.1 + 1.3 * np.cos(th), rtol=0, atol=1e-15)
    np.testing.assert_array_equal(table[0, 3:5], [-1.2, 3.1])
    # e_i as in eq. (8): e_1 = z_1 - z_2 - c_21; e_4 = z_4 - m.
    e1 = table[:, 3:5] - table[:, 7:9] - np.array([0, -1.5])
    np.testing.assert_allclose(table[:, 5:7], e1, atol=1e-12)
    np.testing.assert_allclose(table[:, 17:19], table[:, 15:17] - table[:, 1:3], atol=1e-12)

    metrics = json.loads((out / "metrics.json").read_text())
    for key in ("e_tilde", "delta_tilde", "final_error_norm", "steady_state_amplitude"):
        assert key in metrics
    assert len(metrics["steady_state_amplitude"]) == 4
    np.testing.assert_allclose(
        metrics["final_error_norm"], np.sqrt(np.sum(table[-1, [5, 6, 9, 10, 13, 14, 17, 18]] ** 2))
    )
    resolved = load_scenario(out / "scenario.yaml")
    assert resolved == load_scenario(scenario_file)
    assert yaml.safe_load((out / "scenario.yaml").read_text())["simulation"]["method"] == "auto"


def test_default_run_uses_the_section4_example(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, formtrack_main: Callable[..., Ran]
) -> None:
    monkeypatch.chdir(tmp_path)
    proc = formtrack_main("run", "--no-figures")
    assert proc.returncode == 0, proc.stderr
    (folder,) = (tmp_path / "runs").iterdir()
    assert folder.name.startswith("paper-fig5a-")
    s = load_scenario(folder / "scenario.yaml")
    assert (s.control.law, s.control.velocities, s.control.tau) == ("gamma1", "approximate", 0.5)


BAD_SCENARIOS = [
    (
        "control: {law: gamma2, velocities: approximate, k: 1.7, km: 0.6, tau: 0.3, filter_init: zero}",
        "control: {law: gamma2, velocities: approximate, k: -1.7, km: 0.6, tau: 0.3, filter_init: zero}",
        "control.k must be > 0, got -1.7",
    ),
    ("tau: 0.3", "tua: 0.3", "unknown key 'tua' in control; did you mean 'tau'?"),
    ("tau: 0.3", "tau: .nan", "control.tau must be a finite number, got nan"),
    ("tau: 0.3", "tau: 0", "control.tau must be > 0, got 0"),
    ("t_final: 4", "t_final: 0", "simulation.t_final must be > 0, got 0"),
    (
        "[0.4, 0.9]]",
        "[0.4, 0.9], [1, 1]]",
        "formation.offsets has 4 rows but robots.initial has 4; expected 3",
    ),
    (
        "type: circle",
        "type: expression, x: 'os.system(1)', y: t, dummy",
        "unknown key 'dummy' in path; expected one of type, x, y",
    ),
    ("type: circle", "type: circle, center: [1, 2", "invalid YAML at line"),
]


@pytest.mark.parametrize(("old", "new", "message"), BAD_SCENARIOS)
def test_bad_input_exits_2_with_one_line_and_writes_nothing(
    tmp_path: Path, old: str, new: str, message: str, formtrack_main: Callable[..., Ran]
) -> None:
    assert old in SHORT
    f = tmp_path / "bad.yaml"
    f.write_text(SHORT.replace(old, new))
    out = tmp_path / "out"
    proc = formtrack_main("run", str(f), "--out", str(out))
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr
    assert message in lines[0]
    assert "Traceback" not in proc.stderr
    assert not out.exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bad.yaml"]


def test_expression_that_is_not_a_formula(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, formtrack_main: Callable[..., Ran]
) -> None:
    f = tmp_path / "bad.yaml"
    f.write_text(
        SHORT.replace(
            "path: {type: circle, center: [1.1, -0.4], radius: 1.3, omega: 0.37, phase: 0.4}",
            "path: {type: expression, x: \"__import__('os').system('touch pwned')\", y: t}",
        )
    )
    monkeypatch.chdir(tmp_path)
    proc = formtrack_main("run", str(f))
    assert proc.returncode == 2
    assert proc.stderr.startswith(f"formtrack: error: {f}: path.x: not a plain formula")
    assert not (tmp_path / "pwned").exists()
    assert not (tmp_path / "runs").exists()


def test_missing_file_unknown_preset_and_bad_option(
    tmp_path: Path, formtrack_main: Callable[..., Ran]
) -> None:
    for args, message in [
        (["run", str(tmp_path / "nope.yaml")], "no scenario file or preset named"),
        (["run", "paper-fig5x"], "did you mean the preset 'paper-fig5b'?"),
        (["run", "--bogus"], "unrecognized arguments: --bogus"),
        (["frobnicate"], "invalid choice: 'frobnicate'"),
        (["scenarios", "--show", "paper-fig9"], "no scenario file or preset named 'paper-fig9'"),
    ]:
        proc = formtrack_main(*args)
        assert proc.returncode == 2, args
        assert len(proc.stderr.strip().splitlines()) == 1, proc.stderr
        assert message in proc.stderr


def test_existing_folder_is_not_overwritten_without_force(
    scenario_file: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "out"
    out.mkdir()
    (out / "precious.txt").write_text("keep me")
    assert main(["run", str(scenario_file), "--out", str(out), "--no-figures"]) == 2
    assert "folder exists and is not empty; pass --force" in capsys.readouterr().err
    assert sorted(p.name for p in out.iterdir()) == ["precious.txt"]
    assert main(["run", str(scenario_file), "--out", str(out), "--no-figures", "--force"]) == 0
    # --force replaces the whole folder (issue 10, item 5): a run folder holds one run only
    assert sorted(p.name for p in out.iterdir()) == [
        "metrics.json",
        "scenario.yaml",
        "trajectory.csv",
    ]


def test_scenarios_lists_and_shows_presets(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["scenarios"]) == 0
    listing = capsys.readouterr().out
    for name in (
        "paper-fig3a",
        "paper-fig3b",
        "paper-fig5a",
        "paper-fig5b",
        "paper-remark2",
        "paper-table1-gamma1-tau0.005",
        "paper-table1-gamma2-tau0.005",
    ):
        assert name in listing
    assert main(["scenarios", "--show", "paper-fig3b"]) == 0
    shown = yaml.safe_load(capsys.readouterr().out)
    assert shown["control"]["law"] == "gamma2"


def test_validate(scenario_file: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["validate", str(scenario_file)]) == 0
    assert capsys.readouterr().out.startswith(
        "ok: short: 4 point robots, gamma2-approximate (tau=0.3)"
    )


def test_default_folder_name_is_one_safe_component(tmp_path: Path) -> None:
    from formtrack.workflows.runs import default_folder

    s = load_scenario("paper-fig3a").model_copy(update={"name": "../../etc/my run: v2"})
    folder = default_folder(s, tmp_path)
    assert folder.parent == tmp_path
    assert folder.name.startswith("etc-my-run-v2-")
