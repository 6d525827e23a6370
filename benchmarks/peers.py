"""The same chain workload on peer simulators: IR-SIM, VMAS and the Robotarium simulator.

Optional (``pip install 'formtrack[bench]'``): a peer that is not installed is skipped. Each
peer runs the closest honest equivalent of formtrack's chain with its own robot model and step
function; what the peers' steps include beyond that is listed in ``DIFFERENCES`` (and in
``docs/performance.md``).

The workload (:data:`CHAIN`): n unicycles in the paper's open chain, robot i following robot
i + 1 and the last robot following a circle; the controlled point is ``l`` ahead of the axle;
gamma1 with exact velocities, ``u_i = -k (alpha_i - alpha_(i+1) - c) + dm/dt``, turned into
``(v, w)`` by the near-identity map of the point ahead; held for one period ``dt``.
"""

from __future__ import annotations

import logging
import os
import tempfile
import time
from importlib.util import find_spec
from pathlib import Path
from typing import Any

import numpy as np

#: The shared workload. dt is the Robotarium's fixed step; the path is slow enough that
#: the Robotarium's speed limit (0.2 m/s) does not bind once the chain has formed.
CHAIN: dict[str, Any] = {
    "l": 0.05,  # m, the Robotarium's default projection distance
    "c": (-0.25, 0.0),  # m, offset of each robot from the one it follows
    "k": 1.0,
    "center": (0.0, 0.0),
    "radius": 0.6,  # m
    "omega": 0.15,  # rad/s: 0.09 m/s along the path
    "dt": 0.033,  # s
}

#: Import name of each peer (PyPI name in parentheses in the docs).
PEERS = {"IR-SIM": "irsim", "VMAS": "vmas", "Robotarium simulator": "rps"}

#: What a peer's step does beyond formtrack's (and how it integrates), for the report.
DIFFERENCES = {
    "IR-SIM": "env.step of IR-SIM 2.x: one Python object per robot; diff-drive kinematics "
    "integrated with one Euler step; velocity and acceleration limits (set wide here); "
    "collision_mode 'unobstructed' (no collision handling, as in formtrack); geometry and "
    "status updates per robot; headless",
    "VMAS": "env.step of VMAS (torch, CPU): DiffDrive dynamics (Euler here) turned into "
    "forces, then its physics step (drag 0, no collisions) for every agent, observations "
    "and rewards; batched over environments, a Python loop over agents",
    "Robotarium simulator": "Robotarium.step of rps: Euler unicycle step with the GRITSbot "
    "speed limits (0.2 m/s), its per-step validation (boundaries, O(n^2) pairwise collision "
    "check, actuator limits); the law through rps' own si_to_uni mapping; at most 50 robots",
}


def installed() -> dict[str, bool]:
    """Which peers can be imported."""
    return {name: find_spec(mod) is not None for name, mod in PEERS.items()}


def initial_poses(n: int) -> np.ndarray:
    """``(n, 3)`` poses on a line behind the path's start, the leader (row n - 1) on it."""
    p = np.zeros((n, 3))
    start = np.array(CHAIN["center"]) + np.array([CHAIN["radius"], 0.0])
    back = np.arange(n)[::-1]
    p[:, 0] = start[0] + CHAIN["c"][0] * back - CHAIN["l"]
    p[:, 1] = start[1] + 0.05 * back
    p[:, 2] = 0.5 * np.pi
    return p


def path(t: float) -> tuple[np.ndarray, np.ndarray]:
    """The circle m(t) and dm/dt at time t."""
    r, w = CHAIN["radius"], CHAIN["omega"]
    a = w * t
    m = np.array(CHAIN["center"]) + r * np.array([np.cos(a), np.sin(a)])
    return m, r * w * np.array([-np.sin(a), np.cos(a)])


