"""``quadid run``: flight logs -> rotor map -> vehicle -> PWA rate model -> conformance -> verdicts -> report.

Steps (each a folder of the run directory, see :mod:`quadid.pipeline.store`):

``rotor``
    The base rotor map: fitted on thrust-stand tables when given (with their
    thrust coefficient when they have rotor speeds), else the vehicle
    description's, else the Crazyflie 2.1 firmware's published map (the one
    its controller inverts).
``ingest``
    Per log, in parallel (one worker per log): canonical Parquet export and the
    vehicle identification of the log (:func:`ident.vehicle.identify.identify_flight`:
    data quality, motor lags, thrust coefficient and gains, band-limited inertias).
``vehicle``
    The per-log identifications pooled: inertias with intervals, thrust
    coefficient, gains, motor lags, the data-quality findings and the reasons
    for every value not identified; the refined rotor map and the completed
    vehicle description (:mod:`quadid.pipeline.vehicle`).
``rates``
    The PWA model of the rate dynamics, with residual bounds; one-step and
    50-step prediction errors against the linear hover model on held-back flights.
``conformance``
    Every measured rate trajectory replayed through the model's reachability
    analysis; disturbance bounds grown until every sample is inside.
``verify``
    The same monitors on the paper's model, the nominal model of the logged
    vehicle, the identified vehicle with the controller as flown (the
    firmware's rate PID at 500 Hz with the gains the logs carry, else the
    firmware defaults), and the refined PWA model with the paper's gains on
    the nominal J and re-designed for the identified inertias, over the
    battery voltages the logs saw.
``report``
    ``report.html`` and its PNGs.
"""

from __future__ import annotations

import datetime as dt
import json
import math
import os
import re
import shlex
import time
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from ident.vehicle.control import design_rate, design_rate_lagged
from ident.vehicle.firmware_pid import FirmwareRateGains, logged_rate_gains, motor_model_from_maps
from ident.errors import FitError, IdentError
from ident.modelio import file_sha256, load_model, make_provenance, package_version, save_model
from ident.vehicle.description import VehicleDescription, load_vehicle
from ident.vehicle.quadrotor import QuadrotorParams
from ident.logs.flightlog import FlightLog
from ident.pwa.block_shape import shape_columns, without_block_shape
from ident.pwa.plot import plot_pwa_fit
from ident.rotor.estimate import Estimate, pool
from ident.rotor.map import published_map
from ident.rotor.fit import fit_rotor_stand, plot_rotor_fit
from ident.rotor.speed import stand_thrust_coefficient
from ident.rotor.stand import read_thrust_stand
from reach.algorithms import TaylorZonotope
from reach.conformance import check_conformance
from reach.controller import RATE_STATES
from reach.errors import ModelValidationError, ReachError, SpecificationError
from reach.plot import plot_flowpipe
from reach.solve import verify_firmware, verify_nominal, verify_pwa
from reach.spec import parse_intervals, parse_monitor

from . import rates
from .figures import plot_flight_thrust, plot_prediction_errors, plot_vehicle
from .initial_set import initial_set_for
from .logwork import LogWork, identify_log, process_log
from .report import render_report
from .store import RunStore, StepResult
from .vehicle import battery_actuator, identify_vehicle, within_command_span
from .vehicle_report import vehicle_sections

#: The base rotor map when no thrust-stand table is given.
DEFAULT_BASE_MAP = "firmware_cf21_legacy"
#: The paper's second initial set (rates in rad/s), used for every verdict.
DEFAULT_X0 = "p=0.5:0.7,q=-0.8:-0.6,r=0.7:0.9"
DEFAULT_MONITORS = ("bounded", "target:p=-0.3:0.3,q=-0.3:0.3,r=-0.3:0.3")
STEPS = ("rotor", "ingest", "vehicle", "rates", "conformance", "verify", "report")
#: Replay horizon of the conformance check [samples] (0.1 s at 100 Hz): an open-loop replay of
#: the rate dynamics integrates the disturbance bound, so longer windows leave the model's domain.
CONFORMANCE_HORIZON = 10


@dataclass(frozen=True)
class RunOptions:
    """Options of :func:`run_pipeline` (see ``quadid run --help``)."""

    logs: tuple[str, ...]
    out: Path
    thrust_stand: tuple[str, ...] = ()
    vehicle: str | None = None
    mass: float | None = None
    nominal: str = "models/crazyflie21-nominal.json"
    paper: str = "models/crazyflie1-paper.json"
    validate: tuple[str, ...] = ()
    resume: bool = False
    workers: int = field(default_factory=lambda: os.cpu_count() or 1)
    modes: str | int = "auto"
    x0: str = DEFAULT_X0
    monitors: tuple[str, ...] = DEFAULT_MONITORS
    period: float = 1.0
    seed: int = 0
    rate_options: rates.RateOptions = rates.RateOptions()


def _slug(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9]+", "-", text).strip("-").lower()


def _log_names(paths: Sequence[str]) -> list[str]:
    names = [Path(p).name for p in paths]
    return [n if names.count(n) == 1 else f"{i:02d}-{n}" for i, n in enumerate(names)]


