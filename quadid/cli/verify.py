"""``quadid verify``: reachability verification of the rate loop on a model.

``quadid verify MODEL.json [--relax mc1|mc4|cells:K] [--x0 p=0.5:0.7,q=-0.8:-0.6,r=0.7:0.9]
[--monitor bounded|target:p=-0.3:0.3] [--period T] [--horizon H] [--json]
[--flowpipe OUT.csv] [--plot OUT.png] [--spaceex OUT.xml]``

MODEL is a ``quadrotor`` model (the nominal loop, controller designed on its
inertias, couplings relaxed by McCormick over ``--box``, default ``[-1, 1]^3``)
or a ``pwa`` model (the sampled loop; the controller is designed on the
inertias of ``--controller``, default ``models/crazyflie1-paper.json``).
JSON::

    {"verdict": "proved"|"violated"|"unknown", "reason", "time_s", "symbolic_states",
     "fixpoint_index", "bounds": {"p": [lo, hi], ...}, "witness": null | {"t", "state", ...},
     "bounds_last_period", "fixpoint_contained_in", "periods", "model", "relax", "relax_box",
     "monitor", "period", "initial_set", "initial_modes", "algorithm", "model_file"}

Leaving the relaxation box or the PWA model's domain is an error (exit 1), and so
is a model that fails its checks (:mod:`reach.validate`: a gap, an overlap or an
empty region in a PWA partition, a negative bound, parameters out of range), a
number out of range, or an option of the other model type.
Exit code 0 for ``proved``, 4 for ``violated``, 3 for ``unknown``, 1 on any error.
"""

from __future__ import annotations

import argparse
import sys

from ident.errors import OptionError
from ident.modelio import load_model, read_document, read_json

from .modelpath import resolve_model
from .modes import apply_mode
from .names import MAX_RELAX_CELLS
from .numbers import file_path, image_path, positive, real
from .output import emit_json

