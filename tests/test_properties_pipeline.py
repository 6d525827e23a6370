"""Properties of the per-sample pipeline that hold for all inputs (hypothesis).

* any leader-rooted tree is a valid :class:`Formation`, and its derived structure is right;
* :func:`formtrack.laws.control` broadcasts over any batch shape and equals the per-robot
  formula of eqs. (4)/(5)/(17)/(18);
* :func:`formtrack.estimators.filter_step` follows its exact discrete response to constant
  and ramp inputs, for any tau and dt;
* :func:`formtrack.controller.step` is the composition of its parts (the sampled engine's
  sample as it was written by hand), and the engine runs it;
* the avoidance term's k-d tree form equals the dense form, and its forces cancel in pairs.
"""

from __future__ import annotations

from collections import deque
from typing import Any

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from formtrack import controller, safety
from formtrack.estimators import filter_step, initial_filter_state
from formtrack.formation import Formation
from formtrack.laws import Law, control
from formtrack.models import PointModel, RobotModel, UnicycleModel
from formtrack.paths import Circle
from formtrack.safety import PAIRWISE_MAX_ROBOTS, Avoidance, avoidance
from formtrack.sim.sampled import simulate_sampled

FAST = settings(max_examples=40, deadline=None)

seeds = st.integers(0, 2**32 - 1)


def random_tree(rng: np.random.Generator, n: int) -> Formation:
    """A leader-rooted tree on ``n`` rows: each robot follows one placed before it."""
    order = rng.permutation(n)
    parents = np.full(n, -1)
    for k in range(1, n):
        parents[order[k]] = order[rng.integers(0, k)]
    offsets = rng.uniform(-1.3, 1.3, (n, 2))
    offsets[order[0]] = 0.0
    return Formation(parents, offsets)


def random_law(rng: np.random.Generator, name: str | None = None) -> Law:
    return Law(
        name or str(rng.choice(["gamma1", "gamma2", "none"])),  # type: ignore[arg-type]
        "approximate" if rng.random() < 0.5 else "exact",
        k=float(rng.uniform(0.2, 4.0)),
        km=float(rng.uniform(0.2, 4.0)),
        tau=float(rng.uniform(0.02, 0.9)),
        filter_init="measured" if rng.random() < 0.5 else "zero",
    )


# (a) formations ---------------------------------------------------------------------------


@FAST
@given(seed=seeds, n=st.integers(1, 40))
def test_a_random_leader_rooted_tree_is_a_valid_formation(seed: int, n: int) -> None:
    rng = np.random.default_rng(seed)
    f = random_tree(rng, n)
    assert f.n == n and f.parents[f.leader] == -1
    # the levels partition the rows, and each robot sits one level below its parent
    depth = np.empty(n, dtype=int)
    for d, rows in enumerate(f.levels):
        depth[rows] = d
    assert sorted(np.concatenate(f.levels).tolist()) == list(range(n))
    assert np.all(depth[f.followers] == depth[f.parents[f.followers]] + 1)
    assert np.array_equal(f.has_followers, np.isin(np.arange(n), f.parents))
    # positions laid down the tree from m have zero formation error
    m = rng.uniform(-5, 5, 2)
    z = np.empty((n, 2))
    for rows in f.levels:
        for i in rows:
            z[i] = m if i == f.leader else z[f.parents[i]] + f.offsets[i]
    np.testing.assert_allclose(f.errors(z, m), 0.0, atol=1e-12)
    # accumulate solves u_i = a_i + u_parent(i)
    a = rng.normal(size=(n, 2))
    u = np.empty((n, 2))
    for rows in f.levels:
        for i in rows:
            u[i] = a[i] + (0.0 if i == f.leader else u[f.parents[i]])
    np.testing.assert_allclose(f.accumulate(a), u, rtol=1e-12, atol=1e-12)


# (b) the law ------------------------------------------------------------------------------


def per_robot_law(law: Law, f: Formation, z: Any, m: Any, v_path: Any, v: Any) -> Any:
    """Eqs. (4)/(5)/(17)/(18) robot by robot, parents before children."""
    u = np.empty((f.n, 2))
    for rows in f.levels:
        for i in rows:
            if i == f.leader:
                u[i] = -law.km * (z[i] - m) + v_path
                continue
            p = f.parents[i]
            track = -law.k * (z[i] - z[p] - f.offsets[i])
            if law.name == "gamma1":
                u[i] = track + v_path
            elif law.name == "gamma2":
                u[i] = track + (v[p] if law.approximate else u[p])
            else:
                u[i] = track
    return u