class _Pipeline:
    """One run: options, the step store, and what the steps produced so far."""

    def __init__(self, opts: RunOptions, store: RunStore, tick: Callable[[str], None]) -> None:
        self.opts = opts
        self.store = store
        self.tick = tick
        files = (*opts.logs, *opts.validate, *opts.thrust_stand, *((opts.vehicle,) if opts.vehicle else ()))
        self.hashes = {p: file_sha256(p) for p in files}
        self.nominal: QuadrotorParams = self._quadrotor(opts.nominal)
        self.paper: QuadrotorParams = self._quadrotor(opts.paper)
        self.description = self._description()
        self.steps: list[StepResult] = []
        self.logs: dict[str, FlightLog] = {}
        #: The per-log identifications of an ingest step run in this process (``None`` when it was reused).
        self.fresh_works: list[LogWork] | None = None

    @staticmethod
    def _quadrotor(path: str) -> QuadrotorParams:
        model = load_model(path)
        if not isinstance(model, QuadrotorParams):
            raise IdentError(f"{path}: not a quadrotor model file")
        return model

    def _description(self) -> VehicleDescription:
        """The vehicle description: ``--vehicle`` (else the nominal model's frame), ``--mass`` over its mass."""
        opts = self.opts
        description = (load_vehicle(opts.vehicle) if opts.vehicle
                       else VehicleDescription.from_nominal(self.nominal))
        if opts.mass is not None:
            if not opts.mass > 0:
                raise IdentError(f"--mass must be positive, got {opts.mass}")
            description = description.with_mass(opts.mass, "given: quadid run --mass")
        elif description.mass is not None and "mass" not in description.sources:
            description = replace(description, sources={**description.sources,
                                                        "mass": f"given in {opts.vehicle}"})
        return description

    def _step(self, name: str, options: dict, inputs: dict, work: Callable[[Path], dict]) -> StepResult:
        self.tick(name)
        result = self.store.run(name, options, inputs, work)
        self.steps.append(result)
        return result

    def _provenance(self, inputs: Sequence[str], options: dict) -> dict:
        return make_provenance(input_sha256={p: self.hashes[p] for p in inputs}, options=options)

    # -- steps ------------------------------------------------------------------------------

    def rotor(self) -> StepResult:
        stand = self.opts.thrust_stand

        described = self.description.rotor_map

        def work(folder: Path) -> dict:
            if not stand:
                base = described or published_map(DEFAULT_BASE_MAP)
                source = (f"the vehicle description's ({base.source})" if described
                          else f"published: {DEFAULT_BASE_MAP}")
                save_model(base, folder / "rotor-base.json", self._provenance([], {"base": source}))
                return {"source": source, "model": "rotor-base.json", "plot": None, "family": base.family,
                        "stand_thrust_coefficient": None}
            tables = [read_thrust_stand(p) for p in stand]
            self._check_unchanged({t.path: t.sha256 for t in tables})
            fit = fit_rotor_stand(tables)
            save_model(fit.map, folder / "rotor-base.json", self._provenance(stand, {"family": "auto"}))
            plot_rotor_fit(fit, tables, str(folder / "rotor-fit.png"))
            res = fit.map.residual
            with_speeds = [stand_thrust_coefficient(t) for t in tables if t.omega is not None]
            kf = pool(with_speeds) if with_speeds else None
            return {"source": "thrust stand", "model": "rotor-base.json", "plot": "rotor-fit.png",
                    "family": fit.map.family, "train_rmse_g": res.train_rms_g,
                    "validation_rmse_g": res.validation_rms_g, "validation_max_g": res.validation_max_g,
                    "families": [s.to_dict() for s in fit.scores],
                    "stand_thrust_coefficient": None if kf is None else kf.to_dict()}

        options = {"described": None if described is None else described.to_dict()}
        return self._step("rotor", options, {"stand": [self.hashes[p] for p in stand]}, work)

    @staticmethod
    def _stand_kf(base_step: StepResult) -> Estimate | None:
        stand = base_step.result.get("stand_thrust_coefficient")
        return None if stand is None else Estimate(stand["value"], stand["std"], stand["unit"],
                                                   stand.get("systematic", 0.0))

    def ingest(self, base_step: StepResult) -> StepResult:
        base = load_model(base_step.folder / "rotor-base.json")
        paths = list(dict.fromkeys((*self.opts.logs, *self.opts.validate)))
        names = _log_names(paths)
        stand_kf = self._stand_kf(base_step)

        def work(folder: Path) -> dict:
            jobs = [(p, str(folder / n), base, self.description, self.nominal, stand_kf)
                    for p, n in zip(paths, names)]
            workers = max(1, min(self.opts.workers, len(jobs)))
            if workers == 1:
                done = [process_log(*job) for job in jobs]
            else:
                with ProcessPoolExecutor(max_workers=workers) as pool:
                    done = list(pool.map(process_log, *zip(*jobs)))
            self._check_unchanged({w.path: w.summary["sha256"] for w in done})
            self.fresh_works = done
            return {"workers": workers, "logs": [w.to_dict() for w in done]}

        # what is ingested does not depend on the order of the logs (the rates step does: it holds one back)
        inputs = {"logs": sorted([p, n, self.hashes[p]] for p, n in zip(paths, names)), "base": base_step.key}
        options = {"nominal": self.nominal.to_dict(), "vehicle": self.description.to_dict()}
        step = self._step("ingest", options, inputs, work)
        try:
            entries = {e["path"]: e["parquet"] for e in step.result["logs"]}
        except (KeyError, TypeError) as exc:
            raise IdentError(f"{step.folder / 'step.json'}: not a valid ingest record ({exc!r}); "
                             "run without --resume") from None
        # every later step reads the canonical export, so no log file is parsed twice
        self.logs = {path: FlightLog.from_parquet(step.folder / parquet) for path, parquet in entries.items()}
        return step

    def _works(self, base_step: StepResult, ingest_step: StepResult) -> list[LogWork]:
        """The per-log identifications: the ones the ingest step just made, else made again from its exports.

        Step state is JSON only (nothing is unpickled from a run folder), so a
        reused ingest step gives its logs, not its identification objects; they
        are needed only when the vehicle step runs, and are then recomputed
        from the Parquet exports, which hold exactly what the reader read.
        """
        if self.fresh_works is not None:
            return self.fresh_works
        base = load_model(base_step.folder / "rotor-base.json")
        stand_kf = self._stand_kf(base_step)
        return [identify_log(self.logs[e["path"]], e["path"], e["parquet"], base, self.description, self.nominal,
                             stand_kf) for e in ingest_step.result["logs"]]

    def _check_unchanged(self, read: dict[str, str]) -> None:
        """Refuse files whose bytes, as a reader hashed them, differ from those hashed when the run started."""
        for path, sha in read.items():
            if sha != self.hashes[path]:
                raise IdentError(f"{path} changed during the run (sha256 {self.hashes[path][:12]} when it started, "
                                 f"{sha[:12]} when read); run again on the finished file")

    def vehicle(self, base_step: StepResult, ingest_step: StepResult) -> StepResult:
        base = load_model(base_step.folder / "rotor-base.json")

        def work(folder: Path) -> dict:
            works = self._works(base_step, ingest_step)
            idents = [w.identification for w in works if w.identification is not None]
            if not idents:
                raise FitError("no log supports a vehicle identification: "
                               + "; ".join(f"{w.path}: {w.identification_error}" for w in works))
            vehicle = identify_vehicle(idents, self.nominal, self.description, base)
            prov = self._provenance([w.path for w in works] + ([self.opts.vehicle] if self.opts.vehicle else []),
                                    {"step": "vehicle"})
            save_model(vehicle.params, folder / "quadrotor-identified.json", prov)
            save_model(vehicle.rotor, folder / "rotor-refined.json", prov)
            save_model(vehicle.description, folder / "vehicle.json", prov)
            plot_vehicle([i.to_dict() for i in idents], self.nominal.J, folder / "inertia-bands.png")
            doc = vehicle.to_dict(self.nominal)
            plot_flight_thrust(list(self.logs.values()), vehicle.rotor, doc["mass_kg"], folder / "flight-thrust.png")
            delay, delay_from = rates.torque_delay(idents)
            return {**doc, "model": "quadrotor-identified.json", "torque_delay_s": delay,
                    "torque_delay_from": delay_from,
                    "rotor_model": "rotor-refined.json", "bands_plot": "inertia-bands.png",
                    "thrust_plot": "flight-thrust.png",
                    "logs_not_identifiable": [{"path": w.path, "reason": w.identification_error}
                                              for w in works if w.identification is None]}

        options = {"nominal": self.nominal.to_dict(), "vehicle": self.description.to_dict()}
        return self._step("vehicle", options, {"ingest": ingest_step.key, "base": base_step.key}, work)

    def _split(self) -> tuple[list[str], list[str]]:
        logs = list(self.opts.logs)
        if self.opts.validate:
            return logs, list(self.opts.validate)
        return (logs[:-1], logs[-1:]) if len(logs) > 1 else (logs, [])

    def rate_model(self, ingest_step: StepResult, vehicle_step: StepResult) -> tuple[StepResult, dict]:
        params = self._quadrotor(str(vehicle_step.folder / "quadrotor-identified.json"))
        vehicle = load_vehicle(str(vehicle_step.folder / "vehicle.json"))
        delay, delay_from = _results(vehicle_step, "torque_delay_s", "torque_delay_from")
        train_paths, val_paths = self._split()
        train_logs, val_logs = [self.logs[p] for p in train_paths], [self.logs[p] for p in val_paths]
        regressors = rates.regressors_for(train_logs + val_logs)
        J, J_from = rates.reference_inertia(params, self.nominal)

        skipped: list[dict[str, str]] = []

        def stack(logs: Sequence, offset: int) -> rates.RateDesign | None:
            designs = []
            for log in logs:
                try:
                    d = rates.design([log], vehicle, offset, regressors, torque_delay=delay)
                except FitError as exc:
                    skipped.append({"path": log.meta.source, "reason": str(exc)})
                    continue
                designs.append(d)
                offset = int(d.segment.max()) + 1
            return rates.RateDesign.stack(designs) if designs else None

        train = stack(train_logs, 0)
        val = stack(val_logs, 0 if train is None else int(train.segment.max()) + 1)
        options = self.opts.rate_options

        def work(folder: Path) -> dict:
            if train is None:
                raise FitError("no training log has airborne rate data: " + json.dumps(skipped))
            fit = rates.fit_rates(train, val, J, modes=self.opts.modes, options=options, seed=self.opts.seed,
                                  mass=params.m)
            model = fit.model
            save_model(model, folder / "pwa-rates.json",
                       self._provenance(train_paths + val_paths,
                                        {"regressors": list(model.regressors), "vehicle": vehicle.name,
                                         "torque_delay_s": delay,
                                         "modes": self.opts.modes, "seed": self.opts.seed,
                                         "refinement": options.to_dict(), "reference_J": list(J)}))
            held, X_held = (val, fit.refined.X_val) if val is not None else (train, fit.refined.X)
            errors = rates.prediction_errors(fit, train, held, X_held, params)
            plot_pwa_fit(fit.clustering, train.unshaped.X, train.Y, folder / "pwa-fit.png")
            plot_prediction_errors(errors, folder / "prediction-errors.png")
            logs_used = [d for d in (train, val) if d is not None]
            sources = {src: {"torques": ts, "note": note} for d in logs_used
                       for src, ts, note in zip(d.sources, d.torque_sources, d.notes)}
            vrange = list(rates.RateDesign.stack(logs_used).vbat_range)
            return {
                "model": "pwa-rates.json", "plot": "pwa-fit.png", "errors_plot": "prediction-errors.png",
                "modes": model.n_modes, "parameter_sets": len(set(model.parameter_groups)),
                "mode_selection": fit.selection, "errors_on": "validation" if val is not None else "training",
                "errors": errors, "regressors": list(model.regressors), "outputs": list(model.outputs),
                "mode_physics": rates.physics_summary(fit), "reference_J": list(J), "reference_J_from": J_from,
                "refinement": {**options.to_dict(), "cost_before": fit.refined.cost_before,
                               "cost_after": fit.refined.cost_after},
                "train_logs": train_paths, "validation_logs": val_paths, "skipped": skipped, "inputs": sources,
                "torque_delay_s": delay, "torque_delay_from": delay_from,
                "torque_shift_s": float(np.median(train.torque_shifts)),
                "residual_bound": [m.residual_bound.tolist() for m in model.modes], "vbat_range": vrange,
                "block_shape": [model.regressors[i] for i in shape_columns(model.regressors)],
            }

        step = self._step("rates", {"modes": self.opts.modes, "seed": self.opts.seed, "options": options.to_dict(),
                                    "nominal": self.nominal.to_dict(), "torque_delay_s": delay},
                          {"vehicle": vehicle_step.key, "ingest": ingest_step.key,
                           "train": [self.hashes[p] for p in train_paths],
                           "validation": [self.hashes[p] for p in val_paths]},
                          work)
        return step, {"train": train, "validation": val}

    def conformance(self, rates_step: StepResult, data: dict) -> StepResult:
        # what the verification runs: the model after a rollout's first step, without the gyro block's shape
        model = without_block_shape(load_model(rates_step.folder / "pwa-rates.json"))
        window = rates_step.result["mode_selection"]["observer_window"]
        parts = {k: d for k, d in data.items() if d is not None}

        def work(folder: Path) -> dict:
            doc: dict[str, Any] = {}
            if "validation" in parts and "train" in parts:
                held, held_out = rates.held_back_conformance(model, parts["train"], parts["validation"], window,
                                                             CONFORMANCE_HORIZON)
                doc["held_back"] = {**held.to_dict(), "observer_start_rows": held_out,
                                    "logs": list(dict.fromkeys(parts["validation"].sources))}
            replayed = [rates.conformance_rows(model, d, window) for d in parts.values()]
            X, Y, segment = (np.concatenate([r[i] for r in replayed]) for i in range(3))
            result = check_conformance(model, X, Y, segment, horizon=CONFORMANCE_HORIZON)
            doc["observer_start_rows"] = sum(r[3] for r in replayed)
            rows = rates.RateDesign.stack(list(parts.values()))
            save_model(result.model, folder / "pwa-refined.json",
                       self._provenance(list(self.opts.logs) + list(self.opts.validate),
                                        {"step": "conformance", "horizon": CONFORMANCE_HORIZON}))
            return {**result.to_dict(), **doc, "model": "pwa-refined.json", "vbat_range": list(rows.vbat_range),
                    "model_note": "the rates step's model without its gyro block shape (the first step's only: "
                                  "ident.pwa.block_shape), as every step after a rollout's first"
                    if shape_columns(rates_step.result["regressors"]) else "the rates step's model"}

        return self._step("conformance", {"horizon": CONFORMANCE_HORIZON},
                          {"rates": rates_step.key}, work)

    def verify(self, vehicle_step: StepResult, rates_step: StepResult, conf_step: StepResult) -> StepResult:
        identified = self._quadrotor(str(vehicle_step.folder / "quadrotor-identified.json"))
        refined = load_model(conf_step.folder / "pwa-refined.json")
        vbat = tuple(conf_step.result["vbat_range"])
        lag = vehicle_step.result["actuator_time_constant_s"]
        # the refined model's torques lag its rates' instants by the rates step's shift: the loop delays them alike
        (shift,) = _results(rates_step, "torque_shift_s")
        actuator = replace(battery_actuator(load_model(vehicle_step.folder / "rotor-refined.json"),
                                            published_map(DEFAULT_BASE_MAP), identified, vbat, lag), delay=shift)
        flown = design_rate(self.nominal.J)
        redesigned = design_rate_lagged(identified.J, lag)
        firmware = logged_rate_gains(self.logs.values())
        gains_note = ("logged parameters" if firmware is not None
                      else "firmware defaults: the logs carry no pid_rate parameters")
        firmware = firmware or FirmwareRateGains()
        motors = motor_model_from_maps(load_model(vehicle_step.folder / "rotor-refined.json"),
                                       published_map(DEFAULT_BASE_MAP), vbat, lag)
        opts = self.opts
        # both refined loops start from one set, inside the domain in their rates and in the torques they command
        x0_pwa = initial_set_for(refined, opts.x0, commands=[(actuator.gain @ np.diag(-np.asarray(g.K_f)), actuator.offset)
                                                              for g in (flown, redesigned)])
        loops: list[tuple[str, str, Callable[[str], Any], tuple[float, float] | None, str]] = [
            (f"paper model ({self.paper.name})", "paper gains (pole placement on its J)",
             lambda mon: verify_nominal(self.paper, "mc1", opts.x0, mon, opts.period), None, opts.x0),
            (f"nominal model ({self.nominal.name})", "gains placed on the nominal J",
             lambda mon: verify_nominal(self.nominal, "mc1", opts.x0, mon, opts.period), None, opts.x0),
            ("identified vehicle (rigid body)", f"as flown: firmware rate PID at 500 Hz ({gains_note})",
             lambda mon: verify_firmware(identified, firmware, "mc1", opts.x0, mon, opts.period, motors=motors),
             vbat, opts.x0),
            ("refined PWA model (identified)", "paper gains placed on the nominal J",
             lambda mon: within_command_span(verify_pwa(refined, flown, x0_pwa.x0, mon, opts.period,
                                                        actuator=actuator, controller_name="nominal J"),
                                             flown, identified), vbat, x0_pwa.x0),
            ("refined PWA model (identified)", "re-designed: poles placed on the identified J and lag",
             lambda mon: within_command_span(verify_pwa(refined, redesigned, x0_pwa.x0, mon, opts.period,
                                                        actuator=actuator, controller_name="identified J"),
                                             redesigned, identified), vbat, x0_pwa.x0),
        ]

        def work(folder: Path) -> dict:
            verdicts = []
            for model_name, controller, analyse, vrange, x0 in loops:
                for monitor in opts.monitors:
                    slug = f"{len(verdicts):02d}-" + _slug(f"{model_name}-{controller}-{monitor}")[:60]
                    start = time.perf_counter()
                    entry = {"model": model_name, "controller": controller, "monitor": monitor, "x0": x0,
                             "vbat_range": list(vrange) if vrange else None}
                    try:
                        verdict = analyse(monitor)
                    except (SpecificationError, ModelValidationError):
                        raise                    # bad options or a bad model: an error, never a verdict
                    except ReachError as exc:
                        entry.update({"verdict": "unknown", "reason": f"analysis stopped: {exc}",
                                      "time_s": time.perf_counter() - start, "symbolic_states": 0,
                                      "bounds": {}, "flowpipe": None, "plot": None})
                        verdicts.append(entry)
                        continue
                    verdict.flowpipe.write_csv(folder / f"{slug}.csv")
                    plot_flowpipe(verdict.flowpipe, folder / f"{slug}.png",
                                  title=f"{model_name}, {controller}, {monitor}: {verdict.verdict}")
                    doc = verdict.to_dict()
                    entry.update({k: doc[k] for k in ("verdict", "reason", "time_s", "symbolic_states",
                                                      "fixpoint_index", "bounds", "bounds_last_period",
                                                      "witness")})
                    entry["controller_spec"] = doc["controller"]
                    entry.update({"flowpipe": f"{slug}.csv", "plot": f"{slug}.png"})
                    verdicts.append(entry)
            (folder / "verdicts.json").write_text(json.dumps(verdicts, indent=2, default=str) + "\n")
            (folder / "actuator.json").write_text(json.dumps(actuator.to_dict(), indent=2) + "\n")
            (folder / "firmware-gains.json").write_text(json.dumps(firmware.to_dict(), indent=2) + "\n")
            (folder / "motors.json").write_text(json.dumps(motors.to_dict(), indent=2) + "\n")
            (folder / "commands.txt").write_text(verify_commands(opts.nominal, opts.x0, x0_pwa.x0, opts.period))
            return {"verdicts": verdicts, "x0": opts.x0, "x0_refined": x0_pwa.to_dict(), "period": opts.period,
                    "as_flown": {"controller": "firmware-pid", "gains": firmware.to_dict(), "gains_source": gains_note,
                                 "model": "identified vehicle (rigid body): identified J, refined rotor map, lag",
                                 "motors": motors.to_dict(),
                                 "why_not_pwa": "the firmware's rate PID runs at 500 Hz; the PWA model samples "
                                                f"at {1 / refined.dt:g} Hz and says nothing between its samples"},
                    "gains_flown": {"K_I": flown.K_I.tolist(), "K_f": flown.K_f.tolist()},
                    "gains_redesigned": {"K_I": redesigned.K_I.tolist(), "K_f": redesigned.K_f.tolist(),
                                         "poles": [[p.real, p.imag] for p in redesigned.poles]},
                    "actuator": actuator.to_dict(), "vbat_range": list(vbat)}

        options = {"x0": opts.x0, "monitors": list(opts.monitors), "period": opts.period,
                   "nominal": self.nominal.to_dict(), "paper": self.paper.to_dict(),
                   "nominal_path": str(Path(opts.nominal).resolve())}     # commands.txt names it
        return self._step("verify", options, {"vehicle": vehicle_step.key, "conformance": conf_step.key}, work)


