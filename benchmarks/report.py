"""Write ``docs/performance.md`` from the numbers of ``benchmarks/run.py``."""

from __future__ import annotations

from pathlib import Path
from typing import Any

#: The issue's targets.
POINT_GOAL = 3e9
UNICYCLE_GOAL = 1e8
PAPER_GOAL_MS = 1.0
BATCH_GOAL_S = 2.0
MEMORY_GOAL = 2.0


def _e(x: float) -> str:
    return f"{x:.3g}"


def _verdict(value: float, goal: float, higher: bool) -> str:
    if value >= goal if higher else value <= goal:
        margin = value / goal if higher else goal / value
        return f"met ({margin:.2f}x the goal)"
    ratio = goal / value if higher else value / goal
    return f"**missed** by {ratio:.2f}x"


def _target(name: str, value: float, goal: float, higher: bool, unit: str) -> str:
    return f"| {name} | {_e(goal)} {unit} | {_e(value)} {unit} | {_verdict(value, goal, higher)} |"


def _machine(r: dict[str, Any]) -> list[str]:
    m, bw = r["machine"], r["bandwidth"]
    vec = (
        "AVX-512 present; the kernels ask LLVM for 512-bit vectors (`prefer-vector-width=512`)"
        if m.get("avx512")
        else "no AVX-512; the kernels use the CPU's widest vectors"
    )
    return [
        "## Machine",
        "",
        f"- CPU: {m['cpu']}, {m['cores']} cores; {m['platform']}",
        f"- caches: {m['cache']}; {vec}",
        f"- Python {m['python']}, numpy {m['numpy']}, numba {m['numba']}, "
        f"{m['threads']} numba threads ({m['threading_layer']} layer)",
        f"- memory bandwidth (256 MiB arrays): numpy copy {bw['copy']:.1f} GB/s, numpy triad "
        f"{bw['triad']:.1f} GB/s (one thread), compiled triad on 2 threads "
        f"{bw['triad_2t']:.1f} GB/s",
        f"- load average while running: {', '.join(f'{x:.2f}' for x in m['load_average'])} "
        "(the machine is shared; 2-thread figures suffer most when it is busy)",
        "",
    ]


def _fleets(r: dict[str, Any], row: Any, big: int) -> list[str]:
    lines = [
        "## Fleets: robot-steps per second",
        "",
        "| robot | n | compiled, 1 thread | compiled, 2 threads | plain numpy "
        "| step (2 threads) | numpy step |",
        "|---|---:|---:|---:|---:|---:|---:|",
    ]
    for f in r["fleets"]:
        lines.append(
            f"| {f['robot']} | {f['n']:,} | {_e(f['compiled_1t'])} | {_e(f['compiled_2t'])} | "
            f"{_e(f['numpy'])} | {f['step_us_2t']:.3g} µs | {f['numpy_step_us']:.3g} µs |"
        )
    p3, u3 = row("point", 3), row("unicycle", 3)
    lines += [
        "",
        "Point robots (ideal sensing, gamma1 or no feed-forward) take the fused tile "
        "(`sim/compiled/kernels/point.py`): one pass per cache block and sample. "
        "Unicycles take the general tile (`sim/compiled/kernels/chain.py`). "
        "The per-step overhead of the compiled engine "
        f"is the step time at n = 3 ({p3['step_us_1t'] * 1e3:.0f} ns for point robots, "
        f"{u3['step_us_1t'] * 1e3:.0f} ns for unicycles, one thread), against "
        f"{p3['numpy_step_us']:.1f} µs and {u3['numpy_step_us']:.1f} µs for numpy.",
        "",
        "With the default distance checks (every 1000 samples plus the first and last, an exact "
        "O(n) hashed grid, single-threaded) the largest fleets run at "
        f"{_e(row('point', big)['compiled_2t_with_distance'])} (points) and "
        f"{_e(row('unicycle', big)['compiled_2t_with_distance'])} (unicycles) robot-steps/s over "
        "these short runs: a check costs about as much as a few hundred samples, so it is "
        "amortised only over long runs (`distance_every` sets the cadence, 0 turns it off).",
        "",
        "![throughput](figures/performance.png)",
        "",
    ]
    return lines


