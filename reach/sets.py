"""Convex sets for reachability: boxes, zonotopes, H-polytopes, constrained zonotopes.

Set operations are free functions over the set types (as in LazySets.jl):
:func:`support`, :func:`linear_map`, :func:`minkowski_sum`, :func:`interval_hull`,
:func:`reduce_order`, :func:`intersect_halfspaces`, :func:`is_empty` and
:func:`contains`; the last two return a witness point. Linear programs go
through HiGHS (:mod:`reach.lp`).

* ``Box(lo, hi)``: ``{x : lo <= x <= hi}``.
* ``Zonotope(center, generators)``: ``{c + G xi : xi in [-1, 1]^m}`` (Girard 2005).
* ``HPolytope(A, b)``: ``{x : A x <= b}``.
* ``ConstrainedZonotope(center, generators, A, b)``:
  ``{c + G xi : xi in [-1, 1]^m, A xi <= b}``, what a zonotope intersected with
  half-spaces becomes (Scott et al., Automatica 2016, with inequalities).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Union

import numpy as np
from numpy.typing import ArrayLike

from .lp import PolyhedronLP


def _vec(x: ArrayLike, what: str) -> np.ndarray:
    arr = np.array(x, dtype=float).reshape(-1)
    arr.setflags(write=False)
    return arr


def _mat(x: ArrayLike, rows: int, what: str) -> np.ndarray:
    arr = np.array(x, dtype=float)
    if arr.size == 0 and arr.ndim != 2:
        arr = arr.reshape(rows, 0)
    if arr.ndim != 2 or arr.shape[0] != rows:
        raise ValueError(f"{what}: expected {rows} rows, got shape {arr.shape}")
    arr.setflags(write=False)
    return arr


@dataclass(frozen=True)
class Box:
    """The axis-aligned box ``{x : lo <= x <= hi}`` (empty when some ``lo > hi``)."""

    lo: np.ndarray
    hi: np.ndarray

    def __post_init__(self) -> None:
        object.__setattr__(self, "lo", _vec(self.lo, "lo"))
        object.__setattr__(self, "hi", _vec(self.hi, "hi"))
        if self.lo.shape != self.hi.shape:
            raise ValueError("Box: lo and hi differ in size")

    @property
    def dim(self) -> int:
        return self.lo.size

    @property
    def center(self) -> np.ndarray:
        return (self.lo + self.hi) / 2

    @property
    def radius(self) -> np.ndarray:
        return (self.hi - self.lo) / 2

    def to_zonotope(self) -> "Zonotope":
        """The box as a zonotope with one generator per non-degenerate axis."""
        r = self.radius
        keep = np.flatnonzero(r > 0)
        G = np.zeros((self.dim, keep.size))
        G[keep, np.arange(keep.size)] = r[keep]
        return Zonotope(self.center, G)

    def to_hpolytope(self) -> "HPolytope":
        eye = np.eye(self.dim)
        return HPolytope(np.vstack([eye, -eye]), np.concatenate([self.hi, -self.lo]))


@dataclass(frozen=True)
class Zonotope:
    """The zonotope ``{c + G xi : ||xi||_inf <= 1}``; ``G`` is ``(n, m)``."""

    center: np.ndarray
    generators: np.ndarray

    def __post_init__(self) -> None:
        c = _vec(self.center, "center")
        object.__setattr__(self, "center", c)
        object.__setattr__(self, "generators", _mat(self.generators, c.size, "generators"))

    @property
    def dim(self) -> int:
        return self.center.size

    @property
    def order(self) -> float:
        return self.generators.shape[1] / max(self.dim, 1)


@dataclass(frozen=True)
class HPolytope:
    """The polyhedron ``{x : A x <= b}``."""

    A: np.ndarray
    b: np.ndarray

    def __post_init__(self) -> None:
        b = _vec(self.b, "b")
        A = np.array(self.A, dtype=float)
        if A.size == 0:
            raise ValueError("HPolytope: give at least one constraint (use Box for the whole space)")
        A = np.atleast_2d(A)
        if A.shape[0] != b.size:
            raise ValueError(f"HPolytope: A has {A.shape[0]} rows, b has {b.size}")
        A.setflags(write=False)
        object.__setattr__(self, "A", A)
        object.__setattr__(self, "b", b)

    @property
    def dim(self) -> int:
        return self.A.shape[1]


@dataclass(frozen=True)
class ConstrainedZonotope:
    """``{c + G xi : ||xi||_inf <= 1, A xi <= b}``, a zonotope cut by half-spaces."""

    center: np.ndarray
    generators: np.ndarray
    A: np.ndarray
    b: np.ndarray

    def __post_init__(self) -> None:
        c = _vec(self.center, "center")
        G = _mat(self.generators, c.size, "generators")
        b = _vec(self.b, "b")
        A = _mat(self.A, b.size, "A")
        if A.shape[1] != G.shape[1]:
            raise ValueError("ConstrainedZonotope: A must have one column per generator")
        for name, val in (("center", c), ("generators", G), ("A", A), ("b", b)):
            object.__setattr__(self, name, val)

    @property
    def dim(self) -> int:
        return self.center.size


ConvexSet = Union[Box, Zonotope, HPolytope, ConstrainedZonotope]


def _lp(S: HPolytope | ConstrainedZonotope) -> PolyhedronLP:
    if isinstance(S, HPolytope):
        n = S.dim
        return PolyhedronLP(S.A, S.b, np.full(n, -np.inf), np.full(n, np.inf))
    m = S.generators.shape[1]
    return PolyhedronLP(S.A, S.b, -np.ones(m), np.ones(m))


def support(S: ConvexSet, d: ArrayLike) -> float:
    """The support function ``rho(d) = max_{x in S} d . x`` (``-inf`` for an empty set)."""
    return support_point(S, d)[0]


def support_point(S: ConvexSet, d: ArrayLike) -> tuple[float, np.ndarray | None]:
    """The support function and a maximiser (``None`` if the set is empty or unbounded)."""
    d = np.asarray(d, dtype=float).reshape(-1)
    if isinstance(S, Box):
        if np.any(S.lo > S.hi):
            return -np.inf, None
        x = np.where(d >= 0, S.hi, S.lo)
        return float(d @ x), x
    if isinstance(S, Zonotope):
        s = np.sign(d @ S.generators)
        x = S.center + S.generators @ s
        return float(d @ x), x
    if isinstance(S, HPolytope):
        status, val, x = _lp(S).maximize(d)
        return val, x
    status, val, xi = _lp(S).maximize(S.generators.T @ d)
    if xi is None:
        return val, None
    x = S.center + S.generators @ xi
    return float(d @ x), x


def interval_hull(S: ConvexSet) -> Box:
    """The smallest box containing ``S`` (``2 n`` support evaluations)."""
    if isinstance(S, Box):
        return S
    if isinstance(S, Zonotope):
        r = np.abs(S.generators).sum(axis=1)
        return Box(S.center - r, S.center + r)
    lp = _lp(S)
    n = S.dim
    lo, hi = np.empty(n), np.empty(n)
    for i in range(n):
        e = np.zeros(n)
        e[i] = 1.0
        if isinstance(S, HPolytope):
            hi[i] = lp.maximize(e)[1]
            lo[i] = -lp.maximize(-e)[1]
        else:
            g = S.generators[i]
            hi[i] = S.center[i] + lp.maximize(g)[1]
            lo[i] = S.center[i] - lp.maximize(-g)[1]
    return Box(lo, hi)


def linear_map(M: ArrayLike, S: ConvexSet, offset: ArrayLike | None = None) -> ConvexSet:
    """The image ``M S + offset``.

    Boxes and zonotopes map to zonotopes, constrained zonotopes stay
    constrained zonotopes; an H-polytope maps to an H-polytope when ``M`` is
    square and invertible.
    """
    M = np.atleast_2d(np.asarray(M, dtype=float))
    off = np.zeros(M.shape[0]) if offset is None else np.asarray(offset, dtype=float).reshape(-1)
    if isinstance(S, Box):
        S = S.to_zonotope()
    if isinstance(S, Zonotope):
        return Zonotope(M @ S.center + off, M @ S.generators)
    if isinstance(S, ConstrainedZonotope):
        return ConstrainedZonotope(M @ S.center + off, M @ S.generators, S.A, S.b)
    if M.shape[0] != M.shape[1] or abs(np.linalg.det(M)) < 1e-300:
        raise ValueError("linear_map of an HPolytope needs an invertible square matrix")
    Minv = np.linalg.inv(M)
    A = S.A @ Minv
    return HPolytope(A, S.b + A @ off)


def minkowski_sum(X: Box | Zonotope, Y: Box | Zonotope) -> Zonotope:
    """``X + Y`` for boxes and zonotopes (concatenate the generators)."""
    X = X.to_zonotope() if isinstance(X, Box) else X
    Y = Y.to_zonotope() if isinstance(Y, Box) else Y
    return Zonotope(X.center + Y.center, np.hstack([X.generators, Y.generators]))


def reduce_order(Z: Zonotope, order: float) -> Zonotope:
    """Girard's (2005) order reduction: box the generators that matter least.

    Keeps the ``floor(order * n) - n`` generators with the largest
    ``||g||_1 - ||g||_inf`` and replaces the rest by their interval hull, so the
    result contains ``Z`` and has at most ``order * n`` generators.
    """
    n = Z.dim
    G = Z.generators
    limit = int(np.floor(order * n))
    if G.shape[1] <= limit:
        return Z
    if limit < n:
        raise ValueError(f"reduce_order: order {order} is below 1")
    score = np.abs(G).sum(axis=0) - np.abs(G).max(axis=0)
    idx = np.argsort(score)
    n_keep = limit - n
    boxed = G[:, idx[: G.shape[1] - n_keep]]
    kept = G[:, idx[G.shape[1] - n_keep:]]
    return Zonotope(Z.center, np.hstack([kept, np.diag(np.abs(boxed).sum(axis=1))]))


def intersect_halfspaces(S: ConvexSet, A: ArrayLike, b: ArrayLike) -> HPolytope | ConstrainedZonotope:
    """``S`` intersected with ``{x : A x <= b}`` (a polytope with ``S``'s own constraints added)."""
    A = np.atleast_2d(np.asarray(A, dtype=float))
    b = np.asarray(b, dtype=float).reshape(-1)
    if isinstance(S, Box):
        S = S.to_hpolytope()
    if isinstance(S, HPolytope):
        return HPolytope(np.vstack([S.A, A]), np.concatenate([S.b, b]))
    if isinstance(S, Zonotope):
        S = ConstrainedZonotope(S.center, S.generators, np.zeros((0, S.generators.shape[1])), np.zeros(0))
    return ConstrainedZonotope(
        S.center, S.generators, np.vstack([S.A, A @ S.generators]), np.concatenate([S.b, b - A @ S.center])
    )


def intersect(S: ConvexSet, P: HPolytope | Box) -> HPolytope | ConstrainedZonotope:
    """``S`` intersected with the polytope (or box) ``P``."""
    P = P.to_hpolytope() if isinstance(P, Box) else P
    return intersect_halfspaces(S, P.A, P.b)


def is_empty(S: ConvexSet) -> tuple[bool, np.ndarray | None]:
    """Whether ``S`` is empty; when it is not, a point of ``S`` as witness."""
    if isinstance(S, Box):
        return (True, None) if np.any(S.lo > S.hi) else (False, S.center.copy())
    if isinstance(S, Zonotope):
        return False, S.center.copy()
    feasible, x = _lp(S).feasible()
    if not feasible:
        return True, None
    if isinstance(S, ConstrainedZonotope):
        x = S.center + S.generators @ x
    return False, x


def contains(outer: Box | HPolytope, inner: ConvexSet, tol: float = 0.0) -> tuple[bool, np.ndarray | None]:
    """Whether ``inner`` is a subset of ``outer``.

    Checks every constraint ``a . x <= b`` of ``outer`` against the support
    function of ``inner`` (exact for H-represented ``outer``). When the answer is
    no, the witness is a point of ``inner`` outside ``outer`` (by more than
    ``tol``).
    """
    if isinstance(outer, Box):
        if isinstance(inner, (Box, Zonotope)):
            hull = interval_hull(inner)
            bad_hi = np.flatnonzero(hull.hi > outer.hi + tol)
            bad_lo = np.flatnonzero(hull.lo < outer.lo - tol)
            if bad_hi.size == 0 and bad_lo.size == 0:
                return True, None
            d = np.zeros(outer.dim)
            if bad_hi.size:
                d[bad_hi[0]] = 1.0
            else:
                d[bad_lo[0]] = -1.0
            return False, support_point(inner, d)[1]
        outer = outer.to_hpolytope()
    if isinstance(inner, (HPolytope, ConstrainedZonotope)):
        lp = _lp(inner)
        for a, bound in zip(outer.A, outer.b):
            c = a if isinstance(inner, HPolytope) else inner.generators.T @ a
            status, val, x = lp.maximize(c)
            if status == "infeasible":
                return True, None
            if isinstance(inner, ConstrainedZonotope) and x is not None:
                val += float(a @ inner.center)
                x = inner.center + inner.generators @ x
            if val > bound + tol:
                return False, x
        return True, None
    for a, bound in zip(outer.A, outer.b):
        val, x = support_point(inner, a)
        if val > bound + tol:
            return False, x
    return True, None