def _results(step: StepResult, *keys: str) -> tuple[Any, ...]:
    """``step.result[key]`` for each key; a step of an earlier version without one is an error naming it."""
    try:
        return tuple(step.result[k] for k in keys)
    except KeyError as exc:
        raise IdentError(f"{step.folder / 'step.json'}: no {exc} (a {step.name} step of an earlier version); "
                         "run without --resume") from None


def verify_commands(nominal: str, x0: str, x0_refined: str, period: float) -> str:
    """``verify/commands.txt``: the identified and refined verdicts re-run from the saved files alone.

    ``x0`` is the initial set of the identified vehicle's verdict, ``x0_refined``
    the one of the refined model's (inside its domain, :mod:`.initial_set`).

    A bash script: it changes to the run folder it lies in, so the run folder
    may be moved, and every word is quoted (:func:`shlex.join`), so no path or
    option can break a command or run one of its own.
    """
    period_opt = ["--period", repr(float(period))]
    refined = ["--actuator", "verify/actuator.json", "--x0", x0_refined, *period_opt]
    model = "conformance/pwa-refined.json"
    lines = [["quadid", "verify", "vehicle/quadrotor-identified.json", "--rate-controller", "firmware-pid",
              "--gains", "verify/firmware-gains.json", "--motors", "verify/motors.json", "--x0", x0, *period_opt],
             ["quadid", "verify", model, "--controller", str(Path(nominal).resolve()), *refined],
             ["quadid", "verify", model, "--controller", "vehicle/quadrotor-identified.json", "--lag-aware", *refined]]
    return ("# re-run the identified and refined verdicts from the saved models alone: bash verify/commands.txt "
            "(add --monitor ... --json)\n"
            'cd "$(dirname "$0")/.." || exit 1\n'
            + "".join(shlex.join(line) + "\n" for line in lines))


