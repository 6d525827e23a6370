"""The compiled, batched sampled-data engine: many scenarios, or one very large fleet, at once.

:func:`simulate_batch` runs ``B`` variants of one chain (same n, robot model, law and horizon;
gains, filter constants, offsets, initial states, paths, robot geometry and the sensor grid may
differ per member) through the numba kernels of :mod:`formtrack.sim.compiled.kernels`. Its
laws, filters and kinematics are the reference engine's
(:func:`formtrack.sim.sampled.simulate_sampled`), to rounding; what differs is how the work is
laid out:

* states live in ``(B, n)`` arrays per coordinate, updated in place, cache block by cache block
  over tiles of samples (temporal blocking), in parallel over members or over chunks of one
  long chain (a pipeline, or side by side; see :mod:`formtrack.sim.compiled.kernels`); many short
  chains (up to ``members_max_n`` robots, at least ``members_min_b`` members, no records)
  instead put the members in the vector lanes, states ``(n, B)``
  (:mod:`formtrack.sim.compiled.lanes`); the sizes of all of these are one :class:`Tuning`
  value;
* the metrics (e_tilde, delta_tilde, the steady-state amplitude, ...) are accumulated on the
  fly, so a run needs no stored trajectory; records are kept only when asked for, on the
  output grid (``output_every``).

Scope: ideal sensing or a quantising sensor, no noise, latency, dropped frames, communication
delay or avoidance (those stay with the reference engine), and the paper's open chain.

The smallest inter-robot distance is checked at every sample, as the reference engine does,
for fleets of up to ``Tuning.block`` robots (pair by pair up to ``Tuning.pairs_max_n``, else
with an exact O(n) hashed-grid search); for larger fleets every ``distance_every`` samples
(default ``Tuning.sparse_distance_every``) and at the last sample.
"""

from __future__ import annotations

import importlib.util
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from typing import Any

import numpy as np
import numpy.typing as npt

from formtrack._types import FloatArray, Trajectory
from formtrack.errors import FormtrackError
from formtrack.laws import Law
from formtrack.metrics import STEADY_STATE_FROM  # the steady-state window's one home
from formtrack.models import PointModel, RobotModel, UnicycleModel
from formtrack.paths import Path
from formtrack.scenario import Scenario
from formtrack.sim.compiled import lanes
from formtrack.sim.compiled import slots as ks
from formtrack.sim.compiled.batch import BatchResult as BatchResult  # re-exported: part of this API
from formtrack.sim.compiled.batch import check_laws, check_models, offsets_array, per_member
from formtrack.sim.compiled.cache import prepare_cache
from formtrack.sim.compiled.tuning import DEFAULT_TUNING, Tuning
from formtrack.sim.compiled.warmup import announce_compile
from formtrack.sim.finite import check_batch

_LAW_CODES = {"gamma1": 0, "gamma2": 1, "none": 2}

NUMBA_HINT = (
    "the compiled engine needs numba: pip install 'formtrack[fast]' "
    "(or set simulation.engine to 'reference')"
)


def available() -> bool:
    """True when numba is importable (the compiled engine can run)."""
    return importlib.util.find_spec("numba") is not None


def _kernels() -> Any:
    """The kernels package, imported on first use, after numba's cache is made ready (and,
    when that cache holds no kernel yet, :data:`~formtrack.sim.compiled.warmup.COMPILE_NOTICE`
    logged on the ``formtrack.compile`` logger, once per process)."""
    try:
        announce_compile(prepare_cache())
        from formtrack.sim.compiled import kernels
    except ImportError as exc:
        raise FormtrackError(NUMBA_HINT) from exc
    return kernels


@contextmanager
def _numba_threads(count: int) -> Iterator[None]:
    """numba's thread count set to ``count`` for one run, and restored after it."""
    import numba

    previous = numba.get_num_threads()
    numba.set_num_threads(count)
    try:
        yield
    finally:
        numba.set_num_threads(previous)


def late_row_index(steps: int, output_every: int, dt: float) -> int:
    """First sample index on the output grid with t >= 0.75 t_f, as :mod:`formtrack.metrics`."""
    rows = np.arange(0, steps + 1, output_every)
    t = rows.astype(np.float64) * dt
    t_f = float(t[-1] - t[0])
    late = np.flatnonzero(t >= t[0] + STEADY_STATE_FROM * t_f)
    return int(rows[late[0]])


