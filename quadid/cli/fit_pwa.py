"""``quadid fit pwa``: identify a piecewise-affine (PWARX) model from logs or tables.

Examples::

    quadid fit pwa flight1.usd flight2.usd --preset rates --modes auto -o models/pwa-rates.json
    quadid fit pwa data.csv --output y --regressors y "y[-1]" u "u[-1]" --modes 3 --json
    quadid fit pwa table.csv --output y --regressors x1,x2 --static --modes 3

Names are given space- or comma-separated. Regressors are taken at row ``k``
(``"x[-j]"``: column ``x`` at row ``k - j``), the outputs at row ``k + 1`` (a time
series, the default) or, with ``--static``, at row ``k`` (a plain regression
table, one sample a row). With ``--preset rates`` DATA are flight logs (any format
``quadid ingest`` reads) and the regressors are ``p, q, r, tau_phi, tau_theta,
tau_psi`` at 100 Hz (:mod:`ident.pwa.rates`; torques from the vehicle's torque
path, :func:`ident.vehicle.torque.torque_path`: the rotor speeds where logged and
good, else the PWMs; with ``--body-velocity`` also ``u, v, w``). The vehicle is
``--vehicle`` when that description is complete (a run's ``vehicle/vehicle.json``),
else identified on the DATA logs as ``quadid run`` does (rotor map, thrust
coefficient, motor lags, inertias, the gyro's delay behind the torques), and ``--json`` adds
the open-loop errors at 1, 10 and 50 steps of the constant predictor, linear ARX,
the physics model and the fitted model, as ratios to the constant predictor
(``prediction``, with the fitted model's ratios on each flight alone, ``per_flight``, and
against the targets of ``quadid run``, ``targets``); ``--refine`` constrains every mode to a stable rate block and
physical torque gains and refines it for 50-step prediction, with a disturbance
state (:mod:`ident.pwa.refine`), and ``--block-shape`` adds the gyro block's
shape of a gyro logged faster than the model rate (:mod:`ident.pwa.block_shape`:
the regions and the clustering see the rows without it, its coefficients are fitted
after the refinement, and it serves a prediction's first step only; ``prediction``
then also holds ``latest_sample``, the constant predictor at the latest gyro
sample; the verification refuses such a model: verify it through ``quadid run``,
whose conformance step drops the shape). Otherwise ``.csv`` and ``.parquet`` files are
plain tables and other files flight logs, whose canonical columns (on a clock of
``1 / --dt``) can be named.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import TYPE_CHECKING, Any, NamedTuple

from .modes import apply_mode
from .names import RATES_TORQUE_SOURCES, comma_list
from .numbers import file_path, image_path, integer, modes, positive, real, seed
from .output import emit_json
from .readopts import add_read_options, read_with_options

#: Options of ``--preset rates`` only: (dest, flag, default).
_RATES_ONLY = (("torques", "--torques", "auto"), ("vehicle", "--vehicle", None),
               ("torque_delay", "--torque-delay", None), ("body_velocity", "--body-velocity", False),
               ("block_shape", "--block-shape", False))
#: Most modes, largest local data set, longest sample time and longest observer window the command accepts.
MAX_MODES, MAX_LOCAL_SIZE, MAX_DT_S, MAX_OBSERVER_ROWS = 20, 100_000, 10.0, 1000
DEFAULT_OBSERVER_ROWS = 20

if TYPE_CHECKING:
    import numpy as np
    import pandas as pd

    from ident.pwa.fit import PWAFit


class _Design(NamedTuple):
    """A fit's rows: regressors, outputs, segment ids, their names and the sample time [s].

    With ``--preset rates`` also each row's flight (an index into ``sources``), each flight's gyro rate [Hz] and,
    with the body velocity, each row's thrust and attitude (:data:`ident.pwa.translation.TRANSLATION_COLUMNS`).
    """

    X: np.ndarray
    Y: np.ndarray
    segment: np.ndarray
    regressors: tuple[str, ...]
    outputs: tuple[str, ...]
    dt: float
    flight: np.ndarray | None = None
    sources: tuple[str, ...] = ()
    gyro_rate_hz: tuple[float, ...] = ()
    translation: np.ndarray | None = None


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``pwa`` parser to the ``fit`` subcommand's subparsers."""
    p = subparsers.add_parser(
        "pwa",
        help="piecewise-affine model (clustering procedure of Ferrari-Trecate et al.)",
        description="Identify y_{k+1} = theta_i^T [phi_k; 1] on polyhedral regions of the regressor space.",
    )
    p.add_argument("data", nargs="+", metavar="DATA", help="flight logs or CSV/Parquet tables")
    p.add_argument("--output", nargs="+", metavar="COL",
                   help="output columns, space- or comma-separated (values at the next row; with --static, the same row)")
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--regressors", nargs="+", metavar="COL",
                     help="regressor columns, space- or comma-separated, 'x[-j]' for lags")
    src.add_argument("--preset", choices=["rates"], help="rates: (p, q, r, torques) -> next (p, q, r) at 100 Hz")
    p.add_argument("--modes", type=modes(MAX_MODES), default="auto",
                   help=f"number of modes up to {MAX_MODES}, or 'auto' (BIC) [default: auto]")
    p.add_argument("--max-modes", type=integer(1, MAX_MODES), default=5,
                   help=f"largest number of modes tried by 'auto', at most {MAX_MODES} [5]")
    p.add_argument("--local-size", type=integer(2, MAX_LOCAL_SIZE), default=None,
                   help="local data set size c [2(n+1)+2]")
    p.add_argument("--validate", nargs="+", metavar="DATA", default=None, help="validation logs or tables")
    p.add_argument("--dt", type=positive(MAX_DT_S, "s"), default=None,
                   help=f"sample time, at most {MAX_DT_S:g} s (logs: 0.01; tables: 1)")
    p.add_argument("--static", action="store_true",
                   help="outputs on the same row as the regressors (a static regression table); "
                        "default: a time series, outputs at the next row")
    p.add_argument("--torques", choices=RATES_TORQUE_SOURCES, default=None,
                   help="rates: torques from the logged rotor speeds, the PWMs, or rotor speeds where good [auto]")
    p.add_argument("--vehicle", default=None, metavar="V.json",
                   help="rates: vehicle description (e.g. a run's vehicle/vehicle.json); what it lacks is identified "
                        "on the DATA logs [the nominal Crazyflie 2.1's frame, identified on the logs]")
    p.add_argument("--torque-delay", type=real(0.0, 1.0, unit="s"), default=None, metavar="SECONDS",
                   help="rates: delay of the gyro behind the torques, 0..1 s [identified on the DATA logs]")
    p.add_argument("--body-velocity", action="store_true",
                   help="rates: add the body velocity u, v, w (from logged velocity and attitude) to the regressors")
    p.add_argument("--block-shape", action="store_true",
                   help="rates with --refine: add the gyro block's shape (p_b0.., from a gyro logged faster than "
                        "100 Hz) for the first step of a prediction; such a model is not verified itself")
    p.add_argument("--refine", action="store_true",
                   help="rates: constrain the modes physically and refine them for 50-step prediction")
    p.add_argument("--observer", type=integer(0, MAX_OBSERVER_ROWS), default=None, metavar="ROWS",
                   help=f"rates with --refine: disturbance observer window, 0 for none, at most {MAX_OBSERVER_ROWS} "
                        f"[{DEFAULT_OBSERVER_ROWS}]")
    p.add_argument("--seed", type=seed, default=0, help="random seed [0]")
    p.add_argument("-o", "--out", dest="model_out", type=file_path, default=None, help="write the model JSON here")
    p.add_argument("--json", action="store_true", help="print one JSON document on stdout")
    p.add_argument("--plot", type=image_path, default=None, metavar="FILE.png", help="plot the regions and the fit")
    add_read_options(p)
    p.set_defaults(func=run)


