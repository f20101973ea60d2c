"""SpaceEx export of the relaxed rate loop with its monitor (XML model + .cfg).

The model is written as in the SpaceEx file format (Frehse et al., CAV 2011;
"SpaceEx model language"): a base component ``rate_loop`` with one location
per McCormick cell (invariant: the cell and the envelope constraints on the
couplings ``B1, B2, B3``, declared uncontrolled with ``any`` dynamics), a base
component ``monitor`` (clock ``t``, guard ``t >= T``, reset ``t' == t - T``; the
target monitor adds a second location whose invariant is the target) and a
network component ``system`` binding them. The initial condition constrains
only the state and ``t == 0``, so SpaceEx itself intersects it with every
location's invariant: the couplings are *not* fixed at ``t = 0``, unlike the
published configuration whose ``tau = 0, B = 0`` contradicts its invariants.
"""

from __future__ import annotations

from pathlib import Path
from xml.sax.saxutils import escape

import numpy as np

from .automaton import HybridAutomaton
from .sets import Box
from .spec import TargetMonitor


def _num(x: float) -> str:
    return repr(float(x))


def _linear(coeffs: np.ndarray, names, const: float = 0.0) -> str:
    terms = [f"{_num(c)}*{n}" for c, n in zip(coeffs, names) if c != 0.0]
    if const != 0.0 or not terms:
        terms.append(_num(const))
    return " + ".join(terms).replace("+ -", "- ")


def _param(name: str, local: bool = False, dynamics: str = "any", controlled: bool = True) -> str:
    return (f'    <param name="{name}" type="real" local="{str(local).lower()}" d1="1" d2="1" '
            f'dynamics="{dynamics}" controlled="{str(controlled).lower()}" />\n')


def export_spaceex(automaton: HybridAutomaton, X0: Box, monitor, xml_path, step: float = 1e-3,
                   horizon: float | None = None) -> tuple[Path, Path]:
    """Write ``xml_path`` and the ``.cfg`` beside it for a continuous-time automaton.

    Returns
    -------
    (Path, Path)
        The model and configuration files.
    """
    xml_path = Path(xml_path)
    cfg_path = xml_path.with_suffix(".cfg")
    xs, ws = automaton.variables, automaton.inputs
    out = ['<?xml version="1.0" encoding="iso-8859-1"?>\n',
           '<sspaceex xmlns="http://www-verimag.imag.fr/xml-namespaces/sspaceex" version="0.2" math="SpaceEx">\n',
           '  <component id="rate_loop">\n']
    out += [_param(x) for x in xs] + [_param(w, controlled=False) for w in ws]
    for label in sorted({tr.label for tr in automaton.transitions if tr.label}):
        out.append(f'    <param name="{label}" type="label" local="true" />\n')
    ids = {}
    for i, mode in enumerate(automaton.modes, start=1):
        ids[mode.name] = i
        inv = []
        for a, b in zip(mode.invariant.A, mode.invariant.b):
            inv.append(f"{_linear(a, xs)} <= {_num(b)}")
        for gx, gw, g in zip(mode.Gx, mode.Gw, mode.g):
            inv.append(f"{_linear(np.concatenate([gx, gw]), xs + ws)} <= {_num(g)}")
        flow = []
        for r, x in enumerate(xs):
            flow.append(f"{x}' == {_linear(np.concatenate([mode.A[r], mode.E[r]]), xs + ws, mode.c[r])}")
        out.append(f'    <location id="{i}" name="{mode.name}">\n'
                   f'      <invariant>{escape(" & ".join(inv))}</invariant>\n'
                   f'      <flow>{escape(" & ".join(flow))}</flow>\n    </location>\n')
    for tr in automaton.transitions:
        a = tr.guard.A[0]
        var = xs[int(np.flatnonzero(a)[0])]
        face = tr.guard.b[0] / a[np.flatnonzero(a)[0]]
        sense = ">=" if tr.label.endswith("_up") else "<="
        out.append(f'    <transition source="{ids[tr.source]}" target="{ids[tr.target]}">\n'
                   f'      <label>{tr.label}</label>\n'
                   f'      <guard>{escape(f"{var} {sense} {_num(face)}")}</guard>\n    </transition>\n')
    out.append("  </component>\n")
    T = monitor.period
    out.append('  <component id="monitor">\n' + _param("t"))
    out.append(f'    <location id="1" name="reach">\n      <invariant>t &lt;= {_num(T)}</invariant>\n'
               "      <flow>t' == 1</flow>\n    </location>\n")
    target = isinstance(monitor, TargetMonitor)
    if target:
        out.append(f'    <location id="2" name="stay">\n      <invariant>t &lt;= {_num(T)}</invariant>\n'
                   "      <flow>t' == 1</flow>\n    </location>\n")
    dst = 2 if target else 1
    out.append(f'    <transition source="1" target="{dst}">\n      <guard>t &gt;= {_num(T)}</guard>\n'
               f"      <assignment>t' == t - {_num(T)}</assignment>\n    </transition>\n")
    if target:
        out.append(f'    <transition source="2" target="2">\n      <guard>t &gt;= {_num(T)}</guard>\n'
                   f"      <assignment>t' == t - {_num(T)}</assignment>\n    </transition>\n")
    out.append("  </component>\n")
    out.append('  <component id="system">\n')
    out += [_param(x) for x in xs] + [_param(w, controlled=False) for w in ws] + [_param("t")]
    out.append('    <bind component="rate_loop" as="loop">\n')
    out += [f'      <map key="{v}">{v}</map>\n' for v in xs + ws]
    out.append('    </bind>\n    <bind component="monitor" as="mon">\n      <map key="t">t</map>\n')
    out.append("    </bind>\n  </component>\n</sspaceex>\n")
    xml_path.write_text("".join(out))
    init = " & ".join(f"{x} >= {_num(lo)} & {x} <= {_num(hi)}" for x, lo, hi in zip(xs, X0.lo, X0.hi))
    cfg = [
        "# SpaceEx configuration written by quadid (reach/spaceex.py)",
        'system = "system"',
        f'initially = "{init} & t == 0"',
        'scenario = "stc"',
        'directions = "box"',
        'set-aggregation = "chull"',
        f"sampling-time = {_num(step)}",
        f"time-horizon = {_num(horizon if horizon is not None else 10 * T)}",
        "iter-max = -1",
        'output-variables = "t,p,q,r"',
        'output-format = "INTV"',
        "rel-err = 1.0e-12",
        "abs-err = 1.0e-15",
    ]
    if target:
        bad = " | ".join(f"loc(mon)==stay & {v} <= {_num(lo)} - 1e-9 | loc(mon)==stay & {v} >= {_num(hi)} + 1e-9"
                         for v, (lo, hi) in monitor.target.items())
        cfg.append(f'forbidden = "{bad}"')
    cfg_path.write_text("\n".join(cfg) + "\n")
    return xml_path, cfg_path