def check_options(opts: RunOptions) -> None:
    """Refuse options the verify step would refuse, before any step runs.

    Raises
    ------
    SpecificationError
        On a malformed ``x0`` or monitor, a variable that is no state of the
        rate loops, or a period that is not a multiple of the analyses' steps.
    IdentError
        On no logs, or a non-positive number of workers.
    """
    if not opts.logs:
        raise IdentError("no flight logs given")
    if opts.workers < 1:
        raise IdentError(f"workers must be >= 1, got {opts.workers}")
    states = set(RATE_STATES)
    unknown = set(parse_intervals(opts.x0, "--x0")) - states
    for text in opts.monitors:
        monitor = parse_monitor(text, opts.period)
        unknown |= set(getattr(monitor, "target", {})) - states
    if unknown:
        raise SpecificationError(f"unknown variable(s) {sorted(unknown)}; the states are {', '.join(RATE_STATES)}")
    for what, step in (("the nominal analysis' step", TaylorZonotope().step), ("the rate model's dt", rates.RATE_DT)):
        n = round(opts.period / step)
        if n < 1 or not math.isclose(n * step, opts.period, rel_tol=1e-9):
            raise SpecificationError(f"--period {opts.period:g} s is not a multiple of {what} ({step:g} s)")


def run_pipeline(opts: RunOptions, tick: Callable[[str], None] = lambda name: None) -> dict[str, Any]:
    """Run every step (reusing finished ones with ``opts.resume``) and write ``run.json`` and the report.

    Parameters
    ----------
    opts
        What to run on and how.
    tick
        Called with each step's name as it starts (progress display).

    Returns
    -------
    dict
        The run document (also written to ``<out>/run.json``).
    """
    check_options(opts)
    with RunStore(opts.out, resume=opts.resume) as store:
        return _run(_Pipeline(opts, store, tick), tick)


