"""One robot's sample from its own inputs (controller.robot_step) is the row of the fleet's
sample (controller.step): for every law, point robots and unicycles, chains and trees."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from formtrack.controller import (
    ControllerConfig,
    RobotInputs,
    initial_state,
    robot_initial_state,
    robot_needs,
    robot_step,
    step,
)
from formtrack.errors import LawError
from formtrack.formation import Formation
from formtrack.laws import Law
from formtrack.models import PointModel, UnicycleModel
from formtrack.paths import Circle

LAWS = [
    ("gamma1", "exact"),
    ("gamma2", "exact"),
    ("gamma1", "approximate"),
    ("gamma2", "approximate"),
    ("none", "exact"),
]
TREES = {
    "chain": [1, 2, 3, 4, -1],
    "tree": [4, 4, 0, 0, -1],  # R1, R2 follow R5; R3, R4 follow R1 (rows 0-based)
    "leader-first": [-1, 0, 0, 1, 1],
}


def _inputs(
    config: ControllerConfig, i: int, measured: np.ndarray, t: float, u: np.ndarray | None
) -> RobotInputs:
    """What robot i receives for the sample: exactly what robot_needs names, nothing more."""
    needs = robot_needs(config, i)
    m, dm, _ = config.path.jet(t)
    return RobotInputs(
        measured=measured[i],
        parent=None if needs.parent is None else measured[needs.parent],
        m=m if needs.path_position else None,
        dm=dm if needs.path_velocity else None,
        v_parent=None if not needs.parent_velocity or u is None else u[needs.parent],
    )


def _compare(config: ControllerConfig, samples: list[tuple[float, np.ndarray]]) -> None:
    f = config.formation
    order = np.concatenate(f.levels)  # parents first: gamma2 exact reads the parent's u
    t0, first = samples[0]
    fleet = initial_state(config, t0, first)
    robots = {
        i: robot_initial_state(config, i, t0, _inputs(config, i, first, t0, None))
        for i in range(f.n)
    }
    for t, measured in samples:
        fleet, out = step(config, fleet, t, measured, None)
        u = np.full((f.n, 2), np.nan)
        for i in map(int, order):
            robots[i], mine = robot_step(
                config, i, robots[i], t, _inputs(config, i, measured, t, u)
            )
            u[i] = mine.u
            np.testing.assert_allclose(mine.command, out.command[i], rtol=1e-12, atol=1e-12)
            np.testing.assert_allclose(mine.u, out.u_bar[i], rtol=1e-12, atol=1e-12)
            if out.wheels is not None:
                assert mine.wheels is not None
                np.testing.assert_allclose(mine.wheels, out.wheels[i], rtol=1e-12, atol=1e-12)
            if config.estimates_robots and i != f.leader:
                np.testing.assert_allclose(
                    mine.phi_parent, out.phi[f.parents[i]], rtol=1e-12, atol=1e-12
                )
            if i == f.leader and config.law.approximate:
                np.testing.assert_allclose(mine.phi_m, out.phi_m, rtol=1e-12, atol=1e-12)


@settings(max_examples=25, deadline=None)
@given(
    law=st.sampled_from(LAWS),
    tree=st.sampled_from(sorted(TREES)),
    unicycle=st.booleans(),
    k=st.floats(0.1, 20.0),
    km=st.floats(0.1, 20.0),
    tau=st.floats(0.005, 3.0),
    init=st.sampled_from(["zero", "measured"]),
    seed=st.integers(0, 2**31),
)
def test_robot_by_robot_equals_the_fleet(
    law: tuple[str, str],
    tree: str,
    unicycle: bool,
    k: float,
    km: float,
    tau: float,
    init: str,
    seed: int,
) -> None:
    rng = np.random.default_rng(seed)
    parents = np.array(TREES[tree])
    offsets = rng.uniform(-2.0, 2.0, (5, 2))
    offsets[parents < 0] = 0.0
    formation = Formation(parents, offsets)
    name, velocities = law
    the_law = Law(name, velocities, k, km, tau if velocities == "approximate" else None, init)  # type: ignore[arg-type]
    model = UnicycleModel(0.15, 0.03, 0.25, 0.7) if unicycle else PointModel()
    dt = 0.013
    path = Circle(np.array([1.3, -0.4]), 0.8, 0.37, 0.2)
    config = ControllerConfig(formation, path, the_law, model, dt)
    d = model.state_dim
    samples = [(k_ * dt, rng.uniform(-3.0, 3.0, (5, d))) for k_ in range(6)]
    _compare(config, samples)


def test_what_each_law_reads() -> None:
    f = Formation(np.array(TREES["tree"]), np.zeros((5, 2)))
    path = Circle(np.array([0.0, 0.0]), 1.0, 0.2)

    def needs(name: str, velocities: str, i: int) -> tuple[bool, ...]:
        law = Law(name, velocities, 1.3, 0.7, 0.4 if velocities == "approximate" else None)  # type: ignore[arg-type]
        n = robot_needs(ControllerConfig(f, path, law, PointModel(), 0.01), i)
        return (n.path_position, n.path_velocity, n.parent_velocity, n.publishes_velocity)

    leader, parent, leaf = 4, 0, 2
    assert needs("gamma1", "exact", leaf) == (False, True, False, False)
    assert needs("gamma1", "approximate", leaf) == (True, False, False, False)
    assert needs("gamma2", "exact", leaf) == (False, False, True, False)
    assert needs("gamma2", "exact", parent) == (False, False, True, True)
    assert needs("gamma2", "exact", leader) == (True, True, False, True)
    assert needs("gamma2", "approximate", leaf) == (False, False, False, False)  # positions only
    assert needs("gamma2", "approximate", leader) == (True, False, False, False)


def test_a_missing_input_is_named() -> None:
    f = Formation.chain(np.array([[0.5, 0.0]]))
    law = Law("gamma2", "exact", 1.3, 0.7)
    config = ControllerConfig(f, Circle(np.array([0.0, 0.0]), 1.0, 0.2), law, PointModel(), 0.01)
    state = robot_initial_state(config, 0, 0.0, RobotInputs(np.zeros(2), np.ones(2)))
    with pytest.raises(LawError, match=r"robot 1's gamma2 command needs its parent's velocity"):
        robot_step(config, 0, state, 0.0, RobotInputs(np.zeros(2), np.ones(2)))