def _pack_options(
    law: Law,
    model: RobotModel,
    law_list: Sequence[Law],
    model_list: Sequence[RobotModel],
    quant: FloatArray,
    *,
    record: bool,
    pairs: int,
    per_robot: bool,
    fused: bool,
) -> tuple[FloatArray, npt.NDArray[np.int64]]:
    """The kernels' per-member parameters ``PAR (B, N_PARAMS)`` and shared flags ``FL``
    (slots in :mod:`formtrack.sim.compiled.slots`); ``law`` and ``model`` are what the
    members share (:func:`check_laws`, :func:`check_models`)."""
    approx = law.approximate
    unicycle = isinstance(model, UnicycleModel)
    sensor = bool(np.any(quant > 0))
    PAR = np.zeros((len(law_list), ks.N_PARAMS))
    for b, (lw, md) in enumerate(zip(law_list, model_list, strict=True)):
        PAR[b, ks.P_K], PAR[b, ks.P_KM] = lw.k, lw.km
        PAR[b, ks.P_TAU] = float(lw.tau) if approx and lw.tau is not None else 0.0
        if isinstance(md, UnicycleModel):
            PAR[b, ks.P_L], PAR[b, ks.P_AXLE] = md.l, md.axle_length
            PAR[b, ks.P_R] = md.wheel_radius
            PAR[b, ks.P_LIM] = np.inf if md.max_wheel_speed is None else md.max_wheel_speed
            PAR[b, ks.P_WQ] = 1e-3  # models.quantize_wheels: the Create's 1 mm/s
    PAR[:, ks.P_SQ] = quant
    sat_on = isinstance(model, UnicycleModel) and model.max_wheel_speed is not None
    wq_on = isinstance(model, UnicycleModel) and model.quantize
    FL = np.zeros(ks.N_FLAGS, dtype=np.int64)
    FL[ks.F_MODEL], FL[ks.F_LAW], FL[ks.F_APPROX] = int(unicycle), _LAW_CODES[law.name], int(approx)
    FL[ks.F_INIT] = int(law.filter_init == "measured")
    FL[ks.F_SAT], FL[ks.F_WQ], FL[ks.F_SQ], FL[ks.F_ACT] = sat_on, wq_on, sensor, sat_on or wq_on
    FL[ks.F_REC], FL[ks.F_PAIRS], FL[ks.F_PER_ROBOT] = record, pairs, per_robot
    FL[ks.F_FUSED] = fused
    return PAR, FL


