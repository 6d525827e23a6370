"""The compiled engine equals the reference sampled-data engine, to rounding, for every law."""

from __future__ import annotations

import functools
import os
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

pytest.importorskip("numba")

import formtrack.sim.compiled.engine as C  # noqa: N812
from formtrack.errors import FormtrackError
from formtrack.formation import Formation
from formtrack.laws import Law
from formtrack.metrics import compute_metrics
from formtrack.models import PointModel, RobotModel, UnicycleModel
from formtrack.paths import Circle, Lemniscate
from formtrack.scenario import parse_scenario
from formtrack.sensing import Sensing
from formtrack.sim import choose_engine, simulate
from formtrack.sim.compiled import Tuning
from formtrack.sim.compiled.cache import kernel_sources, prepare_cache
from formtrack.sim.sampled import simulate_sampled

RNG = np.random.default_rng(20240611)
N = 5
OFFSETS = np.array([[0.5, -0.3], [-0.4, 0.7], [0.9, 0.2], [-0.6, -0.8]])
Z0 = np.array([[1.9, -2.2], [-1.3, 0.4], [2.6, 1.7], [-0.8, -1.5], [0.35, 2.45]])
POSES = np.column_stack([Z0, [0.3, -1.2, 2.0, 0.7, -2.9]])
PATH = Circle(np.array([2.1, -0.7]), 1.3, 0.37, 0.4)
# Wheel limit low enough to bind, with wheel quantisation (the Create's actuators).
CREATE = UnicycleModel(0.15, 0.03, 0.25, max_wheel_speed=14.0, quantize=True)
LAWS = [(name, vel) for name in ("gamma1", "gamma2", "none") for vel in ("exact", "approximate")]


def make_law(name: str, vel: str, init: str = "zero") -> Law:
    tau = 0.3 if vel == "approximate" else None
    return Law(name, vel, k=1.7, km=0.6, tau=tau, filter_init=init)  # type: ignore[arg-type]


def assert_same(ref: Any, got: Any, tol: float, distance: bool = True) -> None:
    np.testing.assert_allclose(got.states, ref.states, atol=tol, rtol=0)
    np.testing.assert_allclose(got.commands, ref.commands, atol=tol, rtol=0)
    np.testing.assert_allclose(got.errors, ref.errors, atol=tol, rtol=0)
    if ref.deltas is None:
        assert got.deltas is None
    else:
        np.testing.assert_array_equal(np.isnan(got.deltas), np.isnan(ref.deltas))
        np.testing.assert_allclose(got.deltas, ref.deltas, atol=tol, rtol=0)
    mr, mc = compute_metrics(ref), compute_metrics(got)
    for key in ("e_tilde", "final_error_norm", "max_error_norm"):
        assert getattr(mc, key) == pytest.approx(getattr(mr, key), abs=tol)
    if mr.delta_tilde is not None:
        assert mc.delta_tilde == pytest.approx(mr.delta_tilde, abs=tol)
    np.testing.assert_allclose(mc.steady_state_amplitude, mr.steady_state_amplitude, atol=tol)
    np.testing.assert_allclose(mc.rms_error, mr.rms_error, atol=tol)
    assert mc.extra["saturated_steps"] == mr.extra["saturated_steps"]
    if distance:
        assert mc.extra["min_inter_robot_distance"] == pytest.approx(
            mr.extra["min_inter_robot_distance"], abs=tol
        )


def run_both(
    law: Law, model: RobotModel, quant: float, t_final: float = 2.0, dt: float = 0.01, **kw: Any
) -> tuple[Any, Any, Any]:
    x0 = POSES if isinstance(model, UnicycleModel) else Z0
    ref = simulate_sampled(
        Formation.chain(OFFSETS), PATH, law, x0, t_final, dt, model=model,
        sensing=Sensing(quantization=quant), output_every=2,
    )  # fmt: skip
    res = C.simulate_batch(
        OFFSETS, PATH, law, x0, t_final, dt, models=model, quantization=quant, output_every=2,
        record=True, **kw,
    )  # fmt: skip
    return ref, C.member_trajectory(res, 0, PATH, model), res


