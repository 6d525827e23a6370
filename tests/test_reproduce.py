"""`formtrack reproduce`: figures, Table 1 beside the paper, and the report."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from formtrack.workflows.reproduce import TABLE1_PAPER, reproduce


@pytest.fixture(scope="module")
def folder(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("repro") / "out"
    reproduce(out, progress=False)
    return out


def test_figures_and_report_are_written(folder: Path) -> None:
    for key in ("fig3a", "fig3b", "fig5a", "fig5b", "remark2"):
        for ext in ("png", "svg"):
            f = folder / f"{key}.{ext}"
            assert f.stat().st_size > 10_000, f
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
