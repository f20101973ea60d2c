"""McCormick relaxations of the bilinear rate couplings, on one cell or k x k cells.

The rate loop has three bilinear terms, ``B1 = q r``, ``B2 = p r``, ``B3 = p q``.
Over a cell ``[xL, xU] x [yL, yU]`` the product ``B = x y`` satisfies the
McCormick envelope (da Cunha 2015, eqs. 13-14; McCormick 1976)::

    B >= xL y + yL x - xL yL        B <= xU y + yL x - xU yL
    B >= xU y + yU x - xU yU        B <= xL y + yU x - xL yU

that is ``L(x, y) <= B <= U(x, y)`` with ``L`` the max of the two lower planes
(convex) and ``U`` the min of the two upper planes (concave). The gap ``U - L``
is largest at the cell centre, ``(xU - xL)(yU - yL) / 2`` in total, so MC1 on
``[-1, 1]^2`` leaves ``B`` free in ``[-1, 1]`` at the origin: it can prove
boundedness, not convergence to zero.

The envelope holds **only inside its box**: the relaxation carries its
validity box, and a reach set that leaves it is an error
(:class:`reach.errors.RelaxationBoxError`), never cut by an invariant.

A partition into ``k x k`` cells of each product's box (``k = 1``: MC1,
``k = 2``: MC4 in the benchmark's terms) tightens the gap by ``k^2``.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from .errors import SpecificationError

#: For each coupling B_j, the indices (into p, q, r) of its two factors.
RATE_PRODUCTS: tuple[tuple[int, int], ...] = ((1, 2), (0, 2), (0, 1))
#: Most cells per factor (``cells:32`` takes about 15 s of CPU on the paper's loop; the cost grows as ``k^2``).
MAX_CELLS = 32


def _planes(xL, xU, yL, yU):
    """Coefficients (a, b, c) of the four planes ``a x + b y + c`` (lower1, lower2, upper1, upper2)."""
    return (
        (yL, xL, -xL * yL),
        (yU, xU, -xU * yU),
        (yL, xU, -xU * yL),
        (yU, xL, -xL * yU),
    )


def envelope(x: ArrayLike, y: ArrayLike, xL, xU, yL, yU) -> tuple[np.ndarray, np.ndarray]:
    """The McCormick bounds ``(L, U)`` of ``x y`` at points ``(x, y)`` of the cell."""
    x, y = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
    (a1, b1, c1), (a2, b2, c2), (a3, b3, c3), (a4, b4, c4) = _planes(xL, xU, yL, yU)
    L = np.maximum(a1 * x + b1 * y + c1, a2 * x + b2 * y + c2)
    U = np.minimum(a3 * x + b3 * y + c3, a4 * x + b4 * y + c4)
    return L, U


def _range_on_rect(xL, xU, yL, yU, x0, x1, y0, y1) -> tuple[np.ndarray, np.ndarray]:
    """``min L`` and ``max U`` over the rectangles ``[x0, x1] x [y0, y1]`` (inside their cells).

    All arguments are arrays of the same shape (one entry per cell). ``L`` is a
    max of two planes, so its minimum over a rectangle is at a corner or where
    the ridge ``plane1 = plane2`` crosses an edge; likewise the maximum of ``U``.
    """
    corners_x = np.stack([x0, x0, x1, x1], axis=-1)
    corners_y = np.stack([y0, y1, y0, y1], axis=-1)
    dx, dy = xU - xL, yU - yL

    def ridge_points(sx: float, kappa):
        # ridge: dy * x + sx * dx * y = kappa; crossing of the four edges
        px, py = [], []
        with np.errstate(divide="ignore", invalid="ignore"):
            for xe in (x0, x1):
                ye = (kappa - dy * xe) / (sx * dx)
                ok = (dx > 0) & (ye >= y0) & (ye <= y1)
                px.append(np.where(ok, xe, np.nan))
                py.append(np.where(ok, ye, np.nan))
            for ye in (y0, y1):
                xe = (kappa - sx * dx * ye) / dy
                ok = (dy > 0) & (xe >= x0) & (xe <= x1)
                px.append(np.where(ok, xe, np.nan))
                py.append(np.where(ok, ye, np.nan))
        return np.stack(px, axis=-1), np.stack(py, axis=-1)

    # lower planes equal where dy x + dx y = xU yU - xL yL
    lx, ly = ridge_points(1.0, xU * yU - xL * yL)
    # upper planes equal where -dy x + dx y = xU yL - xL yU  <=>  dy x - dx y = xL yU - xU yL
    ux, uy = ridge_points(-1.0, xL * yU - xU * yL)
    e = (slice(None),) * np.ndim(x0) + (None,)
    cand_lx = np.concatenate([corners_x, lx], axis=-1)
    cand_ly = np.concatenate([corners_y, ly], axis=-1)
    cand_ux = np.concatenate([corners_x, ux], axis=-1)
    cand_uy = np.concatenate([corners_y, uy], axis=-1)
    L, _ = envelope(cand_lx, cand_ly, xL[e], xU[e], yL[e], yU[e])
    _, U = envelope(cand_ux, cand_uy, xL[e], xU[e], yL[e], yU[e])
    return np.nanmin(L, axis=-1), np.nanmax(U, axis=-1)


@dataclass(frozen=True)
class McCormickRelaxation:
    """McCormick relaxation of the three rate couplings over a validity box.

    Attributes
    ----------
    box_lo, box_hi
        The validity box of ``(p, q, r)``: the envelopes hold only inside it.
    k
        Cells per factor: each product's box is split into ``k x k`` equal cells.
    products
        Factor indices of each coupling (default ``B1 = q r, B2 = p r, B3 = p q``).
    """

    box_lo: np.ndarray
    box_hi: np.ndarray
    k: int = 1
    products: tuple[tuple[int, int], ...] = RATE_PRODUCTS

    def __post_init__(self) -> None:
        lo = np.array(self.box_lo, dtype=float).reshape(3)
        hi = np.array(self.box_hi, dtype=float).reshape(3)
        if np.any(lo >= hi):
            raise SpecificationError(f"McCormick box must have lo < hi, got {lo} .. {hi}")
        if not 1 <= int(self.k) <= MAX_CELLS:
            raise SpecificationError(f"McCormick cells per factor must be within 1..{MAX_CELLS}, got {self.k}")
        if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi))):
            raise SpecificationError(f"McCormick box must be finite, got {lo} .. {hi}")
        lo.setflags(write=False)
        hi.setflags(write=False)
        object.__setattr__(self, "box_lo", lo)
        object.__setattr__(self, "box_hi", hi)
        object.__setattr__(self, "k", int(self.k))
        edges = tuple(np.linspace(lo[i], hi[i], int(self.k) + 1) for i in range(3))
        object.__setattr__(self, "_edges", edges)

    @property
    def name(self) -> str:
        return {1: "mc1", 2: "mc4"}.get(self.k, f"cells:{self.k}")

    def edges(self, axis: int) -> np.ndarray:
        """Cell boundaries along factor ``axis`` (0: p, 1: q, 2: r)."""
        return self._edges[axis]

    def cells(self, j: int) -> list[tuple[float, float, float, float]]:
        """The cells ``(xL, xU, yL, yU)`` of product ``j``."""
        a, b = self.products[j]
        ea, eb = self.edges(a), self.edges(b)
        return [(ea[i], ea[i + 1], eb[m], eb[m + 1]) for i in range(self.k) for m in range(self.k)]

    def input_bounds(self, lo: ArrayLike, hi: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
        """Bounds of ``(B1, B2, B3)`` over all states with ``(p, q, r)`` in ``[lo, hi]``.

        ``[lo, hi]`` must lie in the validity box (callers clip it and check
        their reach sets separately). The result is the hull, over every cell
        the rectangle meets, of ``[min L, max U]`` on the rectangle's part in
        that cell: a sound interval for ``B_j`` whichever cell's envelope
        applies (the aggregation of all active cell modes).
        """
        lo = np.asarray(lo, dtype=float)
        hi = np.asarray(hi, dtype=float)
        parts = []
        owner = []
        for j, (a, b) in enumerate(self.products):
            ea, eb = self.edges(a), self.edges(b)
            ia = np.flatnonzero((ea[1:] >= lo[a]) & (ea[:-1] <= hi[a]))
            ib = np.flatnonzero((eb[1:] >= lo[b]) & (eb[:-1] <= hi[b]))
            I = np.repeat(ia, ib.size)
            M = np.tile(ib, ia.size)
            parts.append(np.stack([ea[I], ea[I + 1], eb[M], eb[M + 1],
                                   np.full(I.size, lo[a]), np.full(I.size, hi[a]),
                                   np.full(I.size, lo[b]), np.full(I.size, hi[b])]))
            owner.append(np.full(I.size, j))
        P = np.concatenate(parts, axis=1)
        xL, xU, yL, yU = P[0], P[1], P[2], P[3]
        mn, mx = _range_on_rect(xL, xU, yL, yU, np.maximum(xL, P[4]), np.minimum(xU, P[5]),
                                np.maximum(yL, P[6]), np.minimum(yU, P[7]))
        who = np.concatenate(owner)
        wlo = np.array([mn[who == j].min() for j in range(3)])
        whi = np.array([mx[who == j].max() for j in range(3)])
        # widen by a few ulps of the box: candidate points on the ridges are computed in floating point
        pad = 1e-12 * (1.0 + np.abs(self.box_lo).max() + np.abs(self.box_hi).max()) ** 2
        return wlo - pad, whi + pad

    def pointwise(self, pqr: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
        """Envelope ``(L, U)`` of each coupling at points ``pqr`` (shape (..., 3)) inside the box.

        A point on a cell boundary gets the envelope of one adjacent cell
        (both are exact there).
        """
        pqr = np.asarray(pqr, dtype=float)
        L = np.empty(pqr.shape[:-1] + (3,))
        U = np.empty_like(L)
        width = (self.box_hi - self.box_lo) / self.k
        cell = np.clip(((pqr - self.box_lo) // width).astype(int), 0, self.k - 1)
        lo = self.box_lo + cell * width
        hi = lo + width
        for j, (a, b) in enumerate(self.products):
            L[..., j], U[..., j] = envelope(pqr[..., a], pqr[..., b], lo[..., a], hi[..., a], lo[..., b], hi[..., b])
        return L, U

    def constraints(self, j: int, cell: tuple[float, float, float, float]) -> list[tuple[float, float, float, str]]:
        """The four McCormick inequalities of product ``j`` on ``cell`` as ``(a, b, c, sense)``.

        ``sense`` is ``">="`` or ``"<="`` for ``B_j  sense  a x + b y + c``.
        """
        planes = _planes(*cell)
        return [(*planes[0], ">="), (*planes[1], ">="), (*planes[2], "<="), (*planes[3], "<=")]


_CELLS = re.compile(r"^cells:(\d+)$")


def parse_relax(text: str, box_lo: ArrayLike = (-1, -1, -1), box_hi: ArrayLike = (1, 1, 1)) -> McCormickRelaxation:
    """``"mc1"`` (one cell), ``"mc4"`` (2 x 2 cells) or ``"cells:K"`` (K x K cells)."""
    t = text.strip().lower()
    if t == "mc1":
        k = 1
    elif t == "mc4":
        k = 2
    else:
        m = _CELLS.match(t)
        if not m:
            raise SpecificationError(f"--relax: expected mc1, mc4 or cells:K, got {text!r}")
        k = int(m.group(1))
    return McCormickRelaxation(np.asarray(box_lo, float), np.asarray(box_hi, float), k)
