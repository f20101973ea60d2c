"""Hybrid automata: modes with affine flows (or maps), invariants, guards, resets.

Continuous time, in mode ``m``: ``x' = A x + E w + c`` with the inputs ``w``
constrained, together with the state, by ``Gx x + Gw w <= g`` (how the McCormick
relaxation ties ``B`` to ``(p, q, r)``), while the state stays in the
invariant. Discrete time: ``x+ = A x + c + w`` with ``w`` in a box.
Transitions carry a guard (a polytope) and an affine reset ``x := R x + r``
(``None`` = identity).

Builders: :func:`mccormick_automaton` (one mode per cell of the partition of
``(p, q, r)``), :func:`pwa_automaton` (one mode per region), and the monitors
:func:`clock_monitor` (Fig. 10 of da Cunha 2015) and :func:`target_monitor`
(Fig. 11). :func:`check_initial_set` refuses initial sets that no invariant
admits.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass, field

import numpy as np

from .controller import PWALoop, RateLoop
from .errors import EmptyInitialSetError
from .lp import PolyhedronLP
from .relax import McCormickRelaxation
from .sets import Box, HPolytope


@dataclass(frozen=True)
class Mode:
    """A location: flow (or map), invariant, input constraints."""

    name: str
    A: np.ndarray
    E: np.ndarray
    c: np.ndarray
    invariant: HPolytope | None = None
    #: rows ``Gx x + Gw w <= g`` binding the inputs to the state
    Gx: np.ndarray | None = None
    Gw: np.ndarray | None = None
    g: np.ndarray | None = None
    #: box of the inputs (discrete time: the disturbance box)
    w_lo: np.ndarray | None = None
    w_hi: np.ndarray | None = None


@dataclass(frozen=True)
class Transition:
    """A discrete jump ``source -> target`` when the state is in ``guard``; ``x := R x + r``."""

    source: str
    target: str
    guard: HPolytope
    R: np.ndarray | None = None
    r: np.ndarray | None = None
    label: str = ""


@dataclass(frozen=True)
class HybridAutomaton:
    """Modes and transitions over named state and input variables."""

    name: str
    variables: tuple[str, ...]
    inputs: tuple[str, ...]
    modes: tuple[Mode, ...]
    transitions: tuple[Transition, ...] = ()
    time: str = "continuous"
    dt: float | None = None
    notes: dict = field(default_factory=dict)

    def mode(self, name: str) -> Mode:
        for m in self.modes:
            if m.name == name:
                return m
        raise KeyError(name)


def _halfspace(n: int, i: int, sign: float, bound: float) -> tuple[np.ndarray, float]:
    a = np.zeros(n)
    a[i] = sign
    return a, sign * bound


def mccormick_automaton(loop: RateLoop, relax: McCormickRelaxation) -> HybridAutomaton:
    """The relaxed rate loop as a hybrid automaton, one mode per cell of ``(p, q, r)``.

    Mode ``cell_i_j_k`` has the invariant ``p, q, r`` in that cell and the
    input constraints of each coupling's McCormick envelope on it; a
    transition with identity reset joins each pair of neighbouring cells on
    their common face. The outer faces of the validity box have no transition:
    there the relaxation ends (leaving the box is an error of the analysis).
    """
    n = len(loop.names)
    edges = [relax.edges(a) for a in range(3)]
    modes, transitions = [], []
    k = relax.k
    for idx in itertools.product(range(k), repeat=3):
        lo = np.array([edges[a][idx[a]] for a in range(3)])
        hi = np.array([edges[a][idx[a] + 1] for a in range(3)])
        rows, rhs = [], []
        for a in range(3):
            for sign, bound in ((1.0, hi[a]), (-1.0, lo[a])):
                r, b = _halfspace(n, a, sign, bound)
                rows.append(r)
                rhs.append(b)
        Gx, Gw, g = [], [], []
        for j, (a, b) in enumerate(relax.products):
            cell = (lo[a], hi[a], lo[b], hi[b])
            for ca, cb, cc, sense in relax.constraints(j, cell):
                # B_j >= ca x_a + cb x_b + cc   <=>   ca x_a + cb x_b - B_j <= -cc
                s = 1.0 if sense == ">=" else -1.0
                row_x = np.zeros(n)
                row_x[a], row_x[b] = s * ca, s * cb
                row_w = np.zeros(3)
                row_w[j] = -s
                Gx.append(row_x)
                Gw.append(row_w)
                g.append(-s * cc)
        name = "cell_" + "_".join(str(i) for i in idx)
        modes.append(
            Mode(name, loop.A, loop.E, np.zeros(n), HPolytope(np.array(rows), np.array(rhs)),
                 np.array(Gx), np.array(Gw), np.array(g))
        )
    for idx in itertools.product(range(k), repeat=3):
        for a in range(3):
            if idx[a] + 1 < k:
                nxt = list(idx)
                nxt[a] += 1
                face = edges[a][idx[a] + 1]
                A_eq = np.zeros((2, n))
                A_eq[0, a], A_eq[1, a] = 1.0, -1.0
                guard = HPolytope(A_eq, np.array([face, -face]))
                src = "cell_" + "_".join(map(str, idx))
                dst = "cell_" + "_".join(map(str, nxt))
                transitions.append(Transition(src, dst, guard, label=f"{loop.names[a]}_up"))
                transitions.append(Transition(dst, src, guard, label=f"{loop.names[a]}_down"))
    return HybridAutomaton(
        name=f"rate_loop_{relax.name}",
        variables=tuple(loop.names),
        inputs=("B1", "B2", "B3"),
        modes=tuple(modes),
        transitions=tuple(transitions),
        notes={"box_lo": relax.box_lo.tolist(), "box_hi": relax.box_hi.tolist(), "k": relax.k,
               "parameters": None if loop.gains is None else {
                   "J": loop.J.tolist(), "K_I": np.asarray(loop.gains.K_I, dtype=float).tolist(),
                   "K_f": np.asarray(loop.gains.K_f, dtype=float).tolist()}},
    )


def pwa_automaton(loop: PWALoop) -> HybridAutomaton:
    """The sampled PWA loop as a discrete-time automaton: one mode per region.

    Transitions between every pair of modes are implicit (the next state's
    region picks the mode); they are not listed. ``notes`` keep the model's
    domain (``phi_map z + phi_offset`` within ``domain_lo .. domain_hi``) and
    the number of torque-error states of an uncertain actuator gain, whose
    bound depends on the set (not an affine map), and for a held loop
    (:mod:`reach.held`) the exogenous steps and their shared generators,
    which the modes' disturbance boxes do not hold.
    """
    n = len(loop.names)
    modes = []
    for i, m in enumerate(loop.modes):
        modes.append(Mode(f"region_{i}", m.F, np.zeros((n, 0)), m.g, HPolytope(m.H, m.h),
                          w_lo=m.noise_lo, w_hi=m.noise_hi))
    notes = {"phi_map": loop.phi_map.tolist(), "phi_offset": loop.phi_offset.tolist(),
             "domain_lo": loop.domain_lo.tolist(), "domain_hi": loop.domain_hi.tolist(),
             "regressors": list(loop.regressors), "gain_error_states": loop.n_err,
             "held_exogenous": None if loop.exog_step is None else {
                 "step": loop.exog_step.tolist(), "noise_generators": loop.noise_generators.tolist()}}
    return HybridAutomaton("pwa_loop", tuple(loop.names), (), tuple(modes), time="discrete", dt=loop.dt, notes=notes)


def clock_monitor(period: float) -> HybridAutomaton:
    """Fig. 10: one location, ``t' = 1``, invariant ``t <= T``, guard ``t = T``, reset ``t := t - T``."""
    A = np.zeros((1, 1))
    mode = Mode("run", A, np.zeros((1, 0)), np.ones(1), HPolytope(np.ones((1, 1)), np.array([period])))
    guard = HPolytope(np.array([[1.0], [-1.0]]), np.array([period, -period]))
    return HybridAutomaton(
        "clock_monitor", ("t",), (), (mode,),
        (Transition("run", "run", guard, np.eye(1), np.array([-period]), "period"),),
    )