@pytest.mark.parametrize("quant", [0.0, 0.003])
@pytest.mark.parametrize("unicycle", [False, True], ids=["point", "unicycle"])
@pytest.mark.parametrize(("name", "vel"), LAWS)
def test_every_law_matches_the_reference_engine(
    name: str, vel: str, unicycle: bool, quant: float
) -> None:
    model: RobotModel = CREATE if unicycle else PointModel()
    ref, got, res = run_both(make_law(name, vel), model, quant)
    assert_same(ref, got, 1e-11 if unicycle else 1e-12)
    if unicycle:
        assert got.metadata["saturated_steps"] > 0  # the wheel limit was exercised
    assert res.steady_state_amplitude_max[0] == pytest.approx(
        max(compute_metrics(ref).steady_state_amplitude), abs=1e-12
    )


@pytest.mark.parametrize("threads", [1, 2])
@pytest.mark.parametrize(("name", "vel"), LAWS)
def test_cache_blocks_tiles_and_the_chain_pipeline_match(name: str, vel: str, threads: int) -> None:
    # Tiny blocks and tiles so 5 robots span several blocks, 2 chunks and a pipeline.
    tuning = Tuning(block=2, tile=3, pipeline_min_n=4)
    law = make_law(name, vel, "measured")
    # 0.6 s is 20 tiles of 3 samples: every stage of the pipeline many times over (2 threads
    # hand over at every stage, which is slow when another job holds the second core)
    for model in (PointModel(), CREATE):
        ref, got, res = run_both(
            law, model, 0.003, 0.6, distance_every=1, threads=threads, tuning=tuning
        )
        assert res.metadata["chunks_per_member"] == threads
        assert_same(ref, got, 1e-11)


POINT_LAWS = [(name, vel) for name in ("gamma1", "none") for vel in ("exact", "approximate")]


@pytest.mark.parametrize(("threads", "ghost"), [(1, 0), (2, 2), (2, 256)])
@pytest.mark.parametrize("offsets", ["per link", "repeated"])
@pytest.mark.parametrize(("name", "vel"), POINT_LAWS)
def test_the_fused_point_tile_matches_the_reference(
    name: str, vel: str, offsets: str, threads: int, ghost: int
) -> None:
    # Ideal point robots without gamma2 take one fused pass per sample (kernels.point); tiny
    # blocks so 5 robots span several blocks; on 2 threads 2 chunks side by side, the lower
    # one recomputing the robots above it over tiles of 2 samples (an unknown parent above
    # its ghost rows) or 4 (ghost rows up to the leader).
    tuning = Tuning(point_block=2, ghost_tile=ghost, pipeline_min_n=4)
    law = make_law(name, vel, "measured")
    c = OFFSETS if offsets == "per link" else np.array([0.45, -0.35])
    ref = simulate_sampled(
        Formation.chain(np.broadcast_to(c, (N - 1, 2))), PATH, law, Z0, 2.0, 0.01
    )
    for rows in (1, 4):  # every sample an output row (records, amplitude), or one in four
        res = C.simulate_batch(
            c, PATH, law, Z0, 2.0, 0.01, output_every=rows, record=rows == 1,
            distance_every=7, threads=threads, tuning=tuning,
        )  # fmt: skip
        assert res.metadata["fused_point_tile"] and res.metadata["chunks_per_member"] == threads
        assert threads == 1 or res.metadata["tile"] == min(ghost, 4)
        if rows == 1:
            assert_same(ref, C.member_trajectory(res, 0, PATH, PointModel()), 1e-12, distance=False)
        mr = compute_metrics(ref)
        assert res.e_tilde[0] == pytest.approx(mr.e_tilde, abs=1e-12)
        assert res.final_error_norm[0] == pytest.approx(mr.final_error_norm, abs=1e-12)
        np.testing.assert_allclose(res.final_states[0], ref.states[-1], atol=1e-12, rtol=0)
        # Distances every 7 samples: never below the reference's check at every sample.
        assert res.min_inter_robot_distance[0] >= mr.extra["min_inter_robot_distance"] - 1e-12


def member_batch(unicycle: bool, B: int) -> tuple[list[Any], list[Any], Any, Any]:
    """B members that differ in gains, tau, geometry, path, offsets and initial states."""
    offsets = OFFSETS[None] * (1.0 + 0.1 * np.arange(B))[:, None, None]
    paths = [Circle(np.array([2.1, -0.7 + 0.1 * b]), 1.3, 0.37 + 0.02 * b, 0.4) for b in range(B)]
    base = POSES if unicycle else Z0
    initial = base[None] + RNG.normal(0.0, 0.2, (B, *base.shape))
    models: list[Any] = [
        UnicycleModel(0.15 + 0.01 * b, 0.03, 0.25, max_wheel_speed=14.0, quantize=True)
        if unicycle else PointModel()
        for b in range(B)
    ]  # fmt: skip
    return models, paths, offsets, initial