def _rate_vehicle(args: argparse.Namespace, logs: list):
    """The vehicle of the rates preset (:func:`quadid.pipeline.rates.rate_vehicle`) on the training logs."""
    from ident.vehicle.description import VehicleDescription, load_vehicle
    from ident.vehicle.sim import CF21_NOMINAL
    from quadid.pipeline.rates import rate_vehicle

    description = load_vehicle(args.vehicle) if args.vehicle else VehicleDescription.from_nominal(CF21_NOMINAL)
    return rate_vehicle(logs, description, CF21_NOMINAL, torque_delay_s=args.torque_delay, torque_source=args.torques)


def _is_table(path: str) -> bool:
    return Path(path).suffix.lower() in (".csv", ".parquet", ".pq")


def _read_table(path: str) -> pd.DataFrame:
    """A plain numeric table; bad rows of a CSV are dropped as the log readers drop them."""
    from ident.logs.readers.csvtable import read_csv_table
    from ident.logs.readers.table import parquet_frame

    if Path(path).suffix.lower() == ".csv":
        return read_csv_table(path).frame
    return parquet_frame(path, [])


def _rates_design(logs: list, args: argparse.Namespace, vehicle) -> _Design:
    """The rates preset's rows of flight logs, with ``vehicle``'s torque path."""
    from ident.errors import FitError
    from ident.pwa.block_shape import block_shape_names
    from ident.pwa.rates import (BODY_VELOCITY, RATE_DT, RATE_OUTPUTS, RATE_REGRESSORS, block_shape_count, rate_data,
                                 rate_design)
    from ident.pwa.translation import TRANSLATION_COLUMNS

    if args.static:
        raise FitError("--static applies to tables given with --regressors, not to --preset rates")
    dt = args.dt or RATE_DT
    data = rate_data(logs, vehicle.description, dt=dt, torque_source=args.torques, torque_delay=vehicle.torque_delay)
    regs = (*RATE_REGRESSORS, *(BODY_VELOCITY if args.body_velocity else ()))
    if args.block_shape:
        count = min(block_shape_count(log, dt) for log in logs)
        if not count:
            raise FitError(f"{', '.join(map(str, data.sources))}: --block-shape needs every gyro logged at the torque "
                           f"inputs' rate, faster than 1 / {dt:g} s")
        regs = (*regs, *block_shape_names(count))
    missing = [r for r in regs if r not in data.frame.columns]
    if missing:
        raise FitError(f"{', '.join(map(str, data.sources))}: no {', '.join(missing)} (velocity and attitude are not "
                       "logged)")
    extra = TRANSLATION_COLUMNS if args.body_velocity else ()
    X, Y, seg = rate_design(data, (*regs, *extra, "segment"))  # the frame's segment: its log
    n = len(regs)
    return _Design(X[:, :n], Y, seg, regs, RATE_OUTPUTS, dt, X[:, -1].astype(int), data.sources,
                   tuple(float(log.find("gyro_x").rate_hz) for log in logs), X[:, n:-1] if extra else None)


