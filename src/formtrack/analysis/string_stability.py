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

Below the leader's children these ratios are exactly the link filter ``|L(i w)|`` of
:mod:`formtrack.analysis.links`; only the leader and its children are solved, so a chain of
10^6 robots costs what a chain of 3 does, and the ratios stay exact where the responses
themselves (``|T|^(n-1)``) leave the float range.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from typing import Literal

import numpy as np
import numpy.typing as npt

from formtrack._types import FloatArray
from formtrack.analysis.links import ChainResponse, Kind, chain_response
from formtrack.formation import Formation
from formtrack.laws import Law
from formtrack.paths.base import ComplexArray

Excitation = Literal["auto", "path", "leader"]


@dataclass(frozen=True, eq=False)
class ChainGains:
    """Error responses along the chain.

    Attributes
    ----------
    omegas : (W,) rad/s
    excitation : "path" or "leader"
    chain : the responses, kept compact (the leader's block and the link filter)
    responses : (n, W) complex; e_i per unit excitation (m per m of path, or m per m/s of d),
        formed on first use; inf or NaN where ``|L|^(d-1)`` leaves the float range
    ratios : (n, W) float; ``|e_i / e_parent(i)|`` for followers, NaN for the leader and where
        the parent's response is exactly zero (exact gamma2; the leader without feed-forward),
        formed on first use
    """

    omegas: FloatArray
    excitation: Kind
    chain: ChainResponse

    @cached_property
    def responses(self) -> ComplexArray:
        """``(n, W)`` e_i per unit excitation."""
        return self.chain.errors()

    @cached_property
    def ratios(self) -> FloatArray:
        """``(n, W)`` ``|e_i / e_parent(i)|`` (NaN for the leader)."""
        return self.chain.ratios()

    def peaks(self) -> FloatArray:
        """``(n,)`` largest ratio over frequency per follower (NaN for the leader), in
        ``O(n + W)`` memory."""
        return self.chain.peak_ratios()


def path_excites_errors(law: Law) -> bool:
    """True when a curved path leaves errors in steady state (approximate velocities or none)."""
    return law.approximate or law.name == "none"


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
    elif excitation in ("path", "leader"):
        kind = excitation
    else:
        raise ValueError(f"excitation must be 'auto', 'path' or 'leader', got {excitation!r}")
    return ChainGains(w, kind, chain_response(formation, law, w, kind))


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
