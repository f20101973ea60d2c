"""What a flattened SpaceEx network is, recognised, and verified with quadid's analyses.

:func:`verify_spaceex` reads a model and its ``.cfg`` (:mod:`reach.spaceex_read`),
flattens it, checks the initial set against the invariants, recognises

* the *monitor*: the instance whose only variable is a clock ``t``
  (``t' == 1``, ``t <= T``, reset ``t := t - T`` or ``t := 0`` at ``t >= T``); one
  location is the boundedness monitor, two (``reach`` then ``stay``) the
  target monitor, its target the box the ``.cfg``'s ``forbidden`` leaves
  (``loc(mon)==stay & p < lo | loc(mon)==stay & p > hi | ...``) or the ``stay``
  location's invariant;
* a *continuous rate loop*: every plant location has the flow ``x' = A x + E w``;
  inputs ``w`` (variables without a flow) fixed by an equality of the
  invariants are substituted into the flows, and each remaining input is
  bounded by exactly the four McCormick planes of a product of two states on
  its location's box; the boxes tile a ``k x k x k`` grid. That is the loop
  :func:`reach.solve.verify_relaxed_loop` analyses, with
  :class:`reach.relax.McCormickRelaxation` rebuilt from the grid;
* a *sampled PWA loop*: the plant's states frozen between samples, a clock
  ``tau`` with ``tau' == 1``, ``tau <= dt``, and from each location transitions at
  ``tau >= dt`` resetting ``x := F_i x + g_i + w`` (``w`` bounded in the
  location's invariant), the location's other invariant rows its region, the
  rows shared by every location the model's domain: the loop of
  :func:`reach.solve.verify_pwa_loop`.

Anything else is an error saying what was found. The initial set's box (of
the states) is read from ``initially``; constraints there on inputs (``B1 ==
0``) only enter the emptiness check, which is a linear program over all
variables of each location ``initially`` allows: infeasible everywhere, the
error lists the constraints with a positive multiplier in a Farkas
certificate ``y >= 0, y^T A = 0, y^T b < 0`` of the first such location.
"""

from __future__ import annotations

import re
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from .controller import PWALoop, PWALoopMode, RateLoop
from .errors import EmptyInitialSetError
from .relax import McCormickRelaxation, _planes
from .sets import Box
from .spaceex_read import (
    _LOC,
    FlatLocation,
    FlatNetwork,
    Linear,
    Row,
    SpaceExError,
    conjuncts,
    constraint_rows,
    flatten,
    read_cfg,
    read_network,
    render,
)
from .spec import BoundedMonitor, TargetMonitor, parse_intervals

_TOL = 1e-9


def _close(a: float, b: float) -> bool:
    return abs(a - b) <= _TOL * max(1.0, abs(a), abs(b))


def _same(a: Linear, b: Linear) -> bool:
    keys = set(a.coef) | set(b.coef)
    return _close(a.const, b.const) and all(_close(a.coef.get(k, 0.0), b.coef.get(k, 0.0)) for k in keys)


# ----------------------------------------------------------------------------- the initial set


def _initial(text: str | None, net: FlatNetwork) -> tuple[list[Row], dict[str, str]]:
    """Rows of ``initially`` over the variables, and the locations it fixes (``{instance: location}``)."""
    locs: dict[str, str] = {}
    rest: list[str] = []
    for part in conjuncts(text):
        m = _LOC.fullmatch(part.strip())
        if m:
            inst = m.group(1)
            if inst not in {i.name for i in net.instances}:
                raise SpaceExError(f"initially: loc({inst}) names no instance of {net.system!r}")
            locs[inst] = m.group(2)
        else:
            rest.append(part)
    return constraint_rows(" & ".join(rest), net.constants, "initially"), locs


def _matrices(rows: list[Row], variables: list[str]) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    col = {v: i for i, v in enumerate(variables)}
    le = [r for r in rows if r.kind == "le"]
    eq = [r for r in rows if r.kind == "eq"]

    def mat(rs):
        A = np.zeros((len(rs), len(variables)))
        b = np.zeros(len(rs))
        for i, r in enumerate(rs):
            for v, c in r.expr.coef.items():
                A[i, col[v]] = c
            b[i] = -r.expr.const
        return A, b

    return (*mat(le), *mat(eq))