def _design(paths: list[str], args: argparse.Namespace) -> _Design:
    """The rows of the DATA files (``--regressors``)."""
    import pandas as pd

    from ident.errors import FitError
    from ident.pwa.model import parse_regressor_name
    from ident.pwa.rates import RATE_DT, lagged_design

    if not args.output:
        raise FitError("--output is required with --regressors")
    apply_mode(args, (), _RATES_ONLY, "without --preset rates")
    dt = args.dt or (1.0 if all(_is_table(p) for p in paths) else RATE_DT)
    frames = []
    for i, path in enumerate(paths):
        if _is_table(path):
            frame = _read_table(path)
        else:
            cols = sorted({parse_regressor_name(r)[0] for r in args.regressors} | set(args.output))
            frame = read_with_options(path, args).to_frame(rate_hz=1.0 / dt, columns=cols).reset_index(drop=True)
        frame = frame.copy()
        frame["__segment"] = i
        frames.append(frame)
    table = pd.concat(frames, ignore_index=True)
    X, Y, seg = lagged_design(table, args.regressors, args.output, table["__segment"].to_numpy(),
                              output_lead=0 if args.static else 1)
    return _Design(X, Y, seg, tuple(args.regressors), tuple(args.output), dt)


def fit_document(fit: PWAFit, model=None) -> dict:
    """The ``--json`` document of a fit (of ``model`` when given, e.g. the refined one)."""
    import numpy as np

    model = model or fit.model
    modes = []
    for i, m in enumerate(model.modes):
        entry = m.to_dict()
        entry["parameter_group"] = model.parameter_groups[i]
        modes.append(entry)
    train = fit.train_fit_pct
    val = fit.validation_fit_pct
    return {
        "modes": modes,
        "train_fit_pct": float(np.mean(train)),
        "validation_fit_pct": None if val is None else float(np.mean(val)),
        "train_fit_pct_per_output": dict(zip(model.outputs, np.asarray(train).tolist())),
        "validation_fit_pct_per_output": None if val is None else dict(zip(model.outputs, np.asarray(val).tolist())),
        "fit_time_s": fit.fit_time_s,
        "n_modes": model.n_modes,
        "n_parameter_sets": len(set(model.parameter_groups)),
        "criterion": {str(k): v for k, v in fit.criterion.items()},
        "regressors": list(model.regressors),
        "outputs": list(model.outputs),
        "dt": model.dt,
        "domain": {"lo": model.domain_lo.tolist(), "hi": model.domain_hi.tolist()},
    }