def _run(pipe: _Pipeline, tick: Callable[[str], None]) -> dict[str, Any]:
    """Every step, run.json and the report, while the run folder is locked."""
    opts = pipe.opts
    for stale in ("run.json", "report.html"):      # a run cut short leaves no document of an earlier one
        (opts.out / stale).unlink(missing_ok=True)
    started = dt.datetime.now(dt.timezone.utc).isoformat(timespec="seconds")
    t0 = time.perf_counter()
    base = pipe.rotor()
    ingest = pipe.ingest(base)
    vehicle = pipe.vehicle(base, ingest)
    rates_step, data = pipe.rate_model(ingest, vehicle)
    conf = pipe.conformance(rates_step, data)
    verify = pipe.verify(vehicle, rates_step, conf)
    tick("report")
    doc = {
        "run": {"id": opts.out.name, "out": str(opts.out), "started_utc": started,
                "package_version": package_version(), "nominal": opts.nominal, "paper": opts.paper,
                "inputs": [{"path": p, "sha256": h} for p, h in pipe.hashes.items()],
                "options": {"modes": opts.modes, "x0": opts.x0, "monitors": list(opts.monitors),
                            "period": opts.period, "seed": opts.seed, "workers": opts.workers}},
        "steps": [{"name": s.name, "folder": s.folder.name, "seconds": s.seconds, "reused": s.reused}
                  for s in pipe.steps],
        "rotor": base.result,
        "logs": ingest.result["logs"],
        "vehicle": vehicle.result,
        "rates": rates_step.result,
        "conformance": conf.result,
        "verify": verify.result,
    }
    doc["run"]["analysis_s"] = time.perf_counter() - t0
    report_start = time.perf_counter()
    _report(doc, opts.out)
    doc["steps"].append({"name": "report", "folder": ".", "seconds": time.perf_counter() - report_start,
                         "reused": False})
    doc["run"]["total_s"] = time.perf_counter() - t0
    doc["report"] = "report.html"
    partial = opts.out / ".run.json.partial"
    partial.write_text(json.dumps(doc, indent=2, default=str) + "\n")
    partial.replace(opts.out / "run.json")
    return doc


