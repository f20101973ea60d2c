"""Reach sets of the sampled PWA closed loop: zonotopes, splitting and aggregation.

See :class:`reach.algorithms.ZonotopePWA`. One step maps a zonotope to a
zonotope enclosing all its successors. Inside one region (checked with the
support function) the map is exact, ``F_i X + g_i``, with the mode's
disturbance box added as new generators. A set meeting several regions is
split: for each region it meets (an LP on the constrained zonotope
``X cap R_i`` decides) the piece is enclosed by ``X`` or, with
``refine_pieces``, by ``c + G xi`` with ``xi`` over the interval hull of its
feasible coefficients (``2 m`` LPs); the pieces' images are aggregated into one zonotope, the mean map applied exactly and the
modes' differences boxed (:func:`successor`). A set whose regressors leave
the model's domain box is an error (:class:`reach.errors.ModelDomainError`),
never cut. Held exogenous regressors (:mod:`reach.held`) add their steps as shared generators and are
cut back to their bounds, which every state keeps to. With an uncertain actuator gain the torque-error states are reset,
before and after each step, to the box the current set's commands allow
(:func:`gain_error_box`).
"""

from __future__ import annotations

import numpy as np

from .algorithms import ZonotopePWA
from .controller import PWALoop
from .errors import ModelDomainError
from .held import within_exogenous_bounds
from .lp import PolyhedronLP
from .sets import Box, Zonotope, interval_hull, reduce_order


def _check_domain(loop: PWALoop, X: Zonotope, k: int) -> None:
    pc = loop.phi_map @ X.center + loop.phi_offset
    pr = np.abs(loop.phi_map @ X.generators).sum(axis=1)
    lo, hi = pc - pr, pc + pr
    tol = 1e-9 * (1.0 + np.abs(loop.domain_hi - loop.domain_lo))
    bad = np.flatnonzero((lo < loop.domain_lo - tol) | (hi > loop.domain_hi + tol))
    if bad.size:
        i = bad[0]
        raise ModelDomainError(
            f"step {k} (t = {k * loop.dt:.6g} s): regressor {loop.regressors[i]} ranges over "
            f"[{lo[i]:.6g}, {hi[i]:.6g}], outside the model's domain [{loop.domain_lo[i]:.6g}, "
            f"{loop.domain_hi[i]:.6g}]"
        )


def _piece(X: Zonotope, H: np.ndarray, h: np.ndarray, refine: bool) -> Zonotope | None:
    """A zonotope enclosing ``X cap {H x <= h}``, or ``None`` when that is empty.

    Without ``refine`` the enclosure is ``X`` itself (one LP, for emptiness).
    """
    G = X.generators
    m = G.shape[1]
    if m == 0:
        return X if np.all(H @ X.center <= h + 1e-12) else None
    lp = PolyhedronLP(H @ G, h - H @ X.center, -np.ones(m), np.ones(m))
    feasible, _ = lp.feasible()
    if not feasible:
        return None
    if not refine:
        return X
    lo, hi = np.empty(m), np.empty(m)
    for j in range(m):
        e = np.zeros(m)
        e[j] = 1.0
        hi[j] = min(1.0, lp.maximize(e)[1])
        lo[j] = max(-1.0, -lp.maximize(-e)[1])
    xc, xr = (lo + hi) / 2, (hi - lo) / 2
    return Zonotope(X.center + G @ xc, G * xr)


def gain_error_box(loop: PWALoop, X: Zonotope) -> Zonotope:
    """``X`` with its torque-error states (an uncertain actuator) set to ``|e| <= err_gain @ max |u| + err_offset``.

    The error states are driven by nothing (their rows of every mode's map
    are zero) and only their own generators touch them, so they can be
    replaced: for every ``z`` in ``X`` and every admissible gain error ``D``,
    ``D u(z)`` lies in the new box, ``u`` the controller's command over ``X``.
    Without gain uncertainty ``X`` is returned as it is.
    """
    if not loop.n_err:
        return X
    U = loop.raw_command_map
    u0 = 0.0 if loop.raw_command_offset is None else loop.raw_command_offset
    umax = np.abs(U @ X.center + u0) + np.abs(U @ X.generators).sum(axis=1)
    e = loop.error_bound(umax)
    rows = np.arange(loop.err_slice.start, loop.err_slice.stop)
    c = X.center.copy()
    c[rows] = 0.0
    G = X.generators.copy()
    G[rows] = 0.0
    E = np.zeros((X.dim, rows.size))
    E[rows, np.arange(rows.size)] = e
    return Zonotope(c, np.hstack([G, E]))


