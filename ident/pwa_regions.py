"""Region estimation for PWA models: a multi-class linear classifier, then polyhedra.

The labelled samples of each mode are separated by a multicategory linear
support vector machine (Crammer and Singer's formulation, scikit-learn's
``LinearSVC(multi_class="crammer_singer")``, the multicategory SVM that
Ferrari-Trecate et al. use; Bredensteiner and Bennett's MSVM is its cousin).
It learns one affine score per mode, ``s_i(phi) = w_i^T phi + b_i``, and assigns
``phi`` to ``argmax_i s_i(phi)``. That rule is a partition of the whole space
into convex polyhedra::

    X_i = {phi : (w_j - w_i)^T phi <= b_i - b_j  for all j != i}

which share faces and have no holes; adding the faces of the domain box gives
the bounded regions of :class:`ident.pwa.PWAModel`. Redundant rows are removed
and regions empty inside the box dropped, both by linear programs (HiGHS).
"""

from __future__ import annotations

import warnings

import numpy as np
from scipy.optimize import linprog
from sklearn.exceptions import ConvergenceWarning
from sklearn.svm import LinearSVC

from .errors import FitError


def fit_scores(Xs: np.ndarray, labels: np.ndarray, K: int, *, C: float = 10.0, max_samples: int = 30_000,
               rng: np.random.Generator | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Affine scores of a multicategory linear SVM on scaled regressors.

    Parameters
    ----------
    Xs
        ``(N, n)`` scaled regressors.
    labels
        ``(N,)`` mode of each sample in ``0..K-1``.
    K
        Number of modes (each must have samples).
    C
        Inverse regularisation of the SVM (large: few training errors).
    max_samples
        At most this many samples (drawn at random, stratified by label
        frequency) train the SVM, which bounds its cost on large data.

    Returns
    -------
    W, b
        ``(K, n)`` and ``(K,)``: ``s = Xs @ W.T + b``.
    """
    counts = np.bincount(labels, minlength=K)
    if np.any(counts == 0):
        raise FitError(f"mode(s) {np.flatnonzero(counts == 0).tolist()} have no samples to learn a region from")
    if K == 1:
        return np.zeros((1, Xs.shape[1])), np.zeros(1)
    if Xs.shape[0] > max_samples:
        rng = rng or np.random.default_rng(0)
        keep = rng.choice(Xs.shape[0], size=max_samples, replace=False)
        Xs, labels = Xs[keep], labels[keep]
        present = np.bincount(labels, minlength=K) > 0
        if not present.all():
            raise FitError("a mode has too few samples to be kept when subsampling for the region classifier")
    svm = LinearSVC(multi_class="crammer_singer", C=C, max_iter=20_000, tol=1e-5)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        svm.fit(Xs, labels)
    W, b = np.asarray(svm.coef_, dtype=float), np.asarray(svm.intercept_, dtype=float)
    if W.shape[0] == 1:  # binary problem reported as a single score for class 1
        W = np.vstack([np.zeros_like(W), W])
        b = np.array([0.0, b[0]])
    return W, b


def unscale_scores(W: np.ndarray, b: np.ndarray, mean: np.ndarray, scale: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Scores on ``(phi - mean) / scale`` rewritten on ``phi`` in original units."""
    Wo = W / scale
    return Wo, b - Wo @ mean


def _box_rows(lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    n = lo.size
    return np.vstack([np.eye(n), -np.eye(n)]), np.concatenate([hi, -lo])


def _chebyshev_radius(H: np.ndarray, h: np.ndarray) -> float:
    """Radius of the largest ball inside ``{H x <= h}`` (0 if empty)."""
    norms = np.linalg.norm(H, axis=1)
    n = H.shape[1]
    res = linprog(np.r_[np.zeros(n), -1.0], A_ub=np.hstack([H, norms[:, None]]), b_ub=h,
                  bounds=[(None, None)] * n + [(0, None)], method="highs")
    return float(-res.fun) if res.status == 0 else 0.0


def remove_redundant(H: np.ndarray, h: np.ndarray, tol: float = 1e-9) -> tuple[np.ndarray, np.ndarray]:
    """Drop the rows of ``H x <= h`` implied by the others (one LP per row)."""
    keep = np.ones(H.shape[0], dtype=bool)
    for i in range(H.shape[0]):
        others = keep.copy()
        others[i] = False
        rows_h = h.copy()
        rows_h[i] += 1.0 + abs(h[i])  # relax row i so the LP stays bounded by it
        A = np.vstack([H[others], H[i]])
        bb = np.concatenate([h[others], [rows_h[i]]])
        res = linprog(-H[i], A_ub=A, b_ub=bb, bounds=[(None, None)] * H.shape[1], method="highs")
        if res.status == 0 and -res.fun <= h[i] + tol * max(1.0, abs(h[i])):
            keep[i] = False
    return H[keep], h[keep]


def polyhedral_partition(
    W: np.ndarray, b: np.ndarray, lo: np.ndarray, hi: np.ndarray, *, min_radius: float = 0.0
) -> list[tuple[int, np.ndarray, np.ndarray]]:
    """The argmax regions of affine scores, intersected with a box.

    Parameters
    ----------
    W, b
        ``(K, n)``, ``(K,)`` scores ``s_i = w_i^T phi + b_i`` in original units.
    lo, hi
        ``(n,)`` the domain box.
    min_radius
        Regions whose inscribed ball, measured in the box scaled to the unit
        cube, is not larger than this are dropped as empty.

    Returns
    -------
    list of (index, H, h)
        For every non-empty region, the score index and its irredundant
        H-representation ``H phi <= h`` (box faces included where they bound it).
    """
    K = W.shape[0]
    Hb, hb = _box_rows(lo, hi)
    width = np.where(hi > lo, hi - lo, 1.0)
    out = []
    for i in range(K):
        others = [j for j in range(K) if j != i]
        H = np.vstack([W[others] - W[i], Hb])
        h = np.concatenate([b[i] - b[others], hb])
        # Work in the unit box z = (phi - lo) / width, rows of unit length there.
        Hz, hz = H * width, h - H @ lo
        norms = np.linalg.norm(Hz, axis=1)
        norms[norms == 0] = 1.0
        Hz, hz = Hz / norms[:, None], hz / norms
        if _chebyshev_radius(Hz, hz) <= min_radius:
            continue
        Hz, hz = remove_redundant(Hz, hz)
        # Back to original units: Hz z <= hz  <=>  (Hz / width) phi <= hz + (Hz / width) lo.
        Ho = Hz / width
        out.append((i, Ho, hz + Ho @ lo))
    if not out:
        raise FitError("no region of the partition has interior inside the domain box")
    return out