def _num(x: float | None) -> str:
    return "-" if x is None else f"{x:.4g}"


def _velocity_text(velocity: dict | None) -> str:
    """The report's sentence on where the chosen model's predictions take the body velocity from."""
    if not velocity or velocity.get("along_the_window") != "predicted":
        return ""
    t = velocity["translation"]
    return (f"The body velocity along each prediction is predicted from its start and the thrust (thrust scale "
            f"{t['thrust_scale']:.3f}, drag {', '.join(f'{d:.2f}' for d in t['drag_per_s'])} 1/s, fitted on the training "
            "logs), never read from the log. ")


def _per_flight_text(errors: dict[str, Any]) -> str:
    """The report's sentence on each held-back flight's ratios (none with a single flight)."""
    flights = errors.get("per_flight", {})
    if len(flights) < 2:
        return ""
    horizons = errors["horizons"]

    def one(name: str, e: dict[str, Any]) -> str:
        missed = [str(h) for h, ok in zip(horizons, e["met"]) if not ok]
        return (f"{Path(name).name} {' / '.join(f'{x:.3g}' for x in e['ratio_to_constant'])}"
                + (f" (NOT met at {', '.join(missed)} step(s))" if missed else ""))

    return (f" Each held-back log alone, x the constant predictor at {' / '.join(map(str, horizons))} steps: "
            + "; ".join(one(name, e) for name, e in flights.items()) + ".")


