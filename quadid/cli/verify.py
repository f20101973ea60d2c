"""``quadid verify``: reachability verification of the rate loop on a model.

``quadid verify MODEL.json [--relax mc1|mc4|cells:K] [--x0 p=0.5:0.7,q=-0.8:-0.6,r=0.7:0.9]
[--monitor bounded|target:p=-0.3:0.3] [--period T] [--horizon H] [--json]
[--rate-controller paper|firmware-pid] [--gains G.json] [--motors M.json]
[--flowpipe OUT.csv] [--plot OUT.png] [--spaceex OUT.xml]``, or
``quadid verify MODEL.xml [--cfg MODEL.cfg] [--x0 ...] [--monitor ...] [--period T] [--horizon H]``.

MODEL is a ``quadrotor`` model (the nominal loop, couplings relaxed by McCormick
over ``--box``), a ``pwa`` model (the sampled loop; the controller is designed
on the inertias of ``--controller``, default ``models/crazyflie1-paper.json``)
or a SpaceEx network (``.xml``; initial set, forbidden states, horizon and
sampling time from ``--cfg``, overridden by the options given).

``--rate-controller`` (quadrotor models): ``paper`` (default) is the reference
paper's pole placement on the model's inertias, closed in continuous time,
couplings relaxed over ``--box`` (default ``[-1, 1]^3``); ``firmware-pid`` is the
Crazyflie firmware's rate PID (:mod:`ident.vehicle.firmware_pid`) at 500 Hz,
gains from ``--gains FILE`` (JSON: ``kp``, ``ki``, ``kd``, ``kff``, ``i_limit`` as
roll/pitch/yaw lists, or firmware names ``pid_rate.roll_kp``, ...) else the
firmware defaults, motors from ``--motors FILE`` (as ``quadid run`` writes
``verify/motors.json``) else the firmware's own rotor map with a 0.03 s lag,
relaxation box default ``[-2, 2]^3``. An option that does not apply to the
model and controller given is an error. JSON::

    {"verdict": "proved"|"violated"|"unknown", "reason", "time_s", "symbolic_states",
     "fixpoint_index", "bounds": {"p": [lo, hi], ...}, "witness": null | {"t", "state", ...},
     "bounds_last_period", "fixpoint_contained_in", "periods", "model", "controller": {"name", "gains", ...},
     "relax", "relax_box", "monitor", "period", "initial_set", "algorithm", "model_file"}

Leaving the relaxation box or the PWA model's domain is an error (exit 1), and so
is a model that fails its checks (:mod:`reach.validate`: a gap, an overlap or an
empty region in a PWA partition, a negative bound, parameters out of range) and a
number out of range (``--relax cells:K`` with K <= 32, a period or horizon of at
most 1e5 steps). Exit code 0 for ``proved``, 4 for ``violated``, 3 for ``unknown``,
1 on any error (usage errors included).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from ident.errors import OptionError

from .modelpath import resolve_model
from .names import MAX_RELAX_CELLS
from .numbers import file_path, image_path, positive, real
from .output import emit_json

DEFAULT_CONTROLLER = "models/crazyflie1-paper.json"
_EXIT = {"proved": 0, "violated": 4, "unknown": 3}
#: Range of ``--step`` [s] and the longest ``--period`` and ``--horizon`` [s].
MIN_STEP_S, MAX_STEP_S = 1e-4, 0.1
MAX_PERIOD_S, MAX_HORIZON_S = 10.0, 3600.0
#: Most time steps (continuous), ticks (firmware) or samples (PWA) one period or the horizon may span.
MAX_ANALYSIS_STEPS = 1e5
#: The firmware rate PID's tick [s] (500 Hz).
FIRMWARE_TICK_S = 0.002
#: Which options apply to which analysis: ``quadrotor/paper``, ``quadrotor/firmware-pid``, ``pwa``, ``spaceex``.
_APPLIES = {
    "relax": {"quadrotor/paper", "quadrotor/firmware-pid"},
    "box": {"quadrotor/paper", "quadrotor/firmware-pid"},
    "step": {"quadrotor/paper", "spaceex"},
    "controller": {"pwa"},
    "exog": {"pwa"},
    "exog_step": {"pwa"},
    "actuator": {"pwa"},
    "lag_aware": {"pwa"},
    "rate_controller": {"quadrotor/paper", "quadrotor/firmware-pid"},
    "gains": {"quadrotor/firmware-pid"},
    "motors": {"quadrotor/firmware-pid"},
    "cfg": {"spaceex"},
    "spaceex": {"quadrotor/paper", "pwa", "spaceex"},
}


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``verify`` subcommand."""
    p = subparsers.add_parser("verify", help="prove boundedness / target reaching of the rate loop by reachability")
    p.add_argument("model", help="quadrotor (nominal) or pwa (identified) model file, or a SpaceEx network (.xml)")
    p.add_argument("--relax", type=relax_spec, default=None,
                   help=f"McCormick relaxation: mc1 (default), mc4 or cells:K with K <= {MAX_RELAX_CELLS} (quadrotor)")
    p.add_argument("--box", default=None, help="relaxation validity box, e.g. p=-1:1,q=-1:1,r=-1:1")
    p.add_argument("--x0", default=None, help="initial set, e.g. p=0.5:0.7,q=-0.8:-0.6,r=0.7:0.9 (p, q, r not given: -1:1; others 0)")
    p.add_argument("--monitor", default=None, help="bounded (default) | target:VAR=lo:hi[,VAR=lo:hi]")
    p.add_argument("--period", type=positive(MAX_PERIOD_S, "s"), default=None,
                   help=f"monitor period T, at most {MAX_PERIOD_S:g} s (default 1)")
    p.add_argument("--horizon", type=positive(MAX_HORIZON_S, "s"), default=None,
                   help=f"finite horizon, at most {MAX_HORIZON_S:g} s (default: until a fixpoint)")
    p.add_argument("--step", type=real(MIN_STEP_S, MAX_STEP_S, unit="s"), default=None,
                   help=f"time step of the continuous analysis, {MIN_STEP_S:g}..{MAX_STEP_S:g} s (default 0.002)")
    p.add_argument("--rate-controller", default=None, choices=("paper", "firmware-pid"),
                   help="quadrotor: the paper's pole placement (default) or the Crazyflie firmware's rate PID")
    p.add_argument("--gains", default=None, metavar="FILE.json",
                   help="firmware-pid: rate PID gains (default: the firmware's CF2 defaults)")
    p.add_argument("--motors", default=None, metavar="FILE.json",
                   help="firmware-pid: motor gains, rotor lag, battery range (default: the firmware's own map, 0.03 s)")
    p.add_argument("--cfg", default=None, metavar="FILE.cfg", help="SpaceEx configuration of an .xml model")
    p.add_argument("--controller", default=None, help=f"quadrotor model whose J the gains are designed on (pwa; default {DEFAULT_CONTROLLER})")
    p.add_argument("--exog", default=None, help="bounds of exogenous regressors of a pwa model, e.g. vbat=3.6:4.1")
    p.add_argument("--exog-step", default=None, metavar="NAME=STEP,...",
                   help="hold the exogenous regressors of a pwa model, each moving by at most STEP per sample "
                        "(those not named: freely), e.g. d_q=0.015,u=0.045")
    p.add_argument("--actuator", default=None, metavar="FILE.json",
                   help="pwa: the actuator between command and torque (gain, offset, their radii, lag), as "
                        "`quadid run` writes it to verify/actuator.json (default: ideal)")
    p.add_argument("--lag-aware", action="store_true",
                   help="pwa: design the gains for the controller's J and the actuator's lag "
                        "(three poles) instead of the paper's two-pole design")
    p.add_argument("--json", action="store_true", help="print one JSON document")
    p.add_argument("--flowpipe", type=file_path, default=None, metavar="OUT.csv",
                   help="write the flowpipe's interval hulls")
    p.add_argument("--plot", type=image_path, default=None, metavar="OUT.png", help="draw p, q, r over time and (p, q)")
    p.add_argument("--spaceex", type=file_path, default=None, metavar="OUT.xml",
                   help="export the automaton (+ .cfg) for SpaceEx")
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


