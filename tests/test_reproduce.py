"""`formtrack reproduce`: figures, Table 1 beside the paper, and the report.

The reproduction is made once: by ``formtrack reproduce`` in the background from the start of
the run (conftest, background.py), or here when this module runs first.
"""

from __future__ import annotations

import json
import struct
from pathlib import Path

import numpy as np
import pytest

from background import Background
from formtrack.analysis import analyze
from formtrack.scenario import load_preset
from formtrack.workflows.reproduce import TABLE1_PAPER, TABLE1_PRESETS, reproduce


@pytest.fixture(scope="module")
def folder(tmp_path_factory: pytest.TempPathFactory, background: Background | None) -> Path:
    job = None if background is None else background.wait_for(Path(__file__), "folder")
    if job is None:
        out = tmp_path_factory.mktemp("repro") / "out"
        reproduce(out, progress=False)
        return out
    assert job.proc is not None
    if job.proc.returncode != 0:
        pytest.fail(f"formtrack reproduce failed (exit {job.proc.returncode}): {job.output()}")
    return background.reproduction


def test_figures_and_report_are_written(folder: Path) -> None:
    for key in ("fig3a", "fig3b", "fig5a", "fig5b", "remark2"):
        png = folder / f"{key}.png"
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n", png
        height, width = struct.unpack(">II", png.read_bytes()[16:24])[::-1]
        assert width > 600 and height > 250, (png, width, height)
        assert (folder / f"{key}.svg").read_text().lstrip().startswith("<?xml"), key
    report = (folder / "report.md").read_text()
    for heading in ("## Table 1", "## Where the paper is ambiguous or wrong", "## Engine check"):
        assert heading in report
    assert "eq. (3)" in report.lower() or "Eq. (3)" in report


def test_zero_filter_start_reproduces_e_tilde(folder: Path) -> None:
    table = json.loads((folder / "table1.json").read_text())
    for (tau, law), (e_paper, _delta_paper) in TABLE1_PAPER.items():
        cell = table[f"{law}-tau{tau:g}"]
        assert abs(cell["zero"]["e_tilde"] - e_paper) < 0.01, (law, tau, cell["zero"]["e_tilde"])
        # The other reading of the paper is far off: the choice is what the table decides.
        assert abs(cell["measured"]["e_tilde"] - e_paper) > 0.03, (law, tau)


def test_gamma1_reproduces_to_the_printed_digits(folder: Path) -> None:
    table = json.loads((folder / "table1.json").read_text())
    for tau in (0.5, 0.005):
        assert (
            round(table[f"gamma1-tau{tau:g}"]["zero"]["e_tilde"], 2)
            == TABLE1_PAPER[(tau, "gamma1")][0]
        )


def test_steady_state_amplitudes_match_the_frequency_response(folder: Path) -> None:
    # Each cell's simulated steady |e_i| on the circle is the closed-loop frequency response
    # at the path's frequency (formtrack.analysis), to the integration's accuracy.
    table = json.loads((folder / "table1.json").read_text())
    for (tau, law), preset in TABLE1_PRESETS.items():
        predicted = analyze(load_preset(preset))["steady_state_amplitude"]
        simulated = table[f"{law}-tau{tau:g}"]["zero"]["steady_state_amplitude"]
        assert simulated == pytest.approx(predicted, rel=2e-6), (law, tau)


def test_gamma1_delta_is_the_start_up_kick_plus_the_steady_state(folder: Path) -> None:
    # With empty filters delta_(n+1)(0) = m(0)/tau - dm/dt(0) decays as e^(-t/tau): about
    # |m(0)| / t_f, plus the steady amplitude tau R w^2 / sqrt(1 + (tau w)^2) (report.md).
    table = json.loads((folder / "table1.json").read_text())
    for tau in (0.5, 0.005):
        s = load_preset(TABLE1_PRESETS[(tau, "gamma1")])
        m0 = np.linalg.norm(s.build_path()(0.0))
        w, radius = s.path.omega, s.path.radius
        expected = m0 / s.simulation.t_final + tau * radius * w**2 / np.sqrt(1 + (tau * w) ** 2)
        assert table[f"gamma1-tau{tau:g}"]["zero"]["delta_tilde"] == pytest.approx(
            expected, abs=3e-3
        ), tau
