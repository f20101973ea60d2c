"""``quadid design``: controller gains by pole placement (da Cunha 2015).

``quadid design rate [--model FILE] [--poles=P1,P2 | --wn W --zeta Z] [--json]``
prints the rate-loop gains K_I, K_f per axis. Poles are Python complex literals
separated by a comma, e.g. ``--poles=-14.142+14.142j,-14.142-14.142j``
(write ``--poles=`` with the equals sign, since they start with a minus);
``--wn``/``--zeta`` place ``-zeta wn +- i wn sqrt(1 - zeta^2)`` instead. Default:
the paper's ``20 (-sqrt(2)/2 +- i sqrt(2)/2)``. JSON::

    {"model": PATH, "axes": {"p": {"K_I": .., "K_f": .., "J": .., "poles": [[re, im], [re, im]]},
                             "q": {...}, "r": {...}}}

``quadid design outer [--ratio R] [--poles ... | --wn --zeta] [--json]`` prints the
outer-loop gains (attitude, vertical speed, height, horizontal position) placed
``R`` (5..8) times slower than the loop each wraps; JSON ``{"ratio": R,
"eigenvalues": {...}, "gains": {...}}``.
"""

from __future__ import annotations

import argparse
import math
from dataclasses import asdict

from ident.errors import OptionError
from ident.modelio import load_model

from .modelpath import resolve_model
from .numbers import real
from .output import emit_json

DEFAULT_MODEL = "models/crazyflie1-paper.json"
#: Largest pole magnitude (and natural frequency) [rad/s], and damping ratio, a design may ask for;
#: the smallest natural frequency and damping ratio.
MAX_POLE, MAX_ZETA = 1e4, 100.0
MIN_WN, MIN_ZETA = 1e-3, 1e-3


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add ``design`` and its ``rate`` and ``outer`` actions."""
    p = subparsers.add_parser("design", help="controller gains by pole placement (rate loop, outer loops)")
    p.add_argument("loop", choices=("rate", "outer"), help="which loop to design")
    p.add_argument("--model", default=None, help=f"rate: quadrotor model file (default {DEFAULT_MODEL})")
    p.add_argument("--poles", default=None,
                   help=f"two rate-loop poles, |p| <= {MAX_POLE:g} rad/s, e.g. --poles=-14.142+14.142j,-14.142-14.142j")
    p.add_argument("--wn", type=real(MIN_WN, MAX_POLE, unit="rad/s"), default=None,
                   help=f"rate-loop natural frequency, {MIN_WN:g}..{MAX_POLE:g} rad/s (with --zeta)")
    p.add_argument("--zeta", type=real(MIN_ZETA, MAX_ZETA), default=None,
                   help=f"rate-loop damping ratio, {MIN_ZETA:g}..{MAX_ZETA:g} (with --wn)")
    p.add_argument("--ratio", type=real(5.0, 8.0), default=None,
                   help="outer: time-scale separation, 5..8 (default 5)")
    p.add_argument("--json", action="store_true", help="print one JSON document")
    p.set_defaults(func=run)


def parse_poles(args: argparse.Namespace) -> tuple[complex, complex]:
    """The rate-loop poles from ``--poles`` or ``--wn``/``--zeta`` (default: the paper's)."""
    if args.poles is not None and (args.wn is not None or args.zeta is not None):
        raise OptionError("give either --poles or --wn/--zeta, not both")
    if args.poles is not None:
        try:
            poles = tuple(complex(tok.strip().replace(" ", "")) for tok in args.poles.split(","))
        except ValueError:
            raise OptionError(f"--poles {args.poles!r}: not two comma-separated complex numbers") from None
        if len(poles) != 2:
            raise OptionError(f"--poles {args.poles!r}: need exactly two poles, got {len(poles)}")
        if not all(math.hypot(p.real, p.imag) <= MAX_POLE for p in poles):     # nan and inf fail too
            raise OptionError(f"--poles {args.poles!r}: poles must be finite with |p| <= {MAX_POLE:g} rad/s")
        return poles  # type: ignore[return-value]
    if args.wn is not None or args.zeta is not None:
        if args.wn is None or args.zeta is None:
            raise OptionError("--wn and --zeta go together")
        if not (args.wn > 0 and args.zeta > 0):
            raise OptionError("--wn and --zeta must be positive")
        re = -args.zeta * args.wn
        if args.zeta < 1:
            im = args.wn * math.sqrt(1 - args.zeta**2)
            return complex(re, im), complex(re, -im)
        d = args.wn * math.sqrt(args.zeta**2 - 1)
        return complex(re + d, 0), complex(re - d, 0)
    from ident.vehicle.control import PAPER_RATE_POLES

    return PAPER_RATE_POLES


def _pairs(poles) -> list[list[float]]:
    return [[float(p.real), float(p.imag)] for p in poles]


def run(args: argparse.Namespace) -> int:
    """Print the designed gains."""
    from ident.vehicle.control import design_outer, design_rate, rate_bandwidth
    from ident.vehicle.quadrotor import QuadrotorParams

    poles = parse_poles(args)
    if args.loop == "outer":
        if args.model is not None:
            raise OptionError("--model applies to design rate only")
        args.ratio = 5.0 if args.ratio is None else args.ratio
        try:
            outer = design_outer(poles, ratio=args.ratio)
        except ValueError as exc:
            raise OptionError(str(exc)) from None
        lam1 = rate_bandwidth(poles) / args.ratio
        doc = {
            "ratio": args.ratio,
            "rate_poles": _pairs(poles),
            "eigenvalues": {
                "attitude": -lam1,
                "vertical_speed": [-lam1, -lam1],
                "height": -lam1 / args.ratio,
                "horizontal_position": [-lam1 / args.ratio, -lam1 / args.ratio],
            },
            "gains": {k: (v.tolist() if hasattr(v, "tolist") else v) for k, v in asdict(outer).items()},
        }
        if args.json:
            emit_json(doc)
        else:
            print(f"outer loops {args.ratio:g}x slower than the loop each wraps (rate loop |s| = {rate_bandwidth(poles):.4g} rad/s)")
            for k, v in doc["gains"].items():
                print(f"  {k:8s} {v}")
        return 0
    if args.ratio is not None:
        raise OptionError("--ratio applies to design outer only")
    path = resolve_model(args.model, DEFAULT_MODEL)
    model = load_model(path)
    if not isinstance(model, QuadrotorParams):
        raise OptionError(f"{path}: a {type(model).__name__}, not a quadrotor model")
    try:
        gains = design_rate(model.J, poles)
    except ValueError as exc:
        raise OptionError(str(exc)) from None
    if not all(math.isfinite(k) and k > 0 for k in (*gains.K_I.tolist(), *gains.K_f.tolist())):
        raise OptionError(f"poles {', '.join(f'{p:.4g}' for p in poles)} give gains that are not finite and "
                          "positive (too close to the imaginary axis?)")
    axes = {
        axis: {"K_I": float(gains.K_I[i]), "K_f": float(gains.K_f[i]), "J": float(model.J[i]), "poles": _pairs(gains.poles)}
        for i, axis in enumerate("pqr")
    }
    if args.json:
        emit_json({"model": str(path), "axes": axes})
        return 0
    print(f"rate loop of {model.name} ({path}), poles {', '.join(f'{p:.5g}' for p in gains.poles)}")
    print(f"  {'axis':4s} {'J [kg m^2]':>12s} {'K_I':>12s} {'K_f':>12s}")
    for axis, a in axes.items():
        print(f"  {axis:4s} {a['J']:12.5e} {a['K_I']:12.5e} {a['K_f']:12.5e}")
    return 0
