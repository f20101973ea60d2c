"""``quadid fit rotor``: fit a rotor map (PWM, vbat -> thrust, torque) to thrust-stand tables.

::

    quadid fit rotor DATA... [--family auto|FAMILY] [--method auto|steady|dynamic]
                     [--validate DATA...] [--folds K] [-o models/rotor-NAME.json]
                     [--json] [--plot FILE.png]
                     [--columns pwm=COL,vbat=COL,force=COL[,rpm=COL+COL...]]
                     [--force-unit g|kg|N] [--motors N]

DATA are thrust-stand CSV files (the Bitcraze/IMRCLab layout, or any layout with
``--columns``). The family is chosen by cross-validation by PWM level among the
admissible ones (see :mod:`ident.rotor.fit`). ``--json`` prints one document::

    {"family": .., "method": "steady"|"dynamic", "coefficients": {"names": [..], "values": [[..]]},
     "formula": .., "train_rmse_g": .., "validation_rmse_g": .., "validation_max_g": ..,
     "validation": "level-kfold-5"|"files",
     "residual_bound": {"rms_g": .., "max_g": .., "per_motor_n": ..},
     "valid_range": {"pwm": [lo, hi], "vbat": [lo, hi]},
     "support": {"columns": ["pwm_lo", "pwm_hi", "vbat_lo", "vbat_hi"], "rows": [[..], ..]},
     "lag": {..}|null,
     "torque": {"k_tau": .., "c_tau": .., "source": ..}, "tare_g": [..],
     "families": [{"family", "admissible", "score_g", "validation_rmse_g", "validation_max_g",
                   "train_rmse_g", "files_rmse_g", "note"}, ..],
     "published": {"forster2015": {"raw": .., "tare_corrected": ..}, "firmware_cf21_legacy": {..}},
     "inputs": [{"path": .., "sha256": ..}], "model_file": PATH|null, "plot": PATH|null}

All errors are of the total thrust in gram-force over every row with PWM > 0
(``published.*.raw`` against the raw reading, as published figures are).

With ``--flight`` DATA is one flight log (any format ``quadid ingest`` reads);
the thrust gains per motor over a base map (``--base``: a rotor-map file or a
published map), the thrust lag and the torque coefficients are identified
(:mod:`ident.rotor.flight`); ``--mass`` and ``--inertia Jx,Jy,Jz`` turn the
identified ratios into physical values, and ``-o`` (which needs ``--mass``)
saves the scaled per-motor map. JSON: ``{"mode": "flight", "identified": {..},
"physical": {..}, "lag": {..}, "residual_rms": {..}, "rows": N,
"not_identified": [..], "base": .., "inputs": [..], "model_file": PATH|null}``,
each estimate as ``{"value", "std", "ci95": [lo, hi], "unit"}``.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import TYPE_CHECKING, Any

from ident.errors import FitError
from ident.modelio import QUADROTOR_RANGES, file_sha256, load_model, make_provenance, save_model

from .modes import apply_mode
from .names import PUBLISHED_MAPS, ROTOR_FAMILIES
from .numbers import file_path, image_path, integer, positive, real, real_list
from .output import emit_json
from .readopts import add_read_options, read_with_options

#: Ranges of the in-flight options (those of :data:`ident.modelio.QUADROTOR_RANGES` where they are model fields).
MAX_MASS_KG = QUADROTOR_RANGES["m"][1]
INERTIA_RANGE = QUADROTOR_RANGES["Jx"]
ARM_RANGE = QUADROTOR_RANGES["arm"]
MAX_RATE_HZ = 10_000.0
#: Options of one mode only: (dest, flag, default).
_STAND_ONLY = (("family", "--family", "auto"), ("method", "--method", "auto"), ("validate", "--validate", []),
               ("folds", "--folds", 5), ("plot", "--plot", None), ("columns", "--columns", None),
               ("force_unit", "--force-unit", "g"), ("motors", "--motors", 4))
_FLIGHT_ONLY = (("base", "--base", "firmware_cf21_legacy"), ("mass", "--mass", None), ("inertia", "--inertia", None),
                ("arm", "--arm", 0.046), ("config", "--config", "X"), ("rate", "--rate", 500.0))

if TYPE_CHECKING:
    from ident.rotor.fit import RotorFit
    from ident.rotor.map import RotorMap
    from ident.rotor.stand import StandTable


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``rotor`` parser to the ``fit`` subcommand's subparsers."""
    p = subparsers.add_parser(
        "rotor",
        help="fit a rotor map (PWM, vbat -> thrust, torque) to thrust-stand tables",
        description=(
            "Fit the static rotor map F(PWM, vbat) of a family chosen by cross-validation by PWM "
            "level, with its residual bound, from thrust-stand CSV tables; save it as versioned JSON."
        ),
    )
    p.add_argument("data", nargs="+", metavar="DATA", help="thrust-stand CSV tables (one flight log with --flight)")
    p.add_argument("-o", "--output", type=file_path, metavar="FILE",
                   help="write the model file (e.g. models/rotor-NAME.json)")
    p.add_argument("--json", action="store_true", help="print one JSON document")
    stand = p.add_argument_group("thrust-stand tables (not with --flight)")
    stand.add_argument("--family", default=None, choices=["auto", *ROTOR_FAMILIES], help="model family (default auto)")
    stand.add_argument("--method", default=None, choices=["auto", "steady", "dynamic"],
                       help="steady rows only, or fit through the stand's lag (default auto)")
    stand.add_argument("--validate", nargs="+", default=None, metavar="DATA", help="separate validation tables")
    stand.add_argument("--folds", type=integer(2, 100), default=None,
                       help="cross-validation folds by PWM level, 2..100 (default 5)")
    stand.add_argument("--plot", type=image_path, metavar="FILE.png", help="save a figure of data, fit and residuals")
    stand.add_argument("--columns", metavar="MAP",
                       help="column map pwm=COL,vbat=COL,force=COL[,rpm=COL+COL+...] (default: Bitcraze layout)")
    stand.add_argument("--force-unit", default=None, choices=("g", "kg", "N"), help="unit of the force column (g)")
    stand.add_argument("--motors", type=integer(1, 16), default=None,
                       help="motors the force column is the total of, 1..16 (default 4)")
    flight = p.add_argument_group("in-flight identification")
    flight.add_argument("--flight", action="store_true", help="DATA is one flight log, not thrust-stand tables")
    flight.add_argument("--base", default=None,
                        help=f"base rotor map: a model file or one of {', '.join(PUBLISHED_MAPS)} "
                             "(default firmware_cf21_legacy)")
    flight.add_argument("--mass", type=positive(MAX_MASS_KG, "kg"), help=f"vehicle mass, at most {MAX_MASS_KG:g} kg")
    flight.add_argument("--inertia", type=real_list(3, *INERTIA_RANGE, unit="kg m^2"), metavar="JX,JY,JZ",
                        help="principal inertias [kg m^2]")
    flight.add_argument("--arm", type=real(*ARM_RANGE, unit="m"), default=None,
                        help=f"arm length, {ARM_RANGE[0]:g}..{ARM_RANGE[1]:g} m (default 0.046)")
    flight.add_argument("--config", default=None, choices=("X", "+"), help="frame layout (default X)")
    flight.add_argument("--rate", type=positive(MAX_RATE_HZ, "Hz"), default=None,
                        help=f"resampling rate of the log, at most {MAX_RATE_HZ:g} Hz (default 500)")
    add_read_options(p)
    p.set_defaults(func=run)