@FAST
@given(
    seed=seeds,
    n=st.integers(1, 12),
    batch=st.lists(st.integers(1, 3), min_size=0, max_size=3),
    name=st.sampled_from(["gamma1", "gamma2", "none"]),
)
def test_control_broadcasts_and_equals_the_per_robot_law(
    seed: int, n: int, batch: list[int], name: str
) -> None:
    rng = np.random.default_rng(seed)
    f, law = random_tree(rng, n), random_law(rng, name)
    shape = tuple(batch)
    z = rng.uniform(-4, 4, (*shape, n, 2))
    m = rng.uniform(-4, 4, (*shape, 2))
    v_path = rng.uniform(-2, 2, (*shape, 2))
    v = rng.uniform(-2, 2, (*shape, n, 2)) if name == "gamma2" and law.approximate else None
    u = control(law, f, z, m, v_path, v)
    assert u.shape == (*shape, n, 2)
    for idx in np.ndindex(*shape):
        vi = None if v is None else v[idx]
        one = control(law, f, z[idx], m[idx], v_path[idx], vi)
        np.testing.assert_array_equal(u[idx], one)
        expected = per_robot_law(law, f, z[idx], m[idx], v_path[idx], vi)
        np.testing.assert_allclose(one, expected, rtol=1e-12, atol=1e-12)


# (c) the filter ---------------------------------------------------------------------------


@FAST
@given(
    tau=st.floats(1e-3, 5.0),
    dt=st.floats(1e-4, 0.7),
    x=st.floats(-50, 50),
    eta0=st.floats(-50, 50),
    slope=st.floats(-20, 20),
    steps=st.integers(1, 300),
)
def test_filter_step_follows_its_exact_response_to_constants_and_ramps(
    tau: float, dt: float, x: float, eta0: float, slope: float, steps: int
) -> None:
    # eta_(k+1) = r eta_k + (1 - r) x_k with r = tau / (tau + dt), so for x_k = x + slope k dt
    # the error e_k = x_k - eta_k obeys e_(k+1) = r e_k + slope dt, and
    #   phi_k = e_k / (tau + dt) = r^k e_0 / (tau + dt) + slope (1 - r^k)
    # (a constant input is slope = 0: phi decays as r^k, 0 < r < 1: stable for all tau, dt).
    r = tau / (tau + dt)
    k = np.arange(steps)
    signal = x + slope * k * dt
    eta = np.array([eta0, -eta0])
    phis = np.empty((steps, 2))
    for j in range(steps):
        eta, phis[j] = filter_step(eta, np.array([signal[j], -signal[j]]), dt, tau)
    e0 = x - eta0
    exact = r**k * e0 / (tau + dt) + slope * (1.0 - r**k)
    scale = abs(e0) / (tau + dt) + abs(slope) + 1.0
    tol = 1e-9 * scale * steps
    np.testing.assert_allclose(phis[:, 0], exact, rtol=0, atol=tol)
    np.testing.assert_allclose(phis[:, 1], -exact, rtol=0, atol=tol)
    assert np.all(np.abs(phis[:, 0]) <= max(abs(e0) / (tau + dt), abs(slope)) + tol)
    # started on the signal, a constant gives exactly zero forever
    still = initial_filter_state(np.array([x]), "measured")
    for _ in range(min(steps, 20)):
        still, phi = filter_step(still, np.array([x]), dt, tau)
        assert phi[0] == 0.0 and still[0] == x


# (d) the controller -----------------------------------------------------------------------


class HandWired:
    """The sampled engine's sample as it was wired by hand before formtrack.controller."""

    def __init__(self, cfg: controller.ControllerConfig, t0: float, first: Any) -> None:
        self.cfg = cfg
        est = cfg.law.estimated_robots(cfg.formation)
        self.est = est
        self.eta = initial_filter_state(cfg.model.outputs(first)[est], cfg.law.filter_init)
        self.eta_m = initial_filter_state(cfg.path.jet(t0)[0], cfg.law.filter_init)
        self.last = t0 - cfg.period
        d = cfg.comm_delay_steps
        self.shared: deque[Any] = deque(maxlen=d + 1)
        self.sent: deque[Any] = deque(maxlen=max(d, 1))

    def sample(self, t: float, seen: Any) -> tuple[Any, Any]:
        cfg, law, n = self.cfg, self.cfg.law, self.cfg.formation.n
        tau = float(law.tau) if law.approximate and law.tau is not None else 0.0
        m, dm, _ = cfg.path.jet(t)
        z = cfg.model.outputs(seen)
        elapsed, self.last = t - self.last, t
        phi = np.full((n, 2), np.nan)
        phi_m = np.full(2, np.nan)
        if law.approximate:
            self.eta, phi_est = filter_step(self.eta, z[self.est], elapsed, tau)
            self.eta_m, phi_m = filter_step(self.eta_m, m, elapsed, tau)
            phi[self.est] = phi_est
        v_path = phi_m if law.approximate else dm
        v_robots = None
        if law.name == "gamma2" and law.approximate:
            self.shared.append(np.nan_to_num(phi))
            v_robots = self.shared[0]
        elif law.name == "gamma2" and cfg.comm_delay_steps > 0:
            v_robots = self.sent[0] if self.sent else np.zeros((n, 2))
        u_bar = control(law, cfg.formation, z, m, v_path, v_robots)
        if law.name == "gamma2" and not law.approximate and cfg.comm_delay_steps > 0:
            self.sent.append(u_bar)
        u_bar = u_bar + avoidance(z, cfg.avoidance.radius, cfg.avoidance.gain)
        command, _ = cfg.model.command(seen, u_bar)
        return command, u_bar


