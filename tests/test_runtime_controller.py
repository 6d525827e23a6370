"""The live loop's per-frame controller, its safety checks and the emulated test bed's CPUs.

The controller runs the sampled engine's pipeline (reproduced to 1e-12 in
``tests/test_runtime_live.py``); here: a frame with every robot seen takes a shorter path
than a frame with one missing, and both must agree; the test bed keeps the emulated
hardware off the loop's CPU.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

from formtrack.runtime.camera.tracker import TrackerParams
from formtrack.runtime.controller import initial_state, step
from formtrack.runtime.guard import SafetyLimits, check_frame
from formtrack.runtime.loop import Deadlines, LoopSettings
from formtrack.runtime.rig import controller_config, loop_settings
from formtrack.safety import AVOIDANCE_GAIN
from formtrack.scenario import load_scenario
from formtrack.scenario.live import TrackerSpec


@pytest.mark.parametrize(
    "name", ["paper-exp1-sampled", "paper-exp2-sampled", "paper-exp3-sampled", "paper-exp4-sampled"]
)
def test_a_robot_not_seen_keeps_its_pose_for_the_others_and_its_last_command(name: str) -> None:
    s = load_scenario(name)
    cfg = controller_config(s)
    poses = s.initial_states() + np.array([0.013, -0.021, 0.07])
    state = initial_state(cfg, 0.0, poses)
    state, first = step(cfg, state, 0.008, poses + 0.002)
    assert not first.held.any() and not first.held.flags.writeable
    moved = poses + np.array([0.004, 0.003, -0.01])
    hidden = moved.copy()
    hidden[1] = np.nan
    held_state, held = step(cfg, state, 0.016, hidden)
    # the same frame with robot 2 at its last measured pose: what the others were given
    stand_in = moved.copy()
    stand_in[1] = state.measured[1]
    full_state, full = step(cfg, state, 0.016, stand_in)
    others = [0, 2]
    np.testing.assert_array_equal(held.command[others], full.command[others])
    np.testing.assert_array_equal(held.wheels[others], full.wheels[others])
    np.testing.assert_array_equal(held.u_bar, full.u_bar)
    np.testing.assert_array_equal(held.command[1], first.command[1])
    np.testing.assert_array_equal(held.held, [False, True, False])
    np.testing.assert_array_equal(held_state.measured, full_state.measured)
    np.testing.assert_array_equal(held_state.eta, full_state.eta)
    # the wheel speeds sent are the model's own; a held robot's are those of its command
    np.testing.assert_allclose(held.wheels[1], first.wheels[1], rtol=0, atol=1e-12)
    # nobody seen: nothing changes, every command held
    none_state, none = step(cfg, state, 0.016, np.full_like(moved, np.nan))
    assert none_state is state and none.held.all()
    np.testing.assert_array_equal(none.command, state.command)


def test_the_frame_checks_name_the_robot() -> None:
    poses = np.array([[0.0, 0.0, 0.0], [0.5, 0.0, 1.0], [0.5, 0.2, 2.0]])
    seen = np.array([0.5, 0.5, 0.5])
    limits = SafetyLimits(watchdog_timeout=0.25, min_distance=0.3)
    assert check_frame(limits, 0.6, poses[:2], seen[:2], 0.15) is None
    assert check_frame(limits, 0.6, poses, seen, 0.15) == (
        "collision risk: robots 2 and 3 are 0.200 m apart (live.safety.min_distance 0.3 m)"
    )
    hidden = poses.copy()
    hidden[1] = np.nan  # an unseen robot is not close to anyone
    assert check_frame(limits, 0.6, hidden, seen, 0.15) is None
    late = np.array([0.5, 0.2, 0.5])
    assert check_frame(limits, 0.6, hidden, late, 0.15) == (
        "watchdog: robot 2 not seen for 0.400 s (live.safety.watchdog_timeout 0.25 s)"
    )
    arena = SafetyLimits(arena=np.array([[-0.1, -0.1], [0.45, 0.6]]))
    assert check_frame(arena, 0.6, hidden, seen, 0.15) == (
        "arena: robot 3 at (0.500, 0.200) left live.safety.arena [[-0.1, -0.1], [0.45, 0.6]]"
    )
    ahead = SafetyLimits(arena=np.array([[-0.1, -0.1], [0.6, 0.3]]))  # robot 3's alpha is out
    assert check_frame(ahead, 0.6, hidden, seen, 0.15) == (
        "arena: robot 3 at (0.438, 0.336) left live.safety.arena [[-0.1, -0.1], [0.6, 0.3]]"
    )


@pytest.mark.skipif(
    not hasattr(os, "sched_getaffinity") or len(os.sched_getaffinity(0)) < 2,
    reason="needs two CPUs and Linux's affinity calls",
)
def test_the_test_bed_runs_on_a_cpu_the_loop_does_not_use(tmp_path: Path) -> None:
    pytest.importorskip("cv2")
    from formtrack.runtime.process import split_cpus
    from formtrack.runtime.rig import emulated_rig

    before = os.sched_getaffinity(0)
    split = split_cpus()
    assert split is not None
    loop_cpus, bed_cpus = split
    assert loop_cpus | bed_cpus == before and not loop_cpus & bed_cpus and len(bed_cpus) == 1
    rig = emulated_rig(load_scenario("paper-exp1-sampled"), tmp_path, separate_process=True)
    try:
        assert rig.testbed is not None and rig.testbed._proc is not None
        rig.source.read()  # the loop's first frame
        assert os.sched_getaffinity(0) == loop_cpus
        pid = rig.testbed._proc.pid
        threads = [int(tid) for tid in os.listdir(f"/proc/{pid}/task")]
        assert len(threads) >= 4  # the renderer and a thread per emulated Create
        assert all(os.sched_getaffinity(tid) == bed_cpus for tid in threads)
    finally:
        rig.close()
    assert os.sched_getaffinity(0) == before
    # with one CPU there is nothing to split
    os.sched_setaffinity(0, {min(before)})
    try:
        assert split_cpus() is None
    finally:
        os.sched_setaffinity(0, before)


def test_the_live_defaults_are_the_scenario_specs() -> None:
    # One home for each default: a scenario with no live section runs with the code defaults.
    s = load_scenario("paper-exp1-sampled")
    assert s.live is None
    planned = loop_settings(s, 2.0)
    plain = LoopSettings(duration=2.0)
    assert planned.deadlines == plain.deadlines == Deadlines(0.002, 0.001, 0.002, 0.004)
    assert planned.flush_interval == plain.flush_interval
    for name in ("watchdog_timeout", "stall_timeout", "first_frame_timeout", "min_distance"):
        assert getattr(planned.limits, name) == getattr(plain.limits, name), name
    assert plain.limits.min_distance == 0.35
    spec = TrackerSpec()
    params = TrackerParams(offset=0.12)
    for name in ("rear_diameter", "front_diameter", "threshold", "pair_tolerance", "gate"):
        assert getattr(params, name) == getattr(spec, name), name
    assert controller_config(s).avoidance.gain == s.safety.avoidance_gain == AVOIDANCE_GAIN