def simulate_batch(
    offsets: npt.ArrayLike,
    paths: Path | Sequence[Path],
    laws: Law | Sequence[Law],
    initial: npt.ArrayLike,
    t_final: float,
    dt: float,
    models: RobotModel | Sequence[RobotModel] | None = None,
    quantization: float | Sequence[float] = 0.0,
    output_every: int = 1,
    record: bool = False,
    per_robot: bool | None = None,
    distance_every: int | None = None,
    threads: int | None = None,
    progress: Callable[[float], None] | None = None,
    *,
    tuning: Tuning = DEFAULT_TUNING,
) -> BatchResult:
    """Run B variants of one chain with the compiled sampled-data engine.

    Parameters
    ----------
    offsets : (2,), (n - 1, 2) or (B, n - 1, 2)
        c_21, c_32, ...: the position of R_i relative to R_(i+1) (m); one pair is used for every
        link.
    paths : a :class:`~formtrack.paths.Path`, or one per member
    laws : a :class:`~formtrack.laws.Law`, or one per member (same name, velocities and
        filter_init; gains and tau may differ)
    initial : (n, d) or (B, n, d) initial states: positions, or ``[x, y, theta]`` (unicycles)
    t_final, dt : horizon and sampling period (s); ``t_final`` a whole number of periods
    models : robot model (default point robots), or one per member (same kind and actuator
        options; geometry and limits may differ)
    quantization : the sensor's position grid (m, 0 = ideal), or one per member
    output_every : output grid in samples (records and the metrics taken on rows)
    record : keep states, commands, errors and deltas on the output grid
    per_robot : keep per-robot amplitude and RMS (default True: O(n) memory, for every n)
    distance_every : samples between distance checks (default: every sample up to
        ``tuning.block`` robots, else ``tuning.sparse_distance_every``); 0 turns them off
    threads : numba threads for this run (default: numba's, i.e. the cores); numba's setting
        is restored afterwards
    progress : called with the simulated time after each window
    tuning : the work layout (cache blocks, tiles, pipeline, lanes; see :class:`Tuning`)

    Returns
    -------
    BatchResult
    """
    # Over 120 lines with its numpydoc docstring; the body (about 110) is the engine's front.
    kern = _kernels()
    import numba

    x0 = np.asarray(initial, dtype=np.float64)
    if x0.ndim == 2:
        x0 = x0[None]
    if x0.ndim != 3:
        raise ValueError(f"initial must be (n, d) or (B, n, d), got shape {x0.shape}")
    B, n, d = x0.shape
    law_list = per_member(laws, B, "laws")
    law = check_laws(law_list)
    model_list = per_member(PointModel() if models is None else models, B, "models")
    model = check_models(model_list)
    unicycle = isinstance(model, UnicycleModel)
    if d != (3 if unicycle else 2):
        raise ValueError(f"initial states must have {3 if unicycle else 2} columns, got {d}")
    path_list = per_member(paths, B, "paths")
    quant = np.asarray(per_member(quantization, B, "quantization"), dtype=np.float64)
    steps = round(t_final / dt)
    oe = int(output_every)
    if oe < 1 or steps % oe:
        raise ValueError(f"output_every must divide the {steps} samples, got {output_every}")
    per_robot = True if per_robot is None else per_robot
    dist_every = distance_every
    if dist_every is None:
        dist_every = 1 if n <= tuning.block else tuning.sparse_distance_every
    approx = law.approximate

    most = int(getattr(numba.config, "NUMBA_NUM_THREADS"))  # noqa: B009 (untyped config)
    nthreads = numba.get_num_threads() if threads is None else max(1, min(int(threads), most))
    P = 1
    if nthreads > B and n >= tuning.pipeline_min_n:
        P = nthreads
    # Members in the vector lanes for many short chains; else robots.
    members = P == 1 and not record and n <= tuning.members_max_n and tuning.members_min_b <= B
    # Distances inside the kernel at every sample when a member is one cache block.
    pairs = 0
    if P == 1 and n <= tuning.block and dist_every == 1:
        pairs = 1 if n <= tuning.pairs_max_n else 2
    sensor = bool(np.any(quant > 0))
    if sensor and not np.all(quant > 0):
        raise ValueError("quantization must be > 0 for every member or for none")
    # One fused pass per sample for ideal point robots without gamma2 (kernels.point).
    # (Distances inside the kernel stay with the general tile: they are for short chains,
    # whose samples the general tile runs as fast.)
    fused = not unicycle and not sensor and law.name != "gamma2" and not pairs

    PAR, FL = _pack_options(
        law, model, law_list, model_list, quant, record=record, pairs=pairs,
        per_robot=per_robot, fused=fused,
    )  # fmt: skip
    if members:
        block = max(8, tuning.members_unit_robots // n // 8 * 8)
    else:
        block = tuning.point_block if fused else tuning.block
    pk = lanes.Packed(
        x0=x0,
        OFF=offsets_array(offsets, B, n),
        PAR=PAR,
        FL=FL,
        paths=path_list,
        dt=float(dt),
        steps=steps,
        oe=oe,
        late=late_row_index(steps, oe, dt),
        dist_every=dist_every,
        pairs=pairs,
        block=block,
        tuning=tuning,
    )

    with _numba_threads(nthreads):
        if members:
            out = lanes.run_member_lanes(kern, pk, per_robot, progress)
        else:
            out = lanes.run_robot_lanes(kern, pk, P, record, per_robot, progress)

    t_rows = np.arange(0, steps + 1, oe).astype(np.float64) * dt
    t_f = float(t_rows[-1] - t_rows[0])
    MIND = out.mind
    if n < 2:
        MIND[:] = np.inf
    elif dist_every == 0:
        MIND[:] = np.nan
    ACC = out.ACC
    final = np.stack([out.X, out.Y, out.TH] if out.TH is not None else [out.X, out.Y], axis=-1)
    RS, RC, RE, RD = out.records if out.records is not None else (None, None, None, None)
    return BatchResult(
        t_final=float(t_rows[-1]),
        n_robots=n,
        e_tilde=ACC[:, ks.A_EINT] / t_f,
        delta_tilde=ACC[:, ks.A_DINT] / t_f if approx else None,
        final_error_norm=ACC[:, ks.A_EFINAL].copy(),
        max_error_norm=ACC[:, ks.A_EMAX].copy(),
        steady_state_amplitude_max=out.amax,
        steady_state_amplitude=out.AMP,
        rms_error=np.sqrt(out.RMS / t_f) if out.RMS is not None else None,
        min_inter_robot_distance=MIND,
        saturated_steps=ACC[:, ks.A_SAT].astype(np.int64),
        final_states=final,
        times=t_rows if record else None,
        states=RS,
        commands=RC,
        errors=RE,
        deltas=RD if approx else None,
        metadata={
            "engine": "compiled",
            "law": law.label,
            "dt": float(dt),
            "threads": nthreads,
            **out.facts,
            "min_distance_every": dist_every,
        },
    )


def member_trajectory(
    result: BatchResult, b: int, path: Path, model: RobotModel, *, delta_nan: bool = True
) -> Trajectory:
    """Member ``b`` of a recorded batch as the reference engine's :class:`Trajectory`."""
    if result.times is None or result.states is None or result.commands is None:
        raise ValueError("member_trajectory needs a batch run with record=True")
    if result.errors is None:
        raise ValueError("member_trajectory needs recorded errors")
    t = result.times
    m, dm, _ = path.jet(t)
    states = result.states[:, b]
    commands = result.commands[:, b]
    integrals = {"e_norm": float(result.e_tilde[b] * (t[-1] - t[0]))}
    deltas = None
    if result.delta_tilde is not None and result.deltas is not None:
        integrals["delta_norm"] = float(result.delta_tilde[b] * (t[-1] - t[0]))
        deltas = result.deltas[:, b]
    extras: dict[str, FloatArray] = {}
    if isinstance(model, UnicycleModel):
        extras["wheels"] = model.wheels(commands)
    dist = float(result.min_inter_robot_distance[b])
    return Trajectory(
        t=t,
        reference=m,
        reference_velocity=dm,
        states=states,
        outputs=model.outputs(states),
        commands=commands,
        errors=result.errors[:, b],
        deltas=deltas,
        integrals=integrals,
        extras=extras,
        metadata={
            **result.metadata,
            "min_inter_robot_distance": dist,
            "saturated_steps": int(result.saturated_steps[b]),
            "dropped_frames": 0,
            "integration": "trapezoid over every sample",
        },
    )


def scenario_limits(s: Scenario) -> str | None:
    """Why the compiled engine cannot run scenario ``s``, or None when it can."""
    if s.simulation.mode != "sampled":
        return f"simulation.mode is '{s.simulation.mode}' (the compiled engine is sampled-data)"
    for key in ("noise_std", "heading_noise_std", "latency_steps", "drop_rate", "comm_delay_steps"):
        if getattr(s.sensing, key) != 0:
            return f"sensing.{key} is not 0 (the compiled engine senses ideally or quantised)"
    if s.safety.avoidance_radius != 0:
        return "safety.avoidance_radius is not 0 (the compiled engine has no avoidance)"
    if s.is_tree:
        return "formation.parents gives a tree (the compiled engine runs chains)"
    return None


def batch_key(s: Scenario) -> tuple[Any, ...]:
    """Scenarios with equal keys can share one :func:`simulate_batch` call."""
    model = s.build_model()
    actuators = (
        (model.max_wheel_speed is None, model.quantize) if isinstance(model, UnicycleModel) else ()
    )
    c, sim = s.control, s.simulation
    return (
        type(model).__name__,
        actuators,
        c.law,
        c.velocities,
        c.filter_init,
        s.n_robots,
        round(sim.t_final / sim.dt),
        sim.dt,
        round(s.output_dt / sim.dt),
        s.sensing.quantization > 0,
    )


def simulate_scenarios(
    scenarios: Sequence[Scenario],
    *,
    record: bool = False,
    per_robot: bool | None = None,
    threads: int | None = None,
    progress: Callable[[float], None] | None = None,
    tuning: Tuning = DEFAULT_TUNING,
) -> BatchResult:
    """Run scenarios that share a :func:`batch_key` as one batch (``tuning``: the work layout,
    as :func:`simulate_batch`).

    Raises
    ------
    FormtrackError
        When a scenario is outside the compiled engine's scope, or the keys differ.
    """
    first = scenarios[0]
    key = batch_key(first)
    for s in scenarios:
        reason = scenario_limits(s)
        if reason is not None:
            name = s.name or "scenario"
            raise FormtrackError(f"{name}: the compiled engine cannot run it: {reason}")
        if batch_key(s) != key:
            raise FormtrackError("simulate_scenarios: the scenarios differ in structure")
    offsets = [s.formation_offsets() for s in scenarios]
    same = all(o.shape == offsets[0].shape and np.array_equal(o, offsets[0]) for o in offsets)
    links = (first.n_robots - 1, 2)
    shared = offsets[0] if same else np.stack([np.broadcast_to(o, links) for o in offsets])
    initial = [s.initial_states() for s in scenarios]
    sim = first.simulation
    result = simulate_batch(
        shared,
        _shared_paths(scenarios),
        [s.build_law() for s in scenarios],
        initial[0][None] if len(initial) == 1 else np.stack(initial),
        sim.t_final,
        sim.dt,
        models=[s.build_model() for s in scenarios],
        quantization=[s.sensing.quantization for s in scenarios],
        output_every=round(first.output_dt / sim.dt),
        record=record,
        per_robot=per_robot,
        threads=threads,
        progress=progress,
        tuning=tuning,
    )
    check_batch(result, scenarios)  # NaN or inf states: one line naming time, robot, cause
    return result


def _shared_paths(scenarios: Sequence[Scenario]) -> list[Path]:
    # One object per distinct path spec, so the engine evaluates each path once per window.
    built: dict[str, Path] = {}
    return [built.setdefault(s.path.model_dump_json(), s.build_path()) for s in scenarios]