@pytest.mark.parametrize("quant", [0.0, 0.003])
@pytest.mark.parametrize("unicycle", [False, True], ids=["point", "unicycle"])
@pytest.mark.parametrize(("name", "vel"), LAWS)
def test_member_lanes_match_the_reference_engine(
    name: str, vel: str, unicycle: bool, quant: float
) -> None:
    # Many short chains put the members in the vector lanes (kernels.members); 11 members in
    # units of 8 (a full unit and a partial one) on 2 threads.
    B = 11
    models, paths, offsets, initial = member_batch(unicycle, B)
    laws = [
        Law(name, vel, k=1.7 + 0.1 * b, km=0.6 + 0.05 * b,  # type: ignore[arg-type]
            tau=0.3 + 0.02 * b if vel == "approximate" else None, filter_init="measured")
        for b in range(B)
    ]  # fmt: skip
    res = C.simulate_batch(
        offsets, paths, laws, initial, 2.0, 0.01, models=models, quantization=quant,
        output_every=2, threads=2, tuning=Tuning(members_min_b=2, members_unit_robots=40),
    )  # fmt: skip
    assert res.metadata["lanes"] == "members" and res.metadata["block"] == 8
    for b in (0, 7, 8, 10):
        ref = simulate_sampled(
            Formation.chain(offsets[b]), paths[b], laws[b], initial[b], 2.0, 0.01,
            model=models[b], sensing=Sensing(quantization=quant), output_every=2,
        )  # fmt: skip
        mr = compute_metrics(ref)
        tol = 1e-11
        assert res.e_tilde[b] == pytest.approx(mr.e_tilde, abs=tol)
        assert res.final_error_norm[b] == pytest.approx(mr.final_error_norm, abs=tol)
        assert res.max_error_norm[b] == pytest.approx(mr.max_error_norm, abs=tol)
        if mr.delta_tilde is not None and res.delta_tilde is not None:
            assert res.delta_tilde[b] == pytest.approx(mr.delta_tilde, abs=tol)
        assert res.steady_state_amplitude is not None and res.rms_error is not None
        np.testing.assert_allclose(
            res.steady_state_amplitude[b], mr.steady_state_amplitude, atol=tol
        )
        assert res.steady_state_amplitude_max[b] == pytest.approx(
            max(mr.steady_state_amplitude), abs=tol
        )
        np.testing.assert_allclose(res.rms_error[b], mr.rms_error, atol=tol)
        assert res.saturated_steps[b] == mr.extra["saturated_steps"]
        assert res.min_inter_robot_distance[b] == pytest.approx(
            mr.extra["min_inter_robot_distance"], abs=tol
        )
        np.testing.assert_allclose(res.final_states[b], ref.states[-1], atol=tol, rtol=0)
    if unicycle:
        assert res.saturated_steps.sum() > 0  # the wheel limit was exercised


def test_member_lanes_equal_robot_lanes_on_a_large_batch() -> None:
    B = 300
    models, paths, offsets, initial = member_batch(True, B)
    laws = [Law("gamma2", "approximate", 1.7, 0.6, 0.1 + 0.001 * b) for b in range(B)]
    args = (offsets, paths, laws, initial, 1.0, 0.01)
    lanes = C.simulate_batch(*args, models=models, distance_every=5)
    robots = C.simulate_batch(
        *args, models=models, distance_every=5, tuning=Tuning(members_min_b=B + 1)
    )
    assert (lanes.metadata["lanes"], robots.metadata["lanes"]) == ("members", "robots")
    for key in ("e_tilde", "delta_tilde", "final_error_norm", "max_error_norm",
                "steady_state_amplitude_max", "min_inter_robot_distance", "final_states"):  # fmt: skip
        np.testing.assert_allclose(getattr(lanes, key), getattr(robots, key), atol=1e-11, rtol=0)
    np.testing.assert_array_equal(lanes.saturated_steps, robots.saturated_steps)


