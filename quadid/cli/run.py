"""``quadid run``: the whole pipeline, from flight logs to verdicts on the nominal and identified models."""

from __future__ import annotations

import argparse
import datetime as dt
import sys
from pathlib import Path

from ident.errors import IdentError
from ident.modelio import QUADROTOR_RANGES

from .modelpath import resolve_model
from .numbers import integer, modes, positive, real, seed
from .output import emit_json
from .verify import MAX_PERIOD_S

NOMINAL = "models/crazyflie21-nominal.json"
PAPER = "models/crazyflie1-paper.json"
#: Sample logs the project ships (what ``quadid run`` with no arguments runs on), relative to the repository.
SAMPLE_LOGS = ("logs/cf21-chirp.usd", "logs/cf21-hover.usd", "logs/cf21-multisine.usd")
#: Most parallel workers and PWA modes the command accepts.
MAX_WORKERS, MAX_MODES = 256, 20


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``run`` subcommand."""
    p = subparsers.add_parser(
        "run",
        help="the whole pipeline: ingest, fit rotor map and PWA rate model, check conformance, verify, report",
        description=(
            "Ingest flight logs, fit the rotor map (thrust stand and/or in flight), identify the vehicle "
            "(inertias, actuator lag), fit the PWA rate model with residual bounds, grow them until every "
            "measured trajectory conforms, verify the nominal and the refined closed loops with the same "
            "monitors over the battery voltages seen, and write everything plus report.html to --out. "
            "The last log is held back for validation unless --validate names others."
        ),
    )
    p.add_argument("logs", nargs="*", metavar="LOG",
                   help="flight logs, or folders of them (every file of a known log format, except the "
                        f"simulator's *.truth.* files); default: the shipped samples {', '.join(SAMPLE_LOGS)}")
    p.add_argument("--thrust-stand", nargs="+", default=[], metavar="CSV", help="thrust-stand tables")
    p.add_argument("--vehicle", metavar="V.json",
                   help="vehicle description (models/vehicle-*.json, or a run's vehicle/vehicle.json): mass, frame, "
                        "motor order and spins, rotor diameter, rotor map, known J [the nominal model's frame, "
                        "no mass]")
    p.add_argument("--mass", type=real(*QUADROTOR_RANGES["m"], unit="kg"), metavar="KG",
                   help="take-off mass [kg] of the logged vehicle (over the description's); without one the "
                        "nominal mass is used and the run says so, since absolute inertias scale with it")
    p.add_argument("--nominal", default=None, help=f"nominal model of the logged vehicle [{NOMINAL}]")
    p.add_argument("--paper", default=None, help=f"the reference paper's model, verified alongside [{PAPER}]")
    p.add_argument("--validate", nargs="+", default=[], metavar="LOG", help="held-back validation logs")
    p.add_argument("--out", metavar="DIR", help="run folder [runs/<UTC timestamp>]")
    p.add_argument("--resume", action="store_true",
                   help="reuse the finished steps of --out (or of the newest runs/ folder) whose inputs match")
    p.add_argument("--workers", type=integer(1, MAX_WORKERS), default=None,
                   help=f"parallel workers, one per log, at most {MAX_WORKERS} [cores]")
    p.add_argument("--modes", type=modes(MAX_MODES), default="auto",
                   help=f"PWA modes: a number up to {MAX_MODES} or auto [auto]")
    p.add_argument("--x0", default=None, help="initial set of the verifications [p=0.5:0.7,q=-0.8:-0.6,r=0.7:0.9]")
    p.add_argument("--period", type=positive(MAX_PERIOD_S, "s"), default=1.0,
                   help=f"monitor period T, a multiple of 0.01 s up to {MAX_PERIOD_S:g} s [1]")
    p.add_argument("--seed", type=seed, default=0, help="random seed of the PWA fit [0]")
    p.add_argument("--thorough", action="store_true",
                   help="rate model: up to 3 modes and a larger refinement budget (slower) [up to 2 modes]")
    p.add_argument("--json", action="store_true", help="print the run document (run.json) on stdout")
    p.set_defaults(func=run)


def _out_dir(args: argparse.Namespace) -> Path:
    """``--out``; with ``--resume`` and no ``--out`` the newest ``runs/`` folder; else a new one."""
    if args.out:
        return Path(args.out)
    runs = Path("runs")
    previous = sorted(p for p in runs.iterdir() if p.is_dir()) if args.resume and runs.is_dir() else []
    return previous[-1] if previous else runs / dt.datetime.now(dt.timezone.utc).strftime("%Y%m%dT%H%M%SZ")


def _expand(paths: tuple[str, ...]) -> tuple[str, ...]:
    """Files as given; each folder replaced by its flight logs, sorted (ground-truth files left out)."""
    from ident.errors import LogFormatError
    from ident.logs.readers import detect_format

    out: list[str] = []
    for path in paths:
        folder = Path(path)
        if not folder.is_dir():
            out.append(path)
            continue
        found = []
        for f in sorted(folder.iterdir()):
            if not f.is_file() or ".truth." in f.name:
                continue
            try:
                detect_format(f)
            except LogFormatError:
                continue
            found.append(str(f))
        if not found:
            raise IdentError(f"{folder}: no flight log in this folder")
        out.extend(found)
    return tuple(out)


def run(args: argparse.Namespace) -> int:
    """Run the pipeline; exit 0 when it completes (whatever the verdicts), 1 on an error."""
    from quadid.pipeline.rates import THOROUGH
    from quadid.pipeline.run import DEFAULT_X0, RunOptions, run_pipeline

    logs = _expand(tuple(args.logs)) if args.logs else SAMPLE_LOGS
    vehicle = args.vehicle
    given = logs + tuple(args.validate) + tuple(args.thrust_stand) + ((vehicle,) if vehicle else ())
    missing = [p for p in given if not Path(p).is_file()]
    if missing:
        hint = " (the sample logs are found relative to the repository root)" if not args.logs else ""
        raise IdentError(f"no such file: {', '.join(missing)}{hint}")
    opts = RunOptions(
        logs=logs, out=_out_dir(args), thrust_stand=tuple(args.thrust_stand), vehicle=vehicle, mass=args.mass,
        nominal=str(resolve_model(args.nominal, NOMINAL)), paper=str(resolve_model(args.paper, PAPER)),
        validate=tuple(args.validate), resume=args.resume, modes=args.modes,
        x0=args.x0 or DEFAULT_X0, period=args.period, seed=args.seed,
        **({"rate_options": THOROUGH} if args.thorough else {}),
        **({"workers": args.workers} if args.workers else {}),
    )
    quiet = args.json or not sys.stderr.isatty()
    from tqdm import tqdm

    from quadid.pipeline.run import STEPS

    with tqdm(total=len(STEPS), desc="quadid run", unit="step", disable=quiet, file=sys.stderr) as bar:
        started: list[str] = []

        def tick(name: str) -> None:
            if started:
                bar.update(1)
            started.append(name)
            bar.set_postfix_str(name)

        doc = run_pipeline(opts, tick)
        bar.update(1)
    if args.json:
        emit_json(doc)
    else:
        print(f"run folder: {opts.out}  (report: {opts.out / 'report.html'}, {doc['run']['total_s']:.1f} s)")
        for v in doc["verify"]["verdicts"]:
            print(f"  {v['verdict']:<9} {v['model']} | {v['controller']} | {v['monitor']} ({v['time_s']:.2f} s)")
    return 0