def _column_map(text: str | None) -> dict[str, object] | None:
    if text is None:
        return None
    out: dict[str, object] = {}
    for item in text.split(","):
        key, sep, value = item.partition("=")
        if not sep or key.strip() not in ("pwm", "vbat", "force", "rpm") or not value.strip():
            raise FitError(f"--columns: expected pwm=COL,vbat=COL,force=COL[,rpm=COL+COL], got {item!r}")
        out[key.strip()] = value.strip().split("+") if key.strip() == "rpm" else value.strip()
    return out


def _read(paths: list[str], args: argparse.Namespace) -> list[StandTable]:
    from ident.rotor.stand import read_thrust_stand

    columns = _column_map(args.columns)
    return [read_thrust_stand(p, columns, force_unit=args.force_unit, n_motors=args.motors) for p in paths]


def document(fit: RotorFit, tables: list[StandTable], model_file: str | None, plot: str | None) -> dict[str, Any]:
    """The JSON document of a fit (see the module docstring)."""
    rmap = fit.map
    res = rmap.residual
    doc = rmap.to_dict()
    return {
        "family": rmap.family,
        "method": fit.method,
        "formula": doc["formula"],
        "coefficients": {"names": doc["coef_names"], "values": doc["coef"]},
        "train_rmse_g": res.train_rms_g,
        "validation_rmse_g": res.validation_rms_g,
        "validation_max_g": res.validation_max_g,
        "validation": res.validation,
        "residual_bound": {
            "rms_g": res.validation_rms_g,
            "max_g": max(res.train_max_g, res.validation_max_g or 0.0),
            "per_motor_n": res.per_motor_bound_n,
        },
        "valid_range": doc["valid_range"],
        "support": doc["support"],
        "lag": doc["lag"],
        "torque": {**doc["torque_coef"], "source": rmap.torque_source},
        "tare_g": list(fit.tare_g),
        "families": [s.to_dict() for s in fit.scores],
        "published": fit.published,
        "inputs": [{"path": t.path, "sha256": t.sha256} for t in tables],
        "model_file": model_file,
        "plot": plot,
    }


