"""The formation graph: who follows whom, and at which offset (eq. (2)).

The paper's formation is an open chain: follower R_i (i < n) holds the offset c_(i+1)i to
R_(i+1), and the leader R_n follows the marching path m(t). The graph is kept explicit as a
parent array, so a leader-rooted tree (each follower with one parent) is the same object.

Rows are robots, 0-based: the paper's R_i is row ``i - 1``. Every function broadcasts over
leading axes, so ``z`` may be ``(n, 2)``, ``(T, n, 2)`` or ``(B, n, 2)``.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from typing import TypeVar

import numpy as np

from formtrack._types import BoolArray, FloatArray, IntArray
from formtrack.errors import FormationError

_A = TypeVar("_A", bound=np.ndarray)


@dataclass(frozen=True, eq=False)
class Formation:
    """A leader-rooted formation tree.

    Parameters
    ----------
    parents : (n,) int array
        ``parents[i]`` is the row robot ``i`` follows; the leader has ``-1``.
    offsets : (n, 2) float array
        ``offsets[i]`` is the desired position of robot ``i`` relative to its parent, in metres
        (the paper's c_(i+1)i); the leader's row is zero.
    """

    parents: IntArray
    offsets: FloatArray

    def __post_init__(self) -> None:
        parents = np.asarray(self.parents, dtype=np.int64)
        offsets = np.asarray(self.offsets, dtype=np.float64)
        n = parents.shape[0]
        if parents.ndim != 1 or offsets.shape != (n, 2):
            raise FormationError(
                f"parents must be (n,) and offsets (n, 2); got {parents.shape} and {offsets.shape}"
            )
        roots = np.flatnonzero(parents < 0)
        if roots.size != 1:
            raise FormationError(
                f"a formation needs exactly one leader (parent -1), got {roots.size}"
            )
        if np.any(parents >= n) or np.any(parents == np.arange(n)):
            raise FormationError("parents must index other robots of the formation")
        if np.any(offsets[roots[0]] != 0.0):
            raise FormationError(f"the leader's offset row must be zero, got {offsets[roots[0]]}")
        _check_reaches_leader(parents, int(roots[0]))
        object.__setattr__(self, "parents", parents)
        object.__setattr__(self, "offsets", offsets)

    @classmethod
    def chain(cls, offsets: FloatArray) -> Formation:
        """The paper's open chain: R_i follows R_(i+1), R_n leads.

        Parameters
        ----------
        offsets : (n - 1, 2) float array
            c_21, c_32, ..., c_n(n-1): the position of R_i relative to R_(i+1).
        """
        c = np.asarray(offsets, dtype=np.float64).reshape(-1, 2)
        n = c.shape[0] + 1
        parents = np.append(np.arange(1, n), -1)
        return cls(parents, np.vstack([c, np.zeros((1, 2))]))

    @property
    def n(self) -> int:
        """Number of robots."""
        return int(self.parents.shape[0])

    # The graph is immutable, so what is derived from it is computed once (the live loop
    # evaluates the law every few milliseconds); the cached arrays are read-only.

    @cached_property
    def leader(self) -> int:
        """Row of the leader."""
        return int(np.flatnonzero(self.parents < 0)[0])

    @cached_property
    def followers(self) -> IntArray:
        """Rows of the followers, in row order."""
        return _frozen(np.flatnonzero(self.parents >= 0))

    @cached_property
    def is_chain(self) -> bool:
        """True for the paper's chain: row i follows row i + 1 and the last row leads."""
        n = self.n
        return bool(np.array_equal(self.parents, np.append(np.arange(1, n), -1)))

    @cached_property
    def has_followers(self) -> BoolArray:
        """``(n,)`` mask of the robots some other robot follows (gamma2's velocity sources)."""
        mask = np.zeros(self.n, dtype=bool)
        mask[self.parents[self.parents >= 0]] = True
        return _frozen(mask)

    @cached_property
    def _parent_rows(self) -> IntArray:
        """Each robot's parent row, the leader's own row standing in for its parent."""
        return _frozen(np.where(self.parents < 0, 0, self.parents))

    @cached_property
    def levels(self) -> tuple[IntArray, ...]:
        """Rows grouped by depth below the leader: ``levels[0]`` is the leader alone."""
        return _depth_levels(self.parents)

    def parent_values(self, x: FloatArray, root: FloatArray) -> FloatArray:
        """Each robot's parent's row of ``x``; the leader gets ``root``.

        Parameters
        ----------
        x : (..., n, d) array
        root : (..., d) array
            What the leader follows (m(t) for positions, dm/dt or phi_m for velocities).
        """
        x = np.asarray(x, dtype=np.float64)
        out = x[..., self._parent_rows, :]  # fancy indexing: already a copy
        out[..., self.leader, :] = root
        return out

    def desired(self, z: FloatArray, m: FloatArray) -> FloatArray:
        """Desired positions z_i* of eq. (2): parent's position plus offset; m(t) for the leader.

        Parameters
        ----------
        z : (..., n, 2) array of positions (m)
        m : (..., 2) array, the marching path at the same instants
        """
        return self.parent_values(z, m) + self.offsets

    def errors(self, z: FloatArray, m: FloatArray) -> FloatArray:
        """Formation errors e_i = z_i - z_i* of eq. (8), shape ``(..., n, 2)``."""
        return link_error(np.asarray(z, dtype=np.float64), self.parent_values(z, m), self.offsets)

    def robot_error(self, i: int, z_i: FloatArray, target: FloatArray) -> FloatArray:
        """Robot ``i``'s error e_i of eq. (8) from what it sees alone, shape ``(2,)``.

        Parameters
        ----------
        i : the robot's row
        z_i : (2,) its controlled point (m)
        target : (2,) its parent's controlled point, or m(t) for the leader (m)
        """
        return link_error(z_i, target, self.offsets[i])

    def accumulate(self, a: FloatArray) -> FloatArray:
        """Solve ``u_i = a_i + u_parent(i)`` down the tree (``u_leader = a_leader``).

        This is the recurrence of gamma2 with exact velocities, where each follower adds its
        parent's velocity; it is a reversed cumulative sum on the chain.

        Parameters
        ----------
        a : (..., n, d) array
        """
        a = np.asarray(a, dtype=np.float64)
        if self.is_chain:
            return np.flip(np.cumsum(np.flip(a, axis=-2), axis=-2), axis=-2)
        u = a.copy()
        for rows in self.levels[1:]:
            u[..., rows, :] += u[..., self.parents[rows], :]
        return u

    def transfer_matrix(self) -> FloatArray:
        """``(n, n)`` matrix ``P`` with ``P[i, parent(i)] = 1``: the parent map as a matrix."""
        P = np.zeros((self.n, self.n))
        f = self.followers
        P[f, self.parents[f]] = 1.0
        return P


def link_error(z: FloatArray, target: FloatArray, offset: FloatArray) -> FloatArray:
    """``z - (target + offset)``: the error of eq. (8) of a robot at ``z`` that should sit at
    ``offset`` from ``target`` (its parent, or m(t) with a zero offset for the leader), m.
    The one rule of :meth:`Formation.errors` (the fleet) and :meth:`Formation.robot_error`
    (one robot's agent)."""
    return z - (target + offset)


def _frozen(a: _A) -> _A:
    a.setflags(write=False)
    return a


def _check_reaches_leader(parents: IntArray, leader: int) -> None:
    # Pointer doubling: after ceil(log2 n) jumps every robot of a tree sits on the leader.
    anc = np.where(parents < 0, leader, parents)
    for _ in range(max(1, int(np.ceil(np.log2(max(parents.shape[0], 2))))) + 1):
        anc = anc[anc]
    if np.any(anc != leader):
        raise FormationError("the parent map has a cycle: every follower must reach the leader")


def _depth_levels(parents: IntArray) -> tuple[IntArray, ...]:
    n = parents.shape[0]
    depth = np.full(n, -1, dtype=np.int64)
    depth[parents < 0] = 0
    frontier = parents < 0
    d = 0
    while frontier.any():
        d += 1
        frontier = (parents >= 0) & frontier[np.where(parents < 0, 0, parents)] & (depth < 0)
        depth[frontier] = d
    return tuple(np.flatnonzero(depth == k) for k in range(int(depth.max()) + 1))


#: Formation shapes laid out from the leader (:func:`shape_offsets`).
SHAPES = ("line", "column", "wedge")


def shape_offsets(formation: Formation, shape: str, spacing: float) -> FloatArray:
    """Offsets ``(n, 2)`` that put ``formation``'s robots in a ``shape`` around the leader.

    Robots are ranked r = 0 (the leader), 1, 2, ... in order of depth, then row; robot r's
    place relative to the leader is, with s = ``spacing`` and j = ceil(r / 2), alternating
    sides (+ for odd r):

    - ``line`` (abreast, across x): ``(0, +-s j)``;
    - ``column`` (one behind another, along -x): ``(-s r, 0)``;
    - ``wedge`` (a V opening backwards): ``(-s j, +-s j)``.

    Each link's offset is then the robot's place minus its parent's (the leader's row zero),
    so any tree takes any shape.

    Parameters
    ----------
    formation : the tree (parents are kept)
    shape : one of :data:`SHAPES`
    spacing : s (m), > 0

    Raises
    ------
    FormationError
        ``shape`` is not one of :data:`SHAPES`, or ``spacing`` is not > 0.
    """
    if shape not in SHAPES:
        raise FormationError(f"shape must be one of {', '.join(SHAPES)}, got {shape!r}")
    if not spacing > 0:
        raise FormationError(f"spacing must be > 0, got {spacing}")
    order = np.concatenate(formation.levels)
    r = np.empty(formation.n, dtype=np.float64)
    r[order] = np.arange(formation.n)
    j = np.ceil(r / 2.0)
    side = np.where(r % 2 == 1, 1.0, -1.0)
    if shape == "line":
        place = np.column_stack([np.zeros_like(r), side * j])
    elif shape == "column":
        place = np.column_stack([-r, np.zeros_like(r)])
    else:
        place = np.column_stack([-j, side * j])
    place *= spacing
    offsets = place - formation.parent_values(place, place[formation.leader])
    offsets[formation.leader] = 0.0
    return offsets