def _point_breakdown(r: dict[str, Any], row: Any, big: int) -> list[str]:
    pt = row("point", big)
    mid = row("point", 10**4)
    bw = r["bandwidth"]
    rate = pt["compiled_2t"]
    tile = pt["tile_2t"]
    blocked = 32 / tile  # x, y read and written once per tile
    ns1 = 1e9 / mid["compiled_1t"]
    per_core = rate / 2
    unblocked = bw["triad_2t"] * 1e9 / 32
    return [
        "### Where the point-robot time goes",
        "",
        "- One robot-sample is ``e = z_i - (z_(i+1) + c)``, ``||e||^2`` into the sample's sum, "
        "``z_i += dt (-k e + ff)``: 16 vector operations per 8 robots with AVX-512, 4 loads and "
        "2 stores, in one loop over a cache block of 2048 robots (32 KiB of state, in L1).",
        f"- One thread, n = {mid['n']:,} (cache resident): {_e(mid['compiled_1t'])} robot-steps/s, "
        f"{ns1:.2f} ns per robot-step; n = {big:,}: {_e(pt['compiled_1t'])}. Two threads at "
        f"n = {big:,}: {_e(rate)}, i.e. {_e(per_core)} per core.",
        f"- Memory: without temporal blocking every robot-step would stream its state "
        f"(16 B read, 16 B written): at the measured {bw['triad_2t']:.1f} GB/s that caps the "
        f"engine at {_e(unblocked)} robot-steps/s, {POINT_GOAL / unblocked:.0f}x below the goal. "
        f"With blocking, a block advances a tile of {tile} samples while it sits in cache, "
        f"so a robot-step moves {blocked:.2f} B: {rate * blocked / 1e9:.2f} GB/s at the "
        "measured rate, far within the machine's bandwidth.",
        "- Two threads: the chain's two halves run side by side. Robot i at sample k + 1 "
        "depends only on robot i + 1 at sample k, so the lower half recomputes the "
        f"{tile} robots above it from their positions at the tile's start and then knows its "
        f"parent for the whole tile: {tile}^2 extra robot-steps per tile, "
        f"{100 * tile / (big / 2):.2f}% of the half's work, and no pipeline to fill and "
        "drain (the general tile, which also serves gamma2's in-sample recurrence, keeps the "
        "pipeline). The rest of the gap to twice the 1-thread rate is what the two cores "
        "share (L3, memory, the clock) and, on this machine, other jobs: with one on a core "
        "the 2-thread rate falls towards the 1-thread one.",
        "- What it took: the loops index views of the block from 0, so LLVM sees non-negative "
        "indices (numba wraps negative ones, which had kept the old kernel's state loops "
        "scalar); the state update and the error sum in one pass, only the sum "
        "reassociated; each robot's ||e_i||^2 kept on output rows for the steady-state "
        "amplitude (an integer max over the bit patterns, which vectorises); 512-bit vectors; "
        "the halves side by side instead of a pipeline.",
        "",
    ]


