"""`formtrack.simulate` picks the engine; every choice gives the same answer."""

from __future__ import annotations

import pytest

from formtrack.metrics import compute_metrics
from formtrack.scenario import load_preset
from formtrack.sim import simulate


def _with(preset: str, **control: float | str) -> object:
    s = load_preset(preset)
    return s.model_copy(update={"control": s.control.model_copy(update=control)})


def test_stiff_point_runs_on_closed_form_paths_use_the_exact_solution() -> None:
    s = _with("paper-table1-gamma2-tau0.005", tau=1e-3)
    # 8 s of the preset's 40: the kick of tau = 1e-3 at t = 0 is what makes it stiff
    s = s.model_copy(update={"simulation": s.simulation.model_copy(update={"t_final": 8.0})})  # type: ignore[attr-defined]
    auto = simulate(s)  # type: ignore[arg-type]
    assert auto.metadata["engine"] == "exact"
    radau = simulate(
        s.model_copy(update={"simulation": s.simulation.model_copy(update={"method": "Radau"})})
    )  # type: ignore[attr-defined]
    assert radau.metadata["solver"] == "Radau"
    a, b = compute_metrics(auto), compute_metrics(radau)
    assert a.e_tilde == pytest.approx(b.e_tilde, rel=1e-7)
    assert a.delta_tilde == pytest.approx(b.delta_tilde, rel=1e-6)


def test_mild_runs_use_the_explicit_solver() -> None:
    traj = simulate(load_preset("paper-fig5a"))
    assert (traj.metadata["engine"], traj.metadata["solver"]) == ("continuous", "DOP853")


def test_unicycles_never_take_the_point_robot_closed_form() -> None:
    traj = simulate(load_preset("paper-exp3"))
    assert traj.metadata["engine"] == "continuous"
    assert traj.states.shape[-1] == 3
