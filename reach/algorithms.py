"""Reachability algorithms: options only, each naming the papers it follows.

An algorithm is a small frozen dataclass; the work is done by
:mod:`reach.continuous` and :mod:`reach.discrete`, driven by :mod:`reach.solve`.
"""

from __future__ import annotations

from dataclasses import dataclass

from .errors import SpecificationError


@dataclass(frozen=True)
class TaylorZonotope:
    """Zonotope flowpipes of ``x' = A x + E w + c``, ``w(t)`` in a box, with sound time-interval sets.

    * Discrete-time sets ``X_{k+1} = e^{Ah} X_k + V_k`` as zonotopes, the
      homogeneous part mapped exactly (Girard, HSCC 2005); the input sets
      ``V_k`` kept as generators and boxed only once per ``chunk`` steps, so the
      contraction of the loop is never wrapped into a box that ``|e^{Ah}|``
      would inflate (the wrapping-free idea of Girard, Le Guernic and Maler,
      HSCC 2006).
    * Input set per step: ``V_k = Gamma E w_c + Gamma c + box(r)`` with
      ``r_i = sum_j w_r,j int_0^h |(e^{As} E)_ij| ds``, the integral of a
      sign-definite entry taken exactly, otherwise bounded by
      ``h |E_ij| + h^2/2 (|A| e^{|A| h} |E|)_ij``.
    * Time-interval set over ``[t_k, t_k + h]``: every trajectory satisfies
      ``x(t) in (I + tA) X_k + t E W + t c + t^2 [-K, K]`` with
      ``K = 1/2 |A|^2 e^{|A|h} |X_k| + 1/2 |A| e^{|A|h} (|E| |W| + |c|)``
      (Taylor remainders in elementwise absolute values, as in the Phi-matrices
      of Frehse et al., CAV 2011, instead of norms). The support function of
      the right side is convex in ``t``, so its maximum over ``[0, h]`` is at
      ``t = 0`` or ``t = h``: the interval set is exact at ``t_k`` (no bloating
      of the initial set, which matters when it touches a relaxation box) and
      the error is ``O(h^2 |A|^2 |x|)``, tight for the stiff loop
      (``||A||_inf ~ 430``) because ``|A|`` enters entrywise. A step for
      which ``h^2 K1`` would exceed ``max_bloat`` is computed as sub-steps
      (so a long step cannot make the result explode on a stiff system).
    """

    step: float = 2e-3
    #: largest relative bloat ``h^2 max_i sum_j (K1)_ij`` of a step; longer steps are sub-divided
    max_bloat: float = 0.05
    chunk: int = 50
    max_generators: int = 240
    #: relative and absolute bloat of a symbolic state when it is in no earlier one
    widen: float = 2e-3
    widen_abs: float = 1e-9
    #: stop after this many periods of the monitor without a fixpoint
    max_periods: int = 40

    def __post_init__(self) -> None:
        if not self.step > 0:
            raise SpecificationError(f"step must be > 0, got {self.step}")
        if self.chunk < 1 or self.max_generators < 24:
            raise SpecificationError("chunk must be >= 1 and max_generators >= 24")


@dataclass(frozen=True)
class ZonotopePWA:
    """Zonotope reachability of discrete-time PWA systems with splitting and aggregation.

    A set inside one region is mapped exactly (Girard, HSCC 2005); a set that
    meets several regions is split into one piece per region (an LP decides
    which regions it meets), each enclosed by the set itself or, with
    ``refine_pieces``, by a zonotope from the interval hull of its feasible
    generator coefficients (an LP per bound, the constrained-zonotope view of
    Scott et al., Automatica 2016); the pieces' images are aggregated into one zonotope
    (one set per step, as Hylaa aggregates, Bak and Duggirala, HSCC 2017):
    the mean of the active maps applied exactly, the modes' differences on
    their pieces boxed. Zonotopes are kept below order ``max_order`` by
    Girard's reduction. Boxes would not do: the interval hull of a rotating,
    anisotropic set grows every step (the wrapping effect), and pairwise
    convex-hull merging of pieces inflated the sets in our tests.
    """

    max_order: float = 12.0
    #: enclose each piece ``X cap R_i`` by LPs (tighter, ``2 m`` LPs per piece) instead of by ``X``
    refine_pieces: bool = False
    widen: float = 2e-3
    widen_abs: float = 1e-9
    max_periods: int = 40

    def __post_init__(self) -> None:
        if self.max_order < 2:
            raise SpecificationError("max_order must be >= 2")


@dataclass(frozen=True)
class ZonotopeSampled:
    """Reach sets of a sampled-data loop one controller tick at a time, as affine forms.

    The state at the ticks is a zonotope; the controller's linear parts map it
    exactly, its saturations and cut-offs are enclosed as in the zonotope
    abstract domain of Ghorbal, Goubault and Putot (CAV 2009) with the
    secant relaxations of DeepZ (Singh et al., NeurIPS 2018), one fresh
    generator per corner met; the plant between ticks is the exact sampled
    linear map plus a box for the bounded couplings
    (:mod:`reach.firmware_loop`). Zonotopes are kept below ``max_order``
    by Girard's reduction.
    """

    max_order: float = 20.0
    widen: float = 2e-3
    widen_abs: float = 1e-9
    #: a symbolic state in no earlier one is joined with the previous and extrapolated along a converging
    #: drift by at most this many of its last moves (:func:`reach.solve._periodic`; the yaw integral
    #: converges over seconds)
    extrapolate: float = 20.0
    max_periods: int = 40

    def __post_init__(self) -> None:
        if self.max_order < 2 or self.extrapolate < 0:
            raise SpecificationError("max_order must be >= 2 and extrapolate >= 0")
