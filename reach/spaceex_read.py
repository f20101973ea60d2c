"""SpaceEx models in: a network of affine components, flattened, then analysed like quadid's own models.

The SpaceEx model file (Frehse et al., CAV 2011; the "SpaceEx model language"
of ``sspaceex`` version 0.2) holds components. A *base* component declares
parameters (``param``: ``type="real"`` variables or constants with
``dynamics="any"`` / ``"const"``, ``type="label"`` synchronisation labels,
``local``), locations (``invariant``, ``flow``) and transitions (``label``,
``guard``, ``assignment``). A *network* component instantiates others with
``bind component=... as=...`` whose ``map key=...`` entries rename the child's
parameters to the network's or give them values; a parameter not mapped is
bound to the network's parameter of the same name, else (or when local) it is
the instance's own (``as.name``).

:func:`read_network` parses the XML (the standard library's ElementTree),
:func:`flatten` instantiates the system component and forms the product of
its base instances (transitions with a shared label fire together, others
interleave); expressions are parsed with :mod:`ast` (never evaluated), each
a conjunction of linear (in)equalities once the constants are substituted. A
product of two variables, or a division by one, is an error naming the
component and the variables.

What the flattened network is, and how it is verified, is
:mod:`reach.spaceex_analysis`; the ``.cfg`` is read by :func:`read_cfg`.
"""

from __future__ import annotations

import ast
import itertools
import re
import xml.etree.ElementTree as ET
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .errors import SpecificationError


class SpaceExError(SpecificationError):
    """A SpaceEx model or configuration that cannot be read or analysed."""


# ----------------------------------------------------------------------------- expressions


@dataclass(frozen=True)
class Linear:
    """``sum_i coef[i] x_i + const`` over named variables."""

    coef: Mapping[str, float]
    const: float = 0.0

    def scaled(self, k: float) -> "Linear":
        return Linear({v: k * c for v, c in self.coef.items()}, k * self.const)

    def plus(self, other: "Linear", sign: float = 1.0) -> "Linear":
        coef = dict(self.coef)
        for v, c in other.coef.items():
            coef[v] = coef.get(v, 0.0) + sign * c
        return Linear({v: c for v, c in coef.items() if c != 0.0}, self.const + sign * other.const)

    def substitute(self, var: str, value: "Linear") -> "Linear":
        if var not in self.coef:
            return self
        k = self.coef[var]
        rest = Linear({v: c for v, c in self.coef.items() if v != var}, self.const)
        return rest.plus(value.scaled(k))


@dataclass(frozen=True)
class Row:
    """A constraint ``expr <= 0`` (``kind = "le"``) or ``expr == 0`` (``"eq"``), with the text it came from."""

    expr: Linear
    kind: str
    text: str


_PRIME = re.compile(r"([A-Za-z_][\w.]*)\s*'")
_NAME = re.compile(r"[A-Za-z_][\w.]*")
_LOC = re.compile(r"loc\(\s*([\w.]*)\s*\)\s*==?\s*([\w.]+)")


def _python(text: str) -> str:
    """SpaceEx expression text as Python syntax: ``x'`` -> ``x__d``, ``:=`` -> ``==``, ``^`` -> ``**``, dots escaped."""
    out = _PRIME.sub(lambda m: m.group(1) + "__d", text)
    out = out.replace(":=", "==").replace("^", "**")
    out = re.sub(r"(?<![<>=!])=(?!=)", "==", out)
    return _NAME.sub(lambda m: m.group(0).replace(".", "__dot__"), out)


def _name(py: str) -> str:
    return py.replace("__dot__", ".")


def conjuncts(text: str | None) -> list[str]:
    """The ``&``-separated parts of a SpaceEx condition (``true`` and empty parts dropped)."""
    if text is None:
        return []
    parts = [p.strip() for p in text.replace("&&", "&").split("&")]
    return [p for p in parts if p and p.lower() != "true"]


def render(row: Row) -> str:
    """A row as ``a x + b y <= c`` (``==`` for equalities) with its numbers."""
    terms = " ".join(f"{'-' if c < 0 else '+'} {abs(c):.6g}*{v}" for v, c in row.expr.coef.items())
    terms = terms[2:] if terms.startswith("+ ") else "-" + terms[2:] if terms else "0"
    return f"{terms} {'<=' if row.kind == 'le' else '=='} {-row.expr.const:.6g}"