def _report(doc: dict[str, Any], out: Path) -> None:
    """Render ``report.html`` from a run document; every figure it shows was written by its step (and checked
    on ``--resume`` against the step's record of its files)."""
    logs = [entry for entry in (w.get("summary") for w in doc["logs"]) if entry]
    r, v, c = doc["rates"], doc["vehicle"], doc["conformance"]
    sections = [
        {"title": "Rotor map",
         "text": f"Base map: {doc['rotor']['source']} ({doc['rotor']['family']}). In flight, per-motor gains over "
                 "it (from the rotor speeds where the logs have them, else from the accelerometer) and the motor "
                 "lags were identified.",
         "tables": [{"header": ["motor", "thrust gain", "95 % interval"],
                     "rows": [[i + 1, g["value"], "not identified" if not g.get("ci95") else
                               f"[{g['ci95'][0]:.4f}, {g['ci95'][1]:.4f}]"]
                              for i, g in enumerate(v["thrust_gains"])]}],
         "images": ([{"src": f"rotor/{doc['rotor']['plot']}", "alt": "thrust-stand fit"}] if doc["rotor"]["plot"]
                    else []) + [{"src": f"vehicle/{doc['vehicle']['thrust_plot']}",
                                 "alt": "in-flight thrust fit and residuals"}]},
        *vehicle_sections(doc),
        {"title": "PWA rate model",
         "text": f"{r['modes']} mode(s), {r['parameter_sets']} parameter set(s); regressors "
                 f"{', '.join(r['regressors'])}; trained on {', '.join(r['train_logs'])}; errors on "
                 f"{r['errors_on']} data ({', '.join(r['validation_logs']) or 'training logs'}). Each mode is held to a "
                 f"stable rate block and torque gains of the physical sign with J within "
                 f"{r['refinement']['j_ratio'][0]:g}-{r['refinement']['j_ratio'][1]:g} x the {r['reference_J_from']} "
                 f"J, then refined for {r['refinement']['horizon']}-step open-loop prediction; "
                 f"{'a disturbance state estimated over the ' + str(r['mode_selection']['observer_window']) + ' samples before each prediction is held over it' if r['mode_selection']['observer_window'] else 'no disturbance state'}. "
                 f"Number of modes: {r['mode_selection']['criterion']}. Torques (the vehicle's torque path): "
                 + "; ".join(f"{Path(k).name}: {v['torques']}" + (f" ({v['note']})" if v["note"] else "")
                             for k, v in r["inputs"].items())
                 + f"; the gyro's delay behind them {1e3 * r['torque_delay_s']:.1f} ms ({r['torque_delay_from']}). "
                 + _velocity_text(r["errors"].get("body_velocity"))
                 + f"Baselines: the physics model is the identified vehicle's, open loop (physics) and with the same "
                   f"disturbance state over {r['errors']['physics_disturbance_window']} samples "
                   f"(physics_disturbance). "
                 + (f"The gyro is faster than the model: the deviations of its latest native samples from each "
                    f"block mean ({', '.join(r['block_shape'])}) enter the first predicted step only, and "
                    f"latest_sample is the constant predictor at the latest native sample; the conformance and "
                    f"the verification use the model without them. " if r.get("block_shape") else "")
                 + " ".join(f"{h} step(s): {t['ratio']:.3g} x the constant predictor ({'met' if t['met'] else 'NOT met'}, "
                            f"target <= {t['at_most']:g})." for h, t in r["errors"]["targets"].items())
                 + _per_flight_text(r["errors"]),
         "tables": [{"header": ["model"] + [f"{h}-step error [rad/s]" for h in r["errors"]["horizons"]]
                     + [f"{h}-step / constant" for h in r["errors"]["horizons"]]
                     + [f"{h}-step RMS p, q, r / constant" for h in r["errors"]["horizons"]],
                     "rows": [[name] + [float(x) for x in e["omega_error"]] + [float(x) for x in e["ratio_to_constant"]]
                              + [", ".join(f"{x:.3g}" for x in row) for row in e["rms_ratio_to_constant"]]
                              for name, e in r["errors"]["models"].items()]},
                    {"header": ["mode", "spectral radius", "torque sign", "implied J [kg m^2]", "J / reference"],
                     "rows": [[i, m["spectral_radius"], "physical" if m["torque_sign_ok"] else "WRONG",
                               ", ".join(f"{x:.3g}" for x in m["implied_J"]), ", ".join(f"{x:.3g}" for x in m["J_ratio"])]
                              for i, m in enumerate(r["mode_physics"])]}],
         "images": [{"src": f"rates/{r['plot']}", "alt": "PWA regions and fit"},
                    {"src": f"rates/{r['errors_plot']}", "alt": "prediction error vs horizon, ratio to the constant predictor"}]},
        {"title": "Conformance",
         "text": (f"Model: {c['model_note']}. " if c.get("model_note") else "")
                 + f"{c['windows']} windows of {c['horizon']} samples replayed through the model's reachability "
                 f"analysis from their measured initial states, with the measured torques: {c['samples']} samples "
                 f"checked, {c['unchecked']} not checkable (the replay left the model's domain; coverage "
                 f"{100 * c['coverage']:.0f} %). Worst margin {_num(c['worst_margin_before'])} rad/s before and "
                 f"{_num(c['worst_margin'])} rad/s after growing the disturbance bounds ({c['rounds']} rounds): "
                 f"{'conformant' if c['conformant'] else 'NOT conformant on every sample'}."
                 + (f" Each segment's first row is not replayed ({c['observer_start_rows']} rows): the disturbance "
                    "observer has no past there, so no estimate." if c.get("observer_start_rows") else "")
                 + f" Battery voltages of "
                 f"these rows: {c['vbat_range'][0]:.3f} to {c['vbat_range'][1]:.3f} V."
                 + (f" Held back ({', '.join(Path(x).name for x in c['held_back']['logs'])}), with the bounds grown on "
                    f"the training logs only: {100 * c['held_back']['inside_fraction']:.1f} % of its "
                    f"{c['held_back']['samples'] + c['held_back']['unchecked']} samples inside their reach sets "
                    f"({100 * c['held_back']['coverage']:.1f} % checkable), worst margin "
                    f"{_num(c['held_back']['worst_margin'])} rad/s."
                    if "held_back" in c else ""),
         "tables": [{"header": ["mode", "bound before p, q, r [rad/s]", "bound after p, q, r [rad/s]"],
                     "rows": [[i, ", ".join(f"{x:.4g}" for x in b), ", ".join(f"{x:.4g}" for x in a)]
                              for i, (b, a) in enumerate(zip(c["bound_before"], c["bound_after"]))]}],
         "images": []},
    ]
    verdicts = doc["verify"]["verdicts"]
    document = {
        "run": doc["run"],
        "verdicts": verdicts,
        "verdict_note": f"Refined PWA model rows: {doc['verify']['x0_refined']['source']}.",
        "verdict_plots": [{"src": f"verify/{x['plot']}", "alt": f"{x['model']}, {x['controller']}"}
                          for x in verdicts if x.get("plot") and x["monitor"] == doc["run"]["options"]["monitors"][0]],
        "logs": logs,
        "sections": sections,
        "steps": doc["steps"],
    }
    render_report(document, out)