def _rates_prediction(args: argparse.Namespace, fit: PWAFit, data: _Design, held: _Design,
                      vehicle) -> tuple[Any, dict[str, Any]]:
    """The rates preset's model (refined with ``--refine``) and its ``prediction`` and ``mode_physics`` blocks.

    ``prediction`` gives the errors on ``held`` of all flights together, of each flight alone
    (``per_flight``) and against the targets (``targets``, as ``quadid run`` gives them). With
    ``--refine`` the one-step FIT entries are the refined model's.
    """
    import numpy as np

    from ident.metrics import fit_percent, horizon_table
    from ident.pwa.baselines import ConstantRates
    from ident.pwa.block_shape import add_block_shape, shape_columns, unshaped_columns
    from ident.pwa.observer import OBSERVER_WINDOW
    from ident.pwa.refine import PhysicalBounds, mode_physics, refine_modes
    from quadid.pipeline.rates import (TARGET_RATIOS, RateDesign, baseline_errors, flight_ratios, target_block,
                                       velocity_predictor)

    X, Y, seg, regressors, outputs, dt = data.X, data.Y, data.segment, data.regressors, data.outputs, data.dt
    Xh, Yh, segh = held.X, held.Y, held.segment
    shape, plain = shape_columns(regressors), unshaped_columns(regressors)
    model, Xm, simulator = fit.model, Xh[:, plain], fit.model
    if args.refine:
        start = (add_block_shape(model, [regressors[i] for i in shape], X[:, shape].min(axis=0),
                                 X[:, shape].max(axis=0)) if shape else model)
        order = plain + shape  # the refined model's: add_block_shape puts the shape after the others
        refined = refine_modes(start, X[:, order], Y, seg, bounds=PhysicalBounds(vehicle.J),
                               observer_window=args.observer or None, validation=(Xh[:, order], Yh, segh))
        model, Xm, simulator = refined.model, refined.X_val, refined.predictor
    def design(d: _Design) -> RateDesign:
        return RateDesign(d.X, d.Y, d.segment, np.full(len(d.X), np.nan), d.sources, tuple(regressors),
                          gyro_rate_hz=d.gyro_rate_hz, flight=d.flight, translation=d.translation)

    rows, train = design(held), design(data)
    table = baseline_errors(train, rows, vehicle.params, args.observer or OBSERVER_WINDOW, dt)
    predictor, X_predictor, velocity = velocity_predictor(simulator, Xm, train, rows, vehicle.params.m, dt)
    models = {"constant": ConstantRates(predictor.regressors), "pwa": predictor}
    ours = horizon_table(models, X_predictor, Yh, baseline="constant", segments=segh, stride=1)
    targets = {**TARGET_RATIOS, 1: rows.one_step_target}
    per_flight = flight_ratios(models, "pwa", X_predictor, rows, targets, whole=ours)
    doc = {"prediction": {"on": "validation" if args.validate else "training", "horizons": [1, 10, 50],
                          "models": {**table, "pwa": ours["pwa"]},
                          "targets": target_block(ours["pwa"]["ratio_to_constant"], targets, per_flight),
                          "per_flight": per_flight, "body_velocity": velocity},
           "mode_physics": mode_physics(model, vehicle.J), "refined": bool(args.refine),
           "vehicle": {"name": vehicle.description.name, "reference_J": list(vehicle.J),
                       "reference_J_from": vehicle.J_from, "torque_delay_s": vehicle.torque_delay,
                       "torque_delay_from": vehicle.torque_delay_from}}
    if args.refine:
        train_fit = fit_percent(Y, model.predict(refined.X))
        doc["train_fit_pct"] = float(np.mean(train_fit))
        doc["train_fit_pct_per_output"] = dict(zip(outputs, train_fit.tolist()))
        if args.validate:
            val_fit = fit_percent(Yh, model.predict(Xm))
            doc["validation_fit_pct"] = float(np.mean(val_fit))
            doc["validation_fit_pct_per_output"] = dict(zip(outputs, val_fit.tolist()))
    return model, doc


