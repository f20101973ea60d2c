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

from ident.errors import OptionError
from ident.modelio import load_model

from .modelpath import resolve_model
from .modes import apply_mode
from .names import FLIGHT_SCENARIOS, SIM_CONTROLLERS, SIM_LOG_VARIABLES
from .numbers import file_path, image_path, real, seed
from .output import emit_json

DEFAULT_MODEL = "models/crazyflie1-paper.json"
CLOSED_LOOP_SCENARIOS = ("paper-rates",)
#: Shortest and longest simulated flight [s].
MIN_DURATION_S, MAX_DURATION_S = 0.1, 3600.0
#: Options of one mode only: (dest, flag, default).
_SCENARIO_ONLY = (("model", "--model", None), ("plot", "--plot", None))
_FLIGHT_ONLY = (("output", "-o", None), ("seed", "--seed", 0), ("duration", "--duration", None),
                ("format", "--format", None), ("variables", "--variables", "full"), ("mass", "--mass", 0.029),
                ("config", "--config", "X"), ("controller_hz", "--controller-hz", 500.0),
                ("controller", "--controller", "firmware-pid"))


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``simulate`` subcommand."""
    p = subparsers.add_parser("simulate", help="closed-loop experiments and simulated flight logs")
    what = p.add_mutually_exclusive_group(required=True)
    what.add_argument("--scenario", choices=CLOSED_LOOP_SCENARIOS, help="a closed-loop experiment of the paper")
    what.add_argument("--flight", choices=FLIGHT_SCENARIOS, help="fly a scenario in the flight simulator")
    p.add_argument("--model", default=None, help=f"quadrotor model for --scenario (default {DEFAULT_MODEL})")
    p.add_argument("--plot", type=image_path, default=None, metavar="FILE.png",
                   help="save a figure of the responses (--scenario)")
    p.add_argument("-o", "--output", type=file_path, default=None, help="log file to write (--flight)")
    p.add_argument("--seed", type=seed, default=None, help="random seed (--flight; default 0)")
    p.add_argument("--duration", type=real(MIN_DURATION_S, MAX_DURATION_S, unit="s"), default=None,
                   help=f"flight time, {MIN_DURATION_S:g}..{MAX_DURATION_S:g} s (--flight; the scenario's)")
    p.add_argument("--format", choices=("usd", "csv"), default=None, help="log format (--flight)")
    p.add_argument("--variables", choices=SIM_LOG_VARIABLES, default=None,
                   help="logged variable set (--flight; full; ident-rpm: ident with the RPM deck's rotor speeds)")
    p.add_argument("--mass", type=real(0.0, 1.0, open_lo=True, open_hi=True, unit="kg"), default=None,
                   help="true take-off mass, in (0, 1) kg (--flight; default 0.029)")
    p.add_argument("--config", choices=("X", "+"), default=None, help="frame of the simulated vehicle (--flight; X)")
    p.add_argument("--controller-hz", type=real(50.0, 2000.0, unit="Hz"), default=None,
                   help="controller and logging rate, 50..2000 Hz (--flight; 500 as the firmware, 100 as the paper; "
                        "other than 500 only with --controller paper)")
    p.add_argument("--controller", choices=SIM_CONTROLLERS, default=None,
                   help="what flies (--flight): the firmware's cascaded PID (default; its rate loop runs at 500 Hz, "
                        "X frame) or the paper's nested pole placement")
    p.add_argument("--json", action="store_true", help="print one JSON document")
    p.set_defaults(func=run)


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
        raise OptionError(f"{path}: a {type(model).__name__}, not a quadrotor model")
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
        raise OptionError("--flight needs -o OUT (the log file to write)")
    fmt = args.format or ("csv" if Path(args.output).suffix.lower() == ".csv" else "usd")
    vehicle = crazyflie21(args.seed, mass=args.mass, config=args.config)
    if args.controller == "firmware-pid" and args.controller_hz != 500.0:
        raise OptionError(f"--controller firmware-pid (the default) runs its rate loop at 500 Hz; --controller-hz "
                          f"{args.controller_hz:g} needs --controller paper")
    if args.controller == "firmware-pid" and args.config != "X":
        raise OptionError(f"--controller firmware-pid (the default) mixes for the X frame; --config "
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
        apply_mode(args, _SCENARIO_ONLY, _FLIGHT_ONLY, "with --scenario")
        return _run_paper_rates(args)
    apply_mode(args, _FLIGHT_ONLY, _SCENARIO_ONLY, "with --flight")
    return _run_flight(args)
