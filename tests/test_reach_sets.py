"""Sets: support functions, maps, sums, reduction, intersection, emptiness and containment."""

from __future__ import annotations

import numpy as np
import pytest

from reach.sets import (
    Box,
    ConstrainedZonotope,
    HPolytope,
    Zonotope,
    contains,
    intersect,
    intersect_halfspaces,
    interval_hull,
    is_empty,
    linear_map,
    minkowski_sum,
    reduce_order,
    support,
    support_point,
)

RNG = np.random.default_rng(42)


def _points(Z: Zonotope, n: int = 4000) -> np.ndarray:
    xi = RNG.uniform(-1, 1, (n, Z.generators.shape[1]))
    xi[: n // 4] = np.sign(xi[: n // 4])
    return Z.center + xi @ Z.generators.T


def test_support_of_box_zonotope_polytope_agree():
    B = Box([-1, 0, 2], [1, 3, 2])
    Z = B.to_zonotope()
    P = B.to_hpolytope()
    for _ in range(20):
        d = RNG.normal(size=3)
        assert support(B, d) == pytest.approx(support(Z, d))
        assert support(P, d) == pytest.approx(support(B, d), abs=1e-9)
    assert Z.generators.shape == (3, 2)  # the degenerate axis has no generator


def test_linear_map_and_minkowski_sum_support():
    Z = Zonotope([1.0, -1.0], [[1.0, 0.5, 0.0], [0.0, 1.0, 0.3]])
    M = np.array([[2.0, 1.0], [-1.0, 3.0]])
    W = Box([-0.1, -0.2], [0.1, 0.2])
    S = minkowski_sum(linear_map(M, Z), W)
    for _ in range(20):
        d = RNG.normal(size=2)
        assert support(S, d) == pytest.approx(support(Z, M.T @ d) + support(W, d))
    P = linear_map(M, Box([0, 0], [1, 1]).to_hpolytope())
    for _ in range(10):
        d = RNG.normal(size=2)
        assert support(P, d) == pytest.approx(support(linear_map(M, Box([0, 0], [1, 1])), d), abs=1e-9)


def test_reduce_order_contains_original():
    Z = Zonotope(np.zeros(3), RNG.normal(size=(3, 30)))
    R = reduce_order(Z, 3)
    assert R.generators.shape[1] <= 9
    for _ in range(50):
        d = RNG.normal(size=3)
        assert support(R, d) >= support(Z, d) - 1e-12


def test_intersection_emptiness_with_witness():
    Z = Zonotope([0.0, 0.0], [[1.0, 1.0], [0.0, 1.0]])
    cut = intersect_halfspaces(Z, [[1.0, 0.0]], [1.5])
    assert isinstance(cut, ConstrainedZonotope)
    empty, w = is_empty(cut)
    assert not empty and w[0] <= 1.5 + 1e-9
    assert interval_hull(cut).hi[0] == pytest.approx(1.5)
    empty, w = is_empty(intersect_halfspaces(Z, [[1.0, 0.0]], [-2.5]))
    assert empty and w is None
    P = intersect(Box([0, 0], [1, 1]), HPolytope([[1.0, 1.0]], [0.5]))
    assert interval_hull(P).hi == pytest.approx([0.5, 0.5])
    assert is_empty(intersect(P, Box([0.6, 0.6], [1, 1])))[0]


def test_containment_with_witness_outside():
    outer = Box([-1, -1], [1, 1])
    inside = Zonotope([0.0, 0.0], [[0.5, 0.4], [0.0, 0.5]])
    assert contains(outer, inside) == (True, None)
    sticking = Zonotope([0.5, 0.0], [[0.5, 0.4], [0.0, 0.5]])
    ok, w = contains(outer, sticking)
    assert not ok and w[0] > 1.0
    P = HPolytope([[1.0, 1.0], [-1.0, 0.0], [0.0, -1.0]], [1.0, 0.0, 0.0])  # triangle
    ok, w = contains(P, Box([0.0, 0.0], [0.6, 0.6]))
    assert not ok and w @ np.array([1.0, 1.0]) > 1.0
    assert contains(P, Box([0.0, 0.0], [0.5, 0.5]))[0]
    ok, w = contains(outer, intersect(Box([0, 0], [3, 3]), HPolytope([[1.0, 1.0]], [1.0])))
    assert ok
    value, x = support_point(P, [1.0, 0.0])
    assert value == pytest.approx(1.0) and x == pytest.approx([1.0, 0.0])


def test_zonotope_points_inside_hull():
    Z = Zonotope([0.2, -0.3, 1.0], RNG.normal(size=(3, 7)))
    H = interval_hull(Z)
    pts = _points(Z)
    assert np.all(pts >= H.lo - 1e-12) and np.all(pts <= H.hi + 1e-12)
