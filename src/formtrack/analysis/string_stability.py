"""String stability: how errors grow or shrink down the chain, over frequency.

For each follower i the gain is the ratio of the responses of consecutive errors,
``|e_i(i w) / e_parent(i)(i w)|``, to one excitation at the leader's end:

* ``"path"``: the marching path m(t) itself (what the circle drives; for the approximate laws
  and the no-feed-forward law);
* ``"leader"``: a velocity disturbance on the leader, ``z_n' = u_n + d`` (defined for every
  law; with exact gamma2 the followers add the leader's *command*, so d reaches only R_(n-1)).

Follower-to-follower ratios do not depend on the excitation (it enters at the leader), and
have closed forms (``docs/analysis.md``):

* gamma1 and none (exact or approximate): ``k / (s + k)``, never above 1;
* gamma2, exact: 0 (the followers' errors are decoupled, eq. (10));
* gamma2, approximate: ``T(s) = (k + (1 + tau k) s) / ((1 + tau s)(k + s))`` with
  ``|T(i w)|^2 = 1 + tau w^2 (2k - tau w^2) / ((1 + tau^2 w^2)(k^2 + w^2))``, above 1 for
  ``w^2 < 2k/tau``: the errors grow down the chain, R_1's the largest.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
import numpy.typing as npt

from formtrack._types import FloatArray
from formtrack.analysis.errors import ErrorDynamics, error_dynamics
from formtrack.formation import Formation
from formtrack.laws import Law
from formtrack.paths.base import ComplexArray

Excitation = Literal["auto", "path", "leader"]
Kind = Literal["path", "leader"]


@dataclass(frozen=True, eq=False)
class ChainGains:
    """Error responses along the chain.

    Attributes
    ----------
    omegas : (W,) rad/s
    excitation : "path" or "leader"
    responses : (n, W) complex; e_i per unit excitation (m per m of path, or m per m/s of d)
    ratios : (n, W) float; ``|e_i / e_parent(i)|`` for followers, NaN for the leader and where
        the parent's response is exactly zero (exact gamma2; the leader without feed-forward)
    """

    omegas: FloatArray
    excitation: Kind
    responses: ComplexArray
    ratios: FloatArray

    def peaks(self) -> FloatArray:
        """``(n,)`` largest ratio over frequency per follower (NaN for the leader)."""
        r = np.where(np.isnan(self.ratios), -np.inf, self.ratios).max(axis=1)
        out: FloatArray = np.where(np.isfinite(r), r, np.nan)
        return out


def path_excites_errors(law: Law) -> bool:
    """True when a curved path leaves errors in steady state (approximate velocities or none)."""
    return law.approximate or law.name == "none"


def _input_column(
    dyn: ErrorDynamics, formation: Formation, s: complex, excitation: str
) -> ComplexArray:
    if excitation == "path":
        out: ComplexArray = (dyn.F[:, 0] + s * dyn.F[:, 1] + s * s * dyn.F[:, 2]).astype(complex)
        return out
    # A velocity disturbance on the leader adds d to z_n' = u_n; in error coordinates it enters
    # through the state map: xi' gets T[:, leader] d.
    col: ComplexArray = dyn.T[:, formation.leader].astype(complex)
    return col


def chain_gains(
    formation: Formation, law: Law, omegas: npt.ArrayLike, excitation: Excitation = "auto"
) -> ChainGains:
    """Responses of every e_i and the ratios ``|e_i / e_parent(i)|`` over frequency.

    Parameters
    ----------
    formation, law : the system
    omegas : (W,) rad/s, > 0
    excitation : "path", "leader" or "auto" (the path when it excites the errors, else the
        leader disturbance)
    """
    w = np.atleast_1d(np.asarray(omegas, dtype=np.float64))
    kind: Kind
    if excitation == "auto":
        kind = "path" if path_excites_errors(law) else "leader"
    else:
        kind = excitation
    dyn = error_dynamics(formation, law)
    n = formation.n
    eye = np.eye(dyn.size)
    resp = np.empty((n, w.size), dtype=complex)
    for j, wj in enumerate(w):
        s = 1j * wj
        x = np.linalg.solve(s * eye - dyn.E, _input_column(dyn, formation, s, kind))
        resp[:, j] = x[:n]
    ratios = np.full((n, w.size), np.nan)
    f = formation.followers
    parent = resp[formation.parents[f]]
    ok = parent != 0.0
    ratios[f] = np.where(ok, np.abs(resp[f]) / np.where(ok, np.abs(parent), 1.0), np.nan)
    return ChainGains(w, kind, resp, ratios)


def gamma2_link_gain(k: float, tau: float, omegas: npt.ArrayLike) -> FloatArray:
    """``|T(i w)|`` of gamma2 with approximate velocities (follower to follower), closed form."""
    w2 = np.asarray(omegas, dtype=np.float64) ** 2
    out: FloatArray = np.sqrt(
        1.0 + tau * w2 * (2.0 * k - tau * w2) / ((1.0 + tau * tau * w2) * (k * k + w2))
    )
    return out


def gamma2_link_peak(k: float, tau: float) -> tuple[float, float]:
    """Frequency (rad/s) and value of the peak of ``|T(i w)|`` (gamma2, approximate).

    With ``x = w^2`` the excess ``N / D = tau x (2k - tau x) / ((1 + tau^2 x)(k^2 + x))`` is
    largest where ``N' D - N D' = 0``; the cubic terms cancel, leaving
    ``-(tau^2 (1 + tau^2 k^2) + 2 k tau^3) x^2 - 2 tau^2 k^2 x + 2 k^3 tau = 0``, whose one
    positive root is the peak.
    """
    a = -tau * tau * (1.0 + tau * tau * k * k) - 2.0 * k * tau**3
    b = -2.0 * tau * tau * k * k
    c = 2.0 * k**3 * tau
    x = (-b - np.sqrt(b * b - 4.0 * a * c)) / (2.0 * a)
    w = float(np.sqrt(x))
    return w, float(gamma2_link_gain(k, tau, w))