class _Evaluator:
    """Linear forms of expression trees, with the constants known substituted."""

    def __init__(self, constants: Mapping[str, float], where: str) -> None:
        self.constants = constants
        self.where = where

    def __call__(self, node: ast.AST) -> Linear:
        if isinstance(node, ast.Expression):
            return self(node.body)
        if isinstance(node, ast.Constant) and isinstance(node.value, (int, float)) and not isinstance(node.value, bool):
            return Linear({}, float(node.value))
        if isinstance(node, ast.Name):
            name = _name(node.id)
            if name in self.constants:
                return Linear({}, float(self.constants[name]))
            return Linear({name: 1.0})
        if isinstance(node, ast.UnaryOp) and isinstance(node.op, (ast.USub, ast.UAdd)):
            value = self(node.operand)
            return value.scaled(-1.0) if isinstance(node.op, ast.USub) else value
        if isinstance(node, ast.BinOp):
            a, b = self(node.left), self(node.right)
            if isinstance(node.op, ast.Add):
                return a.plus(b)
            if isinstance(node.op, ast.Sub):
                return a.plus(b, -1.0)
            if isinstance(node.op, ast.Mult):
                if a.coef and b.coef:
                    raise SpaceExError(f"{self.where}: nonlinear term {' * '.join(sorted(a.coef))} * "
                                       f"{' * '.join(sorted(b.coef))} (only affine dynamics are supported)")
                return b.scaled(a.const) if not a.coef else a.scaled(b.const)
            if isinstance(node.op, ast.Div):
                if b.coef:
                    raise SpaceExError(f"{self.where}: division by the variable(s) {', '.join(sorted(b.coef))} "
                                       "(only affine dynamics are supported)")
                if b.const == 0.0:
                    raise SpaceExError(f"{self.where}: division by zero")
                return Linear({v: c / b.const for v, c in a.coef.items()}, a.const / b.const)
            if isinstance(node.op, ast.Pow):
                if a.coef or b.coef:
                    names = sorted(set(a.coef) | set(b.coef))
                    raise SpaceExError(f"{self.where}: power of the variable(s) {', '.join(names)} "
                                       "(only affine dynamics are supported)")
                return Linear({}, a.const ** b.const)
        raise SpaceExError(f"{self.where}: cannot read {ast.unparse(node)!r}")


def _parse(text: str, where: str) -> ast.AST:
    try:
        return ast.parse(_python(text), mode="eval").body
    except SyntaxError as exc:
        raise SpaceExError(f"{where}: cannot parse {text!r} ({exc.msg})") from None


def constraint_rows(text: str | None, constants: Mapping[str, float], where: str) -> list[Row]:
    """The rows of a conjunction of (possibly chained) comparisons."""
    rows: list[Row] = []
    ev = _Evaluator(constants, where)
    for part in conjuncts(text):
        node = _parse(part, where)
        if not isinstance(node, ast.Compare):
            raise SpaceExError(f"{where}: {part!r} is not a comparison")
        terms = [node.left, *node.comparators]
        for op, a, b in zip(node.ops, terms[:-1], terms[1:]):
            la, lb = ev(a), ev(b)
            if isinstance(op, (ast.LtE, ast.Lt)):
                rows.append(Row(la.plus(lb, -1.0), "le", part))
            elif isinstance(op, (ast.GtE, ast.Gt)):
                rows.append(Row(lb.plus(la, -1.0), "le", part))
            elif isinstance(op, ast.Eq):
                rows.append(Row(la.plus(lb, -1.0), "eq", part))
            else:
                raise SpaceExError(f"{where}: unsupported comparison in {part!r}")
    return rows


def equations(text: str | None, constants: Mapping[str, float], where: str, primed: bool) -> dict[str, Linear]:
    """``{var: rhs}`` of ``x' == rhs`` (flows, ``primed``) or ``x' == rhs`` / ``x := rhs`` (assignments)."""
    out: dict[str, Linear] = {}
    for part in conjuncts(text):
        node = _parse(part, where)
        if not (isinstance(node, ast.Compare) and len(node.ops) == 1 and isinstance(node.ops[0], ast.Eq)
                and isinstance(node.left, ast.Name)):
            raise SpaceExError(f"{where}: expected `x' == expression`, got {part!r}")
        lhs = _name(node.left.id)
        derivative = lhs.endswith("__d")
        lhs = lhs[:-3] if derivative else lhs
        if primed and not derivative:
            raise SpaceExError(f"{where}: flow {part!r} does not give a derivative x'")
        if lhs in out:
            raise SpaceExError(f"{where}: {lhs} is given twice")
        out[lhs] = _Evaluator(constants, f"{where}, {'flow' if primed else 'assignment'} of {lhs}")(
            node.comparators[0])
    return out