def test_a_batch_of_different_members_matches_each_reference_run() -> None:
    B = 4
    laws = [Law("gamma2", "approximate", k=1.3 + 0.4 * b, km=0.5 + 0.2 * b, tau=0.1 + 0.07 * b)
            for b in range(B)]  # fmt: skip
    models = [UnicycleModel(0.1 + 0.03 * b, 0.03 + 0.002 * b, 0.25) for b in range(B)]
    paths = [Lemniscate(np.array([0.2 * b, -0.1]), 1.1 + 0.2 * b, 0.29) for b in range(B)]
    offsets = OFFSETS[None] * (1.0 + 0.15 * np.arange(B))[:, None, None]
    initial = POSES[None] + RNG.normal(0.0, 0.2, (B, N, 3))
    res = C.simulate_batch(offsets, paths, laws, initial, 2.0, 0.01, models=models, record=True)
    for b in range(B):
        ref = simulate_sampled(
            Formation.chain(offsets[b]), paths[b], laws[b], initial[b], 2.0, 0.01, model=models[b]
        )
        assert_same(ref, C.member_trajectory(res, b, paths[b], models[b]), 1e-10)


def test_metrics_only_run_equals_the_recorded_run() -> None:
    law = make_law("gamma1", "approximate")
    rec = C.simulate_batch(OFFSETS, PATH, law, Z0, 2.0, 0.01, output_every=4, record=True)
    bare = C.simulate_batch(OFFSETS, PATH, law, Z0, 2.0, 0.01, output_every=4)
    assert bare.states is None and bare.times is None
    for key in ("e_tilde", "delta_tilde", "final_error_norm", "steady_state_amplitude_max"):
        np.testing.assert_array_equal(getattr(bare, key), getattr(rec, key))
    np.testing.assert_array_equal(bare.final_states, rec.final_states)


def test_the_distance_check_at_every_sample_matches_the_reference() -> None:
    n = 23
    offsets = RNG.normal(0.0, 0.4, (n - 1, 2))
    z0 = RNG.normal(0.0, 1.5, (n, 2))
    law = make_law("gamma1", "exact")
    ref = simulate_sampled(Formation.chain(offsets), PATH, law, z0, 2.0, 0.01)
    res = C.simulate_batch(offsets, PATH, law, z0, 2.0, 0.01)  # n > Tuning.pairs_max_n: hashed grid
    assert res.metadata["min_distance_every"] == 1
    assert res.min_inter_robot_distance[0] == pytest.approx(
        ref.metadata["min_inter_robot_distance"], abs=1e-12
    )
    sparse = C.simulate_batch(offsets, PATH, law, z0, 2.0, 0.01, distance_every=7)
    assert sparse.min_inter_robot_distance[0] >= res.min_inter_robot_distance[0]


