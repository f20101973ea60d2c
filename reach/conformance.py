"""Reachset conformance of an identified PWA model with measured trajectories (Althoff's sense).

A model with disturbance bounds is *reachset conformant* with a set of
measurements when every measured trajectory lies in the model's reach set
from the measured initial state with the measured inputs (Roehm, Oehlerking,
Woehrle and Althoff, "Model conformance for cyber-physical systems", ACM
TCPS 2019; Liu, Althoff et al., "Guarantees for real robotic systems:
unifying formal controller synthesis and reachset-conformant
identification", IEEE T-RO 2023). Verification results about the model then
transfer to the measured behaviour.

Replay (:func:`check_conformance`). The rows of ``(X, Y, segment)`` (as
:func:`ident.pwa.rates.rate_design` returns them) are cut into windows
of ``horizon`` consecutive rows of one segment. In a window starting at row
``k0`` the state is the model's outputs ``y``; its initial value is the point
read from the output-named regressors of row ``k0``; every other regressor
(torques, voltage, lagged entries) is a measured input, fixed to its value
in each row. Row ``k0 + j`` then gives the affine map of step ``j``::

    phi = P y + d_j,    y+ = A_i phi + c_i + w,    |w| <= b_i  (region i: H_i phi <= h_i)

which :func:`reach.discrete.successor_modes` propagates as a zonotope with
region splitting (the same machinery as the closed-loop verification),
giving the reach set of ``y`` at each step. Each measured ``Y`` row is checked
against the interval hull ``[lo, hi]`` of its step: its margin is
``min(y - lo, hi - y)`` (signed, per output).

Growth. When a sample is outside (margin ``-delta < 0`` in output ``o`` at
step ``j`` since the replay (re)started), each mode the reach set met at that step gets its bound ``b`` in
output ``o`` raised to ``max(growth * b, b + delta / (j + 1))`` (the
multiplicative rule, with an additive floor so that a zero bound can grow;
``delta / (j + 1)`` is what ``j + 1`` accumulated steps of an integrator need).
Windows that met a changed mode are replayed; the loop stops when every
checked sample is inside or after ``max_rounds`` rounds, in which case the
result is not conformant (``worst_margin < 0``).

A window whose reach set leaves the model's domain box is restarted from the
measured state of the row where it left (a shorter window: nothing is
assumed); a row whose own measured regressors lie outside the domain cannot
be checked and is counted (``unchecked``), and a window where either happened
counts as ``out_of_domain``; nothing is dropped silently, and the result is
conformant only when every sample was checked and is inside.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from .algorithms import ZonotopePWA
from .controller import PWALoop, PWALoopMode
from .discrete import compact, successor_modes
from .errors import ModelDomainError, SpecificationError
from .sets import Zonotope
from .validate import validate_model


@dataclass(frozen=True)
class ConformanceResult:
    """The outcome of :func:`check_conformance`.

    Attributes
    ----------
    model
        The input model with each mode's ``conformance_residual_max`` set to ``bound_after``.
    bound_before, bound_after
        ``(K, n_out)`` per-mode disturbance bounds before and after growing.
    worst_margin_before, worst_margin
        Smallest signed margin of any checked sample and output inside its
        reach box, with the bounds before and after (``-inf`` when no sample
        could be checked).
    windows, samples
        Number of windows replayed and of samples (rows) checked.
    rounds
        Number of growth rounds (0: the model was conformant as given).
    out_of_domain, unchecked
        Windows stopped because a regressor left the domain box, and the
        samples that could not be checked because of it (with the bounds after).
    unchecked_before
        The same count with the bounds before: growing a bound can push a
        window out of the domain, and so make an offending sample uncheckable,
        which is why :attr:`conformant` requires every sample to be checked.
    horizon, growth
        The options used.
    inside
        Checked samples inside their reach box in every output (with the bounds after).
    """

    model: Any
    bound_before: np.ndarray
    bound_after: np.ndarray
    worst_margin_before: float
    worst_margin: float
    windows: int
    samples: int
    rounds: int
    out_of_domain: int = 0
    unchecked: int = 0
    unchecked_before: int = 0
    horizon: int = 50
    growth: float = 1.25
    inside: int = 0

    @property
    def conformant(self) -> bool:
        """Whether every sample could be checked and lies inside its reach box (``worst_margin >= 0``).

        Samples not checkable (the replay left the model's domain) make the
        result not conformant: nothing is known about them. ``worst_margin >= 0``
        alone says that every *checked* sample is inside.
        """
        return self.samples > 0 and self.unchecked == 0 and self.worst_margin >= 0.0

    @property
    def coverage(self) -> float:
        """Fraction of the samples that could be checked."""
        total = self.samples + self.unchecked
        return self.samples / total if total else 0.0

    @property
    def inside_fraction(self) -> float:
        """Fraction of all samples (checked or not) that lie inside their reach box."""
        total = self.samples + self.unchecked
        return self.inside / total if total else 0.0

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready summary (lists; non-finite margins as ``None``)."""

        def num(x: float) -> float | None:
            return float(x) if np.isfinite(x) else None

        return {
            "conformant": self.conformant,
            "bound_before": self.bound_before.tolist(),
            "bound_after": self.bound_after.tolist(),
            "worst_margin_before": num(self.worst_margin_before),
            "worst_margin": num(self.worst_margin),
            "windows": self.windows,
            "samples": self.samples,
            "rounds": self.rounds,
            "out_of_domain": self.out_of_domain,
            "unchecked": self.unchecked,
            "unchecked_before": self.unchecked_before,
            "coverage": self.coverage,
            "inside": self.inside,
            "inside_fraction": self.inside_fraction,
            "horizon": self.horizon,
            "growth": self.growth,
            "outputs": list(self.model.outputs),
        }


@dataclass
class _Replay:
    """The result of replaying one window with given bounds."""

    margins: np.ndarray  # (checked, n_out)
    met: list[tuple[int, ...]]  # modes met per checked step
    depth: list[int]  # steps since the replay (re)started, per checked step
    out_of_domain: bool
    unchecked: int

    @property
    def modes(self) -> set[int]:
        return {i for m in self.met for i in m}


class _OpenLoop:
    """The per-row affine maps of the model with the measured inputs (see the module docstring)."""

    def __init__(self, model, X: np.ndarray) -> None:
        regs = list(model.regressors)
        n_out = len(model.outputs)
        self.model = model
        self.state_cols = [(j, regs.index(o)) for j, o in enumerate(model.outputs) if o in regs]
        P = np.zeros((len(regs), n_out))
        for j, col in self.state_cols:
            P[col, j] = 1.0
        D = X.copy()
        D[:, [col for _, col in self.state_cols]] = 0.0
        self.P, self.D = P, D
        self.F = [m.A @ P for m in model.modes]
        self.HP = [m.H @ P for m in model.modes]
        self.g = [D @ m.A.T + m.c for m in model.modes]  # (N, n_out) per mode
        self.h = [m.h - D @ m.H.T for m in model.modes]  # (N, n_h) per mode
        self.names = tuple(model.outputs)
        self.empty = np.zeros(0)
        self.domain_lo = np.asarray(model.domain_lo, float)
        self.domain_hi = np.asarray(model.domain_hi, float)

    def loop(self, row: int, bounds: np.ndarray) -> PWALoop:
        modes = tuple(
            PWALoopMode(F=self.F[i], g=self.g[i][row], H=self.HP[i], h=self.h[i][row],
                        noise_lo=-bounds[i], noise_hi=bounds[i])
            for i in range(len(self.F))
        )
        return PWALoop(names=self.names, dt=float(self.model.dt), modes=modes, phi_map=self.P,
                       phi_offset=self.D[row], domain_lo=self.domain_lo, domain_hi=self.domain_hi,
                       exog_lo=self.empty, exog_hi=self.empty, regressors=tuple(self.model.regressors),
                       n_out=len(self.names))

    def start(self, X: np.ndarray, row: int) -> Zonotope:
        y0 = np.zeros(len(self.names))
        for j, col in self.state_cols:
            y0[j] = X[row, col]
        return Zonotope(y0, np.zeros((y0.size, 0)))


def _replay(ol: _OpenLoop, X: np.ndarray, Y: np.ndarray, rows: np.ndarray, bounds: np.ndarray,
            alg: ZonotopePWA) -> _Replay:
    """Replay one window; where the reach set leaves the domain, restart from the measured state there.

    A restarted replay is a shorter window from a measured state, so nothing
    is assumed; a row whose own measured regressors lie outside the domain
    cannot be checked and is counted as such.
    """
    margins, met, depth = [], [], []
    left, unchecked = False, 0
    j, start = 0, 0
    Z = ol.start(X, rows[0])
    while j < rows.size:
        row = rows[j]
        try:
            Z, modes = successor_modes(ol.loop(row, bounds), Z, j, alg.refine_pieces)
        except ModelDomainError:
            left = True
            if j == start:          # the measured point itself is outside: skip the row
                unchecked += 1
                j += 1
                start = j
            else:                   # the reach set grew outside: restart from the measured state here
                start = j
            if j < rows.size:
                Z = ol.start(X, rows[j])
            continue
        Z = compact(Z, alg)
        rad = np.abs(Z.generators).sum(axis=1)
        y = Y[row]
        margins.append(np.minimum(y - (Z.center - rad), (Z.center + rad) - y))
        met.append(modes)
        depth.append(j - start)
        j += 1
    return _Replay(np.array(margins).reshape(-1, Y.shape[1]), met, depth, left, unchecked)


def _windows(segment: np.ndarray, horizon: int) -> list[np.ndarray]:
    starts = np.flatnonzero(np.r_[True, segment[1:] != segment[:-1]])
    ends = np.r_[starts[1:], segment.size]
    out = []
    for a, b in zip(starts, ends):
        out.extend(np.arange(k, min(k + horizon, b)) for k in range(a, b, horizon))
    return out


def _worst(replays: list[_Replay]) -> float:
    vals = [r.margins.min() for r in replays if r.margins.size]
    return float(min(vals)) if vals else -np.inf


def check_conformance(model, X: ArrayLike, Y: ArrayLike, segment: ArrayLike, *, horizon: int = 50,
                      growth: float = 1.25, max_rounds: int = 60,
                      algorithm: ZonotopePWA | None = None) -> ConformanceResult:
    """Grow a PWA model's per-mode disturbance bounds until its reach sets contain the measured trajectories.

    Parameters
    ----------
    model
        An :class:`ident.pwa.model.PWAModel`.
    X, Y, segment
        ``(N, n_reg)`` regressors, ``(N, n_out)`` next-step outputs and
        ``(N,)`` segment ids (rows of one id are consecutive samples), as
        :func:`ident.pwa.rates.rate_design` returns them.
    horizon
        Window length (steps of open-loop replay from one measured state).
    growth
        Factor (> 1) applied to an offending mode's bound per round.
    max_rounds
        Growth rounds at most; if samples are still outside then, the result
        says so (``worst_margin < 0``, ``conformant`` false).
    algorithm
        Zonotope options (order reduction, piece refinement) as in verification.

    Returns
    -------
    ConformanceResult

    Raises
    ------
    SpecificationError
        If the arrays do not match the model or hold non-finite values, or an option is invalid.
    ModelValidationError
        If the model fails its checks (:func:`reach.validate.validate_model`).
    """
    validate_model(model, "PWA model")
    X = np.asarray(X, dtype=float)
    Y = np.asarray(Y, dtype=float)
    seg = np.asarray(segment).reshape(-1)
    n_reg, n_out = len(model.regressors), len(model.outputs)
    if X.ndim != 2 or X.shape[1] != n_reg or Y.shape != (X.shape[0], n_out) or seg.size != X.shape[0]:
        raise SpecificationError(
            f"conformance data: X {X.shape}, Y {Y.shape}, segment {seg.shape} do not match the model's "
            f"{n_reg} regressors and {n_out} outputs"
        )
    for name, A in (("X", X), ("Y", Y)):
        bad = np.flatnonzero(~np.isfinite(A).all(axis=1))
        if bad.size:
            raise SpecificationError(f"conformance data: {name} row {bad[0]} holds non-finite values")
    if horizon < 1 or not growth > 1.0 or max_rounds < 0:
        raise SpecificationError(f"conformance options: horizon {horizon} >= 1, growth {growth} > 1, "
                                 f"max_rounds {max_rounds} >= 0 are required")
    alg = algorithm or ZonotopePWA()
    ol = _OpenLoop(model, X)
    before = np.array([m.residual_bound for m in model.modes], dtype=float).reshape(len(model.modes), n_out)
    bounds = before.copy()
    windows = _windows(seg, horizon)
    replays = [_replay(ol, X, Y, rows, bounds, alg) for rows in windows]
    worst_before = _worst(replays)
    unchecked_before = int(sum(r.unchecked for r in replays))
    rounds = 0
    while rounds < max_rounds and _worst(replays) < 0.0:
        need = np.zeros_like(bounds)
        for r in replays:
            for j in np.flatnonzero((r.margins < 0).any(axis=1)):
                deficit = np.maximum(-r.margins[j], 0.0) / (r.depth[j] + 1)
                for i in r.met[j]:
                    need[i] = np.maximum(need[i], deficit)
        grow = need > 0
        new = np.where(grow, np.maximum(growth * bounds, bounds + need), bounds)
        changed = set(np.flatnonzero(grow.any(axis=1)).tolist())
        bounds = new
        rounds += 1
        for w, rows in enumerate(windows):
            if replays[w].modes & changed:
                replays[w] = _replay(ol, X, Y, rows, bounds, alg)
    modes = tuple(replace(m, conformance_residual_max=bounds[i]) for i, m in enumerate(model.modes))
    return ConformanceResult(
        model=replace(model, modes=modes),
        bound_before=before,
        bound_after=bounds,
        worst_margin_before=worst_before,
        worst_margin=_worst(replays),
        windows=len(windows),
        samples=int(sum(r.margins.shape[0] for r in replays)),
        rounds=rounds,
        out_of_domain=int(sum(r.out_of_domain for r in replays)),
        unchecked=int(sum(r.unchecked for r in replays)),
        unchecked_before=unchecked_before,
        horizon=int(horizon),
        growth=float(growth),
        inside=int(sum(np.count_nonzero((r.margins >= 0).all(axis=1)) for r in replays)),
    )
