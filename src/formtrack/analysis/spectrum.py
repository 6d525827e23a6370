"""The spectrum of the closed loops in closed form, beside the numerical eigenvalues.

Per axis, the error matrix of :mod:`formtrack.analysis.errors` is triangular in the order
(delta_(n+1), e_n, delta_n, e_(n-1), ..., e_1), so its eigenvalues are its diagonal:

=====================  ==================================================================
law                    eigenvalues (one axis; the planar loop doubles each multiplicity)
=====================  ==================================================================
gamma1, exact          -k (n - 1 times), -km
gamma2, exact          -k (n - 1 times), -km
none, exact            -k (n - 1 times), -km
gamma1, approximate    -k (n - 1 times), -km, -1/tau
none, approximate      -k (n - 1 times), -km, -1/tau
gamma2, approximate    -k (n - 1 times), -km, -1/tau (n times: one per filter eta_2..eta_n,
                       eta_m)
=====================  ==================================================================

so the characteristic polynomial is ``(l + k)^(n-1) (l + km) (l + 1/tau)^q`` per axis, its
square for the plane. The proof of Proposition 2 prints a sum for gamma1 and
``(l + 1)^(2n)`` with "the eigenvalues do not depend on tau" for gamma2; both are wrong
(``docs/analysis.md``). The loop is Hurwitz for every k, km, tau > 0.

Repeated eigenvalues are defective: -k is one Jordan block of size n - 1 for gamma1, none and
gamma2-approximate (diagonal for gamma2-exact), -1/tau one block of size n for
gamma2-approximate (generic gains). Numerical eigenvalues of a block of size p are perturbed
by about ``eps^(1/p)``; compare characteristic polynomials instead.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
import scipy.sparse as sp

from formtrack._types import FloatArray
from formtrack.analysis.errors import error_dynamics
from formtrack.closedloop import closed_loop
from formtrack.formation import Formation
from formtrack.laws import Law

# Eigenvalues closer than this (relative) are treated as one repeated value.
_MERGE_RTOL = 1e-9


@dataclass(frozen=True)
class Mode:
    """One distinct eigenvalue of the one-axis closed loop.

    Attributes
    ----------
    value : float, the eigenvalue (1/s), real and negative
    multiplicity : int, algebraic multiplicity per axis
    origin : str, where it comes from, e.g. ``"-k: followers' tracking"``
    """

    value: float
    multiplicity: int
    origin: str


def filter_count(formation: Formation, law: Law) -> int:
    """Number of filter states of the loop: 0 (exact), 1 (eta_m), or n_est + 1 (gamma2)."""
    if not law.approximate:
        return 0
    return int(law.estimated_robots(formation).sum()) + 1


def closed_form_spectrum(formation: Formation, law: Law) -> tuple[Mode, ...]:
    """The distinct eigenvalues with their multiplicities, from the closed form above.

    Coinciding values (e.g. ``k == km``) are merged and their origins joined.

    Returns
    -------
    tuple of Mode, sorted from the slowest (closest to 0) to the fastest
    """
    raw: list[tuple[float, int, str]] = []
    followers = formation.n - 1
    if followers:
        raw.append((-float(law.k), followers, "-k: followers' tracking gain"))
    raw.append((-float(law.km), 1, "-km: leader's path-tracking gain"))
    q = filter_count(formation, law)
    if q:
        raw.append((-1.0 / float(law.tau or np.nan), q, "-1/tau: velocity filters"))
    modes: list[Mode] = []
    for value, mult, origin in sorted(raw, key=lambda r: -r[0]):
        if modes and abs(modes[-1].value - value) <= _MERGE_RTOL * abs(value):
            prev = modes.pop()
            modes.append(Mode(prev.value, prev.multiplicity + mult, f"{prev.origin}; {origin}"))
        else:
            modes.append(Mode(value, mult, origin))
    return tuple(modes)


def closed_form_eigenvalues(formation: Formation, law: Law) -> FloatArray:
    """``(s,)`` eigenvalues of one axis, repeated by multiplicity, slowest first (1/s)."""
    return np.concatenate(
        [np.full(m.multiplicity, m.value) for m in closed_form_spectrum(formation, law)]
    )


def characteristic_polynomial_factors(
    formation: Formation, law: Law, planar: bool = False
) -> tuple[tuple[float, int], ...]:
    """The characteristic polynomial as ``((root, multiplicity), ...)``, slowest root first.

    ``prod (l - root)^multiplicity`` is ``(l + k)^(n-1) (l + km) (l + 1/tau)^q`` per axis, its
    square with ``planar``; unlike the expanded coefficients it is exact for any n.
    """
    twice = 2 if planar else 1
    return tuple((m.value, twice * m.multiplicity) for m in closed_form_spectrum(formation, law))


def characteristic_polynomial(formation: Formation, law: Law, planar: bool = False) -> FloatArray:
    """Coefficients of the characteristic polynomial, highest power first.

    ``O(N^2)`` for N roots, and beyond a few hundred roots the coefficients leave the float
    range (``binom(N, j) / tau^j``); :func:`characteristic_polynomial_finite` says when they
    do not, :func:`characteristic_polynomial_factors` is exact for any size.

    Parameters
    ----------
    planar : bool
        False: one axis, ``(l + k)^(n-1) (l + km) (l + 1/tau)^q``; True: its square, the
        polynomial of the planar matrix ``A ⊗ I_2`` (what the paper states).
    """
    roots = closed_form_eigenvalues(formation, law)
    if planar:
        roots = np.repeat(roots, 2)
    out: FloatArray = np.real(np.poly(roots))
    return out


def characteristic_polynomial_finite(
    formation: Formation, law: Law, planar: bool = False
) -> FloatArray | None:
    """:func:`characteristic_polynomial` when every coefficient is a normal float, else None.

    The roots ``-r_i`` are negative, so the coefficients are the elementary symmetric
    polynomials of the ``r_i``: positive, log-concave in their index (Newton's inequalities),
    hence between ``min(1, prod r_i)`` and their sum ``prod (1 + r_i)``. Both ends are checked
    in logarithms before anything is expanded.
    """
    factors = characteristic_polynomial_factors(formation, law, planar)
    r = np.array([-v for v, _ in factors])
    mult = np.array([m for _, m in factors], dtype=np.float64)
    info = np.finfo(np.float64)
    largest = float(np.sum(mult * np.log1p(r)))
    smallest = min(0.0, float(np.sum(mult * np.log(r))))
    if largest >= np.log(info.max) - 1.0 or smallest <= np.log(info.tiny) + 1.0:
        return None
    out = characteristic_polynomial(formation, law, planar)
    return out if bool(np.all(np.isfinite(out)) and np.all(out > 0.0)) else None


def numerical_eigenvalues(formation: Formation, law: Law) -> FloatArray:
    """``(s, 2)`` eigenvalues ``[re, im]`` of the one-axis loop matrix A, by ``numpy.linalg.eig``.

    Repeated eigenvalues come out perturbed (Jordan blocks); see the module docstring.
    """
    lam = np.linalg.eigvals(closed_loop(formation, law).A)
    lam = lam[np.lexsort((lam.imag, -lam.real))]
    return np.column_stack([lam.real, lam.imag])


def is_hurwitz(
    formation: Formation, law: Law, method: Literal["numerical", "closed-form"] = "numerical"
) -> bool:
    """True when every eigenvalue of the loop has a negative real part.

    ``"numerical"``: from the eigenvalues of A (whose perturbations are far smaller than the
    distance of the closed-form eigenvalues from the imaginary axis), dense ``O(N^3)``;
    ``"closed-form"``: from :func:`closed_form_spectrum`, for any size.
    """
    if method == "closed-form":
        return all(m.value < 0.0 for m in closed_form_spectrum(formation, law))
    return bool(np.all(numerical_eigenvalues(formation, law)[:, 0] < 0.0))


def jordan_blocks(formation: Formation, law: Law) -> dict[float, tuple[int, ...]]:
    """Jordan block sizes of each distinct eigenvalue, largest first.

    In the triangular order of :class:`~formtrack.analysis.errors.ErrorDynamics` the error
    matrix of the paper's chain is lower triangular with a nonzero subdiagonal (the couplings
    1, -km/tau, 1, -k/tau, ... of delta_(n+1) -> e_n -> delta_n -> e_(n-1) ..., or km, k, ..
    without the deltas): an unreduced Hessenberg matrix, so every eigenvalue has geometric
    multiplicity one and a single block as long as its multiplicity. Exact gamma2's matrix is
    diagonal (blocks of size one). Other graphs (trees) fall back to numerical ranks of
    ``(E - l I)^j``. This is decided structurally because the couplings can be tiny (``-tau
    k^2 / (1 - tau k)`` for gamma2's -k chain), below what floating-point ranks resolve.
    """
    E = error_dynamics(formation, law).lower  # sparse, lower triangular
    modes = closed_form_spectrum(formation, law)
    if not np.any(sp.tril(E, -1).data != 0.0):  # diagonal
        return {m.value: (1,) * m.multiplicity for m in modes}
    if E.shape[0] == 1 or np.all(E.diagonal(-1) != 0.0):
        return {m.value: (m.multiplicity,) for m in modes}
    return {m.value: _numerical_blocks(E.toarray(), m.value, m.multiplicity) for m in modes}


def _numerical_blocks(E: FloatArray, value: float, multiplicity: int) -> tuple[int, ...]:
    """Block sizes from the Weyr characteristic: ``nullity((E - l I)^j)``, j = 1, 2, ..."""
    size = E.shape[0]
    N = E - value * np.eye(size)
    nullity = [0]
    M = np.eye(size)
    for _ in range(multiplicity):
        M = M @ N
        sv = np.linalg.svd(M, compute_uv=False)
        nullity.append(int(np.sum(sv <= 1e-10 * max(1.0, float(sv[0])))))
        if nullity[-1] >= multiplicity:
            break
    at_least = [nullity[j] - nullity[j - 1] for j in range(1, len(nullity))]
    sizes: list[int] = []
    for j, count in enumerate(at_least, start=1):
        longer = at_least[j] if j < len(at_least) else 0
        sizes += [j] * (count - longer)
    return tuple(sorted(sizes, reverse=True))


def left_eigenvector(matrix: FloatArray, value: float) -> FloatArray:
    """A unit ``w`` with ``w^T M = value w^T`` (a left null vector of ``M - value I``).

    Along it, a homogeneous solution decays exactly as ``e^{value t}`` even on a Jordan block:
    ``d/dt (w^T x) = value w^T x``.
    """
    _, _, vt = np.linalg.svd((matrix - value * np.eye(matrix.shape[0])).T)
    out: FloatArray = vt[-1]
    return out


def decay_envelope(formation: Formation, law: Law) -> tuple[float, int]:
    """The slowest decay of the homogeneous loop: ``||x(t)|| ~ t^p exp(-rate t)``.

    Returns
    -------
    rate : float, 1/s, ``min(k, km, 1/tau)`` (``km`` alone for a single robot)
    p : int, the size of the largest Jordan block of that eigenvalue minus one
    """
    slow = closed_form_spectrum(formation, law)[0]
    return -slow.value, max(jordan_blocks(formation, law)[slow.value]) - 1
