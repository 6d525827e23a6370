"""formtrack benchmarks: the compiled sampled-data engine against plain numpy, same run.

    python benchmarks/run.py            # full: n = 3, 100, 1e4, 1e6 and a 1e4-scenario batch
    python benchmarks/run.py --quick    # smaller fleets and fewer samples (a minute or so)

Writes ``docs/performance.md`` (tables, the machine, the targets met or missed) and
``docs/figures/performance.png``. Timing lives here, never in the test suite.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
sys.path.insert(0, str(HERE))

import numpy_reference as ref  # noqa: E402
import peers as peer_bench  # noqa: E402

from formtrack.laws import Law  # noqa: E402
from formtrack.models import PointModel, UnicycleModel  # noqa: E402
from formtrack.paths import Circle  # noqa: E402
from formtrack.sim.compiled import engine as compiled  # noqa: E402

PATH = Circle(np.array([3.0, 3.0]), 1.0, 0.2, 0.0)
DT = 0.008
C = np.array([-0.5, 0.1])
G1 = Law("gamma1", "exact", k=1.7, km=0.6)
PAPER = Law("gamma1", "approximate", k=1.0, km=1.0, tau=0.5)
PAPER_Z0 = np.array([[-1.0, 3.0], [2.0, 2.0], [2.0, 5.0]])
PAPER_C = np.array([[0.0, -4.0], [-3.0, 2.0]])


def machine() -> dict[str, Any]:
    cpu = "unknown"
    flags: list[str] = []
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name") and cpu == "unknown":
                cpu = line.split(":", 1)[1].strip()
            elif line.startswith("flags") and not flags:
                flags = line.split(":", 1)[1].split()
    except OSError:
        pass
    import numba

    return {
        "cpu": cpu,
        "avx512": "avx512f" in flags,
        "cache": _caches(),
        "cores": os.cpu_count(),
        "python": platform.python_version(),
        "numpy": np.__version__,
        "numba": numba.__version__,
        "threads": numba.get_num_threads(),
        "threading_layer": _threading_layer(),
        "platform": platform.platform(),
    }


def _caches() -> str:
    try:
        out = subprocess.run(["lscpu"], capture_output=True, text=True, check=True).stdout
    except (OSError, subprocess.CalledProcessError):
        return "unknown"
    keep = [
        ln.split(":", 1) for ln in out.splitlines() if ln.strip().startswith(("L1d", "L2", "L3"))
    ]
    return "; ".join(f"{k.strip()} {v.strip()}" for k, v in keep)


def bandwidth() -> dict[str, float]:
    """STREAM-like memory bandwidth (GB/s): numpy copy and triad on 256 MiB arrays (one
    thread), and a compiled two-thread triad on the same arrays."""
    import numba

    n = 2**25
    a = np.ones(n)
    b = np.ones(n)
    c = np.empty(n)
    copy = best(lambda: np.copyto(c, a), 5)
    triad = best(lambda: (np.multiply(b, 1.5, out=c), np.add(c, a, out=c)), 5)
    prange = numba.prange

    @numba.njit(parallel=True)
    def fn(a: np.ndarray, b: np.ndarray, c: np.ndarray, s: float) -> None:
        for i in prange(a.shape[0]):
            c[i] = a[i] + s * b[i]

    fn(a, b, c, 1.5)
    par = best(lambda: fn(a, b, c, 1.5), 5)
    out = {
        "copy": 2 * 8 * n / copy / 1e9,  # read a, write c
        "triad": 5 * 8 * n / triad / 1e9,  # two numpy passes: 3 + 2 arrays streamed
        "triad_2t": 3 * 8 * n / par / 1e9,
    }
    print(json.dumps({"bandwidth_GBps": out}))
    return out


def _threading_layer() -> str:
    import numba

    try:
        return str(numba.threading_layer())
    except ValueError:
        return "not initialised"


def chain(n: int, unicycle: bool) -> np.ndarray:
    x = np.zeros((n, 3 if unicycle else 2))
    x[:, 0] = 0.5 - 0.5 * np.arange(n)
    x[:, 1] = -0.1 * np.arange(n)
    return x


def best(fn: Any, repeat: int) -> float:
    times = []
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return min(times)


def engine_run(
    n: int, steps: int, unicycle: bool, threads: int, repeat: int, **kw: Any
) -> tuple[float, dict[str, Any]]:
    """Best engine time of ``repeat`` metrics-only runs, and the engine's facts."""
    model = UnicycleModel(0.15) if unicycle else PointModel()
    x0 = chain(n, unicycle)
    out = []
    meta: dict[str, Any] = {}
    for _ in range(repeat):
        r = compiled.simulate_batch(
            C, PATH, G1, x0, steps * DT, DT, models=model, per_robot=False, threads=threads, **kw
        )
        out.append(r.metadata["engine_seconds"])
        meta = r.metadata
    return min(out), meta


