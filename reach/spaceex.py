"""SpaceEx export of an analysed loop with its monitor (XML model + ``.cfg``), for SpaceEx and for quadid.

The model is a network in the SpaceEx model language (Frehse et al., CAV 2011;
``sspaceex`` version 0.2, as the SpaceEx model editor writes it): a base
component for the loop, a base component ``monitor`` (clock ``t``, constant
period ``T``; the target monitor adds a ``stay`` location) and a network
component ``system`` binding them as ``loop`` and ``mon``, with the constants'
values in its ``map``s. Every transition carries a label (declared as a local
``label`` parameter), the configuration names the monitor's initial location
in ``initially`` and, for a target, gives ``forbidden`` as the complement of
the target in ``stay``.

* Continuous rate loop (:func:`reach.automaton.mccormick_automaton`): one
  location per McCormick cell, its invariant the cell and the envelope
  constraints on the couplings ``B1, B2, B3`` (declared uncontrolled, with
  ``any`` dynamics); transitions on the cells' common faces. When the loop was
  built from a model (inertias and gains known) its flows keep them as the
  parameters ``Jx, Jy, Jz, K_I_p, ..., K_f_r``. The initial condition constrains
  only the states and ``t == 0``, so the couplings are *not* fixed at ``t = 0``
  (the published configuration's ``tau = 0, B = 0`` contradicts its own
  invariants).
* Sampled PWA loop (:func:`reach.automaton.pwa_automaton`): SpaceEx has no
  discrete time, so the states are frozen (``x' == 0``) while a sampling clock
  ``t_s`` runs to the constant ``dt``; from region ``i`` to region ``j`` a
  transition labelled ``step`` fires at ``t_s >= dt`` when the successor
  ``F_i x + g_i + w`` lies in region ``j`` and assigns it, the disturbances
  ``w_x`` bounded in region ``i``'s invariant (the residual bound, the
  exogenous interval). Every location's invariant also holds the model's
  domain, as ``lo <= phi <= hi`` per regressor. A loop with an uncertain
  actuator gain is refused: its error bound depends on the reach set.

:mod:`reach.spaceex_analysis` reads these files back to the same loops.
"""

from __future__ import annotations

from pathlib import Path
from xml.sax.saxutils import escape

import numpy as np

from .automaton import HybridAutomaton
from .errors import SpecificationError
from .sets import Box
from .spec import TargetMonitor

_HEADER = ('<?xml version="1.0" encoding="iso-8859-1"?>\n'
           '<sspaceex xmlns="http://www-verimag.imag.fr/xml-namespaces/sspaceex" version="0.2" math="SpaceEx">\n')
_AXES = ("p", "q", "r")


def _num(x: float) -> str:
    return repr(float(x))


def _linear(coeffs: np.ndarray, names, const: float = 0.0) -> str:
    terms = [f"{_num(c)}*{n}" for c, n in zip(coeffs, names) if c != 0.0]
    if const != 0.0 or not terms:
        terms.append(_num(const))
    return " + ".join(terms).replace("+ -", "- ")


def _param(name: str, *, local: bool = False, dynamics: str = "any", controlled: bool = True) -> str:
    return (f'    <param name="{name}" type="real" local="{str(local).lower()}" d1="1" d2="1" '
            f'dynamics="{dynamics}" controlled="{str(controlled).lower()}" />\n')


def _label(name: str) -> str:
    return f'    <param name="{name}" type="label" local="true" />\n'


def _location(i: int, name: str, invariant: list[str], flow: list[str]) -> str:
    return (f'    <location id="{i}" name="{name}">\n'
            f'      <invariant>{escape(" & ".join(invariant))}</invariant>\n'
            f'      <flow>{escape(" & ".join(flow))}</flow>\n    </location>\n')


def _transition(src: int, dst: int, label: str, guard: list[str], assignment: list[str] | None = None) -> str:
    out = (f'    <transition source="{src}" target="{dst}">\n      <label>{label}</label>\n'
           f'      <guard>{escape(" & ".join(guard))}</guard>\n')
    if assignment:
        out += f'      <assignment>{escape(" & ".join(assignment))}</assignment>\n'
    return out + "    </transition>\n"


def _monitor(monitor) -> str:
    """The monitor component: clock ``t`` with the constant period ``T``."""
    target = isinstance(monitor, TargetMonitor)
    out = ['  <component id="monitor">\n', _param("t"), _param("T", dynamics="const"), _label("period")]
    if target:
        out.append(_label("reached"))
    out.append(_location(1, "reach", ["t <= T"], ["t' == 1"]))
    if target:
        out.append(_location(2, "stay", ["t <= T"], ["t' == 1"]))
        out.append(_transition(1, 2, "reached", ["t >= T"], ["t' == t - T"]))
        out.append(_transition(2, 2, "period", ["t >= T"], ["t' == t - T"]))
    else:
        out.append(_transition(1, 1, "period", ["t >= T"], ["t' == t - T"]))
    out.append("  </component>\n")
    return "".join(out)


