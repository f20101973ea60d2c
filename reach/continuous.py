"""Flowpipes of ``x' = A x + E w + c`` with ``w(t)`` in a (possibly state-dependent) box.

See :class:`reach.algorithms.TaylorZonotope` for the scheme and its soundness
argument. State-dependent input bounds (the McCormick relaxation: the range of
``B`` depends on where ``(p, q, r)`` is) are handled per step with an a priori
enclosure ``R`` of the watched states: the input box is computed on ``R``
clipped to the relaxation's validity box, the step's interval set ``Omega`` is
computed with it, and the step is accepted only when ``Omega`` lies in ``R``
(else ``R`` is enlarged and the step redone) and in the validity box (else
:class:`reach.errors.RelaxationBoxError`). Soundness: replace each coupling by
its value at the state clipped to ``R`` cap box; that system's trajectories
have their input in the box used, hence lie in ``Omega``, hence in
``R`` cap box, where they coincide with the true (or relaxed) system's.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from scipy.linalg import expm

from .algorithms import TaylorZonotope
from .errors import ReachError, RelaxationBoxError
from .sets import Zonotope, reduce_order

InputBounds = Callable[[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]]


@dataclass(frozen=True)
class AffineInclusion:
    """``x' = A x + E w + c`` with ``w(t)`` in ``[w_lo, w_hi]`` or in ``input_bounds(R)``.

    Attributes
    ----------
    A, E, c
        System matrices (``n x n``, ``n x m``, ``n``).
    names
        State names.
    w_lo, w_hi
        Constant input bounds (used when ``input_bounds`` is ``None``).
    input_bounds
        ``(lo, hi) -> (w_lo, w_hi)``: input bounds valid whenever the watched
        states lie in ``[lo, hi]`` (inside the validity box).
    watch
        Indices of the states ``input_bounds`` depends on.
    valid_lo, valid_hi
        Validity box of ``input_bounds`` on the watched states; leaving it is a
        :class:`RelaxationBoxError`.
    """

    A: np.ndarray
    E: np.ndarray
    c: np.ndarray
    names: tuple[str, ...]
    w_lo: np.ndarray | None = None
    w_hi: np.ndarray | None = None
    input_bounds: InputBounds | None = None
    watch: tuple[int, ...] = ()
    valid_lo: np.ndarray | None = None
    valid_hi: np.ndarray | None = None
    _cache: dict = field(default_factory=dict, compare=False, repr=False)

    def matrices(self, h: float) -> "StepMatrices":
        """The per-step matrices for step ``h`` (cached)."""
        if h not in self._cache:
            self._cache[h] = StepMatrices(self.A, self.E, self.c, h)
        return self._cache[h]


class GridCachedBounds:
    """Input bounds on a rectangle, evaluated on its outward rounding to a grid and cached.

    Bounds valid on a larger rectangle are valid on a smaller one, so rounding
    ``lo`` down and ``hi`` up to a grid of ``cells`` steps across the validity
    box keeps them sound, and the grid makes repeated look-ups cheap.
    """

    def __init__(self, bounds: InputBounds, valid_lo: np.ndarray, valid_hi: np.ndarray, cells: int = 512) -> None:
        self._bounds = bounds
        self._lo = np.asarray(valid_lo, dtype=float)
        self._step = (np.asarray(valid_hi, dtype=float) - self._lo) / cells
        self._cells = cells
        self._cache: dict[tuple[int, ...], tuple[np.ndarray, np.ndarray]] = {}

    def __call__(self, lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        # the 1e-9 cell margin keeps the rounding outward despite floating-point division
        i_lo = np.clip(np.floor((lo - self._lo) / self._step - 1e-9), 0, self._cells).astype(int)
        i_hi = np.clip(np.ceil((hi - self._lo) / self._step + 1e-9), 0, self._cells).astype(int)
        key = tuple(i_lo) + tuple(i_hi)
        hit = self._cache.get(key)
        if hit is None:
            hit = self._bounds(self._lo + i_lo * self._step, self._lo + i_hi * self._step)
            self._cache[key] = hit
        return hit


class StepMatrices:
    """``e^{Ah}``, ``Gamma = int_0^h e^{As} ds``, ``I + hA`` and the remainder matrices."""

    def __init__(self, A: np.ndarray, E: np.ndarray, c: np.ndarray, h: float) -> None:
        n = A.shape[0]
        self.h = h
        self.Phi = expm(A * h)
        aug = np.zeros((2 * n, 2 * n))
        aug[:n, :n] = A
        aug[:n, n:] = np.eye(n)
        Gamma = expm(aug * h)[:n, n:]
        self.Psi = np.eye(n) + h * A
        absA = np.abs(A)
        eabs = expm(absA * h)
        self.K1 = 0.5 * absA @ absA @ eabs
        self.K2 = 0.5 * absA @ eabs
        absE = np.abs(E)
        self.absE = absE
        self.E = E
        self.c = c
        self.GE = Gamma @ E
        self.Gc = Gamma @ c
        D = absA @ eabs @ absE
        definite = absE > h * D
        self.Iabs = np.where(definite, np.abs(self.GE), h * absE + 0.5 * h * h * D)
        self.K_c = self.K2 @ np.abs(c)


@dataclass
class Segment:
    """The interval hulls of a flowpipe piece: one row per time step."""

    t_lo: np.ndarray
    t_hi: np.ndarray
    lo: np.ndarray
    hi: np.ndarray


def substeps(A: np.ndarray, h: float, max_bloat: float) -> int:
    """Sub-steps per step so that the interval set's Taylor bloat ``h^2 K1`` stays below ``max_bloat``.

    ``K1 = 1/2 |A|^2 e^{|A| h}`` multiplies ``|x|`` in the remainder; its largest
    row sum times ``h^2`` is the relative bloat of a step.
    """
    absA = np.abs(A)
    m = 1
    while m < 4096:
        hs = h / m
        bloat = (0.5 * hs * hs * absA @ absA @ expm(absA * hs)).sum(axis=1).max()
        if bloat <= max_bloat:
            return m
        m *= 2
    return m


def flowpipe(
    system: AffineInclusion,
    X0: Zonotope,
    t0: float,
    n_steps: int,
    alg: TaylorZonotope,
) -> tuple[Segment, Zonotope]:
    """Reach sets over ``[t0, t0 + n_steps h]``, one interval hull per step ``h = alg.step``.

    When ``h`` is too long for a tight interval bound (see :func:`substeps`)
    each step is computed as ``m`` sub-steps whose hulls are joined.

    Returns
    -------
    Segment, Zonotope
        The interval hull of the reach set over each step, and the zonotope of
        the reach set at the end time.

    Raises
    ------
    RelaxationBoxError
        If an interval set leaves the validity box of the input bounds.
    """
    key = ("substeps", alg.step, alg.max_bloat)
    if key not in system._cache:
        system._cache[key] = substeps(system.A, alg.step, alg.max_bloat)
    m = system._cache[key]
    seg, end = _flowpipe_fixed(system, X0, t0, n_steps * m, alg.step / m, alg)
    if m == 1:
        return seg, end
    n = system.A.shape[0]
    lo = seg.lo.reshape(n_steps, m, n).min(axis=1)
    hi = seg.hi.reshape(n_steps, m, n).max(axis=1)
    t_lo = t0 + alg.step * np.arange(n_steps)
    return Segment(t_lo, t_lo + alg.step, lo, hi), end


def _flowpipe_fixed(
    system: AffineInclusion,
    X0: Zonotope,
    t0: float,
    n_steps: int,
    h: float,
    alg: TaylorZonotope,
) -> tuple[Segment, Zonotope]:
    M = system.matrices(h)
    n = system.A.shape[0]
    c = X0.center.copy()
    G = np.array(X0.generators, dtype=float)
    n_recent = 0
    t_lo = t0 + h * np.arange(n_steps)
    lo_out = np.empty((n_steps, n))
    hi_out = np.empty((n_steps, n))
    watch = np.asarray(system.watch, dtype=int)
    dynamic = system.input_bounds is not None
    if not dynamic:
        wlo, whi = np.asarray(system.w_lo, float), np.asarray(system.w_hi, float)
    prev_lo = prev_hi = None
    cvec = system.c
    for k in range(n_steps):
        rad = np.abs(G).sum(axis=1)
        xlo, xhi = c - rad, c + rad
        xbar = np.maximum(np.abs(xlo), np.abs(xhi))
        PsiG = M.Psi @ G
        rad_psi = np.abs(PsiG).sum(axis=1)
        cen_psi = M.Psi @ c + h * cvec
        base_K = M.K1 @ xbar + M.K_c

        def omega(wl: np.ndarray, wh: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
            wc, wr = (wl + wh) / 2, (wh - wl) / 2
            wbar = np.maximum(np.abs(wl), np.abs(wh))
            K = base_K + M.K2 @ (M.absE @ wbar)
            cen = cen_psi + h * (M.E @ wc)
            r = rad_psi + h * (M.absE @ wr) + h * h * K
            return np.minimum(xlo, cen - r), np.maximum(xhi, cen + r)

        if dynamic:
            R_lo, R_hi = xlo[watch].copy(), xhi[watch].copy()
            if prev_lo is not None:
                R_lo, R_hi = np.minimum(R_lo, prev_lo), np.maximum(R_hi, prev_hi)
            width = R_hi - R_lo
            R_lo, R_hi = R_lo - 0.02 * width - 1e-12, R_hi + 0.02 * width + 1e-12
            for _attempt in range(8):
                C_lo = np.maximum(R_lo, system.valid_lo)
                C_hi = np.minimum(R_hi, system.valid_hi)
                if np.any(C_lo > C_hi):
                    _raise_box(system, watch, xlo, xhi, t_lo[k])
                wlo, whi = system.input_bounds(C_lo, C_hi)
                o_lo, o_hi = omega(wlo, whi)
                w_lo_s, w_hi_s = o_lo[watch], o_hi[watch]
                if np.any(w_lo_s < system.valid_lo) or np.any(w_hi_s > system.valid_hi):
                    _raise_box(system, watch, o_lo, o_hi, t_lo[k])
                if np.all(w_lo_s >= R_lo) and np.all(w_hi_s <= R_hi):
                    break
                grow = np.maximum(R_lo - w_lo_s, w_hi_s - R_hi).clip(min=0)
                R_lo = np.minimum(R_lo, w_lo_s) - grow - 1e-12
                R_hi = np.maximum(R_hi, w_hi_s) + grow + 1e-12
            else:
                raise ReachError(f"t = {t_lo[k]:.6g} s: the a priori enclosure of the input bounds did not converge")
            prev_lo, prev_hi = w_lo_s, w_hi_s
        else:
            o_lo, o_hi = omega(wlo, whi)
        lo_out[k], hi_out[k] = o_lo, o_hi
        # next discrete set
        wc, wr = (wlo + whi) / 2, (whi - wlo) / 2
        c = M.Phi @ c + M.GE @ wc + M.Gc
        G = np.hstack([M.Phi @ G, np.diag(M.Iabs @ wr)])
        n_recent += n
        if n_recent >= alg.chunk * n:
            recent = np.abs(G[:, G.shape[1] - n_recent:]).sum(axis=1)
            G = np.hstack([G[:, : G.shape[1] - n_recent], np.diag(recent)])
            n_recent = 0
            if G.shape[1] > alg.max_generators:
                G = reduce_order(Zonotope(np.zeros(n), G), alg.max_generators / (2 * n)).generators
            G = G[:, np.abs(G).sum(axis=0) > 0]
    return Segment(t_lo, t_lo + h, lo_out, hi_out), Zonotope(c, G)


def _raise_box(system: AffineInclusion, watch: np.ndarray, lo: np.ndarray, hi: np.ndarray, t: float) -> None:
    for j, i in enumerate(watch):
        name = system.names[i]
        if lo[i] < system.valid_lo[j]:
            raise RelaxationBoxError(
                f"in the step from t = {t:.6g} s the reach set reaches {name} = {lo[i]:.6g}, "
                f"below the relaxation box's {system.valid_lo[j]:.6g}"
            )
        if hi[i] > system.valid_hi[j]:
            raise RelaxationBoxError(
                f"in the step from t = {t:.6g} s the reach set reaches {name} = {hi[i]:.6g}, "
                f"above the relaxation box's {system.valid_hi[j]:.6g}"
            )
    raise RelaxationBoxError(f"t = {t:.6g} s: the reach set left the relaxation box")