def successor(loop: PWALoop, X: Zonotope, k: int, refine: bool = False) -> tuple[Zonotope, int]:
    """A zonotope enclosing every successor of ``X`` (disturbance included), and the number of modes met.

    See :func:`successor_modes`.
    """
    out, met = successor_modes(loop, X, k, refine)
    return out, len(met)


def successor_modes(loop: PWALoop, X: Zonotope, k: int, refine: bool = False) -> tuple[Zonotope, tuple[int, ...]]:
    """A zonotope enclosing every successor of ``X`` (disturbance included), and the indices of the modes met.

    Inside one region the map is exact. Across regions, with ``F``, ``g`` the
    mean of the active modes' maps and ``X_i`` the enclosure of ``X cap R_i``,
    every successor of a point of ``X_i`` is ``F x + g + (F_i - F) x + (g_i - g) + w``,
    which lies in ``F X + g`` plus the interval hull, over ``i``, of
    ``(F_i - F) X_i + g_i - g + W_i``.
    """
    X = gain_error_box(loop, X)
    _check_domain(loop, X, k)
    c, G = X.center, X.generators
    active = []
    met = []
    for i, mode in enumerate(loop.modes):
        HG = np.abs(mode.H @ G).sum(axis=1)
        Hc = mode.H @ c
        if np.any(Hc - HG > mode.h + 1e-12):
            continue
        piece = X if np.all(Hc + HG <= mode.h) else _piece(X, mode.H, mode.h, refine)
        if piece is not None:
            active.append((mode, piece))
            met.append(i)
    if not active:
        raise ModelDomainError(f"step {k} (t = {k * loop.dt:.6g} s): the reach set meets no region")
    if len(active) == 1:
        m, _ = active[0]
        F, g = m.F, m.g
        lo, hi = m.noise_lo, m.noise_hi
    else:
        F = np.mean([m.F for m, _ in active], axis=0)
        g = np.mean([m.g for m, _ in active], axis=0)
        los, his = [], []
        for m, piece in active:
            D = m.F - F
            cen = D @ piece.center + m.g - g
            rad = np.abs(D @ piece.generators).sum(axis=1)
            los.append(cen - rad + m.noise_lo)
            his.append(cen + rad + m.noise_hi)
        lo, hi = np.min(los, axis=0), np.max(his, axis=0)
    shared = [] if loop.noise_generators is None else [loop.noise_generators]
    out = Zonotope(F @ c + g + (lo + hi) / 2, np.hstack([F @ G, np.diag((hi - lo) / 2), *shared]))
    return gain_error_box(loop, within_exogenous_bounds(loop, out)), tuple(met)


def compact(Z: Zonotope, alg: ZonotopePWA) -> Zonotope:
    """``Z`` without zero generators, reduced to order ``alg.max_order`` when above it."""
    G = Z.generators
    G = G[:, np.abs(G).sum(axis=0) > 1e-300]
    Z = Zonotope(Z.center, G)
    if G.shape[1] > alg.max_order * Z.dim:
        Z = reduce_order(Z, alg.max_order)
    return Z


def reach_steps(loop: PWALoop, X0: Box, k0: int, n_steps: int, alg: ZonotopePWA):
    """Reach sets over ``n_steps`` samples from step ``k0``.

    Returns
    -------
    t, lo, hi, end, modes_met
        Sample times (``n_steps + 1``, the first is ``k0 dt``), the interval
        hull of the reach set per sample, the final zonotope, and the number
        of modes the set met per step.
    """
    n = X0.dim
    t = (k0 + np.arange(n_steps + 1)) * loop.dt
    lo = np.empty((n_steps + 1, n))
    hi = np.empty((n_steps + 1, n))
    X = X0.to_zonotope()
    lo[0], hi[0] = X0.lo, X0.hi
    met = []
    for s in range(n_steps):
        X, m = successor(loop, X, k0 + s, alg.refine_pieces)
        met.append(m)
        X = compact(X, alg)
        H = interval_hull(X)
        lo[s + 1], hi[s + 1] = H.lo, H.hi
    return t, lo, hi, X, met