@pytest.mark.parametrize("layout", ["uniform", "clustered", "line"])
def test_hashed_grid_minimum_distance_is_exact(layout: str) -> None:
    n = 3000
    if layout == "uniform":
        p = RNG.uniform(-10, 10, (n, 2))
    elif layout == "clustered":
        p = np.concatenate([RNG.normal(0, 1e-3, (n // 2, 2)), RNG.uniform(-50, 50, (n // 2, 2))])
    else:
        p = np.column_stack([np.arange(n) * 0.7, np.zeros(n)]) + RNG.normal(0, 0.05, (n, 2))
    prepare_cache()  # before the kernels are imported, as the engine does
    from formtrack.sim.compiled.kernels import min_distance_member

    d = np.sqrt(((p[:, None] - p[None]) ** 2).sum(-1))
    np.fill_diagonal(d, np.inf)
    assert min_distance_member(p[:, 0].copy(), p[:, 1].copy()) == pytest.approx(d.min(), rel=1e-15)


def test_the_vectorised_sincos_is_within_two_ulp() -> None:
    x = np.concatenate([RNG.uniform(-7, 7, 20000), RNG.uniform(-1e4, 1e4, 20000), [0.0, -0.0]])
    s, c = np.empty_like(x), np.empty_like(x)
    prepare_cache()
    from numba import njit

    from formtrack.sim.compiled.kernels import sincos

    @njit
    def sincos_array(x: Any, s: Any, c: Any) -> None:
        for i in range(x.shape[0]):
            s[i], c[i] = sincos(x[i])

    sincos_array(x, s, c)
    assert np.all(
        np.abs(s - np.sin(x)) <= 2 * np.spacing(np.maximum(np.abs(np.sin(x)), 1e-300)) + 1e-16
    )
    assert np.all(
        np.abs(c - np.cos(x)) <= 2 * np.spacing(np.maximum(np.abs(np.cos(x)), 1e-300)) + 1e-16
    )


def fleet(n: int, engine: str = "auto", **sim: Any) -> dict[str, Any]:
    return {
        "robots": {"count": n, "layout": {"origin": [0.4, -0.3], "spacing": [-0.45, 0.05]}},
        "formation": {"repeat": [-0.45, 0.05]},
        "path": {"type": "circle", "center": [0.0, 0.0], "radius": 1.3, "omega": 0.37},
        "control": {"law": "gamma2", "velocities": "approximate", "k": 1.7, "km": 0.6, "tau": 0.3},
        "simulation": {"mode": "sampled", "t_final": 1.0, "dt": 0.01, "engine": engine, **sim},
    }


def test_the_front_door_picks_the_engine() -> None:
    assert choose_engine(parse_scenario(fleet(3))) == "sampled"
    assert choose_engine(parse_scenario(fleet(3)), batch=100) == "compiled"
    assert choose_engine(parse_scenario(fleet(80))) == "compiled"
    assert choose_engine(parse_scenario(fleet(80, "reference"))) == "sampled"
    assert choose_engine(parse_scenario(fleet(3, "compiled"))) == "compiled"
    noisy = fleet(80)
    noisy["sensing"] = {"noise_std": 0.01}
    assert choose_engine(parse_scenario(noisy)) == "sampled"


def test_the_front_door_gives_the_reference_trajectory() -> None:
    a = simulate(parse_scenario(fleet(70, "compiled", output_dt=0.05)))
    b = simulate(parse_scenario(fleet(70, "reference", output_dt=0.05)))
    assert a.metadata["engine"] == "compiled" and b.metadata["engine"] == "sampled"
    assert_same(b, a, 1e-12)


def test_compiled_without_numba_is_a_friendly_error(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(C, "available", lambda: False)
    with pytest.raises(FormtrackError, match=r"needs numba: pip install 'formtrack\[fast\]'"):
        choose_engine(parse_scenario(fleet(3, "compiled")))
    assert choose_engine(parse_scenario(fleet(80))) == "sampled"


def test_batch_inputs_are_checked() -> None:
    law = make_law("gamma1", "exact")
    with pytest.raises(
        ValueError, match=r"offsets must be \(2,\), \(n - 1, 2\) or \(B, n - 1, 2\)"
    ):
        C.simulate_batch(np.zeros((2, 2)), PATH, law, Z0, 1.0, 0.01)
    with pytest.raises(ValueError, match="a batch shares the law"):
        C.simulate_batch(
            OFFSETS, PATH, [law, make_law("gamma2", "exact")], np.stack([Z0, Z0]), 1.0, 0.01
        )
    with pytest.raises(ValueError, match="output_every must divide the 100 samples, got 3"):
        C.simulate_batch(OFFSETS, PATH, law, Z0, 1.0, 0.01, output_every=3)


def test_importing_the_kernels_touches_no_file_and_no_setting(tmp_path: Path) -> None:
    # A fresh interpreter imports the kernels package: numba's cache folder setting, the cache
    # files and the digest stamp beside them stay as they were; prepare_cache did not run.
    folder = prepare_cache()
    before = sorted((p.name, p.stat().st_mtime_ns) for p in Path(folder).glob("*"))
    probe = tmp_path / "probe.py"
    probe.write_text(
        "import numba\n"
        "default = numba.config.CACHE_DIR\n"
        "import formtrack.sim.compiled.kernels\n"
        "from formtrack.sim.compiled import cache\n"
        "print(numba.config.CACHE_DIR == default, cache._prepared == [])\n"
    )
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(sys.path)}
    env.pop("NUMBA_CACHE_DIR", None)
    out = subprocess.run(
        [sys.executable, str(probe)], capture_output=True, text=True, env=env, check=True
    )
    assert out.stdout.split() == ["True", "True"]
    assert sorted((p.name, p.stat().st_mtime_ns) for p in Path(folder).glob("*")) == before


def test_the_cache_digest_covers_the_inlined_numpy_formulas() -> None:
    names = {p.name for p in kernel_sources()}
    assert {"chain.py", "slots.py", "laws.py", "estimators.py", "models.py", "sensing.py"} <= names
    assert all(p.is_file() for p in kernel_sources())


def test_the_thread_count_is_restored_after_a_run() -> None:
    import numba

    before = numba.get_num_threads()
    res = C.simulate_batch(OFFSETS, PATH, make_law("gamma1", "exact"), Z0, 0.1, 0.01, threads=1)
    assert res.metadata["threads"] == 1
    assert numba.get_num_threads() == before


def test_tuning_is_checked_and_its_defaults_are_documented() -> None:
    with pytest.raises(ValueError, match=r"Tuning.block must be an integer >= 1, got 0"):
        Tuning(block=0)
    with pytest.raises(ValueError, match=r"Tuning.tile must be an integer >= 1, got 2.5"):
        Tuning(tile=2.5)  # type: ignore[arg-type]
    doc = Tuning.__doc__ or ""
    assert all(f"{name} :" in doc or f"{name}," in doc for name in Tuning.__dataclass_fields__)


def test_the_benchmarks_numpy_loops_compute_the_engines_numbers() -> None:
    import importlib.util

    where = Path(__file__).resolve().parent.parent / "benchmarks" / "numpy_reference.py"
    spec = importlib.util.spec_from_file_location("numpy_reference", where)
    assert spec is not None and spec.loader is not None
    numpy_reference = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(numpy_reference)
    assert numpy_reference.verify(PATH, np.array([-0.45, 0.15]), steps=60, dt=0.01) == []


finite = st.floats(-1e6, 1e6, allow_nan=False, allow_infinity=False)
positive = st.floats(1e-3, 1e3, allow_nan=False, allow_infinity=False)


@functools.cache  # compiled once for every example
def _kernel_rules() -> Any:
    prepare_cache()
    from numba import njit

    from formtrack.sim.compiled.kernels import formulas as f

    @njit
    def per_element(a: Any, b: Any, c: Any, d: Any, p: float, q: float) -> Any:
        out = np.empty((9, a.shape[0]))
        for i in range(a.shape[0]):
            out[0, i], out[1, i] = f.filter_update(a[i], b[i], p, q)
            out[2, i] = f.round_to_grid(a[i], q)
            out[3, i] = f.tracking_command(p, a[i] - b[i], c[i])
            out[4, i], out[5, i] = f.linearizing_pair(c[i], d[i], a[i], b[i], q)
            scale, over = f.wheel_limit_scale(a[i], b[i], q)
            out[6, i], out[7, i] = scale, 1.0 if over else 0.0
            out[8, i] = f.round_rim_speed(a[i], p, q)
        return out

    return per_element


@settings(max_examples=60, deadline=None)
@given(
    st.lists(st.tuples(finite, finite, finite, finite), min_size=1, max_size=20),
    positive,
    positive,
)
def test_the_kernels_run_the_numpy_modules_own_rules_bit_for_bit(
    rows: list[tuple[float, float, float, float]], p: float, q: float
) -> None:
    from formtrack.estimators import filter_update
    from formtrack.laws import tracking_command
    from formtrack.models import linearizing_pair, round_rim_speed, wheel_limit_scale
    from formtrack.sensing import round_to_grid

    a, b, c, d = (np.array(col) for col in zip(*rows, strict=True))
    got = _kernel_rules()(a, b, c, d, p, q)
    scale, over = wheel_limit_scale(a, b, q)
    want = np.stack([
        *filter_update(a, b, p, q), round_to_grid(a, q), tracking_command(p, a - b, c),
        *linearizing_pair(c, d, a, b, q), scale, over.astype(float), round_rim_speed(a, p, q),
    ])  # fmt: skip
    np.testing.assert_array_equal(got, want)


@settings(max_examples=200, deadline=None)
@given(finite, finite, positive)
def test_the_wheel_limit_binds_exactly_above_the_limit(wr: float, wl: float, limit: float) -> None:
    from formtrack.models import wheel_limit_scale

    scale, over = wheel_limit_scale(np.array(wr), np.array(wl), limit)
    peak = max(abs(wr), abs(wl))
    assert bool(over) == (peak > limit)
    if peak <= limit:
        assert scale == 1.0  # exactly: the command is untouched
    else:
        assert scale == limit / peak and max(abs(wr * scale), abs(wl * scale)) <= limit * (
            1 + 1e-15
        )
    infinite, _ = wheel_limit_scale(np.array(wr), np.array(wl), np.inf)
    assert infinite == 1.0