def engine_seconds(
    n: int, steps: int, unicycle: bool, threads: int, repeat: int, **kw: Any
) -> float:
    return engine_run(n, steps, unicycle, threads, repeat, **kw)[0]


def numpy_seconds(n: int, steps: int, unicycle: bool, repeat: int) -> float:
    def run() -> None:
        x = chain(n, unicycle)
        if unicycle:
            ref.unicycle_chain(x, C, PATH, 1.7, 0.6, 0.15, DT, steps)
        else:
            ref.point_chain(x, C, PATH, 1.7, 0.6, DT, steps)

    return best(run, repeat)


def fleet_table(quick: bool) -> list[dict[str, Any]]:
    sizes = [3, 100, 10**4, 10**5] if quick else [3, 100, 10**4, 10**6]
    work = 2e7 if quick else 2e8  # robot-steps per compiled measurement
    rows = []
    for unicycle in (False, True):
        for n in sizes:
            steps = int(min(20000, max(50, work / n / (4 if unicycle else 1))))
            np_steps = max(20, min(steps, int(4e6 / n)))
            row: dict[str, Any] = {"robot": "unicycle" if unicycle else "point", "n": n}
            for threads in (1, 2):
                # More repeats for the largest fleets (the targets): the machine is shared.
                repeat = 9 if n >= 10**5 else 5
                s, meta = engine_run(n, steps, unicycle, threads, repeat, distance_every=0)
                row[f"compiled_{threads}t"] = n * (steps + 1) / s
                row[f"step_us_{threads}t"] = 1e6 * s / (steps + 1)
                row[f"tile_{threads}t"] = meta["tile"]
                row[f"chunks_{threads}t"] = meta["chunks_per_member"]
            row["steps"] = steps
            row["fused"] = bool(meta.get("fused_point_tile", False))
            s_np = numpy_seconds(n, np_steps, unicycle, 2)
            row["numpy"] = n * (np_steps + 1) / s_np
            row["numpy_step_us"] = 1e6 * s_np / (np_steps + 1)
            if n >= 10**5:
                s = engine_seconds(n, steps, unicycle, 2, 1)
                row["compiled_2t_with_distance"] = n * (steps + 1) / s
            rows.append(row)
            print(json.dumps(row))
    return rows


def paper(quick: bool) -> dict[str, Any]:
    steps = 5000
    # once compiled: the first call of a process loads the kernels from the disk cache
    compiled.simulate_batch(PAPER_C, PATH, PAPER, PAPER_Z0, steps * DT, DT)
    one = []
    for _ in range(20):
        r = compiled.simulate_batch(PAPER_C, PATH, PAPER, PAPER_Z0, steps * DT, DT)
        one.append(r.metadata["engine_seconds"])
    B = 1000 if quick else 10**4
    rng = np.random.default_rng(0)
    z0 = PAPER_Z0[None] + rng.normal(0.0, 0.5, (B, 3, 2))
    laws = [Law("gamma1", "approximate", 1.0, 1.0, float(t)) for t in np.geomspace(0.005, 0.5, B)]
    batch = []
    for _ in range(5):
        r = compiled.simulate_batch(PAPER_C, PATH, laws, z0, steps * DT, DT)
        batch.append(r.metadata["engine_seconds"])
    lanes = r.metadata["lanes"]
    one_thread = compiled.simulate_batch(PAPER_C, PATH, laws, z0, steps * DT, DT, threads=1)
    nb = min(B, 1000)
    s_np = best(lambda: ref.paper_batch(z0[:nb].copy(), PAPER_C, PATH, 1.0, 1.0, 0.5, DT, steps), 2)
    out = {
        "paper_ms": 1e3 * float(np.median(one)),
        "paper_best_ms": 1e3 * min(one),
        "batch": B,
        "batch_s": min(batch),
        "batch_scenario_steps_per_s": B * (steps + 1) / min(batch),
        "batch_lanes": lanes,
        "batch_block": r.metadata["block"],
        "batch_1t_s": one_thread.metadata["engine_seconds"],
        "numpy_batch": nb,
        "numpy_batch_s": s_np,
        "numpy_scenario_steps_per_s": nb * (steps + 1) / s_np,
    }
    print(json.dumps(out))
    return out