# ----------------------------------------------------------------------------- the XML


@dataclass
class Param:
    name: str
    type: str
    local: bool
    dynamics: str
    controlled: bool


@dataclass
class Location:
    id: str
    name: str
    invariant: str | None
    flow: str | None


@dataclass
class Transition:
    source: str
    target: str
    label: str | None
    guard: str | None
    assignment: str | None


@dataclass
class Bind:
    component: str
    name: str
    maps: dict[str, str]


@dataclass
class Component:
    id: str
    params: dict[str, Param]
    locations: list[Location] = field(default_factory=list)
    transitions: list[Transition] = field(default_factory=list)
    binds: list[Bind] = field(default_factory=list)

    @property
    def is_network(self) -> bool:
        return bool(self.binds)


def _local(tag: str) -> str:
    return tag.rsplit("}", 1)[-1]


def _text(el: ET.Element, child: str) -> str | None:
    for sub in el:
        if _local(sub.tag) == child:
            return (sub.text or "").strip()
    return None


def read_network(path: str | Path) -> dict[str, Component]:
    """The components of a SpaceEx model file, by id, in file order."""
    try:
        root = ET.parse(str(path)).getroot()
    except ET.ParseError as exc:
        raise SpaceExError(f"{path}: not XML ({exc})") from None
    except OSError as exc:
        raise SpaceExError(f"{path}: {exc.strerror or exc}") from None
    if _local(root.tag) != "sspaceex":
        raise SpaceExError(f"{path}: the root element is <{_local(root.tag)}>, not <sspaceex>")
    comps: dict[str, Component] = {}
    for el in root:
        if _local(el.tag) != "component":
            continue
        cid = el.get("id")
        if not cid:
            raise SpaceExError(f"{path}: a component without an id")
        params: dict[str, Param] = {}
        comp = Component(cid, params)
        for sub in el:
            tag = _local(sub.tag)
            if tag == "param":
                name = sub.get("name", "")
                params[name] = Param(name, sub.get("type", "real"), sub.get("local", "false") == "true",
                                     sub.get("dynamics", "any"), sub.get("controlled", "true") == "true")
            elif tag == "location":
                comp.locations.append(Location(sub.get("id", ""), sub.get("name", sub.get("id", "")),
                                               _text(sub, "invariant"), _text(sub, "flow")))
            elif tag == "transition":
                comp.transitions.append(Transition(sub.get("source", ""), sub.get("target", ""), _text(sub, "label"),
                                                   _text(sub, "guard"), _text(sub, "assignment")))
            elif tag == "bind":
                maps = {m.get("key", ""): (m.text or "").strip() for m in sub if _local(m.tag) == "map"}
                comp.binds.append(Bind(sub.get("component", ""), sub.get("as", sub.get("component", "")), maps))
        if comp.locations and comp.binds:
            raise SpaceExError(f"{path}: component {cid!r} has both locations and binds")
        comps[cid] = comp
    if not comps:
        raise SpaceExError(f"{path}: no component")
    return comps


# ----------------------------------------------------------------------------- configuration


def read_cfg(path: str | Path) -> dict[str, str]:
    """The ``key = value`` lines of a SpaceEx ``.cfg`` file (quotes removed, ``#`` comments skipped)."""
    out: dict[str, str] = {}
    try:
        lines = Path(path).read_text().splitlines()
    except OSError as exc:
        raise SpaceExError(f"{path}: {exc.strerror or exc}") from None
    for number, line in enumerate(lines, start=1):
        text = line.split("#", 1)[0].strip()
        if not text:
            continue
        key, eq, value = text.partition("=")
        if not eq or not key.strip():
            raise SpaceExError(f"{path}, line {number}: expected `key = value`, got {line.strip()!r}")
        value = value.strip()
        if len(value) >= 2 and value[0] == value[-1] == '"':
            value = value[1:-1]
        out[key.strip()] = value
    return out


# ----------------------------------------------------------------------------- flattening


@dataclass
class Instance:
    """A base component instantiated: its parameters renamed to global variable names or fixed to values."""

    name: str
    component: Component
    names: dict[str, str]
    constants: dict[str, float]
    labels: dict[str, str]


@dataclass
class FlatLocation:
    """A location of the product: one location per instance."""

    parts: tuple[tuple[str, str], ...]
    flow: dict[str, Linear]
    invariant: list[Row]

    @property
    def name(self) -> str:
        return " & ".join(f"{inst}.{loc}" for inst, loc in self.parts)

    def part(self, instance: str) -> str:
        return dict(self.parts)[instance]


