"""``quadid simulate``: the paper's closed-loop experiment, or a simulated flight log.

``quadid simulate --scenario paper-rates [--model FILE] [--json] [--plot FILE.png]``
runs da Cunha's Fig. 8 (rates from (0.6, -0.7, 0.8) rad/s to zero under the rate
loop, linear and nonlinear plants) and reports per axis the 2 % settling time
and the overshoot of the nonlinear loop. JSON::

    {"scenario": "paper-rates", "model": PATH,
     "axes": {"p": {"settling_s": .., "overshoot_pct": .., "linear_settling_s": ..,
                    "linear_overshoot_pct": ..}, "q": {...}, "r": {...}},
     "linear_vs_nonlinear_max_abs": ..}

``quadid simulate --flight SCENARIO -o OUT [--seed N] [--duration S] [--format usd|csv]
[--variables full|ident|ident-rpm] [--mass KG] [--config X|+] [--controller-hz HZ] [--controller firmware-pid|paper]``
flies a Crazyflie 2.1 in the flight simulator (:mod:`ident.vehicle.sim`; ``--controller``: the firmware's
cascaded PID, the default, or the paper's nested pole placement) and writes a real uSD binary log
(``usd``, default unless OUT ends in ``.csv``; one record per controller tick)
or cfclient CSV (about 100 Hz), with
``OUT-stem.truth.json`` and ``.truth.parquet`` beside it. JSON: ``{"log": ..,
"truth_json": .., "truth_table": .., "scenario": .., "seed": .., "duration_s": ..,
"format": .., "rows": .., "controller": ..}``.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from ident.errors import IdentError
from ident.modelio import load_model

from .modelpath import resolve_model
from .names import FLIGHT_SCENARIOS, SIM_CONTROLLERS, SIM_LOG_VARIABLES
from .output import emit_json

DEFAULT_MODEL = "models/crazyflie1-paper.json"
CLOSED_LOOP_SCENARIOS = ("paper-rates",)


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``simulate`` subcommand."""
    p = subparsers.add_parser("simulate", help="closed-loop experiments and simulated flight logs")
    what = p.add_mutually_exclusive_group(required=True)
    what.add_argument("--scenario", choices=CLOSED_LOOP_SCENARIOS, help="a closed-loop experiment of the paper")
    what.add_argument("--flight", choices=FLIGHT_SCENARIOS, help="fly a scenario in the flight simulator")
    p.add_argument("--model", default=None, help=f"quadrotor model for --scenario (default {DEFAULT_MODEL})")
    p.add_argument("--plot", default=None, metavar="FILE.png", help="save a figure of the responses")
    p.add_argument("-o", "--output", default=None, help="log file to write (--flight)")
    p.add_argument("--seed", type=int, default=0, help="random seed (--flight; default 0)")
    p.add_argument("--duration", type=float, default=None, help="flight time [s] (--flight)")
    p.add_argument("--format", choices=("usd", "csv"), default=None, help="log format (--flight)")
    p.add_argument("--variables", choices=SIM_LOG_VARIABLES, default="full",
                   help="logged variable set (--flight; ident-rpm: ident with the RPM deck's rotor speeds)")
    p.add_argument("--mass", type=float, default=0.029, help="true take-off mass [kg] (--flight; default 0.029)")
    p.add_argument("--config", choices=("X", "+"), default="X", help="frame of the simulated vehicle (--flight)")
    p.add_argument("--controller-hz", type=float, default=500.0,
                   help="controller and logging rate [Hz] (--flight; 500 as the firmware, 100 as the paper; "
                        "other than 500 only with --controller paper)")
    p.add_argument("--controller", choices=SIM_CONTROLLERS, default="firmware-pid",
                   help="what flies (--flight): the firmware's cascaded PID (default; its rate loop runs at 500 Hz, "
                        "X frame) or the paper's nested pole placement")
    p.add_argument("--json", action="store_true", help="print one JSON document")
    p.set_defaults(func=run)


class SimulateOptionError(IdentError, ValueError):
    """Bad option combination for ``quadid simulate``."""


