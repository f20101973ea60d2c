"""Exogenous regressors that are held between samples: the PWA loop in coordinates of its equilibrium.

:func:`reach.controller.pwa_loop` lets every exogenous regressor (the body
velocity, the disturbance state ``d`` of :mod:`ident.pwa.observer`) take any
value of its bounds at every sample: a disturbance that jumps between its
extremes every 10 ms. On the real flights they move slowly (the observer's
``d`` is a 20-row mean; the velocity changes by a few cm/s per sample), and a
verification that allows the jumps proves nothing on a model whose disturbance
box is wide (on jana, ``d_q`` spans 0.67 rad/s per sample: a body-fixed trim
of -0.15 to -0.24 that differs from flight to flight).

:func:`held_loop` makes each exogenous regressor ``w_j`` a state that is held
and moves by at most ``step_j`` per sample, ``w_{k+1} = w_k + Delta_k``,
``|Delta_j| <= step_j``, and stays within its bounds (the assumption the
model's domain box already makes; a reach set is cut back to the bounds on
those coordinates alone, which encloses every successor that keeps to them).

For a held ``w`` the other states settle at an equilibrium that depends on
it: the integrators at the value that commands the trim torque against
``c + d + E v``, the lagged torques and the previous commands at that
command. A box that starts the integrators at zero for every ``w`` starts
most of them far from it, and its transient leaves the domain. The loop is
therefore written in the coordinates

    delta z_n = z_n - (L w + l),   w unchanged,

``z_n`` the integrators, the torque-error, lagged-torque and previous-command
states, ``z_n^*(w) = L w + l`` their equilibrium in the first mode for the
rates at zero. The outputs (the rates, the monitors' variables) are not
moved. The change is exact and invertible (``z = P delta z + p``), so a set
in the new coordinates encloses exactly the states it stands for; the
equilibrium only makes the box ``delta z_n = 0`` (every state at the
equilibrium of its ``w``) a box. The steps of ``w`` enter as the generators
``step_j (e_j - L e_j)`` (:attr:`reach.controller.PWALoop.noise_generators`).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
from numpy.typing import ArrayLike

from .controller import PWALoop, PWALoopMode
from .errors import ModelDomainError, SpecificationError
from .sets import Zonotope


def held_loop(loop: PWALoop, step: ArrayLike) -> PWALoop:
    """The loop with its exogenous regressors held, each moving by at most ``step`` per sample.

    Parameters
    ----------
    loop
        A sampled loop of :func:`reach.controller.pwa_loop` with exogenous regressors that are free.
    step
        Largest change per sample of each exogenous regressor, in the order of
        ``loop.names[loop.exog_slice]`` (0: constant; non-negative, finite).

    Returns
    -------
    PWALoop
        The loop in the coordinates of the module docstring, with ``exog_step``
        set; its states keep their names (the integrators, lagged torques and
        previous commands are deviations from their equilibrium).

    Raises
    ------
    SpecificationError
        If the loop is held already, has no exogenous regressor, a step is
        negative or not finite, or the first mode has no equilibrium for a held
        input (a closed loop with an eigenvalue 1).
    """
    if loop.exog_step is not None:
        raise SpecificationError("the loop's exogenous regressors are held already")
    ex = np.arange(loop.exog_slice.start, loop.exog_slice.stop)
    if ex.size == 0:
        raise SpecificationError("the loop has no exogenous regressor to hold")
    step = np.asarray(step, dtype=float).reshape(-1)
    if step.size != ex.size or not np.all(np.isfinite(step)) or np.any(step < 0):
        raise SpecificationError(f"exogenous steps: give {ex.size} finite non-negative values, got {step.tolist()}")
    n = len(loop.names)
    free = np.setdiff1d(np.arange(n), ex)

    def holding(mode: PWALoopMode) -> tuple[np.ndarray, np.ndarray]:
        F, g = mode.F.copy(), mode.g.copy()
        F[ex] = 0.0
        F[ex, ex] = 1.0
        g[ex] = 0.0
        return F, g

    F0, g0 = holding(loop.modes[0])
    A = np.eye(free.size) - F0[np.ix_(free, free)]
    if np.linalg.cond(A) > 1e12:
        raise SpecificationError("the closed loop has no equilibrium for a held input (an eigenvalue at 1)")
    L = np.linalg.solve(A, F0[np.ix_(free, ex)])
    l = np.linalg.solve(A, g0[free])
    rows = free >= loop.n_out                      # every state but the outputs and the held regressors
    P = np.eye(n)
    P[np.ix_(free[rows], ex)] = L[rows]
    p = np.zeros(n)
    p[free[rows]] = l[rows]
    P_inv = _inverse(P)
    modes = []
    for mode in loop.modes:
        F, g = holding(mode)
        noise_lo, noise_hi = mode.noise_lo.copy(), mode.noise_hi.copy()
        noise_lo[ex] = noise_hi[ex] = 0.0
        modes.append(PWALoopMode(F=P_inv @ F @ P, g=P_inv @ (F @ p + g - p), H=mode.H @ P, h=mode.h - mode.H @ p,
                                 noise_lo=noise_lo, noise_hi=noise_hi))
    N = P_inv[:, ex] * step[None, :]
    raw, raw_offset = loop.raw_command_map, loop.raw_command_offset
    if raw is not None:
        raw_offset = (np.zeros(raw.shape[0]) if raw_offset is None else raw_offset) + raw @ p
        raw = raw @ P
    return replace(loop, modes=tuple(modes), phi_map=loop.phi_map @ P, phi_offset=loop.phi_offset + loop.phi_map @ p,
                   command_map=None if loop.command_map is None else loop.command_map @ P,
                   command_offset=None if loop.command_offset is None else loop.command_offset + loop.command_map @ p,
                   raw_command_map=raw, raw_command_offset=raw_offset, noise_generators=N, exog_step=step,
                   equilibrium=(P, p))


def _inverse(P: np.ndarray) -> np.ndarray:
    """The inverse of the coordinate change ``P = I + E``: ``E`` maps the held regressors onto the other states
    only, so ``E^2 = 0`` and ``P^-1 = I - E``."""
    return 2 * np.eye(P.shape[0]) - P


def within_exogenous_bounds(loop: PWALoop, X: Zonotope) -> Zonotope:
    """``X`` with its held exogenous coordinates cut back to their bounds (``X`` itself when inside, or not held).

    Every state the loop can reach keeps its exogenous regressors within
    ``exog_lo .. exog_hi``; where ``X``'s interval on such a coordinate leaves
    them, the coordinate is replaced by its interval cut to the bounds,
    independent of the others. The result holds every point of ``X`` whose
    exogenous coordinates are within their bounds.
    """
    if loop.exog_step is None:
        return X
    rows = np.arange(loop.exog_slice.start, loop.exog_slice.stop)
    c, G = X.center, X.generators
    rad = np.abs(G[rows]).sum(axis=1)
    lo, hi = c[rows] - rad, c[rows] + rad
    out = (lo < loop.exog_lo) | (hi > loop.exog_hi)
    if not out.any():
        return X
    cut = rows[out]
    new_lo, new_hi = np.maximum(lo[out], loop.exog_lo[out]), np.minimum(hi[out], loop.exog_hi[out])
    if np.any(new_lo > new_hi):
        raise ModelDomainError(f"held exogenous regressor(s) {[loop.names[i] for i in cut[new_lo > new_hi]]} "
                               "left their bounds entirely")
    c = c.copy()
    G = G.copy()
    c[cut] = (new_lo + new_hi) / 2
    G[cut] = 0.0
    E = np.zeros((X.dim, cut.size))
    E[cut, np.arange(cut.size)] = (new_hi - new_lo) / 2
    return Zonotope(c, np.hstack([G, E]))


def cut_to_bounds(loop: PWALoop, Z: np.ndarray) -> np.ndarray:
    """States (rows) of a held loop with their exogenous regressors clipped to their bounds, the original states
    unchanged (the deviations move with the equilibrium: ``-L`` times the clip); ``Z`` itself when not held.

    A step ``Delta`` that would leave the bounds becomes the admissible step to the bound, no larger.
    """
    if loop.exog_step is None:
        return Z
    ex = loop.exog_slice
    P, _ = loop.equilibrium
    shift = np.clip(Z[:, ex], loop.exog_lo, loop.exog_hi) - Z[:, ex]
    return Z + shift @ _inverse(P)[:, ex].T


def to_original(loop: PWALoop, Z: np.ndarray) -> np.ndarray:
    """States (rows) of a held loop in the original coordinates: the integrators etc. as they are, not deviations."""
    if loop.equilibrium is None:
        return np.asarray(Z, dtype=float)
    P, p = loop.equilibrium
    return np.asarray(Z, dtype=float) @ P.T + p
