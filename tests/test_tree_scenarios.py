"""Trees in scenarios: ``formation.parents`` with one offset per link, its validation, and the
engines on a tree against the closed forms of the linear holonomic loops."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest
from scipy.linalg import expm

from formtrack.errors import ScenarioError
from formtrack.scenario import load_scenario
from formtrack.sim import simulate

K, KM = 1.7, 0.9
# R1 and R2 follow R4 (the leader), R3 follows R1: a tree of depth 2 with the leader in row 3.
PARENTS = [4, 4, 1, None]
OFFSETS = [[0.4, -1.1], [1.3, 0.2], [-0.7, -0.6]]
INITIAL = [[0.2, -0.3], [1.9, 2.4], [3.1, 0.8], [2.2, 4.6]]


def _tree(law: str = "gamma1", **sim: Any) -> dict[str, Any]:
    return {
        "robots": {"initial": INITIAL},
        "formation": {"parents": PARENTS, "offsets": OFFSETS},
        "path": {"type": "circle", "center": [3.0, 3.0], "radius": 1.3, "omega": 0.23},
        "control": {"law": law, "velocities": "exact", "k": K, "km": KM},
        "simulation": {"t_final": 6.0, **sim},
    }


def _error_matrix(law: str) -> np.ndarray:
    """The error dynamics de/dt = B e of the tree: e_i' = -g_i e_i + (gamma1) g_p e_p, since a
    gamma1 follower feeds forward dm/dt where its parent moves at -g_p e_p + dm/dt, while a
    gamma2 follower feeds forward its parent's own velocity (B diagonal)."""
    gains = np.array([K, K, K, KM])
    B = -np.diag(gains)
    if law == "gamma1":
        for i, p in enumerate(PARENTS):
            if p is not None:
                B[i, p - 1] = gains[p - 1]
    return B


def _initial_errors(spec: dict[str, Any] | None = None) -> np.ndarray:
    s = load_scenario(_tree() if spec is None else spec)
    path = s.build_path()
    return s.build_formation().errors(np.array(INITIAL), path.jet(0.0)[0])


def test_the_tree_is_built_with_one_offset_per_link() -> None:
    f = load_scenario(_tree()).build_formation()
    assert f.parents.tolist() == [3, 3, 0, -1]
    np.testing.assert_array_equal(f.offsets, [*OFFSETS, [0.0, 0.0]])


def test_the_chain_as_parents_is_the_chain() -> None:
    chain = {"robots": {"initial": INITIAL[:3]}, "formation": {"offsets": OFFSETS[:2]}}
    base = {"path": _tree()["path"]}
    a = load_scenario({**base, **chain}).build_formation()
    b = load_scenario(
        {**base, **chain, "formation": {"offsets": OFFSETS[:2], "parents": [2, 3, None]}}
    )
    assert not b.is_tree
    np.testing.assert_array_equal(a.parents, b.build_formation().parents)
    np.testing.assert_array_equal(a.offsets, b.build_formation().offsets)


def test_repeat_serves_every_link_of_a_tree() -> None:
    s = load_scenario({**_tree(), "formation": {"parents": PARENTS, "repeat": [0.5, -0.25]}})
    f = s.build_formation()
    np.testing.assert_array_equal(f.offsets[f.followers], np.tile([0.5, -0.25], (3, 1)))


@pytest.mark.parametrize("law", ["gamma1", "gamma2"])
def test_sampled_tree_matches_the_closed_form(law: str) -> None:
    dt = 0.05
    spec = _tree(law, mode="sampled", dt=dt)
    # On a line dm/dt is constant, so the held command moves the leader exactly with m(t).
    spec["path"] = {"type": "line", "start": [3.0, 3.0], "velocity": [0.31, -0.17]}
    traj = simulate(load_scenario(spec))
    step = np.eye(4) + dt * _error_matrix(law)  # z_(k+1) = z_k + dt u_k: e_(k+1) = (I + dt B) e_k
    e = _initial_errors(spec)
    for k in range(traj.t.shape[0]):
        np.testing.assert_allclose(traj.errors[k], e, rtol=0, atol=1e-12)
        e = step @ e


@pytest.mark.parametrize("law", ["gamma1", "gamma2"])
def test_continuous_tree_matches_the_closed_form(law: str) -> None:
    traj = simulate(load_scenario(_tree(law, method="RK45", rtol=1e-10, atol=1e-12)))
    B, e0 = _error_matrix(law), _initial_errors()
    for k in range(0, traj.t.shape[0], 50):
        want = expm(B * traj.t[k]) @ e0
        np.testing.assert_allclose(traj.errors[k], want, rtol=0, atol=1e-8)
    if law == "gamma2":  # every robot's error decays on its own: exp(-g_i t)
        g = np.array([K, K, K, KM])[:, None]
        np.testing.assert_allclose(traj.errors[-1], e0 * np.exp(-g * 6.0), atol=1e-8)


def test_the_compiled_engine_refuses_a_tree() -> None:
    spec = _tree(mode="sampled", engine="compiled")
    with pytest.raises(ScenarioError, match=r"engine 'compiled' runs chains; formation\.parents"):
        load_scenario(spec)


@pytest.mark.parametrize(
    ("parents", "offsets", "message"),
    [
        (
            [4, 4, 1],
            OFFSETS,
            r"^formation\.parents has 3 entries but robots\.initial has 4; expected 4 \(one per "
            r"robot, null for the leader\)$",
        ),
        ([4, 4, 9, None], OFFSETS, r"^formation\.parents\[2\]: R3 must follow a robot 1\.\.4 "),
        ([4, 2, 1, None], OFFSETS, r"^formation\.parents\[1\]: R2 cannot follow itself, got 2$"),
        ([4, None, 1, None], OFFSETS, r"exactly one leader \(null\), got 2: R2, R4$"),
        ([4, 4, 1, 3], OFFSETS, r"exactly one leader \(null\), got none$"),
        (
            [2, 3, 1, None],
            OFFSETS,
            r"^formation\.parents: R1 never reaches the leader R4; R1 -> R2 -> R3 -> R1 is a "
            r"cycle$",
        ),
        (
            [4, 4, 1, None],
            OFFSETS[:2],
            r"^formation\.offsets has 2 rows but formation\.parents has 3 followers; expected 3 ",
        ),
    ],
)
def test_bad_parents_are_one_line_naming_the_robot(
    parents: list[int | None], offsets: list[list[float]], message: str
) -> None:
    spec = _tree()
    spec["formation"] = {"parents": parents, "offsets": offsets}
    with pytest.raises(ScenarioError, match=message):
        load_scenario(spec)


def test_a_cycle_is_named_from_the_first_robot_caught_in_it() -> None:
    spec = _tree()
    spec["robots"] = {"initial": [*INITIAL, [0.0, 1.0]]}
    spec["formation"] = {"parents": [4, 4, 5, None, 3], "offsets": [*OFFSETS, [1.0, 1.0]]}
    with pytest.raises(ScenarioError, match=r"R3 never reaches the leader R4; R3 -> R5 -> R3 is"):
        load_scenario(spec)