MEMORY_CODE = """
import sys, threading, time, numpy as np
from formtrack.laws import Law
from formtrack.models import UnicycleModel, PointModel
from formtrack.paths import Circle
from formtrack.sim.compiled import engine as compiled
PAGE = 4096
def rss():
    with open("/proc/self/statm") as fh:
        return int(fh.read().split()[1]) * PAGE
n, uni = int(sys.argv[1]), sys.argv[2] == "unicycle"
path = Circle(np.array([3.0, 3.0]), 1.0, 0.2, 0.0)
law = Law("gamma2", "approximate", 1.7, 0.6, 0.3)
model = UnicycleModel(0.15) if uni else PointModel()
c = np.array([-0.5, 0.1])
compiled.simulate_batch(c, path, law, np.zeros((3, 3 if uni else 2)), 0.08, 0.008, models=model)
x0 = np.zeros((n, 3 if uni else 2)); x0[:, 0] = -0.5 * np.arange(n)
base = rss(); peak = [base]; done = threading.Event()
def watch():
    while not done.is_set():
        peak[0] = max(peak[0], rss()); time.sleep(0.0005)
th = threading.Thread(target=watch); th.start()
compiled.simulate_batch(c, path, law, x0, 0.8, 0.008, models=model, per_robot=False)
done.set(); th.join()
print(max(peak[0], rss()) - base)
"""


def memory(quick: bool) -> list[dict[str, Any]]:
    n = 10**5 if quick else 10**6
    rows = []
    for robot in ("point", "unicycle"):
        out = subprocess.run(
            [sys.executable, "-c", MEMORY_CODE, str(n), robot],
            capture_output=True, text=True, check=True,
        )  # fmt: skip
        extra = int(out.stdout.strip().splitlines()[-1])
        d = 3 if robot == "unicycle" else 2
        state = n * (d + 2) * 8  # poses (or positions) + the gamma2 filter states
        inputs = n * d * 8  # the caller's (n, d) initial array, not the engine's
        rows.append(
            {
                "robot": robot,
                "n": n,
                "peak_extra_bytes": extra,
                "state_bytes": state,
                "input_bytes": inputs,
            }
        )
        print(json.dumps(rows[-1]))
    return rows


def figure(rows: list[dict[str, Any]], path: Path) -> None:
    from matplotlib.figure import Figure

    fig = Figure(figsize=(7.0, 4.0), layout="constrained")
    ax = fig.add_subplot()
    for robot, marker in (("point", "o"), ("unicycle", "s")):
        rr = [r for r in rows if r["robot"] == robot]
        n = [r["n"] for r in rr]
        two = [r["compiled_2t"] for r in rr]
        ax.loglog(n, two, marker=marker, label=f"{robot}: compiled, 2 threads")
        ax.loglog(
            n, [r["numpy"] for r in rr], marker=marker, ls="--", label=f"{robot}: plain numpy"
        )
    for goal, text in ((3e9, "target, points"), (1e8, "target, unicycles")):
        ax.axhline(goal, color="0.5", lw=0.8, ls=":")
        ax.text(2.2, goal * 1.15, text, fontsize=7, color="0.4")
    ax.set_xlabel("robots n")
    ax.set_ylabel("robot-steps / s")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title("sampled-data engine throughput (gamma1, exact velocities)")
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0] if __doc__ else None)
    ap.add_argument("--quick", action="store_true", help="smaller fleets, fewer samples")
    ap.add_argument("--out", type=Path, default=ROOT / "docs" / "performance.md")
    ap.add_argument("--json", type=Path, default=None, help="also dump the raw numbers here")
    args = ap.parse_args()
    # Warm the kernels (load them from numba's cache, or compile once).
    print("loading the compiled kernels (1-2 minutes when numba compiles them) ...", flush=True)
    compiled.simulate_batch(C, PATH, G1, chain(3, False), 10 * DT, DT)
    compiled.simulate_batch(C, PATH, G1, chain(3, True), 10 * DT, DT, models=UnicycleModel(0.15))
    # The numpy loops must compute the engine's numbers, or comparing their speed means nothing.
    problems = ref.verify(PATH, C, dt=DT)
    if problems:
        print("benchmark aborted: " + "; ".join(problems), file=sys.stderr)
        return 2
    print("numpy reference loops agree with the engine", flush=True)
    results = {
        "machine": machine(),
        "bandwidth": bandwidth(),
        "fleets": fleet_table(args.quick),
        "paper": paper(args.quick),
        "memory": memory(args.quick),
        "peers": peer_bench.run(args.quick),
        "quick": args.quick,
    }
    results["machine"]["threading_layer"] = _threading_layer()
    results["machine"]["load_average"] = os.getloadavg()
    if args.json:
        args.json.write_text(json.dumps(results, indent=1))
    figure(results["fleets"], args.out.parent / "figures" / "performance.png")
    from report import write_report

    write_report(results, args.out)
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
