"""Quantities as affine forms over shared noise symbols: one zonotope, grown one operation at a time.

A value ``x_i = c_i + G_i xi`` with ``xi`` in ``[-1, 1]^m`` shared by all
quantities (affine arithmetic; the zonotope domain of Ghorbal, Goubault and
Putot, CAV 2009, as DeepZ uses it for networks, Singh et al., NeurIPS 2018).
Linear maps are exact. A scalar piecewise-linear map ``y = f(x)`` (a clamp, a
saturation, a cut-off with a jump) is exact when the range ``[l, u]`` of ``x``
lies in one piece; otherwise it is replaced by the sound enclosure

    y = lam x + mu + eps xi_new,      lam = (f(u) - f(l)) / (u - l),

where ``mu +- eps`` is the range of ``f(x) - lam x`` over ``[l, u]``: that
function is linear on each piece, so its extremes are at ``l``, ``u`` and
the pieces' ends (both one-sided values at a jump). Independent bounded
inputs (disturbances, rounding errors) enter as fresh symbols.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from .sets import Zonotope

#: A piece ``(x_from, x_to, slope, intercept)`` of a piecewise-linear map: ``y = slope x + intercept``.
Piece = tuple[float, float, float, float]


def clamp_pieces(lo: float, hi: float) -> tuple[Piece, ...]:
    """``clamp(x, lo, hi)`` as pieces."""
    return ((-np.inf, lo, 0.0, lo), (lo, hi, 1.0, 0.0), (hi, np.inf, 0.0, hi))


def cutoff_pieces(threshold: float) -> tuple[Piece, ...]:
    """``x`` for ``x >= threshold``, else 0 (a jump at ``threshold``)."""
    return ((-np.inf, threshold, 0.0, 0.0), (threshold, np.inf, 1.0, 0.0))


class AffineForms:
    """A growing list of quantities, each an affine form over shared noise symbols.

    Parameters
    ----------
    Z
        The zonotope of the first quantities (its centre and generators).
    """

    def __init__(self, Z: Zonotope) -> None:
        n, m = Z.dim, Z.generators.shape[1]
        self._c = np.zeros(max(4 * n, 64))
        self._G = np.zeros((self._c.size, m + 64))
        self._c[:n] = Z.center
        self._G[:n, :m] = Z.generators
        self.n, self.m = n, m
        self.relaxed = 0

    def _reserve(self, rows: int, cols: int) -> None:
        need_n, need_m = self.n + rows, self.m + cols
        if need_n > self._G.shape[0] or need_m > self._G.shape[1]:
            n_cap = max(need_n, 2 * self._G.shape[0]) if need_n > self._G.shape[0] else self._G.shape[0]
            m_cap = max(need_m, 2 * self._G.shape[1]) if need_m > self._G.shape[1] else self._G.shape[1]
            G = np.zeros((n_cap, m_cap))
            G[: self.n, : self.m] = self._G[: self.n, : self.m]
            c = np.zeros(n_cap)
            c[: self.n] = self._c[: self.n]
            self._G, self._c = G, c

    def _append(self, c: np.ndarray, G: np.ndarray) -> np.ndarray:
        k, cols = G.shape
        self._reserve(k, 0)
        idx = np.arange(self.n, self.n + k)
        self._c[idx] = c
        self._G[idx, :cols] = G
        self.n += k
        return idx

    def interval(self, idx: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Ranges ``(lo, hi)`` of the quantities ``idx``."""
        r = np.abs(self._G[idx, : self.m]).sum(axis=1)
        c = self._c[idx]
        return c - r, c + r

    def linear(self, M: np.ndarray, idx: np.ndarray, offset: np.ndarray | float = 0.0) -> np.ndarray:
        """New quantities ``M @ x[idx] + offset`` (exact); returns their indices."""
        M = np.atleast_2d(np.asarray(M, dtype=float))
        return self._append(M @ self._c[idx] + offset, M @ self._G[idx, : self.m])

    def box(self, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
        """New independent quantities anywhere in ``[lo, hi]`` (one fresh symbol each)."""
        lo, hi = np.asarray(lo, dtype=float).reshape(-1), np.asarray(hi, dtype=float).reshape(-1)
        rad = (hi - lo) / 2
        keep = np.flatnonzero(rad > 0)
        self._reserve(lo.size, keep.size)
        idx = self._append((lo + hi) / 2, np.zeros((lo.size, 0)))
        self._G[idx[keep], self.m + np.arange(keep.size)] = rad[keep]
        self.m += keep.size
        return idx

    def piecewise(self, idx: np.ndarray, pieces: Sequence[Sequence[Piece]]) -> np.ndarray:
        """New quantities ``f_j(x[idx_j])`` for piecewise-linear maps ``f_j`` (``pieces[j]``), soundly enclosed."""
        lo, hi = self.interval(idx)
        k = len(idx)
        lam, mu, eps = np.zeros(k), np.zeros(k), np.zeros(k)
        for j in range(k):
            lam[j], mu[j], eps[j] = _enclose(lo[j], hi[j], pieces[j])
        fresh = np.flatnonzero(eps > 0)
        self.relaxed += fresh.size
        self._reserve(k, fresh.size)
        out = self._append(lam * self._c[idx] + mu, lam[:, None] * self._G[idx, : self.m])
        self._G[out[fresh], self.m + np.arange(fresh.size)] = eps[fresh]
        self.m += fresh.size
        return out

    def zonotope(self, idx: np.ndarray) -> Zonotope:
        """The quantities ``idx`` as a zonotope (zero generators dropped)."""
        G = self._G[idx, : self.m]
        return Zonotope(self._c[idx], G[:, np.abs(G).sum(axis=0) > 0])


def _values(pieces: Sequence[Piece], x: float) -> list[float]:
    """``f(x)`` by every piece whose closed interval holds ``x`` (both one-sided values at a jump)."""
    return [s * x + t for a, b, s, t in pieces if a <= x <= b]


def _enclose(l: float, u: float, pieces: Sequence[Piece]) -> tuple[float, float, float]:
    """``(lam, mu, eps)`` with ``f(x) in lam x + mu +- eps`` for every ``x`` in ``[l, u]``.

    Pieces are half-open, ``[x_from, x_to)``; evaluating both one-sided values
    at every end point keeps the bound sound whichever side a jump takes.
    """
    for a, b, s, t in pieces:
        if a <= l and u < b:
            return s, t, 0.0
    points = [l, u] + [x for a, b, _, _ in pieces for x in (a, b) if l < x < u]
    if u == l:
        vals = _values(pieces, l)
        return 0.0, (min(vals) + max(vals)) / 2, (max(vals) - min(vals)) / 2
    lam = (max(_values(pieces, u)) - min(_values(pieces, l))) / (u - l)
    errs = [v - lam * x for x in points for v in _values(pieces, x)]
    lo, hi = min(errs), max(errs)
    return lam, (lo + hi) / 2, (hi - lo) / 2