DEFAULT_CONTROLLER = "models/crazyflie1-paper.json"
_EXIT = {"proved": 0, "violated": 4, "unknown": 3}
#: Range of ``--step`` [s] and the longest ``--period`` and ``--horizon`` [s].
MIN_STEP_S, MAX_STEP_S = 1e-4, 0.1
MAX_PERIOD_S, MAX_HORIZON_S = 10.0, 3600.0
#: Most time steps (continuous) or samples (PWA) one period or the horizon may span.
MAX_ANALYSIS_STEPS = 1e5


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``verify`` subcommand."""
    p = subparsers.add_parser("verify", help="prove boundedness / target reaching of the rate loop by reachability")
    p.add_argument("model", help="quadrotor (nominal) or pwa (identified) model file")
    nominal = p.add_argument_group("quadrotor (nominal) models only")
    nominal.add_argument("--relax", type=relax_spec, default=None,
                         help=f"McCormick relaxation: mc1, mc4 or cells:K, K <= {MAX_RELAX_CELLS} [mc1]")
    nominal.add_argument("--box", default=None, help="relaxation validity box, e.g. p=-1:1,q=-1:1,r=-1:1")
    nominal.add_argument("--step", type=real(MIN_STEP_S, MAX_STEP_S, unit="s"), default=None,
                         help=f"time step of the continuous analysis, {MIN_STEP_S:g}..{MAX_STEP_S:g} s [0.002]")
    nominal.add_argument("--spaceex", type=file_path, default=None, metavar="OUT.xml",
                         help="export the automaton (+ .cfg) for SpaceEx")
    p.add_argument("--x0", default=None, help="initial set, e.g. p=0.5:0.7,q=-0.8:-0.6,r=0.7:0.9 (p, q, r not given: -1:1; others 0)")
    p.add_argument("--monitor", default="bounded", help="bounded | target:VAR=lo:hi[,VAR=lo:hi]")
    p.add_argument("--period", type=positive(MAX_PERIOD_S, "s"), default=1.0,
                   help=f"monitor period T, at most {MAX_PERIOD_S:g} s [1]")
    p.add_argument("--horizon", type=positive(MAX_HORIZON_S, "s"), default=None,
                   help=f"finite horizon, at most {MAX_HORIZON_S:g} s (default: until a fixpoint)")
    pwa = p.add_argument_group("pwa (identified) models only")
    pwa.add_argument("--controller", default=None,
                     help=f"quadrotor model whose J the gains are designed on [{DEFAULT_CONTROLLER}]")
    pwa.add_argument("--exog", default=None, help="bounds of exogenous regressors, e.g. vbat=3.6:4.1")
    pwa.add_argument("--actuator", default=None, metavar="FILE.json",
                     help="the actuator between command and torque (gain, offset, their radii, lag), as "
                          "`quadid run` writes it to verify/actuator.json (default: ideal)")
    pwa.add_argument("--lag-aware", action="store_true",
                     help="design the gains for the controller's J and the actuator's lag "
                          "(three poles) instead of the paper's two-pole design")
    p.add_argument("--json", action="store_true", help="print one JSON document")
    p.add_argument("--flowpipe", type=file_path, default=None, metavar="OUT.csv",
                   help="write the flowpipe's interval hulls")
    p.add_argument("--plot", type=image_path, default=None, metavar="OUT.png", help="draw p, q, r over time and (p, q)")
    p.set_defaults(func=run)


def relax_spec(text: str) -> str:
    """``type=`` of ``--relax``: ``mc1``, ``mc4`` or ``cells:K`` with ``1 <= K <=`` :data:`MAX_RELAX_CELLS`."""
    t = text.strip().lower()
    if t in ("mc1", "mc4"):
        return t
    head, sep, count = t.partition(":")
    if head == "cells" and sep and count.isdigit() and 1 <= int(count) <= MAX_RELAX_CELLS:
        return t
    raise argparse.ArgumentTypeError(f"expected mc1, mc4 or cells:K with K in 1..{MAX_RELAX_CELLS}, got {text!r}")


#: Options that apply to one model type only, by type: (dest, flag, default).
_ONLY_FOR = {
    "quadrotor": (("relax", "--relax", "mc1"), ("box", "--box", None), ("step", "--step", None),
                  ("spaceex", "--spaceex", None)),
    "pwa": (("controller", "--controller", None), ("exog", "--exog", None), ("actuator", "--actuator", None),
            ("lag_aware", "--lag-aware", False)),
}


def _check_steps(horizon: float | None, period: float, step: float) -> None:
    """Refuse analyses that would take more than :data:`MAX_ANALYSIS_STEPS` steps per period or in all."""
    for what, span in (("--period", period), ("--horizon", horizon)):
        if span is not None and span / step > MAX_ANALYSIS_STEPS:
            raise OptionError(f"{what} {span:g} s is {span / step:.3g} steps of {step:g} s; "
                              f"at most {MAX_ANALYSIS_STEPS:g} are analysed")


def _actuator(path: str | None):
    """The :class:`reach.controller.Actuator` saved in ``path`` (``None`` without a file)."""
    from reach.controller import Actuator
    from reach.errors import SpecificationError

    if path is None:
        return None
    data = read_json(path, SpecificationError)
    try:
        return Actuator.from_dict(data)
    except (ValueError, TypeError, AttributeError) as exc:
        raise SpecificationError(f"--actuator {path}: not an actuator file ({exc})") from None


def run(args: argparse.Namespace) -> int:
    """Run the verification and report it; the exit code encodes the verdict."""
    from reach.algorithms import TaylorZonotope
    from reach.errors import SpecificationError
    from reach.solve import verify_nominal, verify_pwa
    from reach.spec import parse_intervals, parse_monitor

    kind = read_document(args.model)["type"]
    if kind not in _ONLY_FOR:
        raise SpecificationError(f"{args.model}: cannot verify a {kind!r} model (need quadrotor or pwa)")
    other = "pwa" if kind == "quadrotor" else "quadrotor"
    apply_mode(args, _ONLY_FOR[kind], _ONLY_FOR[other], f"to a {kind} model ({args.model}); they are for {other} models")
    model = load_model(args.model)
    parse_monitor(args.monitor, args.period)
    if args.x0 is not None:
        parse_intervals(args.x0, "--x0")
    if kind == "quadrotor":
        box = parse_intervals(args.box, "--box") if args.box else None
        alg = TaylorZonotope() if args.step is None else TaylorZonotope(step=args.step)
        _check_steps(args.horizon, args.period, alg.step)
        verdict = verify_nominal(model, args.relax, args.x0, args.monitor, args.period, args.horizon,
                                 algorithm=alg, box=box)
    else:
        from ident.vehicle.control import design_rate, design_rate_lagged
        from quadid.pipeline.vehicle import within_command_span

        ctrl_path = resolve_model(args.controller, DEFAULT_CONTROLLER)
        ctrl = load_model(ctrl_path)
        if not hasattr(ctrl, "J"):
            raise SpecificationError(f"--controller {ctrl_path}: not a quadrotor model")
        exog = parse_intervals(args.exog, "--exog") if args.exog else None
        _check_steps(args.horizon, args.period, model.dt)
        actuator = _actuator(args.actuator)
        if args.lag_aware and (actuator is None or actuator.time_constant == 0):
            raise SpecificationError("--lag-aware needs an --actuator with a time constant")
        gains = design_rate_lagged(ctrl.J, actuator.time_constant) if args.lag_aware else design_rate(ctrl.J)
        verdict = verify_pwa(model, gains, args.x0, args.monitor, args.period, args.horizon,
                             exog=exog, actuator=actuator, controller_name=str(ctrl_path))
        verdict = within_command_span(verdict, gains, ctrl)
    fp = verdict.flowpipe
    if args.flowpipe:
        fp.write_csv(args.flowpipe)
    if args.plot:
        from reach.plot import plot_flowpipe

        plot_flowpipe(fp, args.plot, title=f"{args.model}: {verdict.verdict}")
    if args.spaceex:
        from reach.spaceex import export_spaceex

        export_spaceex(verdict.automaton, verdict.initial, parse_monitor(args.monitor, args.period), args.spaceex,
                       step=verdict.details["algorithm"]["step"], horizon=args.horizon)
    doc = verdict.to_dict()
    doc["model_file"] = str(args.model)
    if args.json:
        emit_json(doc)
    else:
        out = sys.stdout
        out.write(f"{verdict.verdict}: {verdict.reason}\n")
        out.write(f"  {verdict.symbolic_states} symbolic states, fixpoint index {verdict.fixpoint_index}, "
                  f"{verdict.time_s:.3f} s\n")
        for name, (lo, hi) in verdict.bounds.items():
            last = verdict.bounds_last_period[name]
            out.write(f"  {name:>4}: [{lo: .6g}, {hi: .6g}]   last period [{last[0]: .6g}, {last[1]: .6g}]\n")
        if verdict.witness:
            out.write(f"  witness at t = {verdict.witness['t']:.6g} s: {verdict.witness['state']}\n")
    return _EXIT[verdict.verdict]
