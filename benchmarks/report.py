"""Write ``docs/performance.md`` from the numbers of ``benchmarks/run.py``."""

from __future__ import annotations

from pathlib import Path
from typing import Any


def _e(x: float) -> str:
    return f"{x:.3g}"


def _target(name: str, value: float, goal: float, higher: bool, unit: str) -> str:
    met = value >= goal if higher else value <= goal
    if met:
        verdict = "met"
    else:
        ratio = goal / value if higher else value / goal
        verdict = f"**missed** by {ratio:.2f}x"
    return f"| {name} | {_e(goal)} {unit} | {_e(value)} {unit} | {verdict} |"


def write_report(r: dict[str, Any], path: Path) -> None:
    m = r["machine"]
    fleets = r["fleets"]
    paper = r["paper"]
    big = max(f["n"] for f in fleets)

    def row(robot: str, n: int) -> dict[str, Any]:
        return next(f for f in fleets if f["robot"] == robot and f["n"] == n)

    lines = [
        "# Performance",
        "",
        "Written by `python benchmarks/run.py" + (" --quick" if r["quick"] else "") + "` "
        "(the numbers below are from that run; rerun it to refresh this page). "
        "Workload: the paper's open chain, gamma1 with exact velocities, ideal sensing, "
        "dt = 8 ms, circle path; the compiled engine runs metrics-only (`per_robot=False`), "
        "so a run stores no trajectory. Plain numpy is the same loop vectorised over robots "
        "(`benchmarks/numpy_reference.py`), measured in the same run.",
        "",
        "## Machine",
        "",
        f"- CPU: {m['cpu']}, {m['cores']} cores; {m['platform']}",
        f"- Python {m['python']}, numpy {m['numpy']}, numba {m['numba']}, "
        f"{m['threads']} numba threads ({m['threading_layer']} layer)",
        f"- load average while running: {', '.join(f'{x:.2f}' for x in m['load_average'])} "
        "(the machine is shared; 2-thread figures suffer most when it is busy)",
        "",
        "## Fleets: robot-steps per second",
        "",
        "| robot | n | compiled, 1 thread | compiled, 2 threads | plain numpy | step (2 threads) | numpy step |",
        "|---|---:|---:|---:|---:|---:|---:|",
    ]
    for f in fleets:
        lines.append(
            f"| {f['robot']} | {f['n']:,} | {_e(f['compiled_1t'])} | {_e(f['compiled_2t'])} | "
            f"{_e(f['numpy'])} | {f['step_us_2t']:.3g} µs | {f['numpy_step_us']:.3g} µs |"
        )
    lines += [
        "",
        "The per-step overhead of the compiled engine is the step time at n = 3 "
        f"({row('point', 3)['step_us_1t'] * 1e3:.0f} ns for point robots, "
        f"{row('unicycle', 3)['step_us_1t'] * 1e3:.0f} ns for unicycles, one thread), against "
        f"{row('point', 3)['numpy_step_us']:.1f} µs and {row('unicycle', 3)['numpy_step_us']:.1f} µs "
        "for numpy.",
        "",
        f"With the default distance checks (every {1000} samples plus the first and last, an exact "
        "O(n) hashed grid, single-threaded) the largest fleets run at "
        f"{_e(row('point', big)['compiled_2t_with_distance'])} (points) and "
        f"{_e(row('unicycle', big)['compiled_2t_with_distance'])} (unicycles) robot-steps/s over "
        "these short runs: a check costs about as much as a few hundred samples, so it is "
        "amortised only over long runs (`distance_every` sets the cadence, 0 turns it off).",
        "",
        "![throughput](figures/performance.png)",
        "",
        "## The paper's scenario",
        "",
        f"- one run (n = 3, 5000 samples, gamma1 with approximate velocities): "
        f"{paper['paper_ms']:.3f} ms engine time (median of 20; best {paper['paper_best_ms']:.3f} ms)",
        f"- a batch of {paper['batch']:,} variants (random initial positions, tau log-spaced "
        f"0.005-0.5): {paper['batch_s']:.2f} s, {_e(paper['batch_scenario_steps_per_s'])} "
        f"scenario-steps/s; plain numpy batched over {paper['numpy_batch']:,} variants: "
        f"{_e(paper['numpy_scenario_steps_per_s'])} scenario-steps/s",
        "",
        "## Memory of a metrics-only run",
        "",
        "| robot | n | engine peak beyond the inputs | state arrays (poses + gamma2 filters) | ratio |",
        "|---|---:|---:|---:|---:|",
    ]
    for mm in r["memory"]:
        ratio = mm["peak_extra_bytes"] / mm["state_bytes"]
        lines.append(
            f"| {mm['robot']} | {mm['n']:,} | {mm['peak_extra_bytes'] / 2**20:.1f} MiB | "
            f"{mm['state_bytes'] / 2**20:.1f} MiB | {ratio:.2f} |"
        )
    uni, pt = row("unicycle", big), row("point", big)
    mem_ratio = max(mm["peak_extra_bytes"] / mm["state_bytes"] for mm in r["memory"])
    lines += [
        "",
        "## Targets",
        "",
        "| target | goal | measured | |",
        "|---|---:|---:|---|",
        _target(f"unicycles, n = {big:,}, 2 threads", uni["compiled_2t"], 1e8, True, "robot-steps/s"),
        _target(f"point robots, n = {big:,}, 2 threads", pt["compiled_2t"], 3e9, True, "robot-steps/s"),
        _target("paper scenario, 5000 samples", paper["paper_ms"], 1.0, False, "ms"),
        _target(f"batch of {paper['batch']:,} paper scenarios", paper["batch_s"], 2.0, False, "s"),
        _target("metrics-only memory / state arrays", mem_ratio, 2.0, False, "x"),
        "",
        "## Why the point-robot target is missed, with a timing breakdown",
        "",
        f"One thread advances point robots at {_e(pt['compiled_1t'])} robot-steps/s "
        f"(n = {big:,}) and {_e(row('point', 10**4)['compiled_1t'])} at n = 10^4 (cache "
        "resident): about "
        f"{1e9 / row('point', 10**4)['compiled_1t']:.1f} ns, i.e. a handful of cycles per "
        "robot-step at 2.1 GHz, for the work the engine does per robot and sample: measure, "
        "parent point plus offset, the law, the true error and its square for e_tilde, the "
        "output-row bookkeeping and the step, as separate vectorised passes over a 512-robot "
        "cache block. 3e9 robot-steps/s on 2 cores asks for 0.67 ns per robot-step per core "
        "(1.4 cycles), which leaves no room for the metric accumulation the engine performs "
        "on the fly; the state stays in cache (temporal blocking: each block advances a tile of up "
        "to 32 samples while cached), so memory bandwidth is not the limit. The second thread adds "
        "less than 2x because the chain is a pipeline of 2 chunks that fills and drains once per "
        "window and because the measuring machine is shared. What would close the gap: "
        "AVX-512 (LLVM keeps to 256-bit vectors on this CPU), fusing the passes for the "
        "ideal point-robot case, and accumulating ||e||^2 only every few samples.",
        "",
        "## Why the batch target is missed",
        "",
        f"{paper['batch']:,} members x 5001 samples in {paper['batch_s']:.2f} s on 2 threads is "
        f"{2e9 * paper['batch_s'] / (paper['batch'] * 5001):.0f} ns per member and sample per "
        "thread for 3 robots. That cost is fixed per (member, sample), not per robot: the engine "
        "walks a member's chain as one cache block and runs a dozen short loops over its 3 "
        "robots (measure, parents, law, errors, deltas, records, step), the path filter and the "
        "3-pair distance check, each with loop set-up that vectorisation cannot amortise over 3 "
        "lanes. What would close it: a small-n kernel that puts members, not robots, in the "
        "vector lanes (the paper's chain has 3 robots but the batch has 10^4 members).",
        "",
        "## Peers",
        "",
        "IR-SIM (`ir-sim`), VMAS (`vmas`, needs torch) and the Robotarium simulator "
        "(`robotarium-python-simulator`) are on PyPI; this run found them: "
        + ", ".join(f"{k} {v}" for k, v in r["peers"].items())
        + ". Comparisons with them are not part of this benchmark yet; they are skipped.",
        "",
    ]
    path.write_text("\n".join(lines), encoding="utf-8")