def write_report(r: dict[str, Any], path: Path) -> None:
    fleets = r["fleets"]
    paper = r["paper"]
    big = max(f["n"] for f in fleets)

    def row(robot: str, n: int) -> dict[str, Any]:
        return next(f for f in fleets if f["robot"] == robot and f["n"] == n)

    uni, pt = row("unicycle", big), row("point", big)
    mem_ratio = max(mm["peak_extra_bytes"] / mm["state_bytes"] for mm in r["memory"])
    lines = [
        "# Performance",
        "",
        "Written by `python benchmarks/run.py" + (" --quick" if r["quick"] else "") + "` "
        "(the numbers below are from that run; rerun it to refresh this page). "
        "Workload: the paper's open chain, gamma1 with exact velocities, ideal sensing, "
        "dt = 8 ms, circle path; the compiled engine runs metrics-only (`per_robot=False`), "
        "so a run stores no trajectory. Plain numpy is the same loop vectorised over robots "
        "(`benchmarks/numpy_reference.py`), measured in the same run. Each compiled figure is "
        "the best of 5 runs (9 for the largest fleets, 5 for the batch): the machine is shared, "
        "and interference only ever slows a run down.",
        "",
        *_machine(r),
        *_fleets(r, row, big),
        "## The paper's scenario",
        "",
        f"- one run (n = 3, 5000 samples, gamma1 with approximate velocities): "
        f"{paper['paper_ms']:.3f} ms engine time (median of 20; best {paper['paper_best_ms']:.3f} "
        "ms)",
        f"- a batch of {paper['batch']:,} variants (random initial positions, tau log-spaced "
        f"0.005-0.5, per-robot metrics on): {paper['batch_s']:.2f} s on 2 threads "
        f"({paper['batch_1t_s']:.2f} s on one), {_e(paper['batch_scenario_steps_per_s'])} "
        f"scenario-steps/s, with the members in the vector lanes "
        f"(`sim/compiled/kernels/members.py`, "
        f"lanes: {paper['batch_lanes']}): "
        f"{2e9 * paper['batch_s'] / (paper['batch'] * 5001):.0f} ns per member and sample per "
        f"thread; plain numpy batched over {paper['numpy_batch']:,} variants: "
        f"{_e(paper['numpy_scenario_steps_per_s'])} scenario-steps/s",
        "",
        "## Memory of a metrics-only run",
        "",
        "| robot | n | engine peak beyond the inputs | state arrays (poses + gamma2 filters) "
        "| ratio |",
        "|---|---:|---:|---:|---:|",
    ]
    for mm in r["memory"]:
        ratio = mm["peak_extra_bytes"] / mm["state_bytes"]
        lines.append(
            f"| {mm['robot']} | {mm['n']:,} | {mm['peak_extra_bytes'] / 2**20:.1f} MiB | "
            f"{mm['state_bytes'] / 2**20:.1f} MiB | {ratio:.2f} |"
        )
    lines += [
        "",
        "## Targets",
        "",
        "| target | goal | measured | |",
        "|---|---:|---:|---|",
        _target(
            f"unicycles, n = {big:,}, 2 threads",
            uni["compiled_2t"],
            UNICYCLE_GOAL,
            True,
            "robot-steps/s",
        ),
        _target(
            f"point robots, n = {big:,}, 2 threads",
            pt["compiled_2t"],
            POINT_GOAL,
            True,
            "robot-steps/s",
        ),
        _target("paper scenario, 5000 samples", paper["paper_ms"], PAPER_GOAL_MS, False, "ms"),
        _target(
            f"batch of {paper['batch']:,} paper scenarios",
            paper["batch_s"],
            BATCH_GOAL_S,
            False,
            "s",
        ),
        _target("metrics-only memory / state arrays", mem_ratio, MEMORY_GOAL, False, "x"),
        "",
        *_point_breakdown(r, row, big),
        *_batch_notes(r),
        *COLD_START,
        *_peers(r),
    ]
    path.write_text("\n".join(lines), encoding="utf-8")


def _batch_notes(r: dict[str, Any]) -> list[str]:
    paper = r["paper"]
    return [
        "### The batch of paper scenarios",
        "",
        "The paper's chain has 3 robots, the batch 10^4 members: the robot-lane kernels ran a "
        "dozen loops over 3 robots per member and sample (about 100 ns per member-sample in "
        "all), too short to vectorise. The member-lane kernel stores the states transposed, "
        f"``(n, B)``, and runs every loop over a unit of {paper['batch_block']} members (the "
        "path filter, measuring, the law from the leader down, the errors, per-robot metrics, "
        "the 3 pair distances, the step, the trapezoid of e_tilde), so each loop is a long "
        "vector loop. It is chosen for chains of "
        "up to 16 robots in batches of at least 8 members when no records are kept; "
        f"this run: {paper['batch_s']:.2f} s for {paper['batch']:,} x 5001 member-samples.",
        "",
    ]