@dataclass
class FlatTransition:
    source: int
    target: int
    label: str
    guard: list[Row]
    reset: dict[str, Linear]


@dataclass
class FlatNetwork:
    """The system component flattened: global variables, product locations and transitions."""

    system: str
    instances: list[Instance]
    variables: list[str]
    locations: list[FlatLocation]
    transitions: list[FlatTransition]
    constants: dict[str, float]

    @property
    def states(self) -> list[str]:
        """Variables with a flow somewhere (the others are inputs, free but for the invariants)."""
        flowing = {v for loc in self.locations for v in loc.flow}
        return [v for v in self.variables if v in flowing]

    @property
    def inputs(self) -> list[str]:
        states = set(self.states)
        return [v for v in self.variables if v not in states]

    def instance(self, name: str) -> Instance:
        for inst in self.instances:
            if inst.name == name:
                return inst
        raise KeyError(name)


_NUMBER = re.compile(r"^[-+]?(\d+\.?\d*|\.\d+)([eE][-+]?\d+)?$")


def _instantiate(comps: dict[str, Component], cid: str, prefix: str, names: dict[str, str],
                 constants: dict[str, float], labels: dict[str, str], out: list[Instance], depth: int = 0) -> None:
    if depth > 32:
        raise SpaceExError(f"component {cid!r}: binds nest too deep (a cycle?)")
    comp = comps.get(cid)
    if comp is None:
        raise SpaceExError(f"bind of unknown component {cid!r}")
    if not comp.is_network:
        out.append(Instance(prefix, comp, names, constants, labels))
        return
    for bind in comp.binds:
        child = comps.get(bind.component)
        if child is None:
            raise SpaceExError(f"component {cid!r}: bind of unknown component {bind.component!r}")
        sub = f"{prefix}.{bind.name}" if prefix else bind.name
        c_names: dict[str, str] = {}
        c_consts: dict[str, float] = {}
        c_labels: dict[str, str] = {}
        for key in bind.maps:
            if key not in child.params:
                raise SpaceExError(f"component {cid!r}, bind {bind.name!r}: {bind.component!r} has no parameter {key!r}")
        for pname, param in child.params.items():
            value = bind.maps.get(pname)
            if value is None:
                value = pname if (not param.local and (pname in names or pname in constants or pname in labels
                                                         or pname in comp.params)) else None
            if param.type == "label":
                c_labels[pname] = labels.get(value, f"{prefix}.{value}" if prefix else value) if value else f"{sub}.{pname}"
                continue
            if value is None:
                c_names[pname] = f"{sub}.{pname}"
                continue
            if _NUMBER.match(value):
                c_consts[pname] = float(value)
            elif value in constants:
                c_consts[pname] = constants[value]
            elif value in names:
                c_names[pname] = names[value]
            elif value in comp.params:
                c_names[pname] = f"{prefix}.{value}" if prefix else value
            else:
                try:
                    c_consts[pname] = _Evaluator(constants, f"component {cid!r}, bind {bind.name!r}")(
                        _parse(value, f"component {cid!r}")).const
                except SpaceExError:
                    raise SpaceExError(f"component {cid!r}, bind {bind.name!r}: map {pname} -> {value!r} names no "
                                       f"parameter of {cid!r}") from None
        _instantiate(comps, bind.component, sub, c_names, c_consts, c_labels, out, depth + 1)