def farkas(rows: list[Row], variables: list[str]) -> list[Row] | None:
    """``None`` when ``rows`` are feasible, else the rows a Farkas certificate of their infeasibility combines."""
    from scipy.optimize import linprog

    A_ub, b_ub, A_eq, b_eq = _matrices(rows, variables)
    n = len(variables)
    feas = linprog(np.zeros(n), A_ub=A_ub if len(b_ub) else None, b_ub=b_ub if len(b_ub) else None,
                   A_eq=A_eq if len(b_eq) else None, b_eq=b_eq if len(b_eq) else None,
                   bounds=[(None, None)] * n, method="highs")
    if feas.status == 0:
        return None
    # y >= 0 on the inequalities, z = z+ - z- on the equalities: A^T y + E^T z = 0, sum = 1, minimise b.y + d.z
    M = np.hstack([A_ub.T, A_eq.T, -A_eq.T])
    cost = np.concatenate([b_ub, b_eq, -b_eq])
    cert = linprog(cost, A_eq=np.vstack([M, np.ones((1, M.shape[1]))]), b_eq=np.concatenate([np.zeros(n), [1.0]]),
                   bounds=[(0, None)] * M.shape[1], method="highs")
    if cert.status != 0 or cert.fun >= -1e-12:
        raise SpaceExError("the initial set is reported empty but no Farkas certificate was found")
    y = cert.x
    le = [r for r in rows if r.kind == "le"]
    eq = [r for r in rows if r.kind == "eq"]
    k = len(le)
    used = [le[i] for i in range(k) if y[i] > 1e-9]
    used += [eq[i] for i in range(len(eq)) if y[k + i] > 1e-9 or y[k + len(eq) + i] > 1e-9]
    return used


def check_initial(net: FlatNetwork, rows: list[Row], fixed: Mapping[str, str]) -> list[int]:
    """The locations (indices) where ``initially`` meets the invariant; none is an :class:`EmptyInitialSetError`."""
    allowed = [i for i, loc in enumerate(net.locations)
               if all(loc.part(inst) == name for inst, name in fixed.items())]
    if not allowed:
        raise SpaceExError(f"initially fixes {', '.join(f'loc({k})=={v}' for k, v in fixed.items())}: "
                           "no such location")
    ok = []
    first = None
    for i in allowed:
        culprits = farkas(rows + net.locations[i].invariant, net.variables)
        if culprits is None:
            ok.append(i)
        elif first is None:
            first = (i, culprits)
    if not ok:
        i, culprits = first
        inits = sorted({r.text for r in culprits if any(r is q for q in rows)})
        invs = sorted({f"{r.text} ({render(r)})" for r in culprits if not any(r is q for q in rows)})
        raise EmptyInitialSetError(
            f"the initial set is empty against the invariants (nothing could be proved from it): in "
            f"{net.locations[i].name}" + (f" and {len(allowed) - 1} other location(s)" if len(allowed) > 1 else "")
            + f", initially {' & '.join(inits)} contradicts the invariant {' & '.join(invs)} "
            "(a Farkas certificate combines exactly these constraints into 0 <= negative)")
    return ok


def _box(rows: list[Row], names: list[str], what: str) -> Box:
    lo = np.full(len(names), -np.inf)
    hi = np.full(len(names), np.inf)
    col = {v: i for i, v in enumerate(names)}
    for r in rows:
        vs = [v for v in r.expr.coef if v in col]
        if len(r.expr.coef) != 1 or not vs:
            continue
        v = vs[0]
        a, c = r.expr.coef[v], r.expr.const
        bound = -c / a
        if r.kind == "eq":
            lo[col[v]], hi[col[v]] = max(lo[col[v]], bound), min(hi[col[v]], bound)
        elif a > 0:
            hi[col[v]] = min(hi[col[v]], bound)
        else:
            lo[col[v]] = max(lo[col[v]], bound)
    free = [n for n, a, b in zip(names, lo, hi) if not (np.isfinite(a) and np.isfinite(b))]
    if free:
        raise SpaceExError(f"{what} leaves {', '.join(free)} unbounded")
    return Box(lo, hi)