def random_model(rng: np.random.Generator) -> RobotModel:
    if rng.random() < 0.4:
        return PointModel()
    limit = float(rng.uniform(5.0, 20.0)) if rng.random() < 0.5 else None
    return UnicycleModel(float(rng.uniform(0.05, 0.2)), 0.03, 0.26, limit, bool(rng.random() < 0.5))


def random_states(rng: np.random.Generator, model: RobotModel, n: int) -> Any:
    z = rng.uniform(-1.5, 1.5, (n, 2))
    if isinstance(model, PointModel):
        return z
    return np.column_stack([z, rng.uniform(-np.pi, np.pi, n)])


@FAST
@given(seed=seeds, n=st.integers(1, 7), delay=st.integers(0, 3), samples=st.integers(1, 12))
def test_the_controller_step_is_the_hand_wired_sample(
    seed: int, n: int, delay: int, samples: int
) -> None:
    rng = np.random.default_rng(seed)
    model = random_model(rng)
    radius = float(rng.uniform(0.2, 0.8)) if rng.random() < 0.5 else 0.0
    cfg = controller.ControllerConfig(
        random_tree(rng, n),
        Circle(np.array([0.3, -0.2]), 1.7, 0.4),
        random_law(rng),
        model,
        period=float(rng.uniform(0.005, 0.05)),
        avoidance=Avoidance(radius, float(rng.uniform(0.01, 0.1))),
        comm_delay_steps=delay,
    )
    t = float(rng.uniform(0.0, 3.0))
    states = random_states(rng, model, n)
    state = controller.initial_state(cfg, t, states)
    hand = HandWired(cfg, t, states)
    for _ in range(samples):
        state, out = controller.step(cfg, state, t, states)
        command, u_bar = hand.sample(t, states)
        np.testing.assert_array_equal(out.command, command)
        np.testing.assert_array_equal(out.u_bar, u_bar)
        t += float(rng.uniform(0.5, 1.5)) * cfg.period  # irregular frames, as live
        states = states + rng.normal(0.0, 0.02, states.shape)


@FAST
@given(seed=seeds, n=st.integers(1, 6))
def test_the_sampled_engine_runs_the_controller_sample_by_sample(seed: int, n: int) -> None:
    rng = np.random.default_rng(seed)
    model = random_model(rng)
    f, law = random_tree(rng, n), random_law(rng)
    path = Circle(np.array([-0.4, 0.1]), 1.3, 0.7)
    dt, steps = 0.02, 15
    initial = random_states(rng, model, n)
    traj = simulate_sampled(f, path, law, initial, steps * dt, dt, model=model)
    cfg = controller.ControllerConfig(f, path, law, model, dt)
    state = controller.initial_state(cfg, 0.0, traj.extras["measured"][0])  # what it saw
    for k in range(steps + 1):
        state, out = controller.step(cfg, state, k * dt, traj.extras["measured"][k])
        np.testing.assert_array_equal(out.command, traj.commands[k])
        np.testing.assert_array_equal(out.u_bar, traj.extras["u_bar"][k])


# the avoidance term -----------------------------------------------------------------------


def dense_avoidance(z: Any, radius: float, gain: float) -> Any:
    """The avoidance term pair by pair (closed form of the potential's gradient)."""
    out = np.zeros_like(z)
    for i in range(z.shape[0]):
        for j in range(z.shape[0]):
            d = float(np.hypot(*(z[i] - z[j])))
            if i != j and d < radius:
                out[i] += gain * (1.0 / d - 1.0 / radius) / d**3 * (z[i] - z[j])
    return out


@settings(max_examples=15, deadline=None)
@given(
    seed=seeds,
    n=st.integers(2, PAIRWISE_MAX_ROBOTS + 80),
    radius=st.floats(0.05, 0.6),
    gain=st.floats(0.01, 0.2),
)
def test_avoidance_is_the_pairwise_sum_in_both_forms(
    seed: int, n: int, radius: float, gain: float
) -> None:
    rng = np.random.default_rng(seed)
    z = rng.uniform(0.0, 0.3 * np.sqrt(n), (n, 2))
    du = avoidance(z, radius, gain)
    expected = dense_avoidance(z, radius, gain)
    scale = np.abs(expected).max() + 1.0
    np.testing.assert_allclose(du, expected, rtol=1e-12, atol=1e-12 * scale)
    np.testing.assert_allclose(du.sum(axis=0), 0.0, atol=1e-11 * scale * n)  # pairs cancel
    if n <= PAIRWISE_MAX_ROBOTS:  # small fleets take the dense form; the tree's agrees
        pairs = safety._avoidance_pairs(z, radius, gain)
        np.testing.assert_allclose(pairs, du, rtol=1e-12, atol=1e-12 * scale)