def flatten(comps: dict[str, Component], system: str | None = None,
            constants: Mapping[str, float] | None = None, max_locations: int = 20000) -> FlatNetwork:
    """Instantiate ``system`` (default: the last component) and form the product of its base instances.

    ``constants`` fixes top-level ``const`` parameters (e.g. from the ``.cfg``'s
    ``initially``). Every ``const`` parameter must end up with a value.
    """
    sid = system or list(comps)[-1]
    if sid not in comps:
        raise SpaceExError(f"system component {sid!r} not found (components: {', '.join(comps)})")
    top = comps[sid]
    names = {p: p for p, param in top.params.items() if param.type != "label" and p not in (constants or {})}
    labels = {p: p for p, param in top.params.items() if param.type == "label"}
    instances: list[Instance] = []
    _instantiate(comps, sid, "", names, dict(constants or {}), labels, instances)
    per_instance = []
    variables: list[str] = []
    for inst in instances:
        comp = inst.component
        local_names = dict(inst.names)
        for pname, param in comp.params.items():
            if param.type == "label" or pname in inst.constants or pname in local_names:
                continue
            local_names[pname] = f"{inst.name}.{pname}" if inst.name else pname
        missing = [p for p, param in comp.params.items()
                   if param.type != "label" and param.dynamics == "const" and p not in inst.constants]
        if missing:
            raise SpaceExError(f"component {comp.id!r} (instance {inst.name or sid}): constant parameter(s) "
                               f"{', '.join(missing)} have no value (map them in the bind or fix them in `initially`)")
        inst.names = local_names
        for pname, gname in local_names.items():
            if gname not in variables:
                variables.append(gname)
        locs = []
        for loc in comp.locations:
            where = f"component {comp.id!r}, location {loc.name!r}"
            consts = inst.constants
            rename = lambda lin: _rename(lin, local_names)  # noqa: E731
            flow = {local_names.get(v, v): rename(e) for v, e in equations(loc.flow, consts, where, True).items()}
            for v in flow:
                if v not in variables:
                    raise SpaceExError(f"{where}: flow of undeclared variable {v!r}")
            inv = [Row(rename(r.expr), r.kind, f"[{inst.name}.{loc.name}] {r.text}")
                   for r in constraint_rows(loc.invariant, consts, where)]
            locs.append((loc, flow, inv))
        trans = []
        ids = {loc.id: i for i, loc in enumerate(comp.locations)}
        for tr in comp.transitions:
            where = f"component {comp.id!r}, transition {tr.source} -> {tr.target}"
            if tr.source not in ids or tr.target not in ids:
                raise SpaceExError(f"{where}: unknown location")
            guard = [Row(_rename(r.expr, local_names), r.kind, r.text)
                     for r in constraint_rows(tr.guard, inst.constants, where)]
            reset = {local_names.get(v, v): _rename(e, local_names)
                     for v, e in equations(tr.assignment, inst.constants, where, False).items()}
            label = inst.labels.get(tr.label, tr.label) if tr.label else None
            trans.append((ids[tr.source], ids[tr.target], label, guard, reset))
        alphabet = {inst.labels.get(t.label, t.label) for t in comp.transitions if t.label}
        alphabet |= {inst.labels[p] for p, param in comp.params.items() if param.type == "label" and p in inst.labels}
        per_instance.append((inst, locs, trans, alphabet))
    count = int(np.prod([len(locs) for _, locs, _, _ in per_instance]))
    if count > max_locations:
        raise SpaceExError(f"the product of the components has {count} locations (at most {max_locations} supported)")
    locations: list[FlatLocation] = []
    index: dict[tuple[int, ...], int] = {}
    for combo in itertools.product(*[range(len(locs)) for _, locs, _, _ in per_instance]):
        flow: dict[str, Linear] = {}
        inv: list[Row] = []
        for (inst, locs, _, _), k in zip(per_instance, combo):
            loc, f, rows = locs[k]
            for v, e in f.items():
                if v in flow:
                    raise SpaceExError(f"two components give the flow of {v} (instance {inst.name})")
                flow[v] = e
            inv.extend(rows)
        index[combo] = len(locations)
        locations.append(FlatLocation(tuple((inst.name, locs[k][0].name) for (inst, locs, _, _), k
                                            in zip(per_instance, combo)), flow, inv))
    transitions: list[FlatTransition] = []
    labels_all = sorted({lab for *_, alpha in per_instance for lab in alpha})
    for combo, src in index.items():
        for i, (inst, _, trans, alpha) in enumerate(per_instance):
            for s, t, label, guard, reset in trans:
                if s != combo[i] or (label is not None and any(label in other[3] for j, other in
                                                                enumerate(per_instance) if j != i)):
                    continue
                nxt = list(combo)
                nxt[i] = t
                transitions.append(FlatTransition(src, index[tuple(nxt)], label or "", guard, reset))
        for label in labels_all:
            takers = [i for i, entry in enumerate(per_instance) if label in entry[3]]
            if len(takers) < 2:
                continue
            options = [[tr for tr in per_instance[i][2] if tr[2] == label and tr[0] == combo[i]] for i in takers]
            for chosen in itertools.product(*options):
                nxt = list(combo)
                guard, reset = [], {}
                for i, (s, t, _, g, r) in zip(takers, chosen):
                    nxt[i] = t
                    guard.extend(g)
                    reset.update(r)
                transitions.append(FlatTransition(src, index[tuple(nxt)], label, guard, reset))
    return FlatNetwork(sid, instances, variables, locations, transitions, dict(constants or {}))


def _rename(lin: Linear, names: Mapping[str, str]) -> Linear:
    return Linear({names.get(v, v): c for v, c in lin.coef.items()}, lin.const)