def run(args: argparse.Namespace) -> int:
    """Fit, save, report."""
    from ident.errors import FitError
    from ident.modelio import make_provenance, save_model
    from ident.pwa.block_shape import unshaped_columns
    from ident.pwa.fit import identify_pwa
    from ident.pwa.plot import plot_pwa_fit

    args.regressors = comma_list(args.regressors)
    args.output = comma_list(args.output)
    if args.refine and args.preset != "rates":
        raise FitError("--refine needs --preset rates")
    if args.block_shape and not args.refine:
        raise FitError("--block-shape needs --refine (the refinement fits the shape's coefficients)")
    if args.refine:
        args.observer = DEFAULT_OBSERVER_ROWS if args.observer is None else args.observer
    elif args.observer is not None:
        raise FitError("--observer applies with --refine only")
    vehicle = None
    if args.preset == "rates":
        apply_mode(args, _RATES_ONLY, (), "")
        logs = [read_with_options(p, args) for p in args.data]
        vehicle = _rate_vehicle(args, logs)
        data = _rates_design(logs, args, vehicle)
        held = _rates_design([read_with_options(p, args) for p in args.validate], args, vehicle) if args.validate \
            else None
        if held and held.regressors != data.regressors:
            raise FitError(f"the validation logs give the regressors {', '.join(held.regressors)}, the training logs "
                           f"{', '.join(data.regressors)} (their gyros are logged at other rates)")
    else:
        data = _design(args.data, args)
        held = _design(args.validate, args) if args.validate else None
    X, Y, seg, regressors, outputs, dt = data.X, data.Y, data.segment, data.regressors, data.outputs, data.dt
    # the regions and the clustering never see the rates preset's block shape
    plain = unshaped_columns(regressors) if args.preset == "rates" else list(range(len(regressors)))
    Xv, Yv = (held.X[:, plain], held.Y) if held else (None, None)
    fit = identify_pwa(
        X[:, plain], Y, n_modes=args.modes, regressors=tuple(regressors[i] for i in plain), outputs=outputs, dt=dt,
        local_size=args.local_size, max_modes=args.max_modes, X_val=Xv, Y_val=Yv, random_state=args.seed,
    )
    model, extra = fit.model, {}
    if args.preset == "rates":
        model, extra = _rates_prediction(args, fit, data, held or data, vehicle)
    doc = {**fit_document(fit, model), **extra}
    doc["static"] = args.static
    if args.model_out:
        options = {"preset": args.preset, "regressors": list(model.regressors), "outputs": list(outputs),
                   "static": args.static,
                   "vehicle": vehicle.description.name if vehicle else None,
                   "torque_delay_s": vehicle.torque_delay if vehicle else None,
                   "torques": args.torques if args.preset == "rates" else None, "refine": args.refine,
                   "block_shape": args.block_shape,
                   "observer": args.observer if args.refine else None,
                   "modes": args.modes, "local_size": args.local_size, "seed": args.seed}
        inputs = list(args.data) + list(args.validate or [])
        saved = save_model(model, args.model_out, provenance=make_provenance(inputs, options))
        doc["model_file"] = str(saved)
    if args.plot:
        plot_pwa_fit(fit, X[:, plain], Y, args.plot)
        doc["plot_file"] = args.plot
    if args.json:
        emit_json(doc)
    else:
        val = "" if doc["validation_fit_pct"] is None else f", validation FIT {doc['validation_fit_pct']:.1f} %"
        ratios = ""
        if "prediction" in doc:
            r = doc["prediction"]["models"]["pwa"]["ratio_to_constant"]
            ratios = (f", {doc['prediction']['on']} error / constant at 1, 10, 50 steps: "
                      + ", ".join(f"{x:.3g}" for x in r))
            flights = doc["prediction"]["per_flight"]
            if len(flights) > 1:
                ratios += " (" + "; ".join(f"{Path(name).name} " + ", ".join(f"{x:.3g}" for x in e["ratio_to_constant"])
                                           for name, e in flights.items()) + ")"
        print(f"{model.n_modes} modes ({doc['n_parameter_sets']} parameter sets), "
              f"train FIT {doc['train_fit_pct']:.1f} %{val}{ratios}, {fit.fit_time_s:.2f} s"
              + (f" -> {doc['model_file']}" if args.model_out else ""))
    return 0
