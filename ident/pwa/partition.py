"""Checks that the regions of a PWA model partition its domain box: no gap, no overlap, no empty region.

A :class:`ident.pwa.model.PWAModel` promises that its regions ``{H_i phi <= h_i}``
cover the domain box without holes and meet only on shared faces. The
reachability analysis relies on it: a reach set is split over the regions it
meets, so a state in a hole would be dropped (and a "proved" verdict would be
unsound), and a state in two overlapping regions would have two successors
the model does not define. This module checks it with linear programs
(HiGHS, through :func:`scipy.optimize.linprog`), in the domain box scaled to
the unit cube with every row of unit length, so that the tolerance means the
same on every axis:

* a region is *empty* when the largest ball inside it (its Chebyshev ball,
  within the box) has a radius of at most :data:`TOLERANCE`;
* two regions *overlap* when their intersection holds a ball larger than that;
* a *gap* is a piece of the box that is left, with a ball larger than that,
  after every region is subtracted from it (the box minus a region is split
  along the region's rows into convex pieces, the usual polytope set
  difference).

The identification drops regions whose ball is at most ``1e-9`` of the box
(:func:`ident.pwa.regions.polyhedral_partition`), so slivers thinner than that
are accepted here as well. The work is bounded: more than :data:`MAX_LPS`
linear programs is an error (the partition is refused, never accepted
unchecked).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy.optimize import linprog

#: Radius of the largest ball (in the domain box scaled to the unit cube) below which a set counts as empty.
TOLERANCE = 1e-9
#: Most linear programs one check may solve.
MAX_LPS = 20_000


class PartitionTooComplex(Exception):
    """The check would need more than :data:`MAX_LPS` linear programs."""


@dataclass(frozen=True)
class PartitionDefect:
    """One way the regions fail to partition the box.

    Attributes
    ----------
    kind
        ``"empty"``, ``"overlap"`` or ``"gap"``.
    modes
        The modes concerned (one for ``empty``, two for ``overlap``, none for ``gap``).
    point
        A point of the defect in the regressors' units (the centre of its
        largest ball; ``None`` for an empty region).
    radius
        That ball's radius in the unit-cube scaling.
    """

    kind: str
    modes: tuple[int, ...]
    point: np.ndarray | None
    radius: float


class _Cube:
    """The domain box as the unit cube ``u in [0, 1]^d`` over its non-degenerate axes."""

    def __init__(self, lo: np.ndarray, hi: np.ndarray) -> None:
        self.lo, self.hi = lo, hi
        self.free = np.flatnonzero(hi > lo)
        self.width = (hi - lo)[self.free]
        self.lps = 0

    def rows(self, H: np.ndarray, h: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``H phi <= h`` as unit-length rows ``A u <= b`` on the cube (degenerate axes fixed at ``lo``)."""
        A = H[:, self.free] * self.width
        b = h - H @ self.lo
        norms = np.linalg.norm(A, axis=1)
        flat = norms == 0
        if np.any(flat & (b < -TOLERANCE)):   # a row 0 <= b < 0: nothing satisfies it
            return np.zeros((1, self.free.size)), np.array([-1.0])
        keep = ~flat
        return A[keep] / norms[keep, None], b[keep] / norms[keep]

    def point(self, u: np.ndarray) -> np.ndarray:
        """The regressor vector at cube coordinates ``u``."""
        x = self.lo.copy()
        x[self.free] = self.lo[self.free] + u * self.width
        return x

    def ball(self, A: np.ndarray, b: np.ndarray) -> tuple[float, np.ndarray | None]:
        """Radius and centre of the largest ball in ``{A u <= b}`` within the cube (radius -1 when empty)."""
        self.lps += 1
        if self.lps > MAX_LPS:
            raise PartitionTooComplex(f"more than {MAX_LPS} linear programs")
        d = self.free.size
        eye = np.eye(d)
        A_ub = np.vstack([np.hstack([A, np.ones((A.shape[0], 1))]),
                          np.hstack([eye, np.ones((d, 1))]), np.hstack([-eye, np.ones((d, 1))])])
        b_ub = np.concatenate([b, np.ones(d), np.zeros(d)])
        c = np.zeros(d + 1)
        c[-1] = -1.0
        res = linprog(c, A_ub=A_ub, b_ub=b_ub, bounds=[(None, None)] * d + [(0, None)], method="highs")
        if res.status != 0:
            return -1.0, None
        return float(res.x[-1]), res.x[:d]


def _cuts(A: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Rows that cut the unit cube at all (the largest value of the row over the cube exceeds its bound)."""
    return np.flatnonzero(np.clip(A, 0.0, None).sum(axis=1) > b + TOLERANCE)


def _subtract(cube: _Cube, piece: tuple[np.ndarray, np.ndarray], region: tuple[np.ndarray, np.ndarray]):
    """The convex pieces, with interior, of ``piece`` minus ``region``."""
    A, b = piece
    C, d = region
    radius, _ = cube.ball(np.vstack([A, C]), np.concatenate([b, d]))
    if radius <= TOLERANCE:
        return [piece]                      # they do not meet: the piece stays whole
    out = []
    for k in _cuts(C, d):
        outside = (np.vstack([A, -C[k]]), np.concatenate([b, [-d[k]]]))
        r, _ = cube.ball(*outside)
        if r > TOLERANCE:
            out.append(outside)
        A, b = np.vstack([A, C[k]]), np.concatenate([b, [d[k]]])
    return out


def partition_defects(
    regions: Sequence[tuple[np.ndarray, np.ndarray]], lo: np.ndarray, hi: np.ndarray
) -> list[PartitionDefect]:
    """Every empty region, every overlapping pair and the first gap of a partition of the box ``[lo, hi]``.

    Parameters
    ----------
    regions
        ``(H_i, h_i)`` per mode: the region ``{phi : H_i phi <= h_i}``.
    lo, hi
        The domain box; at least one axis must have ``lo < hi``.

    Returns
    -------
    list of PartitionDefect
        Empty when the regions partition the box.

    Raises
    ------
    PartitionTooComplex
        When the check would need more than :data:`MAX_LPS` linear programs.
    """
    cube = _Cube(np.asarray(lo, dtype=float), np.asarray(hi, dtype=float))
    if cube.free.size == 0:
        raise ValueError("the domain box is a single point")
    scaled = [cube.rows(np.asarray(H, dtype=float), np.asarray(h, dtype=float)) for H, h in regions]
    defects: list[PartitionDefect] = []
    alive = []
    for i, (A, b) in enumerate(scaled):
        radius, _ = cube.ball(A, b)
        if radius <= TOLERANCE:
            defects.append(PartitionDefect("empty", (i,), None, max(radius, 0.0)))
        else:
            alive.append(i)
    for n, i in enumerate(alive):
        for j in alive[n + 1:]:
            radius, centre = cube.ball(np.vstack([scaled[i][0], scaled[j][0]]),
                                       np.concatenate([scaled[i][1], scaled[j][1]]))
            if radius > TOLERANCE:
                defects.append(PartitionDefect("overlap", (i, j), cube.point(centre), radius))
    d = cube.free.size
    pieces = [(np.zeros((0, d)), np.zeros(0))]
    for i in alive:
        pieces = [p for piece in pieces for p in _subtract(cube, piece, scaled[i])]
        if not pieces:
            break
    if pieces:
        radius, centre = cube.ball(*pieces[0])
        defects.append(PartitionDefect("gap", (), cube.point(centre), radius))
    return defects