# ----------------------------------------------------------------------------- the monitor


def _monitor(net: FlatNetwork, forbidden: str | None):
    """``(instance name, clock, monitor)`` of the clock monitor instance, or ``None``."""
    for inst in net.instances:
        comp = inst.component
        variables = [inst.names[p] for p, param in comp.params.items()
                     if param.type != "label" and p in inst.names]
        if len(variables) != 1 or not comp.locations:
            continue
        t = variables[0]
        flows = [loc.flow.get(t) for loc in net.locations]
        if not all(f is not None and not f.coef and f.const == 1.0 for f in flows):
            continue
        periods = set()
        for tr in net.transitions:
            if t not in tr.reset:
                continue
            for r in tr.guard:
                if set(r.expr.coef) == {t} and r.expr.coef[t] < 0:
                    periods.add(-r.expr.const / r.expr.coef[t])
        if len(periods) != 1:
            continue
        T = periods.pop()
        names = [loc.name for loc in comp.locations]
        if len(names) == 1:
            return inst.name, t, BoundedMonitor(T)
        target = _target(forbidden, inst.name, names[-1], net)
        return inst.name, t, TargetMonitor(T, target)
    return None


def _target(forbidden: str | None, inst: str, stay: str, net: FlatNetwork) -> dict[str, tuple[float, float]]:
    """The box ``forbidden`` leaves around the states while the monitor is in ``stay``."""
    target: dict[str, list[float]] = {}
    for disjunct in (forbidden or "").split("|"):
        parts = conjuncts(disjunct)
        if not parts:
            continue
        m = [_LOC.fullmatch(p.strip()) for p in parts]
        locs = [x for x in m if x]
        if len(locs) != 1 or locs[0].group(1) != inst or locs[0].group(2) != stay:
            raise SpaceExError(f"forbidden: {disjunct.strip()!r} is not `loc({inst})=={stay} & var < lo` "
                               "or `... & var > hi`")
        rows = constraint_rows(" & ".join(p for p, x in zip(parts, m) if not x), net.constants, "forbidden")
        if len(rows) != 1 or len(rows[0].expr.coef) != 1:
            raise SpaceExError(f"forbidden: {disjunct.strip()!r} must bound one variable")
        (v, a), c = next(iter(rows[0].expr.coef.items())), rows[0].expr.const
        bound = -c / a
        lo, hi = target.setdefault(v, [-np.inf, np.inf])
        if a > 0:        # v <= bound is forbidden: the target starts there
            target[v][0] = bound
        else:            # v >= bound is forbidden
            target[v][1] = bound
    if not target:
        raise SpaceExError(f"the monitor has a `{stay}` location but `forbidden` gives no target")
    return {v: (lo, hi) for v, (lo, hi) in target.items()}


# ----------------------------------------------------------------------------- the plant


def _plant(net: FlatNetwork, monitor_inst: str | None) -> tuple[list[FlatLocation], list[int]]:
    """One representative product location per plant location (the monitor's part dropped)."""
    seen: dict[tuple, int] = {}
    for i, loc in enumerate(net.locations):
        key = tuple(p for p in loc.parts if p[0] != monitor_inst)
        seen.setdefault(key, i)
    return [net.locations[i] for i in seen.values()], list(seen.values())