def chain_law(alpha: np.ndarray, t: float) -> np.ndarray:
    """gamma1, exact velocities, for controlled points ``alpha (..., n, 2)``: ``u (..., n, 2)``."""
    m, dm = path(t)
    e = np.empty_like(alpha)
    e[..., :-1, :] = alpha[..., :-1, :] - (alpha[..., 1:, :] + np.asarray(CHAIN["c"]))
    e[..., -1, :] = alpha[..., -1, :] - m
    return -CHAIN["k"] * e + dm


def chain_error(poses: np.ndarray, t: float) -> float:
    """``||e||`` of the chain (all robots' errors stacked) at poses ``(n, 3)`` and time t:
    a check that a peer ran the same closed loop."""
    heading = np.column_stack([np.cos(poses[:, 2]), np.sin(poses[:, 2])])
    alpha = poses[:, :2] + CHAIN["l"] * heading
    u = chain_law(alpha, t) - path(t)[1]
    return float(np.linalg.norm(u) / CHAIN["k"])


def _rate(robot_steps: int, seconds: float, **extra: Any) -> dict[str, Any]:
    return {"robot_steps_per_s": robot_steps / seconds, "seconds": seconds, **extra}


def robotarium(n: int = 50, steps: int = 300) -> dict[str, Any] | None:
    """The chain on the Robotarium simulator (``rps``): its dynamics, limits and checks."""
    if find_spec("rps") is None:
        return None
    import matplotlib

    matplotlib.use("Agg")
    from rps.robotarium import Robotarium
    from rps.utilities.transformations import create_si_to_uni_mapping

    n = min(n, 50)  # the simulator refuses more
    r = Robotarium(
        number_of_robots=n,
        show_figure=False,
        sim_in_real_time=False,
        initial_conditions=initial_poses(n).T.copy(),
    )
    si_to_uni, uni_to_si = create_si_to_uni_mapping(projection_distance=CHAIN["l"])
    start = time.perf_counter()
    for k in range(steps):
        poses = r.get_poses()
        alpha = uni_to_si(poses).T
        dxi = chain_law(alpha, k * r.time_step).T.copy()
        r.set_velocities(np.arange(n), si_to_uni(dxi, poses))
        r.step()
    seconds = time.perf_counter() - start
    err = chain_error(r.get_poses().T, steps * r.time_step)
    return _rate(n * steps, seconds, n=n, steps=steps, dt=r.time_step, final_error=err)


def irsim(n: int = 50, steps: int = 300) -> dict[str, Any] | None:
    """The chain on IR-SIM: a headless world of diff-drive robots, ``env.step`` per sample."""
    if find_spec("irsim") is None:
        return None
    import matplotlib

    matplotlib.use("Agg")
    import irsim as ir
    import yaml

    dt = CHAIN["dt"]
    poses = initial_poses(n)
    world = {
        "world": {
            "height": 200,
            "width": 200,
            "offset": [-100, -100],
            "step_time": dt,
            "sample_time": dt,
            "collision_mode": "unobstructed",
        },
        "robot": [
            {
                "number": n,
                "distribution": {"name": "manual"},
                "kinematics": {"name": "diff"},
                "shape": {"name": "circle", "radius": 0.05},
                "state": poses.tolist(),
                "vel_max": [100.0, 100.0],
                "vel_min": [-100.0, -100.0],
                "acce": [1e9, 1e9],
            }
        ],
    }
    logging.getLogger("matplotlib").setLevel(logging.ERROR)
    with tempfile.TemporaryDirectory() as tmp:
        f = Path(tmp) / "chain.yaml"
        f.write_text(yaml.safe_dump(world))
        env = ir.make(str(f), headless=True, log_level="ERROR")
    robots = env.robot_list
    L = CHAIN["l"]
    start = time.perf_counter()
    for k in range(steps):
        p = np.array([rb.state[:3, 0] for rb in robots])
        cs, sn = np.cos(p[:, 2]), np.sin(p[:, 2])
        u = chain_law(p[:, :2] + L * np.column_stack([cs, sn]), k * dt)
        v = cs * u[:, 0] + sn * u[:, 1]
        w = (-sn * u[:, 0] + cs * u[:, 1]) / L
        env.step([np.array([[v[i]], [w[i]]]) for i in range(n)], action_id=0)
    seconds = time.perf_counter() - start
    err = chain_error(np.array([rb.state[:3, 0] for rb in robots]), steps * dt)
    return _rate(n * steps, seconds, n=n, steps=steps, dt=dt, final_error=err)


