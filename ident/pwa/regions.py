"""Region estimation for PWA models: a multi-class linear classifier, then polyhedra.

The labelled samples of each mode are separated by a multicategory linear
classifier: the robust linear program of Bennett and Mangasarian's
multicategory discrimination (MRLP, one of the two classifiers Ferrari-Trecate
et al. use) with a small 1-norm margin term (so, a 1-norm multicategory SVM),
solved by HiGHS in its dual form (one variable per (sample, other class) and
one constraint per score coefficient, so the simplex basis stays tiny however
many samples overlap other modes) over a working set of rows that grows by
the rows whose margin falls short. On the real pick-and-place data (4,800
samples, 5 modes, a quarter of the margins violated at the optimum) a solve
takes about 0.2 s against 4 s for the primal LP, whose dual simplex pays one
iteration per violated margin on a basis as large as the rows; on 20,000
separable synthetic samples about 0.02 s against 0.35 s. scikit-learn's ``LinearSVC(multi_class="crammer_singer")``
was tried first: at the large ``C`` needed to place boundaries between close
samples of two modes its solver did not converge and left 1-3 % of
separable training samples on the wrong side. The classifier learns one
affine score per mode, ``s_i(phi) = w_i^T phi + b_i``, and assigns
``phi`` to ``argmax_i s_i(phi)``. That rule is a partition of the whole space
into convex polyhedra::

    X_i = {phi : (w_j - w_i)^T phi <= b_i - b_j  for all j != i}

which share faces and have no holes; adding the faces of the domain box gives
the bounded regions of :class:`ident.pwa.model.PWAModel`. Redundant rows are removed
and regions empty inside the box dropped, both by linear programs (HiGHS).
"""

from __future__ import annotations

import numpy as np
from scipy import sparse
from scipy.optimize import linprog

from ident.errors import FitError