def target_monitor(period: float, target: dict[str, tuple[float, float]]) -> HybridAutomaton:
    """Fig. 11: ``reach`` (``t <= T``) then ``stay`` with the target as invariant; leaving it is bad."""
    A = np.zeros((1, 1))
    reach = Mode("reach", A, np.zeros((1, 0)), np.ones(1), HPolytope(np.ones((1, 1)), np.array([period])))
    stay = Mode("stay", A, np.zeros((1, 0)), np.ones(1), HPolytope(np.ones((1, 1)), np.array([period])))
    guard = HPolytope(np.array([[1.0], [-1.0]]), np.array([period, -period]))
    return HybridAutomaton(
        "target_monitor", ("t",), (), (reach, stay),
        (Transition("reach", "stay", guard, np.eye(1), np.array([-period]), "reached"),
         Transition("stay", "stay", guard, np.eye(1), np.array([-period]), "period")),
        notes={"target": dict(target)},
    )


def check_initial_set(automaton: HybridAutomaton, X0: Box) -> list[str]:
    """The modes whose invariant (and input constraints) admit a point of ``X0``.

    For continuous modes the LP is over ``(x, w)``: some state of ``X0`` in the
    invariant together with some input satisfying ``Gx x + Gw w <= g``.

    Raises
    ------
    EmptyInitialSetError
        If no mode admits any point of ``X0``: an analysis from it would prove
        everything vacuously.
    """
    n = len(automaton.variables)
    admitted = []
    for mode in automaton.modes:
        m_in = 0 if mode.Gw is None else mode.Gw.shape[1]
        rows, rhs = [np.zeros((0, n + m_in))], [np.zeros(0)]
        if mode.invariant is not None:
            rows.append(np.hstack([mode.invariant.A, np.zeros((mode.invariant.A.shape[0], m_in))]))
            rhs.append(mode.invariant.b)
        if mode.Gw is not None:
            rows.append(np.hstack([mode.Gx, mode.Gw]))
            rhs.append(mode.g)
        lo = np.concatenate([X0.lo, np.full(m_in, -np.inf)])
        hi = np.concatenate([X0.hi, np.full(m_in, np.inf)])
        feasible, _ = PolyhedronLP(np.vstack(rows), np.concatenate(rhs), lo, hi).feasible()
        if feasible:
            admitted.append(mode.name)
    if not admitted:
        raise EmptyInitialSetError(
            f"{automaton.name}: the initial set {X0.lo.tolist()} .. {X0.hi.tolist()} meets no mode's "
            "invariant and input constraints; nothing could be proved from it"
        )
    return admitted