def vmas(n: int = 3, envs: int = 1000, steps: int = 300) -> dict[str, Any] | None:
    """The chain on VMAS: ``envs`` environments of n DiffDrive agents, one ``env.step`` each."""
    if find_spec("vmas") is None or find_spec("torch") is None:
        return None
    import torch
    from vmas import make_env
    from vmas.simulator.core import Agent, Sphere, World
    from vmas.simulator.dynamics.diff_drive import DiffDrive
    from vmas.simulator.scenario import BaseScenario

    dt = CHAIN["dt"]
    poses = torch.tensor(initial_poses(n), dtype=torch.float32)

    class Chain(BaseScenario):  # type: ignore[misc]
        def make_world(self, batch_dim: int, device: Any, **kwargs: Any) -> Any:
            world = World(batch_dim, device, dt=dt, drag=0.0, linear_friction=0.0)
            for i in range(n):
                world.add_agent(
                    Agent(
                        name=f"robot_{i}",
                        shape=Sphere(0.05),
                        collide=False,
                        dynamics=DiffDrive(world, integration="euler"),
                        u_range=[1e3, 1e3],
                    )
                )
            return world

        def reset_world_at(self, env_index: int | None = None) -> None:
            for i, agent in enumerate(self.world.agents):
                rows = poses[i].expand(self.world.batch_dim, 3)
                agent.set_pos(rows[:, :2].clone(), batch_index=env_index)
                agent.set_rot(rows[:, 2:].clone(), batch_index=env_index)

        def observation(self, agent: Any) -> Any:
            return torch.cat([agent.state.pos, agent.state.rot], dim=-1)

        def reward(self, agent: Any) -> Any:
            return torch.zeros(self.world.batch_dim, device=self.world.device)

    torch.set_num_threads(os.cpu_count() or 1)
    env = make_env(Chain(), num_envs=envs, device="cpu", continuous_actions=True)
    agents = env.agents
    L = CHAIN["l"]
    c = torch.tensor(CHAIN["c"], dtype=torch.float32)
    start = time.perf_counter()
    with torch.no_grad():
        for k in range(steps):
            pos = torch.stack([a.state.pos for a in agents], dim=1)  # (envs, n, 2)
            th = torch.stack([a.state.rot[:, 0] for a in agents], dim=1)
            cs, sn = torch.cos(th), torch.sin(th)
            alpha = pos + L * torch.stack([cs, sn], dim=-1)
            m, dm = (torch.tensor(x, dtype=torch.float32) for x in path(k * dt))
            e = torch.empty_like(alpha)
            e[:, :-1] = alpha[:, :-1] - (alpha[:, 1:] + c)
            e[:, -1] = alpha[:, -1] - m
            u = -CHAIN["k"] * e + dm
            v = cs * u[..., 0] + sn * u[..., 1]
            w = (-sn * u[..., 0] + cs * u[..., 1]) / L
            env.step([torch.stack([v[:, i], w[:, i]], dim=-1) for i in range(n)])
    seconds = time.perf_counter() - start
    last = torch.cat(
        [
            torch.stack([a.state.pos[0] for a in agents]),
            torch.stack([a.state.rot[0] for a in agents]),
        ],
        dim=-1,
    )
    err = chain_error(last.double().numpy(), steps * dt)
    return _rate(n * envs * steps, seconds, n=n, envs=envs, steps=steps, dt=dt, final_error=err)


