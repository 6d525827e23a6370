"""The marching-path interface: m(t) with its exact first and second derivatives."""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from formtrack._types import FloatArray

ComplexArray = npt.NDArray[np.complex128]


@dataclass(frozen=True, eq=False)
class PolyHarmonic:
    """A path ``m(t) = constant + slope t + Re(sum_k amplitudes[k] exp(i omegas[k] t))``.

    Paths of this form have closed-form closed-loop responses (the loops are linear), which
    the exact engine and the frequency-domain analysis use.

    Parameters
    ----------
    constant, slope : (2,) float arrays (m, m/s)
    omegas : (K,) float array of angular frequencies (rad/s), all non-zero
    amplitudes : (K, 2) complex array (m)
    """

    constant: FloatArray
    slope: FloatArray
    omegas: FloatArray
    amplitudes: ComplexArray

    def jet(self, t: npt.ArrayLike) -> tuple[FloatArray, FloatArray, FloatArray]:
        """m, dm/dt, d2m/dt2 at times ``t``, each of shape ``t.shape + (2,)``."""
        tt = np.asarray(t, dtype=np.float64)[..., None, None]
        phase = np.exp(1j * self.omegas[:, None] * tt)  # (..., K, 1)
        a = self.amplitudes * phase
        iw = 1j * self.omegas[:, None]
        m = self.constant + self.slope * tt[..., 0] + np.real(a.sum(axis=-2))
        dm = self.slope + np.real((iw * a).sum(axis=-2)) + 0.0 * tt[..., 0]
        ddm = np.real((iw * iw * a).sum(axis=-2)) + 0.0 * tt[..., 0]
        return m, dm, ddm


class Path(ABC):
    """A marching path m(t) in the plane, twice differentiable, in metres and seconds."""

    #: True for a path made as the run goes (:meth:`advance` changes it).
    online = False

    @abstractmethod
    def jet(self, t: npt.ArrayLike) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Position, velocity and acceleration at times ``t``.

        Parameters
        ----------
        t : array_like of shape (...)
            Times in seconds.

        Returns
        -------
        m, dm, ddm : float arrays of shape ``(..., 2)``
            m(t) in m, dm/dt in m/s, d2m/dt2 in m/s^2, all exact (to rounding).
        """

    def __call__(self, t: npt.ArrayLike) -> FloatArray:
        """m(t), shape ``(..., 2)``."""
        return self.jet(t)[0]

    def advance(self, t: float) -> None:
        """Make the path up to time ``t`` (s). Every loop that runs a controller sample by
        sample calls it before it reads the path at a sample's time; a path known in advance
        ignores it, a path made online (:class:`~formtrack.paths.operator.OperatorPath`)
        shapes itself from the operator's latest input."""
        return  # a concrete no-op: most paths are known in advance

    def harmonics(self) -> PolyHarmonic | None:
        """The path as a :class:`PolyHarmonic`, or None when it has no such closed form."""
        return None
