"""The continuous-time engine: the closed loop integrated by ``scipy.integrate.solve_ivp``.

The state is ``[s (n, d), eta_j (for robots whose velocity is estimated), eta_m, I_e, I_d]``
flattened, with ``s`` the robot states of the model (positions, or unicycle poses) and the
law acting on the model's controlled points z = outputs(s). ``I_e`` and ``I_d`` integrate
sqrt(sum ||e_i||^2) and the delta norm alongside the loop, so e_tilde and delta_tilde are
true integrals, not sums over the output grid (a small tau's start-up transient lasts
milliseconds).

The right-hand side is vectorised (``y`` may be ``(N, k)``), which makes the implicit
solvers' finite-difference Jacobians one call.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
import numpy.typing as npt
from scipy.integrate import solve_ivp

from formtrack._types import FloatArray, Trajectory
from formtrack.errors import FormtrackError, NonFiniteError, SolverBudgetError
from formtrack.estimators import dirty_derivative, initial_filter_state, velocity_estimate_errors
from formtrack.formation import Formation
from formtrack.geometry import fleet_norm
from formtrack.laws import Law, control
from formtrack.models import PointModel, RobotModel, UnicycleModel
from formtrack.paths import Path
from formtrack.sim.finite import Loop, check_state, likely_cause

#: solve_ivp methods a scenario may name; "auto" picks by stiffness.
SOLVERS = ("auto", "RK45", "DOP853", "Radau", "BDF", "LSODA")

#: Budget of right-hand-side evaluations (each one state, or one vectorised Jacobian): this
#: many, plus RHS_EVALUATIONS_PER_SECOND per simulated second. The paper's presets take
#: under 5 000 for 40 s (about 100 a second); a path or loop the solver cannot resolve would
#: shrink its steps without end, and the budget turns that into an error.
RHS_EVALUATIONS = 50_000
RHS_EVALUATIONS_PER_SECOND = 2_000

# Beyond this many fastest time constants per run, an explicit method pays for stability
# rather than accuracy, so "auto" switches to an implicit one.
_STIFF_RATIO = 4000.0


def fastest_rate(law: Law) -> float:
    """Largest decay rate of the closed loop, 1/s: max(k, km, 1/tau)."""
    rates = [law.k, law.km]
    if law.approximate and law.tau is not None:
        rates.append(1.0 / law.tau)
    return float(max(rates))


def choose_solver(law: Law, t_final: float) -> str:
    """ "Radau" for a stiff run (fast filter over a long horizon), "DOP853" otherwise."""
    return "Radau" if fastest_rate(law) * t_final > _STIFF_RATIO else "DOP853"


class _Loop:
    """Packing of the state vector and the right-hand side."""

    def __init__(self, formation: Formation, path: Path, law: Law, model: RobotModel) -> None:
        self.formation, self.path, self.law, self.model = formation, path, law, model
        self.n = formation.n
        self.d = model.state_dim
        self.est = law.estimated_robots(formation)
        self.n_est = int(self.est.sum())
        self.unestimated = ~np.append(self.est, True)  # delta rows NaN by design
        self.approx = law.approximate
        self.size = self.d * self.n + (2 * self.n_est + 2 if self.approx else 0) + 2

    def unpack(self, y: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
        """States (..., n, d), eta (..., n_est, 2), eta_m (..., 2), integrals from y (N, ...)."""
        yt = np.moveaxis(y, 0, -1)
        n, ne, k = self.n, self.n_est, self.d * self.n
        lead = yt.shape[:-1]
        states = yt[..., :k].reshape(*lead, n, self.d)
        if not self.approx:
            return states, np.zeros((*lead, 0, 2)), np.zeros((*lead, 2)), yt[..., -2:]
        eta = yt[..., k : k + 2 * ne].reshape(*lead, ne, 2)
        eta_m = yt[..., k + 2 * ne : k + 2 * ne + 2]
        return states, eta, eta_m, yt[..., -2:]

    def evaluate(
        self, t: FloatArray, y: FloatArray
    ) -> tuple[FloatArray, FloatArray, FloatArray | None, dict[str, FloatArray]]:
        """Law output u_bar, errors e, deltas and filter estimates at times t for states y."""
        states, eta, eta_m, _ = self.unpack(y)
        z = self.model.outputs(states)
        m, dm, _ = self.path.jet(t)
        extras: dict[str, FloatArray] = {}
        deltas = None
        if self.approx:
            tau = float(self.law.tau)  # type: ignore[arg-type]
            phi_m = dirty_derivative(m, eta_m, tau)
            phi = np.full_like(z, np.nan)
            phi[..., self.est, :] = dirty_derivative(z[..., self.est, :], eta, tau)
            v_robots = np.nan_to_num(phi) if self.law.name == "gamma2" else None
            u = control(self.law, self.formation, z, m, phi_m, v_robots)
            deltas = velocity_estimate_errors(self.formation, phi, phi_m, dm, self.est)
            extras = {"phi": phi, "phi_m": phi_m}
        else:
            u = control(self.law, self.formation, z, m, dm)
        return u, self.formation.errors(z, m), deltas, extras

    def rhs(self, t: float, y: FloatArray) -> FloatArray:
        u, e, deltas, extras = self.evaluate(np.asarray(t), y)
        states = self.unpack(y)[0]
        rates = self.model.rates(states, self.model.command(states, u)[0])
        parts = [rates.reshape(*rates.shape[:-2], -1)]
        if self.approx:
            phi = extras["phi"][..., self.est, :]
            parts += [phi.reshape(*phi.shape[:-2], -1), extras["phi_m"]]
        d_norm = (
            fleet_norm(deltas, skip=self.unestimated)
            if deltas is not None
            else np.zeros(u.shape[:-2])
        )
        parts += [fleet_norm(e)[..., None], d_norm[..., None]]
        return np.moveaxis(np.concatenate(parts, axis=-1), -1, 0)

    def initial(self, s0: FloatArray) -> FloatArray:
        parts = [s0.ravel()]
        z0 = self.model.outputs(s0)
        if self.approx:
            m0 = self.path.jet(0.0)[0]
            init = self.law.filter_init
            parts += [
                initial_filter_state(z0[self.est], init).ravel(),
                initial_filter_state(m0, init),
            ]
        parts.append(np.zeros(2))
        return np.concatenate(parts)


def simulate_continuous(
    formation: Formation,
    path: Path,
    law: Law,
    initial: npt.ArrayLike,
    t: npt.ArrayLike,
    model: RobotModel | None = None,
    method: str = "auto",
    rtol: float = 1e-9,
    atol: float = 1e-11,
    progress: Callable[[float], None] | None = None,
    budget: int | None = None,
) -> Trajectory:
    """Integrate the closed loop and sample it on ``t``.

    Parameters
    ----------
    formation, path, law
        The system.
    initial : (n, d) initial robot states: positions (m), or ``[x, y, theta]`` for unicycles
    t : (T,) output times (s), starting at 0
    model : the robots' kinematics; default :class:`~formtrack.models.PointModel`
    method : a name of :data:`SOLVERS`
    rtol, atol : solver tolerances
    progress : called with the solver's time now and then (for a progress bar)
    budget : most right-hand-side evaluations; default :data:`RHS_EVALUATIONS` plus
        :data:`RHS_EVALUATIONS_PER_SECOND` per second of ``t[-1]``

    Returns
    -------
    Trajectory
        ``integrals`` holds ``e_norm`` (and ``delta_norm`` with approximate velocities) over
        ``[0, t[-1]]``.

    Raises
    ------
    NonFiniteError
        A state or rate is NaN or infinite (the message names the time, robot and cause).
    SolverBudgetError
        The solver used more than ``budget`` evaluations.
    """
    tt = np.asarray(t, dtype=np.float64)
    if tt.ndim != 1 or tt.shape[0] < 2 or tt[0] != 0.0:
        raise ValueError("t must be a 1-D grid of at least two times starting at 0")
    s0 = np.asarray(initial, dtype=np.float64)
    robot = PointModel() if model is None else model
    loop = _Loop(formation, path, law, robot)
    solver = choose_solver(law, float(tt[-1])) if method == "auto" else method
    if solver not in SOLVERS:
        raise FormtrackError(f"unknown solver {solver!r}; expected one of {', '.join(SOLVERS)}")

    if budget is None:
        budget = RHS_EVALUATIONS + int(RHS_EVALUATIONS_PER_SECOND * float(tt[-1]))
    seen = [0.0]
    calls = [0]
    guard = Loop(formation, law, path)

    def fun(ti: float, y: FloatArray) -> FloatArray:
        if progress is not None and ti > seen[0]:
            seen[0] = ti
            progress(ti)
        calls[0] += 1
        if calls[0] > budget:
            raise SolverBudgetError(
                f"the {solver} solver took more than {budget} right-hand-side evaluations and "
                f"reached only t = {ti:.6g} s of {tt[-1]:g} (a path or loop faster than "
                f"rtol {rtol:g} can follow; raise simulation.rtol or try mode 'sampled')"
            )
        rates = loop.rhs(ti, y)
        if not (math.isfinite(y.sum()) and math.isfinite(rates.sum())):
            check_state(ti, loop.unpack(y)[0], guard)
            check_state(ti, loop.unpack(rates)[0], guard, "rate")
            raise NonFiniteError(
                f"the velocity filters' state is not finite at t = {ti:.6g} s; likely cause: "
                f"{likely_cause(guard, ti)}"
            )
        return rates

    sol = solve_ivp(
        fun,
        (float(tt[0]), float(tt[-1])),
        loop.initial(s0),
        method=solver,
        t_eval=tt,
        rtol=rtol,
        atol=atol,
        vectorized=True,
    )
    if sol.status != 0:
        raise FormtrackError(f"the {solver} solver failed: {sol.message}")
    Y = sol.y  # (N, T)
    u, e, deltas, extras = loop.evaluate(tt, Y)
    states, _, _, ints = loop.unpack(Y)
    commands, _ = robot.command(states, u)
    if isinstance(robot, UnicycleModel):
        extras = {**extras, "u_bar": u, "wheels": robot.wheels(commands)}
    integrals = {"e_norm": float(ints[-1, 0])}
    if law.approximate:
        integrals["delta_norm"] = float(ints[-1, 1])
    m, dm, _ = path.jet(tt)
    return Trajectory(
        t=tt,
        reference=m,
        reference_velocity=dm,
        states=states.copy(),
        outputs=robot.outputs(states),
        commands=commands,
        errors=e,
        deltas=deltas,
        integrals=integrals,
        extras=extras,
        metadata={
            "engine": "continuous",
            "solver": solver,
            "law": law.label,
            "rhs_evaluations": int(sol.nfev),
            "jacobians": int(sol.njev),
        },
    )
