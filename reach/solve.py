"""From a model and a specification to a verdict: flowpipes, fixpoints, witnesses.

* :func:`verify_nominal` — the continuous rate loop of the nominal model with
  its couplings relaxed by McCormick (MC1, MC4, k x k cells), the rate
  controller designed on the model's inertias.
* :func:`verify_pwa` — the sampled closed loop of an identified PWA model.
* :func:`verify_firmware` — the Crazyflie firmware's rate PID at 500 Hz on the
  nominal rigid body (:mod:`reach.firmware_loop`), couplings relaxed by McCormick.

Both run the monitor's periods (:mod:`reach.spec`): after each period ``T``
the reach set at the guard ``t = T`` becomes a new symbolic state (its
interval hull); when it is contained in a stored one, a fixpoint is found and
the flowpipes computed so far bound the system for all time. When a new state
is in no earlier one, it is widened by a relative ``widen`` before being
stored (any superset is a sound start), which lets the iteration close
instead of creeping towards its limit from inside.

A :class:`Verdict` is ``proved`` (sound for the model named: the relaxed
nominal loop, or the PWA model with its residual bounds), ``violated`` (a
concrete simulated trajectory of that model breaks the specification: the
witness) or ``unknown`` (the over-approximation touched the bad set without a
concrete counterexample, or no fixpoint was found within the limits).
Leaving the relaxation box or the model's domain raises an error instead.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ident.vehicle.control import RateGains, design_rate

from .algorithms import TaylorZonotope, ZonotopePWA, ZonotopeSampled
from .automaton import check_initial_set, mccormick_automaton, pwa_automaton
from .continuous import AffineInclusion, GridCachedBounds, flowpipe
from .controller import Actuator, PWALoop, RateLoop, pwa_loop, rate_loop
from .held import cut_to_bounds, held_loop, to_original
from .discrete import reach_steps
from .firmware_loop import firmware_loop, reach_ticks
from .errors import RelaxationBoxError, SpecificationError
from .relax import McCormickRelaxation, parse_relax
from .sets import Box, contains, interval_hull
from .spec import BoundedMonitor, TargetMonitor, parse_intervals, parse_monitor
from .validate import validate_inertias, validate_model, validate_pwa_loop


@dataclass
class Flowpipe:
    """Interval hulls of the reach set, one row per time interval ``[t_lo, t_hi]``.

    ``period`` gives, per row, the index of the monitor period it belongs to.
    """

    names: tuple[str, ...]
    t_lo: np.ndarray
    t_hi: np.ndarray
    lo: np.ndarray
    hi: np.ndarray
    period: np.ndarray

    def bounds(self, rows: np.ndarray | slice = slice(None)) -> dict[str, list[float]]:
        """``{var: [lo, hi]}`` over the rows given (default all)."""
        lo, hi = self.lo[rows], self.hi[rows]
        return {n: [float(lo[:, i].min()), float(hi[:, i].max())] for i, n in enumerate(self.names)}

    def to_frame(self):
        """The flowpipe as a pandas DataFrame (columns ``t_lo, t_hi, <var>_lo, <var>_hi``)."""
        import pandas as pd

        cols: dict[str, np.ndarray] = {"t_lo": self.t_lo, "t_hi": self.t_hi}
        for i, n in enumerate(self.names):
            cols[f"{n}_lo"] = self.lo[:, i]
            cols[f"{n}_hi"] = self.hi[:, i]
        return pd.DataFrame(cols)

    def write_csv(self, path) -> None:
        """Write the CSV of :meth:`to_frame` (full float precision)."""
        header = ["t_lo", "t_hi"] + [f"{n}_{s}" for n in self.names for s in ("lo", "hi")]
        data = np.empty((self.t_lo.size, 2 + 2 * len(self.names)))
        data[:, 0], data[:, 1] = self.t_lo, self.t_hi
        data[:, 2::2], data[:, 3::2] = self.lo, self.hi
        np.savetxt(path, data, delimiter=",", header=",".join(header), comments="", fmt="%.17g")

    def contains_samples(self, t: np.ndarray, X: np.ndarray, tol: float = 0.0) -> np.ndarray:
        """For sample times ``t`` (K,) and states ``X`` (K, N, n): mask (K, N) of samples inside their row."""
        rows = np.searchsorted(self.t_hi, t - 1e-12, side="left").clip(0, self.t_hi.size - 1)
        lo, hi = self.lo[rows][:, None, :], self.hi[rows][:, None, :]
        return np.all((X >= lo - tol) & (X <= hi + tol), axis=-1)


@dataclass
class Verdict:
    """The outcome of a verification (see the module docstring)."""

    verdict: str
    reason: str
    time_s: float
    symbolic_states: int
    fixpoint_index: int | None
    bounds: dict[str, list[float]]
    bounds_last_period: dict[str, list[float]]
    witness: dict[str, Any] | None
    flowpipe: Flowpipe
    details: dict[str, Any] = field(default_factory=dict)
    #: the automaton analysed and its initial box (not part of the JSON)
    automaton: Any = None
    initial: Box | None = None

    def to_dict(self) -> dict[str, Any]:
        """The JSON document of ``quadid verify --json``."""
        out = {
            "verdict": self.verdict,
            "reason": self.reason,
            "time_s": self.time_s,
            "symbolic_states": self.symbolic_states,
            "fixpoint_index": self.fixpoint_index,
            "bounds": self.bounds,
            "witness": self.witness,
            "bounds_last_period": self.bounds_last_period,
        }
        out.update(self.details)
        return out


def _widen(S: Box, rel: float, absolute: float) -> Box:
    r = S.radius * (1.0 + rel) + absolute
    return Box(S.center - r, S.center + r)


@dataclass
class _Run:
    segments: list = field(default_factory=list)
    states: list = field(default_factory=list)
    fixpoint: tuple[int, int] | None = None
    violation: tuple[float, float, str] | None = None
    periods: int = 0


def _periodic(step: Callable[[Box, int, int], tuple[tuple, Box]], X0: Box, monitor, steps_per_period: int,
              horizon_steps: int | None, max_periods: int, widen: float, widen_abs: float, names,
              known: Box | None = None, first_candidate: int = 0, join: float = 0.0) -> _Run:
    """Run the monitor's periods; ``known`` bounds every reachable state (a widened state is clipped to it).

    Fixpoints are searched among the stored states from ``first_candidate``
    on (and the monitor's own first one): a step that starts its first period
    from a subset of ``X0`` must not count ``X0`` itself. With ``join > 0``, a
    new state in no earlier one is joined with the previous state (their
    interval hull), and a bound that moved by ``d`` after moving by ``d_prev``
    the period before (``rho = d / d_prev < 1``: a slow mode converging
    geometrically, with ``d rho / (1 - rho)`` still to go) is pushed that far
    again, at most ``join d``: any superset is a sound start, and a set
    drifting towards its limit (a slow integrator) is then soon contained in
    its own extrapolation instead of creeping past every stored state.
    """
    run = _Run(states=[X0])
    done_steps = 0
    j = 0
    moves = (np.zeros(X0.dim), np.zeros(X0.dim))
    while True:
        if horizon_steps is not None:
            if done_steps >= horizon_steps:
                break
            n = min(steps_per_period, horizon_steps - done_steps)
        else:
            if j >= max_periods:
                break
            n = steps_per_period
        seg, end = step(run.states[-1], j, n)
        run.segments.append(seg)
        run.periods = j + 1
        done_steps += n
        t_lo, t_hi, lo, hi = seg
        bad = monitor.violation(names, t_lo, t_hi, lo, hi)
        if bad is not None:
            row, var = bad
            run.violation = (float(t_lo[row]), float(t_hi[row]), var)
            break
        if n < steps_per_period:
            break
        for i in range(max(monitor.first_fixpoint_state, first_candidate), len(run.states)):
            if contains(run.states[i], end)[0]:
                run.fixpoint = (len(run.states), i)
                break
        if run.fixpoint is not None:
            run.states.append(end)
            break
        if j >= 1:
            if join > 0:
                prev = run.states[-1]
                up, down = np.maximum(end.hi - prev.hi, 0.0), np.maximum(prev.lo - end.lo, 0.0)
                push_up, push_down = _remaining(up, moves[0], join), _remaining(down, moves[1], join)
                moves = (up, down)
                end = Box(np.minimum(end.lo, prev.lo) - push_down, np.maximum(end.hi, prev.hi) + push_up)
            end = _widen(end, widen, widen_abs)
            if known is not None:
                end = Box(np.maximum(end.lo, known.lo), np.minimum(end.hi, known.hi))
        run.states.append(end)
        j += 1
    return run


def _remaining(move: np.ndarray, previous: np.ndarray, limit: float) -> np.ndarray:
    """``move rho / (1 - rho)`` with ``rho = move / previous`` where ``0 < rho < 1``, at most ``limit move``; else 0."""
    with np.errstate(divide="ignore", invalid="ignore"):
        rho = np.where(previous > 0, move / previous, np.inf)
        rest = np.where((move > 0) & (rho < 1), move * rho / (1 - rho), 0.0)
    return np.minimum(rest, limit * move)


def _flowpipe_of(run: _Run, names) -> Flowpipe:
    t_lo = np.concatenate([s[0] for s in run.segments])
    t_hi = np.concatenate([s[1] for s in run.segments])
    lo = np.vstack([s[2] for s in run.segments])
    hi = np.vstack([s[3] for s in run.segments])
    period = np.concatenate([np.full(s[0].size, j) for j, s in enumerate(run.segments)])
    return Flowpipe(tuple(names), t_lo, t_hi, lo, hi, period)


def _verdict(run: _Run, names, t_start: float, witness_fn, details: dict, monitor) -> Verdict:
    fp = _flowpipe_of(run, names)
    last = fp.period == fp.period.max()
    witness = None
    if run.violation is not None:
        t0, t1, var = run.violation
        witness = witness_fn(t1 + monitor.period)
        if witness is not None:
            verdict = "violated"
            reason = (f"a simulated trajectory of the model ({witness['model']}) is outside the target "
                      f"{monitor.name} at t = {witness['t']:.6g} s, after T = {monitor.period:g} s")
        else:
            verdict = "unknown"
            reason = (f"the over-approximation leaves the target in [{t0:.6g}, {t1:.6g}] s ({var}); "
                      "no simulated trajectory does, so this may be over-approximation error")
    elif run.fixpoint is not None:
        new, old = run.fixpoint
        verdict = "proved"
        reason = (f"fixpoint: symbolic state {new} (at t = {new * monitor.period:g} s) is contained in "
                  f"symbolic state {old}; the reach sets bound the model for all time"
                  + ("" if isinstance(monitor, BoundedMonitor) else ", and stay in the target after T"))
    else:
        verdict = "unknown"
        reason = (f"no fixpoint by containment within {run.periods} periods of {monitor.period:g} s; "
                  f"the bounds hold on [0, {fp.t_hi[-1]:.6g}] s only")
    details = dict(details)
    details["fixpoint_contained_in"] = None if run.fixpoint is None else run.fixpoint[1]
    details["periods"] = run.periods
    return Verdict(
        verdict=verdict,
        reason=reason,
        time_s=time.perf_counter() - t_start,
        symbolic_states=len(run.states),
        fixpoint_index=None if run.fixpoint is None else run.fixpoint[0],
        bounds=fp.bounds(),
        bounds_last_period=fp.bounds(last),
        witness=witness,
        flowpipe=fp,
        details=details,
    )


def initial_box(names, x0: Box | Mapping[str, tuple[float, float]] | str | None,
                default: Mapping[str, tuple[float, float]]) -> Box:
    """The initial box over ``names`` from a Box, a ``{name: (lo, hi)}`` map or ``"p=a:b,..."``.

    Variables not given take their ``default`` interval, else ``[0, 0]``.
    """
    if isinstance(x0, Box):
        if x0.dim != len(names):
            raise SpecificationError(f"initial box has {x0.dim} entries, the state has {len(names)}")
        return x0
    spec = dict(default) if x0 is None else (parse_intervals(x0, "--x0") if isinstance(x0, str) else dict(x0))
    unknown = set(spec) - set(names)
    if unknown:
        raise SpecificationError(f"--x0: unknown variable(s) {sorted(unknown)}; states are {', '.join(names)}")
    base = dict(default) if x0 is not None else {}
    base.update(spec)
    lo = np.array([base.get(n, (0.0, 0.0))[0] for n in names], dtype=float)
    hi = np.array([base.get(n, (0.0, 0.0))[1] for n in names], dtype=float)
    return Box(lo, hi)


def _relaxation(relax: str | McCormickRelaxation, box: Mapping[str, tuple[float, float]] | None,
                half_width: float) -> McCormickRelaxation:
    """The relaxation named, over ``box`` (rates not given: ``[-half_width, half_width]``)."""
    if isinstance(relax, McCormickRelaxation):
        return relax
    b = {v: (-half_width, half_width) for v in ("p", "q", "r")}
    b.update(box or {})
    return parse_relax(relax, np.array([b[v][0] for v in ("p", "q", "r")]), np.array([b[v][1] for v in ("p", "q", "r")]))


def _monitor(monitor, period):
    if isinstance(monitor, (BoundedMonitor, TargetMonitor)):
        return monitor
    return parse_monitor(monitor, period)


# ----------------------------------------------------------------------------- nominal model


def simulate_rate_loop(loop: RateLoop, X0: np.ndarray, duration: float, dt: float = 5e-4,
                       relax: McCormickRelaxation | None = None, every: int = 2):
    """RK4 trajectories of the rate loop from the rows of ``X0``; samples every ``every`` steps.

    With ``relax=None`` the true nonlinear couplings are used; otherwise the
    relaxed model with the adversarial admissible coupling ``B_j = U_j`` or
    ``L_j``, whichever pushes axis ``j`` away from zero. Trajectories of the
    relaxed model are only defined while inside the relaxation box; samples
    after leaving it are NaN.
    """
    X = np.array(X0, dtype=float)
    n_steps = int(round(duration / dt))

    def f(Y):
        if relax is None:
            return loop.rhs(Y)
        L, U = relax.pointwise(np.clip(Y[:, :3], relax.box_lo, relax.box_hi))
        push = loop.coupling * Y[:, :3] > 0
        return loop.rhs(Y, np.where(push, U, L))

    ts, xs = [0.0], [X.copy()]
    alive = np.ones(X.shape[0], dtype=bool)
    for k in range(1, n_steps + 1):
        k1 = f(X)
        k2 = f(X + 0.5 * dt * k1)
        k3 = f(X + 0.5 * dt * k2)
        k4 = f(X + dt * k3)
        X = X + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        if relax is not None:
            alive &= np.all((X[:, :3] >= relax.box_lo) & (X[:, :3] <= relax.box_hi), axis=1)
        if k % every == 0:
            snap = X.copy()
            snap[~alive] = np.nan
            ts.append(k * dt)
            xs.append(snap)
    return np.array(ts), np.stack(xs)


def _candidate_points(X0: Box, n_random: int = 200, seed: int = 0) -> np.ndarray:
    free = np.flatnonzero(X0.hi > X0.lo)
    pts = [X0.center]
    if free.size <= 6:
        for bits in range(2 ** free.size):
            x = X0.center.copy()
            for m, i in enumerate(free):
                x[i] = X0.hi[i] if (bits >> m) & 1 else X0.lo[i]
            pts.append(x)
    rng = np.random.default_rng(seed)
    pts.extend(X0.lo + rng.random((n_random, X0.dim)) * (X0.hi - X0.lo))
    return np.array(pts)


def verify_nominal(
    params,
    relax: str | McCormickRelaxation = "mc1",
    x0: Box | Mapping[str, tuple[float, float]] | str | None = None,
    monitor="bounded",
    period: float = 1.0,
    horizon: float | None = None,
    *,
    gains: RateGains | None = None,
    algorithm: TaylorZonotope | None = None,
    box: Mapping[str, tuple[float, float]] | None = None,
) -> Verdict:
    """Verify the nominal rate loop with McCormick-relaxed couplings.

    Parameters
    ----------
    params
        A :class:`ident.vehicle.quadrotor.QuadrotorParams` (or anything with ``J``), or the inertias.
    relax
        ``"mc1"``, ``"mc4"``, ``"cells:K"`` or a :class:`McCormickRelaxation`.
    x0
        Initial set over ``p, q, r, p_I, q_I, r_I`` (default ``p, q, r`` in
        ``[-1, 1]``, integral states 0); variables not given are 0.
    monitor
        ``"bounded"``, ``"target:p=-0.3:0.3"`` or a monitor object.
    period, horizon
        The monitor's period ``T`` [s]; an optional finite horizon [s] (default:
        run until a fixpoint, at most ``algorithm.max_periods`` periods).
    gains
        Controller gains (default: :func:`ident.vehicle.control.design_rate` on ``J``).
    box
        Relaxation validity box ``{p: (lo, hi), ...}`` (default ``[-1, 1]^3``).

    Raises
    ------
    RelaxationBoxError
        If the initial set or a reach set leaves the relaxation box.
    EmptyInitialSetError
        If the initial set meets no mode's invariant.
    ModelValidationError
        If the model's parameters are not finite or out of range (:mod:`reach.validate`).
    """
    J = validate_inertias(params)
    K = design_rate(J) if gains is None else gains
    loop = rate_loop(J, K)
    rel = _relaxation(relax, box, 1.0)
    X0 = initial_box(loop.names, x0, {"p": (-1.0, 1.0), "q": (-1.0, 1.0), "r": (-1.0, 1.0)})
    model = {"J": J.tolist(), "K_I": np.asarray(K.K_I).tolist(), "K_f": np.asarray(K.K_f).tolist(),
             "poles": [[p.real, p.imag] for p in K.poles]}
    return verify_relaxed_loop(loop, rel, X0, _monitor(monitor, period), horizon, algorithm,
                               {"model": model, "controller": paper_controller(K)})


def verify_relaxed_loop(loop: RateLoop, rel: McCormickRelaxation, X0: Box, monitor, horizon: float | None = None,
                        algorithm: TaylorZonotope | None = None, details: Mapping[str, Any] | None = None) -> Verdict:
    """The analysis of :func:`verify_nominal` on a given loop, relaxation and initial box.

    ``loop``'s first three states are the factors of the couplings (as in
    :func:`reach.controller.rate_loop`); ``details`` (the model and
    controller entries) go into the verdict's document.
    """
    t_start = time.perf_counter()
    alg = algorithm or TaylorZonotope()
    mon = _monitor(monitor, None)
    if np.any(X0.lo > X0.hi):
        raise SpecificationError("the initial set is empty (lo > hi)")
    automaton = mccormick_automaton(loop, rel)
    admitted = check_initial_set(automaton, X0)
    factors = loop.names[:3]
    if np.any(X0.lo[:3] < rel.box_lo) or np.any(X0.hi[:3] > rel.box_hi):
        raise RelaxationBoxError(
            f"the initial set {X0.lo[:3].tolist()} .. {X0.hi[:3].tolist()} of ({', '.join(factors)}) is not inside "
            f"the relaxation box {rel.box_lo.tolist()} .. {rel.box_hi.tolist()}"
        )
    system = AffineInclusion(
        loop.A, loop.E, np.zeros(len(loop.names)), loop.names,
        input_bounds=GridCachedBounds(rel.input_bounds, rel.box_lo, rel.box_hi),
        watch=(0, 1, 2), valid_lo=rel.box_lo, valid_hi=rel.box_hi,
    )
    n_period = int(round(mon.period / alg.step))
    if abs(n_period * alg.step - mon.period) > 1e-9 * max(1.0, mon.period) or n_period < 1:
        raise SpecificationError(f"the period {mon.period} s is not a multiple of the step {alg.step} s")
    horizon_steps = None if horizon is None else int(np.ceil(horizon / alg.step - 1e-9))

    def step(S: Box, j: int, n: int):
        seg, end = flowpipe(system, S.to_zonotope(), j * mon.period, n, alg)
        return (seg.t_lo, seg.t_hi, seg.lo, seg.hi), interval_hull(end)

    run = _periodic(step, X0, mon, n_period, horizon_steps, alg.max_periods, alg.widen, alg.widen_abs, loop.names)

    def witness(t_max: float):
        if not isinstance(mon, TargetMonitor):
            return None
        pts = _candidate_points(X0)
        for model_name, r in (("nonlinear", None), ("relaxed, adversarial admissible B", rel)):
            ts, xs = simulate_rate_loop(loop, pts, t_max, relax=r)
            bad = mon.point_violation(loop.names, ts, np.nan_to_num(xs, nan=0.0)) & ~np.isnan(xs).any(-1)
            if bad.any():
                k, i = np.argwhere(bad)[0]
                return {"t": float(ts[k]), "state": dict(zip(loop.names, xs[k, i].tolist())),
                        "initial_state": dict(zip(loop.names, pts[i].tolist())), "model": model_name}
        return None

    doc = dict(details or {})
    doc.update({
        "relax": rel.name,
        "relax_box": {v: [float(rel.box_lo[i]), float(rel.box_hi[i])] for i, v in enumerate(factors)},
        "monitor": mon.name,
        "period": mon.period,
        "initial_set": {v: [float(X0.lo[i]), float(X0.hi[i])] for i, v in enumerate(loop.names)},
        "initial_modes": len(admitted),
        "algorithm": {"name": "TaylorZonotope", "step": alg.step, "chunk": alg.chunk, "widen": alg.widen},
    })
    verdict = _verdict(run, loop.names, t_start, witness, doc, mon)
    verdict.automaton, verdict.initial = automaton, X0
    return verdict


# ----------------------------------------------------------------------------- PWA model


def _mode_index(loop: PWALoop, Z: np.ndarray, tol: float = 1e-9) -> np.ndarray:
    idx = np.full(Z.shape[0], -1)
    for i, m in enumerate(loop.modes):
        inside = np.all(Z @ m.H.T <= m.h + tol, axis=1) & (idx < 0)
        idx[inside] = i
    return idx


def simulate_pwa_loop(loop: PWALoop, Z0: np.ndarray, n_steps: int, rng: np.random.Generator | None = None,
                      disturbance: str = "random") -> np.ndarray:
    """Trajectories (``n_steps + 1``, N, n) of the sampled PWA loop from the rows of ``Z0``.

    ``disturbance``: ``"zero"``, ``"random"`` (uniform in each mode's residual
    box and the exogenous box, new each step) or ``"extreme"`` (random corners).
    A held loop's exogenous regressors move by a step of the same kind and stay
    within their bounds (:mod:`reach.held`; the states are in its coordinates).
    States whose regressors leave the domain become NaN. With an uncertain
    actuator gain the nominal gain is simulated (torque errors zero).
    """
    rng = rng or np.random.default_rng(0)

    def draw(shape: tuple[int, int]) -> np.ndarray:
        """Where in its interval each disturbance lies, as a fraction (0.5: the middle)."""
        if disturbance == "zero":
            return np.full(shape, 0.5)
        if disturbance == "extreme":
            return rng.integers(0, 2, shape).astype(float)
        return rng.random(shape)

    Z = np.array(Z0, dtype=float)
    out = [Z.copy()]
    for _ in range(n_steps):
        phi = Z @ loop.phi_map.T + loop.phi_offset
        inside = np.all((phi >= loop.domain_lo - 1e-9) & (phi <= loop.domain_hi + 1e-9), axis=1)
        idx = _mode_index(loop, np.nan_to_num(Z))
        ok = inside & (idx >= 0) & ~np.isnan(Z).any(axis=1)
        idx = np.where(ok, idx, 0)
        lo = np.stack([loop.modes[i].noise_lo for i in idx])
        hi = np.stack([loop.modes[i].noise_hi for i in idx])
        noise = lo + draw(lo.shape) * (hi - lo)
        if loop.noise_generators is not None:
            N = loop.noise_generators
            noise = noise + (2.0 * draw((Z.shape[0], N.shape[1])) - 1.0) @ N.T
        nxt = np.empty_like(Z)
        for i, m in enumerate(loop.modes):
            sel = idx == i
            nxt[sel] = Z[sel] @ m.F.T + m.g
        nxt = cut_to_bounds(loop, nxt + noise)
        nxt[~ok] = np.nan
        Z = nxt
        out.append(Z.copy())
    return np.stack(out)


def verify_pwa(
    model,
    gains: RateGains,
    x0: Box | Mapping[str, tuple[float, float]] | str | None = None,
    monitor="bounded",
    period: float = 1.0,
    horizon: float | None = None,
    *,
    exog: Mapping[str, tuple[float, float]] | None = None,
    algorithm: ZonotopePWA | None = None,
    controller_name: str = "",
    actuator: Actuator | None = None,
    exog_step: Mapping[str, float] | None = None,
) -> Verdict:
    """Verify the sampled closed loop of an identified PWA model (see :func:`reach.controller.pwa_loop`).

    Parameters
    ----------
    model
        An :class:`ident.pwa.model.PWAModel`.
    gains
        The rate controller's gains (e.g. ``design_rate(params.J)``).
    x0
        Initial set over the loop's states (outputs, integral states,
        exogenous); default: the outputs over the model's domain box ranges
        intersected with ``[-1, 1]``, integral states 0, exogenous over their bounds.
    exog
        Bounds of the exogenous regressors (default: the model's domain box).
    actuator
        Gain, offset and rotor lag between the controller's command and the
        model's torque regressors (:class:`reach.controller.Actuator`; default
        identity, no lag). With a lag the state gets the lagged torques
        ``tau_*_s``; their initial set defaults to the interval hull of the
        applied command ``G u + o`` over the initial set of the other states
        (the actuator settled at the initial command, with any gain in the
        actuator's uncertainty); give them in ``x0`` (``"tau_phi_s=a:b"``) to
        change it.
    exog_step
        Hold the exogenous regressors (:func:`reach.held.held_loop`): each
        moves by at most this much per sample (a regressor not named: by its
        bounds' width, i.e. freely) and stays within its bounds. The loop's
        integrators, lagged torques and previous commands are then deviations
        from the equilibrium of the held regressors; their initial set defaults
        to it (the integrators at 0, the lagged torques and previous commands
        at the deviation of the initial command from the equilibrium's).

    Raises
    ------
    ModelDomainError
        If a reach set's regressors leave the model's domain box.
    ModelValidationError
        If the model fails its checks: a gap, an overlap or an empty region in
        its partition, a negative bound, names the loop cannot close
        (:func:`reach.validate.validate_pwa_loop`).
    """
    t_start = time.perf_counter()
    validate_pwa_loop(model)
    alg = algorithm or ZonotopePWA()
    names_ex = [r for r in model.regressors if r not in model.outputs and not r.startswith("tau_")]
    elo = ehi = None
    if exog:
        unknown = set(exog) - set(names_ex)
        if unknown:
            raise SpecificationError(f"exogenous bounds for unknown regressor(s) {sorted(unknown)}")
        dlo = dict(zip(model.regressors, np.asarray(model.domain_lo, float)))
        dhi = dict(zip(model.regressors, np.asarray(model.domain_hi, float)))
        elo = [exog.get(r, (dlo[r], dhi[r]))[0] for r in names_ex]
        ehi = [exog.get(r, (dlo[r], dhi[r]))[1] for r in names_ex]
    loop = pwa_loop(model, gains, elo, ehi, actuator)
    names_held = list(loop.names[loop.exog_slice])
    if exog_step is not None:
        unknown = set(exog_step) - set(names_held)
        if unknown:
            raise SpecificationError(f"exogenous steps for unknown regressor(s) {sorted(unknown)}")
        width = loop.exog_hi - loop.exog_lo
        loop = held_loop(loop, [float(exog_step.get(r, width[i])) for i, r in enumerate(names_held)])
    mon = _monitor(monitor, period)
    if loop.exog_step is not None and isinstance(mon, TargetMonitor):
        moved = set(mon.target) - set(loop.names[: loop.n_out]) - set(names_held)
        if moved:
            raise SpecificationError(f"target on {sorted(moved)}: with held exogenous regressors those states are "
                                     "deviations from their equilibrium; a target may name the rates and the "
                                     "held regressors")
    default = {}
    for i, o in enumerate(loop.names[: loop.n_out]):
        j = list(model.regressors).index(o) if o in model.regressors else None
        lo, hi = (-1.0, 1.0) if j is None else (max(-1.0, model.domain_lo[j]), min(1.0, model.domain_hi[j]))
        default[o] = (lo, hi)
    for i, e in enumerate(loop.names[loop.exog_slice]):
        default[e] = (float(loop.exog_lo[i]), float(loop.exog_hi[i]))
    X0 = initial_box(loop.names, x0, default)
    # the lagged torques and the previous commands start at the commands of the initial set (unless x0 names them)
    # (held: their deviations from the equilibrium's command, the command's dependence on the deviations alone)
    for states, axes in ((loop.lag_slice, loop.lag_axes), (loop.prev_slice, loop.prev_axes)):
        if not axes:
            continue
        C = loop.command_map[axes].copy()
        if loop.exog_step is None:
            cen = C @ X0.center + loop.command_offset[axes]
        else:
            C[:, loop.exog_slice] = 0.0
            cen = C @ X0.center
        rad = np.abs(C) @ X0.radius
        if loop.n_err:
            U = loop.raw_command_map
            u0 = 0.0 if loop.raw_command_offset is None else loop.raw_command_offset
            err = np.zeros(3)
            err[loop.err_axes] = loop.error_bound(np.abs(U @ X0.center + u0) + np.abs(U) @ X0.radius)
            rad = rad + err[axes]
        default.update({n: (float(cen[i] - rad[i]), float(cen[i] + rad[i])) for i, n in enumerate(loop.names[states])})
    X0 = initial_box(loop.names, x0, default)
    details = {
        "model": {"type": "pwa", "modes": len(model.modes), "dt": loop.dt, "regressors": list(model.regressors),
                  "outputs": list(model.outputs), "controller": controller_name,
                  "K_I": np.asarray(gains.K_I).tolist(), "K_f": np.asarray(gains.K_f).tolist()},
        "controller": {**paper_controller(gains), "designed_on": controller_name},
        "actuator": loop.actuator.to_dict(),
    }
    if loop.exog_step is not None:
        details["exogenous_held"] = {
            "step": dict(zip(names_held, loop.exog_step.tolist())),
            "coordinates": "the integrators, lagged torques and previous commands are deviations from their "
                           "equilibrium for the held exogenous regressors (reach.held); rates and exogenous as they are"}
    return verify_pwa_loop(loop, X0, mon, horizon, alg, details, t_start)


def verify_pwa_loop(loop: PWALoop, X0: Box, monitor, horizon: float | None = None,
                    algorithm: ZonotopePWA | None = None, details: Mapping[str, Any] | None = None,
                    t_start: float | None = None) -> Verdict:
    """The analysis of :func:`verify_pwa` on a given sampled loop and initial box (``details`` go into the document)."""
    t_start = time.perf_counter() if t_start is None else t_start
    alg = algorithm or ZonotopePWA()
    mon = _monitor(monitor, None)
    automaton = pwa_automaton(loop)
    admitted = check_initial_set(automaton, X0)
    n_period = int(round(mon.period / loop.dt))
    if n_period < 1 or abs(n_period * loop.dt - mon.period) > 1e-9 * max(1.0, mon.period):
        raise SpecificationError(f"the period {mon.period} s is not a multiple of the model's dt {loop.dt} s")
    horizon_steps = None if horizon is None else int(np.ceil(horizon / loop.dt - 1e-9))
    pieces: list[int] = []

    def step(S: Box, j: int, n: int):
        t, lo, hi, end, met = reach_steps(loop, S, j * n_period, n, alg)
        pieces.extend(met)
        first = 0 if j == 0 else 1
        return (t[first:], t[first:], lo[first:], hi[first:]), interval_hull(end)

    known = None
    if loop.exog_lo.size:
        klo, khi = np.full(len(loop.names), -np.inf), np.full(len(loop.names), np.inf)
        klo[loop.exog_slice], khi[loop.exog_slice] = loop.exog_lo, loop.exog_hi
        known = Box(klo, khi)
    run = _periodic(step, X0, mon, n_period, horizon_steps, alg.max_periods, alg.widen, alg.widen_abs, loop.names,
                    known)

    def witness(t_max: float):
        if not isinstance(mon, TargetMonitor):
            return None
        pts = _candidate_points(X0)
        n = int(np.ceil(t_max / loop.dt))
        rng = np.random.default_rng(1)
        for dist in ("zero", "extreme", "random"):
            xs = simulate_pwa_loop(loop, pts, n, rng, dist)
            ts = np.arange(n + 1) * loop.dt
            bad = mon.point_violation(loop.names, ts, np.nan_to_num(xs, nan=0.0)) & ~np.isnan(xs).any(-1)
            if bad.any():
                k, i = np.argwhere(bad)[0]
                return {"t": float(ts[k]), "state": dict(zip(loop.names, to_original(loop, xs[k, i]).tolist())),
                        "initial_state": dict(zip(loop.names, to_original(loop, pts[i]).tolist())),
                        "model": f"pwa, {dist} disturbance"}
        return None

    doc = dict(details or {})
    doc.update({
        "relax": None,
        "monitor": mon.name,
        "period": mon.period,
        "initial_set": {v: [float(X0.lo[i]), float(X0.hi[i])] for i, v in enumerate(loop.names)},
        "initial_modes": len(admitted),
        "exogenous_bounds": {n: [float(loop.exog_lo[i]), float(loop.exog_hi[i])]
                             for i, n in enumerate(loop.names[loop.exog_slice])},
        "algorithm": {"name": "ZonotopePWA", "max_order": alg.max_order, "widen": alg.widen,
                      "max_modes_met_per_step": max(pieces) if pieces else 0},
    })
    verdict = _verdict(run, loop.names, t_start, witness, doc, mon)
    verdict.automaton, verdict.initial = automaton, X0
    return verdict


# ----------------------------------------------------------------------------- firmware rate PID


def paper_controller(gains: RateGains) -> dict[str, Any]:
    """The ``"controller"`` entry of a verdict for the reference paper's pole-placement gains."""
    return {"name": "paper", "law": "tau = -K_I x_I - K_f w (da Cunha 2015, eqs. 15-16)",
            "gains": {"K_I": np.asarray(gains.K_I).tolist(), "K_f": np.asarray(gains.K_f).tolist(),
                      "poles": [[complex(p).real, complex(p).imag] for p in gains.poles]}}


def verify_firmware(
    params,
    gains=None,
    relax: str | McCormickRelaxation = "mc1",
    x0: Box | Mapping[str, tuple[float, float]] | str | None = None,
    monitor="bounded",
    period: float = 1.0,
    horizon: float | None = None,
    *,
    motors=None,
    box: Mapping[str, tuple[float, float]] | None = None,
    base_command: tuple[float, float] | None = None,
    algorithm: ZonotopeSampled | None = None,
) -> Verdict:
    """Verify the firmware's rate PID closed around the nominal rigid body (:mod:`reach.firmware_loop`).

    Parameters
    ----------
    params
        A :class:`ident.vehicle.quadrotor.QuadrotorParams`.
    gains
        :class:`ident.vehicle.firmware_pid.FirmwareRateGains` (default: the firmware's CF2 defaults).
    relax
        ``"mc1"``, ``"mc4"``, ``"cells:K"`` or a relaxation, over ``box``
        (default ``[-2, 2]^3``: the rates between ticks must stay inside).
    x0
        Initial set over :attr:`reach.firmware_loop.FirmwareLoop.names` (default
        ``p, q, r`` in ``[-1, 1]``, the integrals and ``dp, dq, dr`` 0). Unless
        given, the lagged torques start settled: the applied torque of the
        first command, linked to the rest of the initial state.
    monitor, period, horizon
        As for :func:`verify_nominal`.
    motors
        :class:`ident.vehicle.firmware_pid.MotorModel` (default: the firmware's
        own rotor map, rotor lag 0.03 s, 3.0-4.2 V).
    base_command
        Collective command per motor ``(lo, hi)`` [PWM-scale counts] (default: hover).

    Raises
    ------
    RelaxationBoxError
        If the rates leave the relaxation box between ticks.
    ModelValidationError
        If the model's parameters are not finite or out of range (:mod:`reach.validate`).
    """
    from ident.vehicle.firmware_pid import FirmwareRateGains, simulate_firmware_loop

    t_start = time.perf_counter()
    validate_model(params, "quadrotor model")
    alg = algorithm or ZonotopeSampled()
    rel = _relaxation(relax, box, 2.0)
    loop = firmware_loop(params, gains or FirmwareRateGains(), motors, rel, base_command)
    mon = _monitor(monitor, period)
    X0 = initial_box(loop.names, x0, {"p": (-1.0, 1.0), "q": (-1.0, 1.0), "r": (-1.0, 1.0)})
    if np.any(X0.lo > X0.hi):
        raise SpecificationError("the initial set is empty (lo > hi)")
    torques = [n for n in loop.names if n.startswith("tau_")]
    given = set(loop.names) if isinstance(x0, Box) else set(parse_intervals(x0, "--x0") if isinstance(x0, str)
                                                                else (x0 or {}))
    settled = bool(torques) and not set(torques) & given
    Z0 = loop.settled(X0) if settled else X0.to_zonotope()
    if settled:
        X0 = interval_hull(Z0)
    if np.any(X0.lo[:3] < rel.box_lo) or np.any(X0.hi[:3] > rel.box_hi):
        raise RelaxationBoxError(
            f"the initial set {X0.lo[:3].tolist()} .. {X0.hi[:3].tolist()} of (p, q, r) is not inside the "
            f"relaxation box {rel.box_lo.tolist()} .. {rel.box_hi.tolist()}"
        )
    n_period = int(round(mon.period / loop.dt))
    if n_period < 1 or abs(n_period * loop.dt - mon.period) > 1e-9 * max(1.0, mon.period):
        raise SpecificationError(f"the period {mon.period} s is not a multiple of the controller's {loop.dt} s")
    horizon_steps = None if horizon is None else int(np.ceil(horizon / loop.dt - 1e-9))

    def step(S: Box, j: int, n: int):
        t_lo, t_hi, lo, hi, end = reach_ticks(loop, Z0 if j == 0 else S, j * n_period, n, alg.max_order)
        return (t_lo, t_hi, lo, hi), end

    run = _periodic(step, X0, mon, n_period, horizon_steps, alg.max_periods, alg.widen, alg.widen_abs, loop.names,
                    first_candidate=1 if settled else 0, join=alg.extrapolate)

    def witness(t_max: float):
        if not isinstance(mon, TargetMonitor) or not set(mon.target) <= {"p", "q", "r"} or (torques and not settled):
            return None
        pts = _candidate_points(X0)
        trace = simulate_firmware_loop(params, loop.gains, loop.motors, pts[:, :3], t_max, integral0=pts[:, 3:6],
                                       d_omega0=pts[:, 6:9], base_command=loop.base_command[0])
        X = np.zeros(trace.omega.shape[:2] + (len(loop.names),))
        X[..., :3] = trace.omega
        bad = mon.point_violation(loop.names, trace.t, X)
        if bad.any():
            k, i = np.argwhere(bad)[0]
            return {"t": float(trace.t[k]), "state": dict(zip(("p", "q", "r"), trace.omega[k, i].tolist())),
                    "initial_state": dict(zip(loop.names, pts[i].tolist())),
                    "model": "nonlinear rigid body, firmware PID (integer casts, battery compensation, cap)"}
        return None

    details = {
        "model": {"type": "quadrotor", "name": getattr(params, "name", ""), "J": np.asarray(params.J).tolist()},
        "controller": {"name": "firmware-pid", "gains": loop.gains.to_dict(),
                       "law": "Crazyflie firmware rate PID (pid.c pidUpdate, attitude_pid_controller.c), "
                              "int16 saturation, legacy mixer, battery compensation, powerDistributionCap"},
        "motors": loop.motors.to_dict(),
        "base_command": list(loop.base_command),
        "relax": rel.name,
        "relax_box": {v: [float(rel.box_lo[i]), float(rel.box_hi[i])] for i, v in enumerate(("p", "q", "r"))},
        "monitor": mon.name,
        "period": mon.period,
        "initial_set": {v: [float(X0.lo[i]), float(X0.hi[i])] for i, v in enumerate(loop.names)},
        "initial_torque": ("settled: the applied torque of the first command, linked to the initial state"
                           if settled else "given" if torques else None),
        "units": {"p, q, r, dp, dq, dr": "rad/s", "I_roll, I_pitch, I_yaw": "deg (the PIDs' integrals, FRD-signed)",
                  "tau_*_s": "N m"},
        "algorithm": {"name": "ZonotopeSampled", "step": loop.dt, "max_order": alg.max_order, "widen": alg.widen},
    }
    verdict = _verdict(run, loop.names, t_start, witness, details, mon)
    verdict.details["saturations_met_ticks"] = loop.saturations.to_dict()
    verdict.initial = X0
    return verdict