def _check_steps(args: argparse.Namespace, step: float) -> None:
    """Refuse analyses that would take more than :data:`MAX_ANALYSIS_STEPS` steps per period or in all."""
    for what, span in (("--period", args.period), ("--horizon", args.horizon)):
        if span is not None and span / step > MAX_ANALYSIS_STEPS:
            raise OptionError(f"{what} {span:g} s is {span / step:.3g} steps of {step:g} s; "
                              f"at most {MAX_ANALYSIS_STEPS:g} are analysed")


def _check_options(args: argparse.Namespace, analysis: str) -> None:
    """An option given that the analysis does not use is an error, never silently ignored."""
    from reach.errors import SpecificationError

    for name, kinds in _APPLIES.items():
        value = getattr(args, name)
        if value not in (None, False) and analysis not in kinds:
            flag = "--" + name.replace("_", "-")
            raise SpecificationError(f"{flag} does not apply to {args.model} ({analysis.replace('/', ', ')})")


def _actuator(path: str | None):
    """The :class:`reach.controller.Actuator` saved in ``path`` (``None`` without a file)."""
    from ident.modelio import read_json
    from reach.controller import Actuator
    from reach.errors import SpecificationError

    if path is None:
        return None
    data = read_json(path, SpecificationError)
    try:
        return Actuator.from_dict(data)
    except (ValueError, TypeError, AttributeError) as exc:
        raise SpecificationError(f"--actuator {path}: not an actuator file ({exc})") from None