def _eliminate(locs: list[FlatLocation], states: list[str], inputs: list[str]) -> tuple[list[dict], list[list[Row]],
                                                                                          list[str], dict[str, Linear]]:
    """Substitute the inputs fixed by equalities of every location into the flows and the other rows."""
    flows = [dict(loc.flow) for loc in locs]
    rows = [list(loc.invariant) for loc in locs]
    defined: dict[str, Linear] = {}
    changed = True
    while changed:
        changed = False
        for w in [w for w in inputs if w not in defined]:
            defs = []
            for rs in rows:
                cand = [r for r in rs if r.kind == "eq" and w in r.expr.coef
                        and all(v in states or v == w for v in r.expr.coef)]
                if not cand:
                    break
                r = cand[0]
                k = r.expr.coef[w]
                defs.append(Linear({v: -c / k for v, c in r.expr.coef.items() if v != w}, -r.expr.const / k))
            if len(defs) != len(rows):
                continue
            if not all(_same(d, defs[0]) for d in defs):
                raise SpaceExError(f"input {w} is fixed by different equalities in different locations")
            value = defs[0]
            defined[w] = value
            for f in flows:
                for v in list(f):
                    f[v] = f[v].substitute(w, value)
            rows = [[Row(r.expr.substitute(w, value), r.kind, r.text) for r in rs
                     if not (r.kind == "eq" and w in r.expr.coef)] for rs in rows]
            changed = True
    return flows, rows, [w for w in inputs if w not in defined], defined


def _cell(rows: list[Row], states: list[str]) -> dict[str, tuple[float, float]]:
    """Bounds of single states in rows without inputs."""
    out: dict[str, list[float]] = {}
    for r in rows:
        if len(r.expr.coef) == 1 and next(iter(r.expr.coef)) in states and r.kind == "le":
            (v, a), c = next(iter(r.expr.coef.items())), r.expr.const
            lo, hi = out.setdefault(v, [-np.inf, np.inf])
            if a > 0:
                out[v][1] = min(hi, -c / a)
            else:
                out[v][0] = max(lo, -c / a)
    return {v: (lo, hi) for v, (lo, hi) in out.items()}


def _envelope(rows: list[Row], w: str, cell: Mapping[str, tuple[float, float]], where: str) -> tuple[str, str]:
    """The two factors of the product whose McCormick envelope on ``cell`` the rows on ``w`` are."""
    lower, upper = [], []
    for r in rows:
        if w not in r.expr.coef:
            continue
        k = r.expr.coef[w]
        plane = {v: -c / k for v, c in r.expr.coef.items() if v != w}, -r.expr.const / k
        (upper if k > 0 else lower).append(plane)
    factors = sorted({v for plane, _ in lower + upper for v in plane})
    if len(lower) != 2 or len(upper) != 2 or len(factors) > 2:
        raise SpaceExError(f"{where}: input {w} is bounded by {len(lower)} lower and {len(upper)} upper plane(s) in "
                           f"{', '.join(factors) or 'no state'}; only McCormick envelopes of a product of two states "
                           "(two lower, two upper planes) are supported")
    for x, y in ((factors[0], factors[-1]), (factors[-1], factors[0])) if len(factors) == 2 else ():
        if x not in cell or y not in cell:
            continue
        (xL, xU), (yL, yU) = cell[x], cell[y]
        planes = _planes(xL, xU, yL, yU)
        want_lo = [({x: a, y: b}, c) for a, b, c in planes[:2]]
        want_hi = [({x: a, y: b}, c) for a, b, c in planes[2:]]

        def match(got, want):
            return all(any(_close(gc, wc) and all(_close(g.get(v, 0.0), wv.get(v, 0.0)) for v in (x, y))
                           for wv, wc in want) for g, gc in got)

        if match(lower, want_lo) and match(upper, want_hi):
            return x, y
    raise SpaceExError(f"{where}: the planes bounding {w} are not the McCormick envelope of a product of two "
                       "states on the location's box")


