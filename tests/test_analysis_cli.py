"""``formtrack analyze`` end to end, :func:`analyze` against simulation, and the prediction table.

``--json`` runs as a real console process; the other command cases call
:func:`formtrack.cli.main` in this process (``formtrack_main``).
"""

from __future__ import annotations

import json
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
import yaml

from conftest import Ran
from formtrack.analysis import analyze, prediction_table, simulated_quantities
from formtrack.metrics import compute_metrics
from formtrack.scenario import load_scenario
from formtrack.sim import simulate

SHORT = """
name: short
robots: {model: point, initial: [[1.9, -2.2], [-1.3, 0.4], [2.6, 1.7], [-0.8, -1.5], [0.35, 2.45]]}
formation: {offsets: [[0.5, -0.3], [-0.4, 0.7], [0.9, 0.2], [-0.6, -0.8]]}
path: {type: circle, center: [2.1, -0.7], radius: 1.3, omega: 0.37, phase: 0.4}
control: {law: gamma2, velocities: approximate, k: 1.7, km: 0.6, tau: 0.3, filter_init: zero}
simulation: {mode: continuous, t_final: 60, output_dt: 0.05}
"""

KEYS = {"eigenvalues", "hurwitz", "steady_state_amplitude", "delta_bound", "max_stable_dt"}


def _run(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "formtrack", "analyze", *args],
        capture_output=True,
        text=True,
        timeout=120,
    )


@pytest.fixture
def scenario_file(tmp_path: Path) -> Path:
    f = tmp_path / "short.yaml"
    f.write_text(SHORT)
    return f


def test_analyze_json_end_to_end(scenario_file: Path) -> None:
    proc = _run(str(scenario_file), "--json")
    assert proc.returncode == 0, proc.stderr
    out = json.loads(proc.stdout)  # exactly one JSON object
    assert set(out) >= KEYS
    assert out["hurwitz"] is True
    ev = np.array(out["eigenvalues"])
    assert ev.shape == (10, 2)  # z1..z5, eta2..eta5, eta_m
    np.testing.assert_allclose(np.sort(ev[:, 0]), np.sort([-1.7] * 4 + [-0.6] + [-1 / 0.3] * 5))
    assert len(out["steady_state_amplitude"]) == 5
    assert out["delta_bound"] == pytest.approx(0.3 * 1.3 * 0.37**2)
    assert out["max_stable_dt"] == pytest.approx(2 / 1.7)
    # and it is what the simulation shows
    s = load_scenario(scenario_file)
    sim = simulated_quantities(simulate(s), s)
    np.testing.assert_allclose(
        sim["steady_state_amplitude"], out["steady_state_amplitude"], rtol=1e-4
    )
    assert sim["decay_rate"] == pytest.approx(0.6, rel=1e-3)


def test_analyze_human_summary_and_plots(
    scenario_file: Path, tmp_path: Path, formtrack_main: Callable[..., Ran]
) -> None:
    plots = tmp_path / "plots"
    proc = formtrack_main("analyze", str(scenario_file), "--plot", str(plots))
    assert proc.returncode == 0, proc.stderr
    assert "hurwitz" in proc.stdout and "max stable dt" in proc.stdout
    assert sorted(p.name for p in plots.iterdir()) == [
        "bode.png", "stability_map.png", "string_stability.png",
    ]  # fmt: skip
    assert all(p.stat().st_size > 10_000 for p in plots.iterdir())


@pytest.mark.parametrize(
    ("text", "fragment"),
    [
        ("robots: {initial: [[0, 0]]}\nformation: {offsets: []}\npath: {type: circle, center: [0, 0], radius: 1, omega: 0.2}\ncontrol: {k: -0.5}\n",
         "control.k must be > 0, got -0.5"),
        ("robots: {initial: [[0, 0], [1, 1]]}\nformation: {offsets: [[1, 0]]}\npath: {type: circle, center: [0, 0], radius: 1, omega: 0.2}\ncontrol: {tua: 0.5}\n",
         "unknown key 'tua' in control; did you mean 'tau'?"),
    ],
)  # fmt: skip
def test_bad_scenario_is_one_line_and_exit_2(
    tmp_path: Path, text: str, fragment: str, formtrack_main: Callable[..., Ran]
) -> None:
    f = tmp_path / "bad.yaml"
    f.write_text(text)
    proc = formtrack_main("analyze", str(f), "--json")
    assert proc.returncode == 2
    assert proc.stdout == ""
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and fragment in lines[0] and lines[0].startswith("formtrack: error:")