def _verify_quadrotor(args: argparse.Namespace, model, box):
    from reach.algorithms import TaylorZonotope
    from reach.solve import verify_firmware, verify_nominal

    monitor, period = args.monitor or "bounded", 1.0 if args.period is None else args.period
    if args.rate_controller == "firmware-pid":
        from ident.vehicle.firmware_pid import read_gains, read_motors

        _check_steps(args, FIRMWARE_TICK_S)
        gains = None if args.gains is None else read_gains(args.gains)
        motors = None if args.motors is None else read_motors(args.motors)
        return verify_firmware(model, gains, args.relax or "mc1", args.x0, monitor, period, args.horizon,
                               motors=motors, box=box)
    alg = TaylorZonotope() if args.step is None else TaylorZonotope(step=args.step)
    _check_steps(args, alg.step)
    return verify_nominal(model, args.relax or "mc1", args.x0, monitor, period, args.horizon, algorithm=alg, box=box)


def _verify_pwa(args: argparse.Namespace, model):
    from ident.modelio import load_model
    from ident.vehicle.control import design_rate, design_rate_lagged
    from quadid.pipeline.vehicle import within_command_span
    from reach.errors import SpecificationError
    from reach.solve import verify_pwa
    from reach.spec import parse_intervals

    ctrl_path = resolve_model(args.controller, DEFAULT_CONTROLLER)
    ctrl = load_model(ctrl_path)
    if not hasattr(ctrl, "J"):
        raise SpecificationError(f"--controller {ctrl_path}: not a quadrotor model")
    exog = parse_intervals(args.exog, "--exog") if args.exog else None
    exog_step = _exog_steps(args.exog_step) if args.exog_step else None
    _check_steps(args, model.dt)
    actuator = _actuator(args.actuator)
    if args.lag_aware and (actuator is None or actuator.time_constant == 0):
        raise SpecificationError("--lag-aware needs an --actuator with a time constant")
    gains = design_rate_lagged(ctrl.J, actuator.time_constant) if args.lag_aware else design_rate(ctrl.J)
    verdict = verify_pwa(model, gains, args.x0, args.monitor or "bounded", 1.0 if args.period is None else args.period,
                         args.horizon, exog=exog, actuator=actuator, controller_name=str(ctrl_path),
                         exog_step=exog_step)
    return within_command_span(verdict, gains, ctrl)


def _exog_steps(text: str) -> dict[str, float]:
    """``--exog-step``: ``"name=step,..."`` -> ``{name: step}`` (finite, non-negative)."""
    from reach.errors import SpecificationError

    out: dict[str, float] = {}
    for item in text.split(","):
        name, sep, value = item.partition("=")
        try:
            step = float(value)
        except ValueError:
            step = float("nan")
        if not sep or not name.strip() or not (step >= 0.0 and step != float("inf")):
            raise SpecificationError(f"--exog-step: {item!r} is not NAME=STEP with a finite STEP >= 0")
        if name.strip() in out:
            raise SpecificationError(f"--exog-step: {name.strip()!r} given twice")
        out[name.strip()] = step
    return out


def run(args: argparse.Namespace) -> int:
    """Run the verification and report it; the exit code encodes the verdict."""
    from reach.errors import SpecificationError
    from reach.spec import parse_intervals, parse_monitor

    if Path(args.model).suffix.lower() == ".xml":
        from reach.spaceex_analysis import verify_spaceex

        _check_options(args, "spaceex")
        verdict = verify_spaceex(args.model, args.cfg, x0=args.x0, monitor=args.monitor, period=args.period,
                                 horizon=args.horizon, step=args.step)
        kind = "spaceex"
    else:
        from ident.modelio import load_model, read_document

        kind = read_document(args.model)["type"]
        if kind == "quadrotor":
            _check_options(args, f"quadrotor/{args.rate_controller or 'paper'}")
        elif kind == "pwa":
            _check_options(args, "pwa")
        else:
            raise SpecificationError(f"{args.model}: cannot verify a {kind!r} model (need quadrotor or pwa)")
        model = load_model(args.model)
        if kind == "quadrotor":
            verdict = _verify_quadrotor(args, model, parse_intervals(args.box, "--box") if args.box else None)
        else:
            verdict = _verify_pwa(args, model)
    fp = verdict.flowpipe
    if args.flowpipe:
        fp.write_csv(args.flowpipe)
    if args.plot:
        from reach.plot import plot_flowpipe

        plot_flowpipe(fp, args.plot, title=f"{args.model}: {verdict.verdict}")
    if args.spaceex:
        from reach.spaceex import export_spaceex

        export_spaceex(verdict.automaton, verdict.initial,
                       parse_monitor(verdict.details["monitor"], verdict.details["period"]), args.spaceex,
                       step=verdict.details["algorithm"].get("step"), horizon=args.horizon)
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
            out.write(f"  {name:>11}: [{lo: .6g}, {hi: .6g}]   last period [{last[0]: .6g}, {last[1]: .6g}]\n")
        if verdict.witness:
            out.write(f"  witness at t = {verdict.witness['t']:.6g} s: {verdict.witness['state']}\n")
    return _EXIT[verdict.verdict]