def _system(loop_id: str, variables, constants: dict[str, float], period: float) -> str:
    out = ['  <component id="system">\n'] + [_param(v) for v in variables] + [_param("t")]
    out.append(f'    <bind component="{loop_id}" as="loop">\n')
    out += [f'      <map key="{v}">{v}</map>\n' for v in variables]
    out += [f'      <map key="{k}">{_num(v)}</map>\n' for k, v in constants.items()]
    out.append('    </bind>\n    <bind component="monitor" as="mon">\n      <map key="t">t</map>\n')
    out.append(f'      <map key="T">{_num(period)}</map>\n    </bind>\n  </component>\n')
    return "".join(out)


def _rate_flows(automaton: HybridAutomaton, mode) -> tuple[list[str], dict[str, float]]:
    """The flows, with the model's inertias and gains as parameters when the loop was built from them."""
    xs, ws = automaton.variables, automaton.inputs
    params = automaton.notes.get("parameters")
    if params is None or xs[:6] != ("p", "q", "r", "p_I", "q_I", "r_I"):
        return [f"{x}' == {_linear(np.concatenate([mode.A[r], mode.E[r]]), xs + ws, mode.c[r])}"
                for r, x in enumerate(xs)], {}
    J = dict(zip(("Jx", "Jy", "Jz"), params["J"]))
    consts = {**J, **{f"K_I_{a}": v for a, v in zip(_AXES, params["K_I"])},
              **{f"K_f_{a}": v for a, v in zip(_AXES, params["K_f"])}}
    inertia = ("Jx", "Jy", "Jz")
    coupling = ("(Jy - Jz)/Jx", "(Jz - Jx)/Jy", "(Jx - Jy)/Jz")
    flows = [f"{a}' == {coupling[i]}*{ws[i]} + (-K_I_{a}*{a}_I - K_f_{a}*{a})/{inertia[i]}"
             for i, a in enumerate(_AXES)]
    flows += [f"{a}_I' == {a}" for a in _AXES]
    flows += [f"{x}' == {_linear(np.concatenate([mode.A[r], mode.E[r]]), xs + ws, mode.c[r])}"
              for r, x in enumerate(xs) if r >= 6]
    return flows, consts


def _continuous(automaton: HybridAutomaton) -> tuple[str, list[str], dict[str, float]]:
    xs, ws = automaton.variables, automaton.inputs
    out = ['  <component id="rate_loop">\n']
    out += [_param(x) for x in xs] + [_param(w, controlled=False) for w in ws]
    flows, consts = _rate_flows(automaton, automaton.modes[0])
    out += [_param(k, dynamics="const") for k in consts]
    out += [_label(lab) for lab in sorted({tr.label for tr in automaton.transitions})]
    ids = {}
    for i, mode in enumerate(automaton.modes, start=1):
        ids[mode.name] = i
        inv = [f"{_linear(a, xs)} <= {_num(b)}" for a, b in zip(mode.invariant.A, mode.invariant.b)]
        inv += [f"{_linear(np.concatenate([gx, gw]), xs + ws)} <= {_num(g)}"
                for gx, gw, g in zip(mode.Gx, mode.Gw, mode.g)]
        out.append(_location(i, mode.name, inv, _rate_flows(automaton, mode)[0]))
    for tr in automaton.transitions:
        if not tr.label:
            raise SpecificationError(f"transition {tr.source} -> {tr.target} has no label")
        a = tr.guard.A[0]
        j = int(np.flatnonzero(a)[0])
        face = tr.guard.b[0] / a[j]
        sense = ">=" if tr.label.endswith("_up") else "<="
        out.append(_transition(ids[tr.source], ids[tr.target], tr.label, [f"{xs[j]} {sense} {_num(face)}"]))
    out.append("  </component>\n")
    return "".join(out), list(xs) + list(ws), consts