def _base_map(name: str) -> RotorMap:
    from ident.rotor.map import RotorMap, published_map

    if name in PUBLISHED_MAPS:
        return published_map(name)
    model = load_model(name)
    if not isinstance(model, RotorMap):
        raise FitError(f"{name}: not a rotor_map model file")
    return model


def run_flight(args: argparse.Namespace) -> int:
    """In-flight identification from one log; returns the exit code."""
    from ident.rotor.flight import fit_rotor_flight

    if len(args.data) != 1:
        raise FitError("--flight fits one flight log per run")
    if args.output and args.mass is None:
        raise FitError("-o with --flight needs --mass (without it the thrust is known only per unit mass)")
    inertia = None if args.inertia is None else list(args.inertia)
    log = read_with_options(args.data[0], args)
    fit = fit_rotor_flight(log.to_frame(args.rate), _base_map(args.base), rate_hz=args.rate, mass=args.mass,
                           inertia=inertia, arm=args.arm, config=args.config)
    model_file = None
    inputs = {args.data[0]: file_sha256(args.data[0])}
    if args.output:
        provenance = make_provenance(
            inputs=[args.base] if args.base not in PUBLISHED_MAPS else [],
            input_sha256=inputs,
            options={"command": "fit rotor --flight", "base": args.base, "mass": args.mass, "inertia": inertia,
                     "arm": args.arm, "config": args.config, "rate": args.rate},
        )
        model_file = str(save_model(fit.map, args.output, provenance=provenance))
    doc = {"mode": "flight", **fit.to_dict(), "base": args.base,
           "inputs": [{"path": k, "sha256": v} for k, v in inputs.items()], "model_file": model_file}
    if args.json:
        emit_json(doc)
        return 0
    print(f"in-flight rotor fit of {args.data[0]} ({fit.rows} airborne samples at {args.rate:g} Hz, base {args.base})")
    print(f"  thrust lag: alpha {fit.lag.alpha_per_row:.4f} per sample, delay {fit.lag.delay_rows} samples")
    for group in ("identified", "physical"):
        for name, est in doc[group].items():
            for i, e in enumerate(est if isinstance(est, list) else [est]):
                label = f"{name}[{i + 1}]" if isinstance(est, list) else name
                print(f"  {label:<22} {e['value']:.6g} [{e['ci95'][0]:.6g}, {e['ci95'][1]:.6g}] {e['unit']}")
    print("  not identified: " + "; ".join(doc["not_identified"]))
    if model_file:
        print(f"  saved {model_file}")
    return 0


def run(args: argparse.Namespace) -> int:
    """Fit, save, plot and report; returns the exit code."""
    if args.flight:
        apply_mode(args, _FLIGHT_ONLY, _STAND_ONLY, "with --flight")
    else:
        apply_mode(args, _STAND_ONLY, _FLIGHT_ONLY, "without --flight")
    if args.flight:
        return run_flight(args)
    from ident.rotor.fit import fit_rotor_stand, plot_rotor_fit

    tables = _read(args.data, args)
    validate = _read(args.validate, args)
    fit = fit_rotor_stand(tables, family=args.family, method=args.method, folds=args.folds, validate=validate)
    model_file = None
    if args.output:
        provenance = make_provenance(
            inputs=[*args.data, *args.validate],
            options={"command": "fit rotor", "family": args.family, "method": fit.method, "folds": args.folds,
                     "validate": list(args.validate), "columns": args.columns, "force_unit": args.force_unit,
                     "motors": args.motors},
        )
        model_file = str(save_model(fit.map, args.output, provenance=provenance))
    if args.plot:
        Path(args.plot).parent.mkdir(parents=True, exist_ok=True)
        plot_rotor_fit(fit, tables, args.plot)
    doc = document(fit, tables, model_file, args.plot)
    if args.json:
        emit_json(doc)
        return 0
    print(f"rotor map: {doc['family']} ({doc['method']} method), {doc['formula']}")
    print(f"  coefficients {dict(zip(doc['coefficients']['names'], doc['coefficients']['values'][0]))}")
    print(f"  train RMSE {doc['train_rmse_g']:.3f} g, validation RMSE {doc['validation_rmse_g']:.3f} g "
          f"({doc['validation']}), max {doc['residual_bound']['max_g']:.3f} g, "
          f"per-motor bound {doc['residual_bound']['per_motor_n'] * 1000:.2f} mN")
    print("  family           admissible  score_g  validation_rmse_g  train_rmse_g")
    for s in doc["families"]:
        print(f"  {s['family']:<16} {str(s['admissible']):<11} {s['score_g']:7.3f}  {s['validation_rmse_g']:17.3f}"
              f"  {s['train_rmse_g']:12.3f}  {s['note']}")
    for name, errs in doc["published"].items():
        print(f"  published {name}: {errs['raw']:.3f} g raw, {errs['tare_corrected']:.3f} g tare-corrected")
    if model_file:
        print(f"  saved {model_file}")
    if args.plot:
        print(f"  plot {args.plot}")
    return 0