def formtrack_chain(n: int, envs: int, steps: int) -> dict[str, Any]:
    """The same workload on formtrack's compiled engine (B = ``envs`` members, metrics only)."""
    from formtrack.laws import Law
    from formtrack.models import UnicycleModel
    from formtrack.paths import Circle
    from formtrack.sim.compiled import engine as compiled

    dt = CHAIN["dt"]
    circle = Circle(np.array(CHAIN["center"]), CHAIN["radius"], CHAIN["omega"], 0.0)
    law = Law("gamma1", "exact", CHAIN["k"], CHAIN["k"])
    x0 = np.broadcast_to(initial_poses(n), (envs, n, 3)).copy()
    model = UnicycleModel(CHAIN["l"])
    compiled.simulate_batch(CHAIN["c"], circle, law, x0, 2 * dt, dt, models=model)
    best = np.inf
    for _ in range(5):
        r = compiled.simulate_batch(
            CHAIN["c"], circle, law, x0, steps * dt, dt, models=model, per_robot=False
        )
        best = min(best, r.metadata["engine_seconds"])
    err = float(r.final_error_norm[0])
    return _rate(n * envs * (steps + 1), best, n=n, envs=envs, steps=steps, dt=dt, final_error=err)


def formtrack_reference(n: int, steps: int) -> dict[str, Any]:
    """The same workload on formtrack's reference sampled-data engine (plain numpy)."""
    from formtrack.formation import Formation
    from formtrack.laws import Law
    from formtrack.models import UnicycleModel
    from formtrack.paths import Circle
    from formtrack.sim.sampled import simulate_sampled

    dt = CHAIN["dt"]
    circle = Circle(np.array(CHAIN["center"]), CHAIN["radius"], CHAIN["omega"], 0.0)
    law = Law("gamma1", "exact", CHAIN["k"], CHAIN["k"])
    formation = Formation.chain(np.broadcast_to(np.asarray(CHAIN["c"]), (n - 1, 2)))
    model = UnicycleModel(CHAIN["l"])
    start = time.perf_counter()
    traj = simulate_sampled(formation, circle, law, initial_poses(n), steps * dt, dt, model=model)
    seconds = time.perf_counter() - start
    err = float(np.linalg.norm(traj.errors[-1]))
    return _rate(n * (steps + 1), seconds, n=n, steps=steps, dt=dt, final_error=err)


def run(quick: bool = False) -> dict[str, Any]:
    """Every installed peer beside formtrack on three workloads: one chain of 50 robots, one
    of 3, and a batch of short chains (3 robots, many environments: VMAS's regime)."""
    steps = 100 if quick else 300
    fleet = 50
    envs = 100 if quick else 1000
    out: dict[str, Any] = {"installed": installed(), "differences": DIFFERENCES, "chain": CHAIN}
    rows: list[dict[str, Any]] = []

    def add(workload: str, name: str, res: dict[str, Any] | None) -> None:
        if res is not None:
            rows.append({"workload": workload, "simulator": name, **res})
            print({"workload": workload, "simulator": name, **res})

    for n in (fleet, 3):
        one = f"one chain of {n} unicycles"
        add(one, "formtrack compiled", formtrack_chain(n, 1, steps))
        add(one, "formtrack reference", formtrack_reference(n, steps))
        add(one, "Robotarium simulator", robotarium(n, steps))
        add(one, "IR-SIM", irsim(n, steps))
        add(one, "VMAS", vmas(n, 1, steps))
    many = f"{envs:,} chains of 3 unicycles"
    add(many, "formtrack compiled", formtrack_chain(3, envs, steps))
    add(many, "VMAS", vmas(3, envs, steps))
    out["rows"] = rows
    return out


if __name__ == "__main__":
    import json

    print(json.dumps(run(quick=True), indent=1, default=str))