def _plot_paper_rates(result, path: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4.2))
    colors = ("tab:blue", "tab:green", "tab:red")
    for i, (axis, c) in enumerate(zip("pqr", colors)):
        ax.plot(result.t, result.nonlinear[:, i], color=c, label=f"{axis} nonlinear")
        ax.plot(result.t, result.linear[:, i], color=c, linestyle="--", linewidth=1.0, label=f"{axis} linear")
    ax.axhline(0.0, color="k", linewidth=0.5)
    ax.set_xlabel("time [s]")
    ax.set_ylabel("angular rate [rad/s]")
    ax.set_title("Rate loop from (0.6, -0.7, 0.8) rad/s to 0 (da Cunha 2015, Fig. 8)")
    ax.legend(ncol=3, fontsize=8)
    ax.grid(True, alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def _run_paper_rates(args: argparse.Namespace) -> int:
    from ident.vehicle.closedloop import PAPER_INITIAL_RATES, simulate_paper_rates
    from ident.vehicle.control import design_rate
    from ident.vehicle.quadrotor import QuadrotorParams

    path = resolve_model(args.model, DEFAULT_MODEL)
    model = load_model(path)
    if not isinstance(model, QuadrotorParams):
        raise SimulateOptionError(f"{path}: a {type(model).__name__}, not a quadrotor model")
    result = simulate_paper_rates(model.J, design_rate(model.J), PAPER_INITIAL_RATES)
    axes = {
        a: {
            "settling_s": result.metrics[a].settling_s,
            "overshoot_pct": result.metrics[a].overshoot_pct,
            "linear_settling_s": result.linear_metrics[a].settling_s,
            "linear_overshoot_pct": result.linear_metrics[a].overshoot_pct,
        }
        for a in "pqr"
    }
    if args.plot:
        _plot_paper_rates(result, args.plot)
    if args.json:
        emit_json(
            {
                "scenario": "paper-rates",
                "model": str(path),
                "initial_rates": list(PAPER_INITIAL_RATES),
                "axes": axes,
                "linear_vs_nonlinear_max_abs": result.linear_vs_nonlinear_max_abs,
                "plot": args.plot,
            }
        )
        return 0
    print(f"paper-rates on {model.name}: rates from {PAPER_INITIAL_RATES} rad/s to 0")
    print(f"  {'axis':4s} {'settling [s]':>12s} {'overshoot [%]':>14s}   (linear: settling, overshoot)")
    for a, m in axes.items():
        print(
            f"  {a:4s} {m['settling_s']:12.4f} {m['overshoot_pct']:14.2f}   "
            f"({m['linear_settling_s']:.4f}, {m['linear_overshoot_pct']:.2f})"
        )
    print(f"  max |linear - nonlinear| = {result.linear_vs_nonlinear_max_abs:.3e} rad/s")
    if args.plot:
        print(f"  plot: {args.plot}")
    return 0


def _run_flight(args: argparse.Namespace) -> int:
    from ident.vehicle.sim import crazyflie21, simulate_flight, write_flight

    if args.output is None:
        raise SimulateOptionError("--flight needs -o OUT (the log file to write)")
    fmt = args.format or ("csv" if Path(args.output).suffix.lower() == ".csv" else "usd")
    if args.duration is not None and not args.duration > 0:
        raise SimulateOptionError(f"--duration must be positive, got {args.duration}")
    if not 0.0 < args.mass < 1.0:
        raise SimulateOptionError(f"--mass must be in kg (0..1), got {args.mass}")
    vehicle = crazyflie21(args.seed, mass=args.mass, config=args.config)
    if not 50.0 <= args.controller_hz <= 2000.0:
        raise SimulateOptionError(f"--controller-hz must be within 50..2000, got {args.controller_hz}")
    if args.controller == "firmware-pid" and args.controller_hz != 500.0:
        raise SimulateOptionError(f"--controller firmware-pid (the default) runs its rate loop at 500 Hz; --controller-hz "
                                  f"{args.controller_hz:g} needs --controller paper")
    if args.controller == "firmware-pid" and args.config != "X":
        raise SimulateOptionError(f"--controller firmware-pid (the default) mixes for the X frame; --config "
                                  f"{args.config} needs --controller paper")
    result = simulate_flight(args.flight, vehicle, seed=args.seed, duration=args.duration,
                             controller_hz=args.controller_hz, controller=args.controller)
    csv_step = max(int(round(result.controller_hz / 100.0)), 1)
    paths = write_flight(result, args.output, fmt, variables=args.variables,
                         csv_rate_hz=result.controller_hz / csv_step)
    doc = {
        "log": str(paths[0]),
        "truth_json": str(paths[1]),
        "truth_table": str(paths[2]),
        "scenario": args.flight,
        "seed": args.seed,
        "duration_s": result.scenario.duration,
        "format": fmt,
        "rows": len(result.truth) if fmt == "usd" else len(result.truth.iloc[::csv_step]),
        "controller": args.controller,
    }
    if args.json:
        emit_json(doc)
    else:
        print(f"simulated {args.flight} ({result.scenario.duration:g} s, seed {args.seed}, {args.controller}): "
              f"{paths[0]}")
        print(f"  ground truth: {paths[1]}, {paths[2]}")
    return 0


def run(args: argparse.Namespace) -> int:
    """Run the closed-loop experiment or the flight simulation."""
    if args.scenario is not None:
        return _run_paper_rates(args)
    return _run_flight(args)