def _discrete(automaton: HybridAutomaton) -> tuple[str, list[str], dict[str, float]]:
    notes = automaton.notes
    if "phi_map" not in notes:
        raise SpecificationError("a discrete-time automaton needs its domain (reach.automaton.pwa_automaton)")
    if notes.get("gain_error_states"):
        raise SpecificationError("a PWA loop with an uncertain actuator gain has no SpaceEx form (its error bound "
                                 "depends on the reach set); export it with a known gain")
    if notes.get("held_exogenous"):
        raise SpecificationError("a PWA loop with held exogenous regressors has no SpaceEx form here (their steps "
                                 "are shared generators and their bounds cut the sets); export the free loop")
    xs = automaton.variables
    noisy = [i for i in range(len(xs)) if any(m.w_hi[i] > m.w_lo[i] for m in automaton.modes)]
    ws = [f"w_{xs[i]}" for i in noisy]
    phi = np.asarray(notes["phi_map"], dtype=float)
    offset = np.asarray(notes["phi_offset"], dtype=float)
    domain = [f"{_num(lo)} <= {_linear(row, xs, off)} <= {_num(hi)}"
              for row, off, lo, hi in zip(phi, offset, notes["domain_lo"], notes["domain_hi"])]
    out = ['  <component id="pwa_loop">\n'] + [_param(x) for x in xs] + [_param("t_s")]
    out += [_param(w, controlled=False) for w in ws] + [_param("dt", dynamics="const"), _label("step")]
    flows = [f"{x}' == 0" for x in xs] + ["t_s' == 1"]

    def successor(m) -> list[tuple[np.ndarray, np.ndarray, float]]:
        """Row r of ``F x + g + w``: (coefficients on x, on w, constant)."""
        rows = []
        for r in range(len(xs)):
            wc = np.zeros(len(ws))
            if r in noisy:
                wc[noisy.index(r)] = 1.0
            rows.append((m.A[r], wc, m.c[r]))
        return rows

    for i, m in enumerate(automaton.modes, start=1):
        inv = domain + [f"{_linear(a, xs)} <= {_num(b)}" for a, b in zip(m.invariant.A, m.invariant.b)]
        inv += ["t_s <= dt"] + [f"{_num(m.w_lo[r])} <= {w} <= {_num(m.w_hi[r])}" for w, r in zip(ws, noisy)]
        out.append(_location(i, m.name, inv, flows))
    for i, m in enumerate(automaton.modes, start=1):
        nxt = successor(m)
        assign = [f"{x}' == {_linear(np.concatenate([fx, fw]), list(xs) + ws, c)}" for x, (fx, fw, c) in zip(xs, nxt)]
        assign.append("t_s' == 0")
        Fx = np.array([fx for fx, _, _ in nxt])
        Fw = np.array([fw for _, fw, _ in nxt]).reshape(len(xs), len(ws))
        g = np.array([c for _, _, c in nxt])
        for j, target in enumerate(automaton.modes, start=1):
            H, h = target.invariant.A, target.invariant.b
            guard = ["t_s >= dt"] + [f"{_linear(np.concatenate([hr @ Fx, hr @ Fw]), list(xs) + ws)} <= {_num(b - hr @ g)}"
                                     for hr, b in zip(H, h)]
            out.append(_transition(i, j, "step", guard, assign))
    out.append("  </component>\n")
    return "".join(out), list(xs) + ["t_s"] + ws, {"dt": float(automaton.dt)}


def export_spaceex(automaton: HybridAutomaton, X0: Box, monitor, xml_path, step: float | None = None,
                   horizon: float | None = None) -> tuple[Path, Path]:
    """Write ``xml_path`` and the ``.cfg`` beside it.

    Parameters
    ----------
    automaton
        A continuous rate loop or a sampled PWA loop (see the module docstring).
    X0
        The initial box over ``automaton.variables``.
    monitor
        The monitor analysed (its period ``T``; a target becomes ``forbidden``).
    step
        ``sampling-time`` of the configuration (default: the loop's ``dt``, else 1 ms).
    horizon
        ``time-horizon`` (default ``10 T``).

    Returns
    -------
    (Path, Path)
        The model and configuration files.
    """
    xml_path = Path(xml_path)
    cfg_path = xml_path.with_suffix(".cfg")
    if automaton.time == "discrete":
        loop, variables, consts = _discrete(automaton)
        loop_id, extra = "pwa_loop", " & t_s == 0"
    else:
        loop, variables, consts = _continuous(automaton)
        loop_id, extra = "rate_loop", ""
    xml_path.write_text(_HEADER + loop + _monitor(monitor) + _system(loop_id, variables, consts, monitor.period)
                        + "</sspaceex>\n")
    xs = automaton.variables
    init = " & ".join(f"{x} == {_num(lo)}" if lo == hi else f"{x} >= {_num(lo)} & {x} <= {_num(hi)}"
                      for x, lo, hi in zip(xs, X0.lo, X0.hi))
    sampling = step if step is not None else (automaton.dt or 1e-3)
    cfg = [
        "# SpaceEx configuration written by quadid (reach/spaceex.py)",
        'system = "system"',
        f'initially = "loc(mon)==reach & {init}{extra} & t == 0"',
        'scenario = "stc"',
        'directions = "box"',
        'set-aggregation = "chull"',
        f"sampling-time = {_num(sampling)}",
        f"time-horizon = {_num(horizon if horizon is not None else 10 * monitor.period)}",
        "iter-max = -1",
        f'output-variables = "t,{",".join(xs[:3])}"',
        'output-format = "INTV"',
        "rel-err = 1.0e-12",
        "abs-err = 1.0e-15",
    ]
    if isinstance(monitor, TargetMonitor):
        bad = " | ".join(f"loc(mon)==stay & {v} < {_num(lo)} | loc(mon)==stay & {v} > {_num(hi)}"
                         for v, (lo, hi) in monitor.target.items())
        cfg.append(f'forbidden = "{bad}"')
    cfg_path.write_text("\n".join(cfg) + "\n")
    return xml_path, cfg_path