#: Measured by hand, not by this run (docs/performance.md keeps it when regenerated).
COLD_START = [
    "## Cold start",
    "",
    (
        "The compiled engine's kernels are compiled by numba on first use and kept in numba's"
        " on-disk cache (beside `sim/compiled/kernels/`, or a temporary folder for a "
        "read-only install; `sim/compiled/cache.py`). Measured by hand on the shared 2-core "
        "development machine (2026-12-17, other jobs running; not by `benchmarks/run.py`), "
        "`formtrack run fleet-million-unicycles --metrics-only --out DIR`, whole process:"
    ),
    "",
    (
        "- empty cache (`rm -rf src/formtrack/sim/compiled/kernels/__pycache__`): 87.8 s and "
        "79.1 s (two tries); warm cache: 24.5 s and 17.7 s. So the first run spends about 60 "
        "s compiling (the issue measured 29.5 s cold against 1.45 s warm for a 1000-unicycle "
        "run on a quiet machine);"
    ),
    (
        "- `formtrack warmup` with an empty cache: 73.2 s (it compiles all 17 kernel "
        "specialisations: 41.8 s for the first chain, which compiles the robot-lane kernels, "
        "5.9 s for the pipeline, 22.5 s for the member lanes, the rest loaded); the run after"
        " it: 17.9 s."
    ),
    "",
    (
        "When a compiled run finds no kernel in the cache, the CLI prints one line on stderr "
        "before it compiles, `compiling the fast engine once (about 60 s); later runs start "
        "at once` (the 60 is `COLD_COMPILE_S` in `sim/compiled/warmup.py`, from the "
        "measurement above; `--quiet` prints nothing). The check looks for numba's index "
        "files of the kernel modules in the cache folder: a cache holding some kernels but "
        "not the ones a run needs says nothing (it errs on silence), and a warm run never "
        "says it. The Python API logs the same line at INFO on the `formtrack.compile` "
        "logger. `formtrack warmup` (or `python -m formtrack.sim.compiled --warmup`) compiles"
        " everything ahead of time, one line per step and `compiled N kernels in S s into "
        "CACHE`; the test suite's background job runs the same list (`warmup_steps`)."
    ),
    "",
]


def _peers(r: dict[str, Any]) -> list[str]:
    p = r["peers"]
    steps = p["rows"][0]["steps"] if p.get("rows") else 0
    lines = [
        "## Peers",
        "",
        "The same closed loop on IR-SIM (`ir-sim`), VMAS (`vmas`, on torch) and the Robotarium "
        "simulator (`robotarium-python-simulator`), each with its own robot model and step "
        "function (`benchmarks/peers.py`; `pip install 'formtrack[bench]'`, a peer that is not "
        "installed is skipped). Workload: unicycles in the paper's chain, the controlled "
        f"point {p['chain']['l']} m ahead of the axle, offsets {tuple(p['chain']['c'])} m, "
        f"gamma1 with exact velocities (k = {p['chain']['k']}), a circle of radius "
        f"{p['chain']['radius']} m at {p['chain']['omega']} rad/s, dt = {p['chain']['dt']} s "
        f"(the Robotarium's), {steps} samples. The law is the same numpy expression for every "
        "peer, so the peer figures include it (a few µs per step). *final ‖e‖* is the chain's "
        "error at the last sample, a check that every simulator ran the same closed loop: "
        "while the chain converges the values agree to 4 digits; once it has converged "
        "(the 3-robot chains) they show the one real difference, the integration over a hold "
        "period: the peers take one Euler step (all three agree with each other), formtrack "
        "the exact arc of the unicycle, whose steady error is smaller.",
        "",
    ]
    found = ", ".join(
        f"{k} {'installed' if v else 'not installed'}" for k, v in p["installed"].items()
    )
    lines += [f"This run found: {found}.", ""]
    rows = p.get("rows", [])
    if rows:
        lines += [
            "| workload | simulator | robot-steps/s | formtrack compiled is | final ‖e‖ (m) |",
            "|---|---|---:|---:|---:|",
        ]
        ref = {
            x["workload"]: x["robot_steps_per_s"]
            for x in rows
            if x["simulator"] == "formtrack compiled"
        }
        for x in rows:
            speedup = ref[x["workload"]] / x["robot_steps_per_s"]
            rel = "" if x["simulator"] == "formtrack compiled" else f"{speedup:,.0f}x faster"
            lines.append(
                f"| {x['workload']} | {x['simulator']} | {_e(x['robot_steps_per_s'])} | {rel} | "
                f"{x['final_error']:.5f} |"
            )
        lines.append("")
    lines += ["What each peer's step does beyond formtrack's:", ""]
    lines += [f"- {k}: {v}." for k, v in p["differences"].items()]
    lines += [
        "- formtrack compiled: metrics on the fly (e_tilde, amplitudes, RMS) and, for these "
        "small fleets, the exact smallest inter-robot distance at every sample; the reference "
        "engine additionally records the full trajectory.",
        "",
    ]
    return lines