def _rate_loop(net: FlatNetwork, monitor_inst: str | None, clock: str | None):
    """``(RateLoop, McCormickRelaxation)`` of a continuous McCormick-relaxed network."""
    locs, _ = _plant(net, monitor_inst)
    states = [v for v in net.states if v != clock]
    flows, rows, free, _ = _eliminate(locs, states, list(net.inputs))
    for f in flows:
        missing = [v for v in states if v not in f]
        if missing:
            raise SpaceExError(f"state(s) {', '.join(missing)} have no flow in some location")
    A = np.array([[flows[0][v].coef.get(u, 0.0) for u in states] for v in states])
    E = np.array([[flows[0][v].coef.get(w, 0.0) for w in free] for v in states])
    c = np.array([flows[0][v].const for v in states])
    for f in flows[1:]:
        if not all(_same(f[v], flows[0][v]) for v in states):
            raise SpaceExError("the plant's locations have different flows (only cell partitions of one affine "
                               "flow are supported)")
    if np.any(c != 0.0):
        raise SpaceExError("the flows have constant terms; the rate-loop analysis needs x' = A x + E w")
    stray = sorted({u for v in states for u in flows[0][v].coef} - set(states) - set(free))
    if stray:
        raise SpaceExError(f"the plant's flows use {', '.join(stray)}, neither a state nor an input")
    if len(free) != 3:
        raise SpaceExError(f"the network has {len(free)} free input(s) ({', '.join(free)}) after substituting the "
                           "fixed ones; the rate-loop analysis needs three McCormick-relaxed couplings")
    cells, products = [], None
    for loc, rs in zip(locs, rows):
        cell = _cell(rs, states)
        pairs = tuple(_envelope(rs, w, cell, loc.name) for w in free)
        if products is None:
            products = pairs
        elif pairs != products:
            raise SpaceExError(f"{loc.name}: the couplings are products of other states than elsewhere")
        cells.append(cell)
    factors = sorted({v for pair in products for v in pair}, key=states.index)
    if len(factors) != 3 or len({frozenset(p) for p in products}) != 3:
        raise SpaceExError(f"the couplings {products} are not the three products of three states")
    order = [next(v for v in factors if v not in pair) for pair in products]
    order += [v for v in states if v not in order]
    perm = [states.index(v) for v in order]
    A, E = A[np.ix_(perm, perm)], E[perm]
    edges = []
    for v in order[:3]:
        lows = sorted({cell[v][0] for cell in cells})
        highs = sorted({cell[v][1] for cell in cells})
        edges.append(np.array(lows + [highs[-1]]))
    k = len(edges[0]) - 1
    box_lo = np.array([e[0] for e in edges])
    box_hi = np.array([e[-1] for e in edges])
    rel = McCormickRelaxation(box_lo, box_hi, k)
    for v, e in zip(order[:3], edges):
        if len(e) != k + 1 or not np.allclose(e, np.linspace(e[0], e[-1], k + 1), rtol=0, atol=1e-12 * (1 + abs(e).max())):
            raise SpaceExError(f"the locations' boxes of {v} are not a uniform grid of {k} cells")
    grid = {tuple(int(np.argmin(np.abs(e - cell[v][0]))) for v, e in zip(order[:3], edges)) for cell in cells}
    if len(cells) != k ** 3 or len(grid) != k ** 3:
        raise SpaceExError(f"{len(cells)} plant locations do not tile a {k} x {k} x {k} grid")
    coupling = np.diag(E[:3, :3]).copy()
    for arr in (A, E, coupling):
        arr.setflags(write=False)
    loop = RateLoop(J=np.full(3, np.nan), gains=None, A=A, E=E, coupling=coupling, names=tuple(order))
    return loop, rel