def fit_scores(
    Xs: np.ndarray,
    labels: np.ndarray,
    K: int,
    *,
    costs: np.ndarray | None = None,
    boundary: np.ndarray | None = None,
    l1: float = 1e-6,
    max_samples: int = 20_000,
    ramp: float | None = None,
    ramp_passes: int = 1,
    rng: np.random.Generator | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Affine scores of a multicategory linear classifier (1-norm MSVM, one LP).

    Solves, with HiGHS (through its dual, :func:`_hinge_lp`), the robust linear
    program of Bennett and Mangasarian's multicategory discrimination with a
    1-norm margin term::

        min  sum_i N/(K |C_i|) sum_{k in C_i} sum_{j != i} c_kj s_kj  +  l1 * sum |W|
        s.t. (w_i - w_j)^T x_k + b_i - b_j >= 1 - s_kj,   s_kj >= 0,

    for every sample ``k`` of class ``i``. Misclassified samples cost their
    distance to the right side (hinge) times the cost ``c_kj``, classes count
    equally whatever their size (a sample weighs 1 on average, so ``l1`` means
    the same at every N), and the small ``l1`` term picks a wide-margin
    solution among the separating ones. Costs make the classification
    cost-sensitive: a sample that mode ``j`` predicts about as well as its own
    mode barely constrains the boundary between the two.

    Parameters
    ----------
    Xs
        ``(N, n)`` scaled regressors.
    labels
        ``(N,)`` mode of each sample in ``0..K-1``.
    K
        Number of modes (each must have samples).
    costs
        ``(N, K)`` cost ``c_kj >= 0`` of putting sample ``k`` in class ``j``
        (the entry of its own class is ignored); default 1.
    l1
        Weight of the 1-norm of the score slopes.
    boundary
        ``(N,)`` bool: samples near a boundary (e.g. whose neighbourhood holds
        several labels). When subsampling they are kept first, since they are
        the ones that place the boundaries.
    max_samples
        At most this many samples enter the LP (the boundary samples, then a
        random draw of the others), which bounds its cost on large data.
    ramp, ramp_passes
        Ramp loss (Collobert, Sinz, Weston and Bottou, ICML 2006): the hinge
        of a sample is capped at ``ramp`` (in margins: 2 is one margin width
        on the wrong side), solved by the concave-convex procedure, up to
        ``ramp_passes`` re-solves in which the rows whose slack
        ``max(0, 1 - margin)`` exceeds ``ramp`` cost nothing. A hinge grows
        with the distance to the right side, so one label deep inside
        another region (a noisy sample that a neighbouring mode happens to
        predict decisively better) would drag the boundary over the several
        samples near it; the ramp lets the classifier give such a label up. ``None`` (default): plain hinge, one LP.

    Returns
    -------
    W, b
        ``(K, n)`` and ``(K,)``: the class of ``x`` is ``argmax(W x + b)``.
    """
    counts = np.bincount(labels, minlength=K)
    if np.any(counts == 0):
        raise FitError(f"mode(s) {np.flatnonzero(counts == 0).tolist()} have no samples to learn a region from")
    n = Xs.shape[1]
    if K == 1:
        return np.zeros((1, n)), np.zeros(1)
    if Xs.shape[0] > max_samples:
        rng = rng or np.random.default_rng(0)
        pool = np.zeros(Xs.shape[0], dtype=bool) if boundary is None else np.asarray(boundary, dtype=bool)
        first = np.flatnonzero(pool)
        if first.size >= max_samples:
            keep = rng.choice(first, size=max_samples, replace=False)
        else:
            rest = rng.choice(np.flatnonzero(~pool), size=max_samples - first.size, replace=False)
            keep = np.concatenate([first, rest])
        Xs, labels = Xs[keep], labels[keep]
        costs = None if costs is None else costs[keep]
        counts = np.bincount(labels, minlength=K)
        if np.any(counts == 0):
            raise FitError("a mode has too few samples to be kept when subsampling for the region classifier")
    N = Xs.shape[0]
    # Rows: every (sample k of class i, other class j) with a cost. Its margin is
    # (w_i - w_j)^T x_k + b_i - b_j = M_r z with z = (vec W, b).
    ks = np.repeat(np.arange(N), K - 1)
    js = ((labels[:, None] + np.arange(1, K)[None, :]) % K).reshape(-1)
    ckj = np.ones(ks.size) if costs is None else costs[ks, js]
    use = ckj > 1e-6  # rows without cost constrain nothing
    ks, js, ckj = ks[use], js[use], ckj[use]
    iis = labels[ks]
    R = ks.size
    nW = K * n
    feat = np.arange(n)[None, :]
    xk = Xs[ks]
    rows = np.arange(R)
    M = sparse.csr_matrix(
        (np.concatenate([xk.ravel(), -xk.ravel(), np.ones(R), -np.ones(R)]),
         (np.concatenate([np.repeat(rows, n), np.repeat(rows, n), rows, rows]),
          np.concatenate([(iis[:, None] * n + feat).ravel(), (js[:, None] * n + feat).ravel(), nW + iis, nW + js]))),
        shape=(R, nW + K),
    )
    weight = ckj * (N / K) / counts[iis]
    dropped = np.zeros(R, dtype=bool)
    for _ in range(1 + (ramp_passes if ramp is not None else 0)):
        z = _hinge_lp(M, np.where(dropped, 0.0, weight), nW, l1)
        if ramp is None:
            break
        far = 1.0 - M @ z > ramp  # hinge slack beyond the ramp
        if np.array_equal(far, dropped):
            break
        dropped = far
    return z[:nW].reshape(K, n), z[nW:]


#: Rows (spread evenly) of the first working set of the classifier LP.
_FIRST_ROWS = 1000
#: Margin shortfall below which a row outside the working set counts as met.
_MARGIN_TOL = 1e-7


def _hinge_lp(M: sparse.csr_matrix, weight: np.ndarray, n_slopes: int, l1: float) -> np.ndarray:
    """``z`` minimising ``l1 |z[:n_slopes]|_1 + sum_r weight_r max(0, 1 - M_r z)``.

    Solved over a working set of rows: from ``_FIRST_ROWS`` rows spread over
    all, every row whose margin the solution leaves short of 1 is added and
    the LP solved again, until no row outside the set is short. A row whose
    margin is met has no hinge and constrains nothing at the solution, so the
    last solution is the optimum over all rows. On separable data a few
    hundred rows near the boundaries decide the solution; where the modes
    overlap the set grows to the rows whose margin the optimum violates.
    Each solve is :func:`_hinge_dual`.
    """
    candidate = weight > 0
    rows = np.flatnonzero(candidate)
    if rows.size == 0:
        return np.zeros(M.shape[1])  # no hinge: the 1-norm alone, least at zero
    active = np.zeros(M.shape[0], dtype=bool)
    active[rows[np.linspace(0, rows.size - 1, min(rows.size, _FIRST_ROWS)).astype(np.int64)]] = True
    while True:
        chosen = np.flatnonzero(active)
        z = _hinge_dual(M[chosen], weight[chosen], n_slopes, l1)
        short = (M @ z < 1.0 - _MARGIN_TOL) & candidate & ~active
        if not short.any():
            return z
        active |= short


def _hinge_dual(M: sparse.csr_matrix, weight: np.ndarray, n_slopes: int, l1: float) -> np.ndarray:
    """The problem of :func:`_hinge_lp` on the rows of ``M``, by its dual LP.

    The primal LP has one hinge slack and one constraint per row of ``M``;
    its dual has one bounded variable per row and only one constraint per
    entry of ``z``::

        max  sum_r y_r   s.t.  |M_W^T y| <= l1,  M_b^T y = 0,  0 <= y <= weight

    (``M_W``: the slope columns, ``M_b``: the offsets). ``z`` is read off the
    multipliers of those few constraints. The primal's simplex pays for every
    row whose margin is violated at the optimum (one basis change each, on a
    basis as large as the rows): cheap on separable data, thousands of
    iterations when the modes overlap. The dual's basis has ``len(z)`` rows,
    whatever the number of samples and violations. (HiGHS's presolve finds
    nothing to remove here and costs more than it saves.)
    """
    MT = M.T.tocsr()
    slopes, offsets = MT[:n_slopes], MT[n_slopes:]
    res = linprog(-np.ones(M.shape[0]), A_ub=sparse.vstack([slopes, -slopes]), b_ub=np.full(2 * n_slopes, l1),
                  A_eq=offsets, b_eq=np.zeros(offsets.shape[0]), bounds=np.c_[np.zeros_like(weight), weight],
                  method="highs-ds", options={"presolve": False})
    if res.status != 0:
        raise FitError(f"region classifier LP failed: {res.message}")
    upper, lower = res.ineqlin.marginals[:n_slopes], res.ineqlin.marginals[n_slopes:]
    return np.concatenate([lower - upper, -res.eqlin.marginals])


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