def _main_in_process(*args: str) -> int:
    from formtrack.cli import main

    return main(["analyze", *args])


def test_missing_scenario_and_plot_onto_a_file(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    assert _main_in_process("no-such-preset") == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and "no scenario file or preset" in err
    f = tmp_path / "file"
    f.write_text("x")
    assert _main_in_process("paper-fig5a", "--plot", str(f)) == 2
    captured = capsys.readouterr()
    assert "is not a folder" in captured.err and captured.out == ""
    assert _main_in_process("paper-fig5a", "--json") == 0
    assert json.loads(capsys.readouterr().out)["hurwitz"] is True


@pytest.mark.parametrize(
    "preset",
    ["paper-fig3a", "paper-fig3b", "paper-fig5a", "paper-fig5b", "paper-remark2",
     "paper-table1-gamma1-tau0.005", "paper-table1-gamma2-tau0.005"],
)  # fmt: skip
def test_analyze_presets_is_plain_json(preset: str) -> None:
    out = analyze(load_scenario(preset))
    text = json.dumps(out, allow_nan=False)
    assert set(json.loads(text)) >= KEYS
    exact = "exact" in out["law"]
    assert (out["delta_bound"] is None) == exact
    if exact and "none" not in out["law"]:
        assert out["steady_state_amplitude"] == [0.0, 0.0, 0.0]


def test_non_circle_paths_give_null_amplitudes() -> None:
    base = load_scenario("paper-fig5b").to_dict()
    base["path"] = {"type": "lemniscate", "center": [0, 0], "size": 1.5, "omega": 0.3}
    out = analyze(load_scenario(base))
    assert out["steady_state_amplitude"] is None
    assert out["steady_state_peak"]["errors"] is not None
    base["path"] = {"type": "expression", "x": "sin(0.3*t)", "y": "0.2*t"}
    out = analyze(load_scenario(base))
    assert out["steady_state_amplitude"] is None and out["steady_state_peak"] is None
    assert out["delta_bound"] == pytest.approx(0.5 * 0.3**2, rel=1e-6)
    json.dumps(out, allow_nan=False)


def test_prediction_table_puts_predictions_beside_simulations() -> None:
    cases = []
    for preset in ("paper-fig5a", "paper-remark2"):
        s = load_scenario(preset)
        traj = simulate(s)
        sim = compute_metrics(traj).to_dict() | simulated_quantities(traj, s)
        cases.append((preset, s, sim))
    table = prediction_table(cases)
    lines = table.strip().splitlines()
    assert len(lines) == 2 + 2
    assert lines[0].startswith("| case |")
    fig5a = lines[2].split("|")
    assert "gamma1-approximate" in fig5a[2]
    rel = float(fig5a[7])
    assert rel < 1e-6  # predicted vs simulated steady-state amplitudes
    assert fig5a[4].strip() == "1 / 1"  # decay rate predicted / simulated


def _short() -> dict:
    out: dict = yaml.safe_load(SHORT)
    return out


def test_sampled_section_and_model_notes() -> None:
    base = _short()
    base["simulation"] = {"mode": "sampled", "t_final": 13.0, "dt": 1.3, "allow_unstable": True}
    base["sensing"] = {"noise_std": 0.01}
    out = analyze(load_scenario(base))
    assert out["sampled"]["dt"] == 1.3
    assert out["sampled"]["stable"] is False  # 1.3 > 2 / 1.7
    assert out["sampled"]["spectral_radius"] == pytest.approx(abs(1 - 1.7 * 1.3))
    assert out["sampled"]["steady_state_amplitude"] is None
    assert any("noise_std" in note for note in out["model_notes"])
    base["simulation"]["dt"] = 0.05
    out = analyze(load_scenario(base))
    assert out["sampled"]["stable"] is True
    assert len(out["sampled"]["steady_state_amplitude"]) == 5


def test_single_robot() -> None:
    d = _short()
    d["robots"]["initial"] = [[0.2, 0.1]]
    d["formation"]["offsets"] = []
    out = analyze(load_scenario(d))
    assert out["eigenvalues"] == [[-0.6, 0.0], [-1 / 0.3, 0.0]]
    assert out["max_stable_dt"] == pytest.approx(2 / 0.6)
    assert out["string_stability"]["follower_peak"] is None
    json.dumps(out, allow_nan=False)