def _pwa_loop(net: FlatNetwork, monitor_inst: str | None, clock: str | None) -> PWALoop:
    """The :class:`PWALoop` of a sampled network (see the module docstring)."""
    locs, index = _plant(net, monitor_inst)
    states = [v for v in net.states if v != clock]
    taus = [v for v in states if all((f := loc.flow.get(v)) is not None and not f.coef and f.const == 1.0
                                     for loc in locs)]
    if len(taus) != 1:
        raise SpaceExError(f"a sampled network needs one sampling clock, found {taus or 'none'}")
    tau = taus[0]
    names = [v for v in states if v != tau]
    noise_vars = net.inputs
    dts = {-r.expr.const / r.expr.coef[tau] for loc in locs for r in loc.invariant
           if set(r.expr.coef) == {tau} and r.expr.coef[tau] > 0}
    if len(dts) != 1:
        raise SpaceExError(f"the sampling clock {tau} needs one bound {tau} <= dt in every location, found {dts}")
    dt = dts.pop()
    state_rows = [[r for r in loc.invariant if r.expr.coef and set(r.expr.coef) <= set(names)] for loc in locs]
    common = [r for r in state_rows[0] if all(any(_same(r.expr, q.expr) and r.kind == q.kind for q in rs)
                                              for rs in state_rows[1:])]
    col = {v: i for i, v in enumerate(names)}
    modes = []
    for loc, i_loc, rs in zip(locs, index, state_rows):
        outgoing = [tr for tr in net.transitions if tr.source == i_loc and tau in tr.reset]
        if not outgoing:
            raise SpaceExError(f"{loc.name}: no sampling transition")
        reset = outgoing[0].reset
        for tr in outgoing[1:]:
            if set(tr.reset) != set(reset) or not all(_same(tr.reset[v], reset[v]) for v in reset):
                raise SpaceExError(f"{loc.name}: the sampling transitions reset the states differently")
        F = np.zeros((len(names), len(names)))
        g = np.zeros(len(names))
        lo, hi = np.zeros(len(names)), np.zeros(len(names))
        bounds = _cell([r for r in loc.invariant if set(r.expr.coef) <= set(noise_vars)], noise_vars)
        for v in names:
            e = reset.get(v, Linear({v: 1.0}))
            row = col[v]
            g[row] = e.const
            for u, c in e.coef.items():
                if u in col:
                    F[row, col[u]] = c
                elif u in bounds and c == 1.0:
                    lo[row], hi[row] = bounds[u]
                else:
                    raise SpaceExError(f"{loc.name}: the reset of {v} uses {u}, neither a state nor a bounded "
                                       "disturbance entering with coefficient 1")
        region = [r for r in rs if not any(r is q for q in common)]
        H = np.array([[r.expr.coef.get(v, 0.0) for v in names] for r in region]).reshape(-1, len(names))
        h = np.array([-r.expr.const for r in region])
        modes.append(PWALoopMode(F=F, g=g, H=H, h=h, noise_lo=lo, noise_hi=hi))
    pos = [r for r in common if r.kind == "le"]
    phi, dlo, dhi, regs = [], [], [], []
    used = set()
    for i, r in enumerate(pos):
        if i in used:
            continue
        a = np.array([r.expr.coef.get(v, 0.0) for v in names])
        for j in range(i + 1, len(pos)):
            b = np.array([pos[j].expr.coef.get(v, 0.0) for v in names])
            if j not in used and np.allclose(a, -b, rtol=0, atol=1e-15):
                used |= {i, j}
                up, down = (r, pos[j]) if np.any(a > 0) and a[np.flatnonzero(a)[0]] > 0 else (pos[j], r)
                vec = np.array([up.expr.coef.get(v, 0.0) for v in names])
                phi.append(vec)
                dhi.append(-up.expr.const)
                dlo.append(down.expr.const)
                nz = np.flatnonzero(vec)
                regs.append(names[nz[0]] if nz.size == 1 and vec[nz[0]] == 1.0 else up.text)
                break
    if not phi:
        raise SpaceExError("the sampled network's locations share no range constraints (its domain)")
    exog = [i for i, v in enumerate(names) if all(not m.F[i].any() and m.g[i] == 0.0 and m.noise_hi[i] > m.noise_lo[i]
                                                  and m.noise_lo[i] == modes[0].noise_lo[i]
                                                  and m.noise_hi[i] == modes[0].noise_hi[i] for m in modes)]
    start = exog[0] if exog else 2 * (len(names) // 2)
    if exog and (exog != list(range(start, start + len(exog))) or start % 2):
        exog, start = [], 2 * (len(names) // 2)
    return PWALoop(names=tuple(names), dt=dt, modes=tuple(modes), phi_map=np.array(phi), phi_offset=np.zeros(len(phi)),
                   domain_lo=np.array(dlo), domain_hi=np.array(dhi),
                   exog_lo=np.array([modes[0].noise_lo[i] for i in exog]),
                   exog_hi=np.array([modes[0].noise_hi[i] for i in exog]), regressors=tuple(regs), n_out=start // 2)


# ----------------------------------------------------------------------------- entry point


def _start(rows: list[Row], names, x0: str | None) -> Box:
    """The initial box: ``initially``'s bounds of the states, the ``--x0`` intervals given replacing theirs."""
    given = parse_intervals(x0, "--x0") if x0 is not None else {}
    unknown = set(given) - set(names)
    if unknown:
        raise SpaceExError(f"--x0: unknown variable(s) {sorted(unknown)}; states are {', '.join(names)}")
    spec = {v: iv for v, iv in given.items()}
    rest = [v for v in names if v not in spec]
    if rest:
        box = _box(rows, rest, "initially" if rows else "the missing initial set (no `initially`, no --x0)")
        spec.update({v: (float(a), float(b)) for v, a, b in zip(rest, box.lo, box.hi)})
    return Box(np.array([spec[v][0] for v in names]), np.array([spec[v][1] for v in names]))


def _number(conf: Mapping[str, str], key: str, path) -> float | None:
    if key not in conf:
        return None
    try:
        return float(conf[key])
    except ValueError:
        raise SpaceExError(f"{path}: {key} = {conf[key]!r} is not a number") from None


def verify_spaceex(xml: str | Path, cfg: str | Path | None = None, *, x0: str | None = None,
                   monitor: str | None = None, period: float | None = None, horizon: float | None = None,
                   step: float | None = None):
    """Verify a SpaceEx network (see the module docstring); the options override the ``.cfg``.

    Returns
    -------
    reach.solve.Verdict
        With ``details["model"] = {"type": "spaceex", "file", "system", "structure", "locations", ...}``.
    """
    from .algorithms import TaylorZonotope
    from .solve import verify_pwa_loop, verify_relaxed_loop
    from .spec import parse_monitor

    conf = read_cfg(cfg) if cfg is not None else {}
    comps = read_network(xml)
    system = conf.get("system") or None
    top = comps.get(system or list(comps)[-1])
    fixed = {}
    if top is not None:
        consts = {p for p, param in top.params.items() if param.dynamics == "const"}
        for part in conjuncts(conf.get("initially")):
            m = re.fullmatch(r"\s*([A-Za-z_]\w*)\s*==\s*([-+0-9.eE]+)\s*", part)
            if m and m.group(1) in consts:
                fixed[m.group(1)] = float(m.group(2))
    net = flatten(comps, system, fixed)
    found = _monitor(net, conf.get("forbidden"))
    mon_inst, clock, mon = found if found else (None, None, None)
    rows, locs = _initial(conf.get("initially"), net)
    if rows or locs:
        check_initial(net, rows, locs)
    if monitor is not None or period is not None or mon is None:
        mon = parse_monitor(monitor or (mon.name if mon else "bounded"),
                            period if period is not None else (mon.period if mon else None))
    horizon = horizon if horizon is not None else _number(conf, "time-horizon", cfg)
    sampled = all(not (f := loc.flow.get(v)).coef and f.const in (0.0, 1.0)
                  for loc in net.locations for v in net.states if v != clock)
    details: dict[str, Any] = {"model": {"type": "spaceex", "file": str(xml), "cfg": None if cfg is None else str(cfg),
                                         "system": net.system, "locations": len(net.locations),
                                         "transitions": len(net.transitions), "monitor_instance": mon_inst},
                               "controller": {"name": "given by the network"}}
    if sampled:
        loop = _pwa_loop(net, mon_inst, clock)
        details["model"]["structure"] = "sampled PWA loop"
        return verify_pwa_loop(loop, _start(rows, loop.names, x0), mon, horizon, None, details)
    loop, rel = _rate_loop(net, mon_inst, clock)
    details["model"]["structure"] = "McCormick-relaxed continuous loop"
    X0 = _start(rows, loop.names, x0)
    sampling = step if step is not None else _number(conf, "sampling-time", cfg)
    alg = TaylorZonotope() if sampling is None else TaylorZonotope(step=sampling)
    return verify_relaxed_loop(loop, rel, X0, mon, horizon, alg, details)
