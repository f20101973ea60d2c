"""The continuous flowpipe scheme on random stiff systems: every trajectory stays inside."""

from __future__ import annotations

import numpy as np
import pytest

from reach.algorithms import TaylorZonotope
from reach.continuous import AffineInclusion, flowpipe
from reach.sets import Box


def _random_system(rng, n=4, m=2, stiff=200.0):
    """A stable system with poles spread from -1 to -stiff and a rotation, plus a constant drift."""
    Q, _ = np.linalg.qr(rng.normal(size=(n, n)))
    D = np.diag(-np.geomspace(1.0, stiff, n))
    D[0, 1], D[1, 0] = 30.0, -30.0
    A = Q @ D @ Q.T
    return A, rng.normal(size=(n, m)), rng.normal(size=n) * 0.5


@pytest.mark.parametrize("seed,step", [(0, 1e-3), (1, 5e-3), (2, 2e-2)])
def test_random_trajectories_inside_flowpipe(seed, step):
    rng = np.random.default_rng(seed)
    A, E, c = _random_system(rng)
    n, m = E.shape
    system = AffineInclusion(A, E, c, tuple(f"x{i}" for i in range(n)), w_lo=-np.ones(m), w_hi=np.ones(m))
    X0 = Box(-np.ones(n) * 0.5, np.ones(n))
    n_steps = int(round(1.0 / step))
    seg, end = flowpipe(system, X0.to_zonotope(), 0.0, n_steps, TaylorZonotope(step=step, chunk=10))
    # trajectories: random corners/points, inputs switching at random times between corners of W
    N, sub = 2000, 5
    dt = step / sub
    X = X0.lo + rng.random((N, n)) * (X0.hi - X0.lo)
    X[:200] = np.where(rng.random((200, n)) < 0.5, X0.lo, X0.hi)
    w = np.where(rng.random((N, m)) < 0.5, -1.0, 1.0)
    worst = 0.0
    for k in range(n_steps * sub):
        row = k // sub
        worst = max(worst, float(np.max(seg.lo[row] - X)), float(np.max(X - seg.hi[row])))
        flip = rng.random((N, m)) < 0.2
        w = np.where(flip, -w, w)
        f = lambda Y: Y @ A.T + w @ E.T + c  # noqa: E731  (w held over the RK4 step)
        k1 = f(X)
        k2 = f(X + 0.5 * dt * k1)
        k3 = f(X + 0.5 * dt * k2)
        k4 = f(X + dt * k3)
        X = X + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    assert worst <= 1e-9
    # the end set contains the end states
    r = np.abs(end.generators).sum(axis=1)
    assert np.all(X >= end.center - r - 1e-9) and np.all(X <= end.center + r + 1e-9)
    # a long step does not blow the sets up (it is sub-divided where the Taylor bound would be loose)
    fine, _ = flowpipe(system, X0.to_zonotope(), 0.0, 1000, TaylorZonotope(step=1e-3, chunk=10))
    assert np.all(seg.hi[-1] - seg.lo[-1] <= 1.3 * (fine.hi[-1] - fine.lo[-1]))
