"""The rate-dynamics model of the pipeline: PWA fit, physical refinement, honest prediction errors.

Regressors are the ``rates`` preset's: p, q, r and the three body torques
of the identified vehicle's torque path (:func:`ident.vehicle.torque.torque_path`:
the logged rotor speeds where a channel is good, else the PWMs through the
motor's speed model or the identified rotor map and lag), moved later by the
gyro's delay behind them (:func:`torque_delay`), plus the body velocity
``u, v, w`` when every log has velocity and attitude and the gyro block's
shape (:mod:`ident.pwa.block_shape`, a rollout's first step only) when every
log's gyro is faster than the model; outputs are the next-step rates at
100 Hz. The voltage is not a
regressor: the rotor map already carries it, and a regressor makes every
flight at a battery state outside the training range leave the model's
domain. It enters the verification through the actuator instead
(:func:`quadid.pipeline.vehicle.battery_actuator`), over the range of
voltages of the rows kept here.

The model (:func:`fit_rates`): for each number of modes the clustering
procedure gives the regions and a first estimate; :func:`ident.pwa.refine.refine_modes`
constrains every mode to a stable rate block and torque gains of the
physical sign within a factor of the vehicle's inertia, adds the
disturbance state of :mod:`ident.pwa.observer` and minimises the 50-step
simulation error; the number of modes is the fewest whose held-back
multi-step error (the largest of its ratios to the constant predictor at 1, 10
and 50 steps) is within :data:`SELECTION_TOLERANCE` of the best, and the
disturbance state is kept only when it scores better.

Every prediction error (:func:`prediction_errors`) is shown next to the
constant predictor, linear ARX on the same measured regressors and the physics
model of the identified vehicle (open loop, and with the same disturbance
state), and with a fast gyro the constant predictor at its latest sample, as
ratios to the constant predictor at 1, 10 and 50 steps, on the held-back logs.
Outside the pipeline, :func:`rate_vehicle` identifies the vehicle on the logs
as the pipeline's vehicle step does (``quadid fit pwa``, the benchmarks).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from ident.errors import FitError
from ident.logs.flightlog import FlightLog
from ident.metrics import HORIZONS, horizon_table, window_starts
from ident.pwa.baselines import ConstantRates, LatestSample, PhysicsRates, fit_arx
from ident.pwa.block_shape import add_block_shape, block_shape_names, shape_columns, unshaped_columns
from ident.pwa.fit import PWAFit, identify_pwa
from ident.pwa.model import PWAModel
from ident.pwa.observer import (DISTURBANCE, OBSERVER_WINDOW, HeldDisturbance, disturbance_regressors, has_disturbance,
                                observed_rows)
from ident.pwa.rates import (BODY_VELOCITY, RATE_DT, RATE_OUTPUTS, RATE_REGRESSORS, block_shape_count, rate_data,
                             rate_design)
from ident.pwa.refine import PhysicalBounds, RefinedRates, mode_physics, refine_modes
from ident.pwa.translation import TRANSLATION_COLUMNS, PredictedVelocity, fit_translation
from ident.vehicle.description import VehicleDescription
from ident.rotor.map import published_map
from ident.vehicle.identify import FlightIdentification, identify_flight
from ident.vehicle.quadrotor import QuadrotorParams
from reach.conformance import ConformanceResult, check_conformance

from .vehicle import PLAUSIBLE_RATIO, identify_vehicle

#: The prediction horizon the modes are refined for and the longest one reported [samples].
HORIZON = max(HORIZONS)
#: A model with more modes must beat the fewest-mode one within this factor of held-back score to be chosen.
SELECTION_TOLERANCE = 1.05
#: Largest ratios to the constant predictor the chosen model must reach (issue 12), per horizon ...
TARGET_RATIOS = {1: 1.0, 10: 1.0, 50: 1.0}
#: ... and one step ahead when the gyro is logged faster than the model rate (the 500 Hz uSD logs).
FAST_GYRO_ONE_STEP_TARGET = 0.75


@dataclass(frozen=True)
class RateOptions:
    """How the rate model is fitted (``quadid run`` keeps the defaults fast).

    Attributes
    ----------
    max_modes
        Largest number of modes tried with ``modes="auto"``.
    stride
        Spacing of the training rollouts' starting rows in the refinement.
    max_nfev
        Least-squares budget of the refinement.
    observer_window
        Rows of the disturbance observer (``None``: none).
    choose_observer
        Also fit every number of modes without the disturbance state, and keep
        whichever scores better on the held-back data.
    j_ratio, damping
        The physical bounds (see :class:`ident.pwa.refine.PhysicalBounds`).
    """

    max_modes: int = 2
    stride: int = 10
    max_nfev: int = 40
    observer_window: int | None = OBSERVER_WINDOW
    choose_observer: bool = True
    j_ratio: tuple[float, float] = (0.5, 2.0)
    damping: tuple[float, float] = (0.1, 10.0)

    def to_dict(self) -> dict[str, Any]:
        return {"max_modes": self.max_modes, "stride": self.stride, "max_nfev": self.max_nfev,
                "observer_window": self.observer_window, "choose_observer": self.choose_observer,
                "j_ratio": list(self.j_ratio),
                "damping_per_s": list(self.damping), "horizon": HORIZON}


#: Heavier settings (``quadid run --thorough``).
THOROUGH = RateOptions(max_modes=3, stride=3, max_nfev=100)


@dataclass(frozen=True)
class RateDesign:
    """Regressors ``X``, next-step outputs ``Y``, segment ids and battery voltage of some flights' rows.

    ``flight`` is each row's flight, its index in ``sources`` (``None``: every row is of one flight);
    ``translation`` each row's thrust and attitude (:data:`ident.pwa.translation.TRANSLATION_COLUMNS`), for
    predicting the body velocity along a rollout (``None``: the rows have no body velocity).
    """

    X: np.ndarray
    Y: np.ndarray
    segment: np.ndarray
    vbat: np.ndarray
    sources: tuple[str, ...]
    regressors: tuple[str, ...] = RATE_REGRESSORS
    torque_sources: tuple[str, ...] = ()
    notes: tuple[str, ...] = ()
    gyro_rate_hz: tuple[float, ...] = ()
    torque_shifts: tuple[float, ...] = ()
    flight: np.ndarray | None = None
    translation: np.ndarray | None = None

    @property
    def flights(self) -> np.ndarray:
        """``(N,)`` each row's flight (zeros when the design does not say)."""
        return np.zeros(len(self.X), dtype=np.int64) if self.flight is None else self.flight

    def flight_name(self, index: int) -> str:
        """The source of flight ``index`` (``"flight <index>"`` when the design names none)."""
        return self.sources[index] if index < len(self.sources) else f"flight {index}"

    def rows(self, keep: np.ndarray) -> RateDesign:
        """The design of the rows ``keep`` (a boolean mask); the per-flight tuples stay whole."""
        return replace(self, X=self.X[keep], Y=self.Y[keep], segment=self.segment[keep], vbat=self.vbat[keep],
                       flight=self.flights[keep],
                       translation=None if self.translation is None else self.translation[keep])

    @property
    def vbat_range(self) -> tuple[float, float]:
        """Battery voltage range over the rows [V] (NaN when no log had it)."""
        v = self.vbat[np.isfinite(self.vbat)]
        return (float(v.min()), float(v.max())) if v.size else (float("nan"), float("nan"))

    @staticmethod
    def stack(parts: Sequence[RateDesign]) -> RateDesign:
        """The rows of several designs together (of one regressor set); each part's flights stay apart."""
        flights, offset = [], 0
        for d in parts:
            flights.append(d.flights + offset)
            offset += max(len(d.sources), int(d.flights.max()) + 1 if d.flights.size else 0)
        return RateDesign(np.vstack([d.X for d in parts]), np.vstack([d.Y for d in parts]),
                          np.concatenate([d.segment for d in parts]), np.concatenate([d.vbat for d in parts]),
                          tuple(src for d in parts for src in d.sources), parts[0].regressors,
                          tuple(s for d in parts for s in d.torque_sources), tuple(n for d in parts for n in d.notes),
                          tuple(r for d in parts for r in d.gyro_rate_hz), tuple(x for d in parts for x in d.torque_shifts),
                          np.concatenate(flights),
                          None if any(d.translation is None for d in parts)
                          else np.vstack([d.translation for d in parts]))

    @property
    def unshaped(self) -> RateDesign:
        """The rows without the block shape regressors (:mod:`ident.pwa.block_shape`)."""
        if not shape_columns(self.regressors):
            return self
        keep = unshaped_columns(self.regressors)
        return replace(self, X=self.X[:, keep], regressors=tuple(self.regressors[i] for i in keep))

    def columns(self, names: Sequence[str]) -> np.ndarray:
        """The regressor columns ``names``, in that order."""
        missing = [n for n in names if n not in self.regressors]
        if missing:
            raise FitError(f"the rate design has no regressors {', '.join(missing)}")
        return self.X[:, [self.regressors.index(n) for n in names]]

    @property
    def one_step_target(self) -> float:
        """The one-step target ratio: :data:`FAST_GYRO_ONE_STEP_TARGET` when every gyro is logged faster than 1.5 / dt."""
        fast = self.gyro_rate_hz and min(self.gyro_rate_hz) > 1.5 / RATE_DT
        return FAST_GYRO_ONE_STEP_TARGET if fast else TARGET_RATIOS[1]


def regressors_for(logs: Sequence[FlightLog]) -> tuple[str, ...]:
    """The rate model's regressors for these logs.

    The body velocity joins when every log has velocity and attitude; the
    gyro block's shape (:mod:`ident.pwa.block_shape`) when every log's gyro
    is faster than the model, with the fewest native samples any log has.
    """
    def has_velocity(log: FlightLog) -> bool:
        return all(log.has(c) for c in ("vel_n", "vel_e", "vel_d")) and (
            all(log.has(c) for c in ("quat_w", "quat_x", "quat_y", "quat_z"))
            or all(log.has(c) for c in ("roll", "pitch", "yaw")))

    velocity = BODY_VELOCITY if logs and all(has_velocity(g) for g in logs) else ()
    shape = min((block_shape_count(g, RATE_DT) for g in logs), default=0)
    return RATE_REGRESSORS + velocity + block_shape_names(shape)


@dataclass(frozen=True)
class RateVehicle:
    """The vehicle a rate model is fitted with, outside the pipeline (``quadid fit pwa``, benchmarks).

    Attributes
    ----------
    description
        What the torque path uses: the given description when it is complete
        (a run's ``vehicle/vehicle.json``), else the one identified on the logs.
    params
        The physics baseline's vehicle (identified inertias where the logs
        identify them).
    J, J_from
        The inertias the physical bounds are centred on and where they come from.
    torque_delay, torque_delay_from
        The gyro's delay behind the torques [s] (:func:`torque_delay`) and where it comes from.
    """

    description: VehicleDescription
    params: QuadrotorParams
    J: tuple[float, ...]
    J_from: str
    torque_delay: float
    torque_delay_from: str


def is_complete(description: VehicleDescription, logs: Sequence[FlightLog], torque_source: str = "auto") -> bool:
    """Whether ``description`` has everything the torque path of ``logs`` needs (rotor map, lags, and the thrust
    coefficient when a log's rotor speeds are used)."""
    speeds = torque_source != "pwm" and any(all(g.has(f"omega_{i}") for i in range(1, 5)) for g in logs)
    return (description.rotor_map is not None and description.motor_time_constants is not None
            and (description.thrust_coefficient is not None or not speeds))


def rate_vehicle(logs: Sequence[FlightLog], description: VehicleDescription, nominal: QuadrotorParams,
                 *, torque_delay_s: float | None = None, torque_source: str = "auto") -> RateVehicle:
    """Identify the vehicle on ``logs`` as the pipeline's vehicle step does, keeping a complete description's values.

    Each log's identification (:func:`ident.vehicle.identify.identify_flight`) is
    pooled (:func:`quadid.pipeline.vehicle.identify_vehicle`); the description's
    own rotor map (else the firmware's published one) is the base. The torque
    delay is :func:`torque_delay` of the identifications unless
    ``torque_delay_s`` is given. ``torque_source`` is the rate model's
    (:func:`ident.pwa.rates.rate_frame`): with ``"pwm"`` no thrust coefficient is needed.

    Raises
    ------
    FitError
        If no log supports an identification and the description is not complete.
    """
    base = description.rotor_map or published_map("firmware_cf21_legacy")
    idents, errors = [], []
    for log in logs:
        try:
            idents.append(identify_flight(log, description, base, nominal))
        except FitError as exc:
            errors.append(str(exc))
    complete = is_complete(description, logs, torque_source)
    if not idents and not complete:
        raise FitError("the vehicle cannot be identified on these logs (" + "; ".join(errors)
                       + "); give a complete vehicle description (a run's vehicle/vehicle.json)")
    if idents:
        identified = identify_vehicle(idents, nominal, description, base)
        params = identified.params
        J, J_from = reference_inertia(params, nominal)
        delay, delay_from = torque_delay(idents)
    else:
        params = nominal if description.inertia is None else replace(nominal, Jx=description.inertia[0],
                                                                     Jy=description.inertia[1],
                                                                     Jz=description.inertia[2])
        J, J_from = tuple(params.J.tolist()), "the vehicle description's" if description.inertia else "nominal"
        delay, delay_from = 0.0, "none: no log supports a vehicle identification"
    if description.inertia is not None:
        J, J_from = tuple(description.inertia), "the vehicle description's"
    if torque_delay_s is not None:
        delay, delay_from = float(torque_delay_s), "given"
    return RateVehicle(description if complete else identified.description, params, J, J_from, delay, delay_from)


def reference_inertia(identified: QuadrotorParams, nominal: QuadrotorParams) -> tuple[tuple[float, ...], str]:
    """The inertias the physical bounds are centred on: the identified ones when plausible, else the nominal ones."""
    ratio = identified.J / nominal.J
    if np.all((ratio >= PLAUSIBLE_RATIO[0]) & (ratio <= PLAUSIBLE_RATIO[1])):
        return tuple(identified.J.tolist()), "identified"
    return tuple(nominal.J.tolist()), (f"nominal (identified J is {', '.join(f'{r:.2f}' for r in ratio)} x nominal: "
                                       "implausible)")


def design(logs: Sequence[FlightLog], vehicle: VehicleDescription, segment_offset: int = 0,
           regressors: Sequence[str] = RATE_REGRESSORS, torque_source: str = "auto",
           torque_delay: float = 0.0) -> RateDesign:
    """The regressor matrix of ``logs`` (usable rows only, segments split at landings and gaps)."""
    data = rate_data(list(logs), vehicle, dt=RATE_DT, torque_source=torque_source, torque_delay=torque_delay)
    extra = TRANSLATION_COLUMNS if set(BODY_VELOCITY) <= set(regressors) else ()
    X, Y, seg = rate_design(data, (*regressors, *extra, "vbat", "segment"), RATE_OUTPUTS)  # segment: the log
    n = len(regressors)
    return RateDesign(X[:, :n], Y, seg + segment_offset, X[:, -2], data.sources, tuple(regressors),
                      data.torque_sources, data.notes, tuple(float(g.find("gyro_x").rate_hz) for g in logs),
                      data.torque_shifts, X[:, -1].astype(np.int64), X[:, n:-2] if extra else None)


def torque_delay(idents: Sequence[FlightIdentification]) -> tuple[float, str]:
    """The gyro's delay behind the torques [s]: the median over the logs of the band-limited inertia fits' delays.

    Of the roll and pitch axes each log identifies (:mod:`ident.vehicle.inertia`
    estimates the delay with ``J``; the yaw axis is seldom identified and its
    band delays hit the search limit). 0 when no log identifies one, said so.
    """
    delays = [a.band.delay_s for i in idents if i.inertia is not None for a in i.inertia.axes[:2]
              if a.J is not None and a.band is not None]
    if not delays:
        return 0.0, "none: no log identifies the roll or pitch inertia (and with it the delay)"
    return float(np.median(delays)), (f"identified: the median of {len(delays)} band-limited roll and pitch inertia "
                                      f"fits' delays ({min(delays) * 1e3:.1f} to {max(delays) * 1e3:.1f} ms)")


@dataclass(frozen=True)
class RateFit:
    """The chosen rate model and how it was chosen.

    Attributes
    ----------
    model
        The refined model (with the disturbance regressors when an observer is used).
    refined
        Its refinement (regressor matrices with the disturbance columns).
    clustering
        The clustering fit it started from (for the region plot).
    selection
        ``{"criterion", "observer_window", "score": {candidate: ...}}``: the held-back score of every
        candidate (number of modes, with or without the disturbance state).
    bounds
        The physical bounds the modes were held to.
    """

    model: PWAModel
    refined: RefinedRates
    clustering: PWAFit
    selection: dict[str, Any]
    bounds: PhysicalBounds


def _score(refined: RefinedRates, train: RateDesign, data: RateDesign, X: np.ndarray, mass: float | None) -> float:
    """The largest over the horizons of the model's error ratio to the constant predictor on ``data``, as it predicts
    (the body velocity predicted: :func:`velocity_predictor`)."""
    predictor, X, _ = velocity_predictor(refined.predictor, X, train, data, mass)
    table = horizon_table({"constant": ConstantRates(predictor.regressors), "model": predictor}, X, data.Y,
                          baseline="constant", segments=data.segment, stride=5)
    return float(np.max(table["model"]["ratio_to_constant"]))


def fit_rates(train: RateDesign, validation: RateDesign | None, J: Sequence[float], *,
              modes: int | str = "auto", options: RateOptions = RateOptions(), seed: int = 0,
              mass: float | None = None) -> RateFit:
    """Identify, constrain and refine the PWA rate model; choose the number of modes on held-back data.

    Parameters
    ----------
    train, validation
        Training rows and held-back rows (``None``: the training rows score the candidates).
    J
        Reference inertias for the physical bounds.
    modes
        A number of modes, or ``"auto"`` (1 .. ``options.max_modes``).
    options
        Refinement settings.
    seed
        Seed of the clustering.
    mass
        Vehicle mass [kg], for the body velocity predicted along the scoring windows (needed when the rows have
        the body velocity).

    Raises
    ------
    FitError
        With fewer than 200 training rows, or when no number of modes can be fitted.
    """
    if train.X.shape[0] < 200:
        raise FitError(f"only {train.X.shape[0]} airborne samples at 100 Hz: too few for a PWA rate model")
    bounds = PhysicalBounds(tuple(float(v) for v in J), options.j_ratio, options.damping)
    held = validation if validation is not None else train
    counts = range(1, options.max_modes + 1) if modes == "auto" else [int(modes)]
    windows = [options.observer_window]
    if options.choose_observer and options.observer_window is not None:
        windows.append(None)
    fits: dict[tuple[int, int | None], tuple[PWAFit, RefinedRates]] = {}
    scores: dict[tuple[int, int | None], float] = {}
    plain = train.unshaped
    shape = [n for n in train.regressors if n not in plain.regressors]
    Z = train.columns(shape)
    order = [*plain.regressors, *shape]  # the refined model's: add_block_shape puts the shape after the others
    X = train.columns(order)
    X_val = None if validation is None else validation.columns(order)
    for k in counts:
        try:
            clustering = identify_pwa(plain.X, train.Y, n_modes=k, regressors=plain.regressors,
                                      outputs=RATE_OUTPUTS, dt=RATE_DT, random_state=seed)
        except FitError:
            if modes != "auto":
                raise
            continue
        start = (add_block_shape(clustering.model, shape, Z.min(axis=0), Z.max(axis=0)) if shape
                 else clustering.model)
        for window in windows:
            refined = refine_modes(start, X, train.Y, train.segment, bounds=bounds,
                                   horizon=HORIZON, stride=options.stride, observer_window=window,
                                   max_nfev=options.max_nfev,
                                   validation=None if validation is None else
                                   (X_val, validation.Y, validation.segment))
            fits[(k, window)] = (clustering, refined)
            scores[(k, window)] = _score(refined, train, held,
                                         refined.X_val if validation is not None else refined.X, mass)
        # the disturbance state is decided on the fewest modes; more modes are tried with that choice only
        windows = [min((key for key in scores), key=scores.get)[1]]
    if not fits:
        raise FitError("no number of modes could be fitted")
    best = min(scores.values())
    chosen = min((key for key, v in scores.items() if v <= SELECTION_TOLERANCE * best),
                 key=lambda key: (key[0], key[1] is not None, scores[key]))
    clustering, refined = fits[chosen]
    where = "held-back" if validation is not None else "training (no held-back log)"
    criterion = ("given number of modes" if modes != "auto" else "fewest modes") + (
        f" (and no disturbance state unless it scores better, decided on the fewest modes) within "
        f"{SELECTION_TOLERANCE:g} x the best {where} multi-step score (the largest of its error ratios to the "
        "constant predictor at 1, 10, 50 steps)")
    return RateFit(model=refined.model, refined=refined, clustering=clustering,
                   selection={"criterion": criterion, "observer_window": chosen[1],
                              "score": {f"{k} mode(s), " + (f"observer {w}" if w else "no observer"): v
                                        for (k, w), v in scores.items()}},
                   bounds=bounds)


def prediction_errors(fit: RateFit, train: RateDesign, held: RateDesign, X_held: np.ndarray,
                      params: QuadrotorParams) -> dict[str, Any]:
    """Errors at 1, 10, 50 steps on ``held`` of the constant predictor, ARX, physics and the chosen model.

    ``X_held`` is the chosen model's regressor matrix of ``held`` (with the
    estimated disturbance columns); ARX is fitted on ``train`` by least
    squares on the same measured regressors; the physics model is Euler's
    equations with ``params`` (the identified vehicle), open loop
    (``physics``) and with the disturbance state the chosen model uses
    (``physics_disturbance``: its observer window, or the default one when the
    chosen model has none; said in ``physics_disturbance_window``). These
    three see the rows without the block shape; when the rows have it, the
    constant predictor at the latest native gyro sample (``latest_sample``)
    joins them. Every window of the held-back rows is used (stride 1).

    ``per_flight`` gives, for each held-back flight with a window of 50 rows,
    the constant predictor's error, the chosen model's ratios to it and
    whether each meets its target: the errors of all flights together can
    hide one that loses. ``targets`` says both whether all together meet the
    targets (``met``) and whether every flight does (``met_on_every_flight``).
    """
    window = fit.selection["observer_window"] or OBSERVER_WINDOW
    predictor, X_ours, velocity = velocity_predictor(fit.refined.predictor, X_held, train, held, params.m)
    models = {"constant": ConstantRates(predictor.regressors), "quadid": predictor}
    ours = horizon_table(models, X_ours, held.Y, baseline="constant", segments=held.segment, stride=1)
    table = {**baseline_errors(train, held, params, window), "quadid": ours["quadid"]}
    targets = {**TARGET_RATIOS, 1: held.one_step_target}
    per_flight = flight_ratios(models, "quadid", X_ours, held, targets, whole=ours)
    return {"horizons": list(HORIZONS), "models": table, "physics_disturbance_window": window,
            "targets": target_block(table["quadid"]["ratio_to_constant"], targets, per_flight),
            "per_flight": per_flight, "body_velocity": velocity}


def velocity_predictor(predictor: Any, X_held: np.ndarray, train: RateDesign, held: RateDesign, mass: float | None,
                       dt: float = RATE_DT) -> tuple[Any, np.ndarray, dict[str, Any]]:
    """A rate predictor as it predicts from a window's start, its regressor rows of ``held``, and how it gets the
    body velocity along the window.

    A predictor with body-velocity regressors gets it predicted (:class:`ident.pwa.translation.PredictedVelocity`:
    the translational equations with thrust scale and drag fitted on ``train``, the vehicle's ``mass``), never
    read from the log: the velocity is a state. ``"along_the_window"`` is ``"predicted"`` (with
    ``"translation"``) or ``"none"`` (the predictor has no body velocity).

    Parameters
    ----------
    predictor
        The rate predictor (``regressors``, ``outputs``, ``simulate``), e.g. a refinement's ``predictor``.
    X_held
        Its regressor rows of ``held``.
    train, held
        The training and held-back rows (with ``translation`` when the predictor has body velocity).
    mass
        Vehicle mass [kg] (``None`` only for a predictor without the body velocity).
    dt
        Row period [s].
    """
    if not set(BODY_VELOCITY) <= set(predictor.regressors):
        return predictor, X_held, {"along_the_window": "none"}
    if train.translation is None or held.translation is None or mass is None:
        raise FitError("the rate design has body velocity but not the thrust, attitude and mass to predict it")
    translation = fit_translation(train.columns(RATE_OUTPUTS), train.columns(BODY_VELOCITY), train.translation[:, 1:],
                                  train.translation[:, 0], train.segment, mass, dt)
    return (PredictedVelocity(predictor, translation, dt), np.hstack([X_held, held.translation]),
            {"along_the_window": "predicted", "translation": translation.to_dict()})


def target_block(ratios: Sequence[float], targets: dict[int, float],
                 per_flight: dict[str, dict[str, Any]]) -> dict[str, dict[str, Any]]:
    """``{horizon: {"ratio", "at_most", "met", "met_on_every_flight"}}`` of a model's ratios to the constant
    predictor at :data:`HORIZONS` (all flights together) and of its ratios per flight (:func:`flight_ratios`)."""
    return {str(h): {"ratio": r, "at_most": targets[h], "met": r <= targets[h],
                     "met_on_every_flight": all(e["met"][i] for e in per_flight.values())}
            for i, (h, r) in enumerate(zip(HORIZONS, ratios))}


def flight_ratios(models: dict[str, Any], name: str, X: np.ndarray, rows: RateDesign, targets: dict[int, float],
                  whole: dict[str, Any] | None = None) -> dict[str, dict[str, Any]]:
    """Model ``name``'s errors on each flight of ``rows`` alone, as ratios to the constant predictor.

    Parameters
    ----------
    models
        ``{"constant": ..., name: ...}``, predictors for :func:`ident.metrics.horizon_table`.
    name
        The model whose ratios are given.
    X
        Its regressor matrix of ``rows`` (row for row).
    rows
        The rows, with each row's flight (:attr:`RateDesign.flights`).
    targets
        The largest ratio that meets the target at each horizon.
    whole
        The table of all rows together, taken as is when there is only one flight.

    Returns
    -------
    dict
        ``{flight: {"constant_error", "ratio_to_constant", "met"}}`` for each flight with a window of
        :data:`HORIZON` rows; ``met`` says for each horizon whether the ratio is at most its target.
    """
    per_flight = {}
    flights = np.unique(rows.flights)
    for f in flights:
        if flights.size == 1 and whole is not None:
            errors = whole
        else:
            keep = rows.flights == f
            part = rows.rows(keep)
            if not window_starts(len(part.X), HORIZON, part.segment).size:
                continue
            errors = horizon_table(models, X[keep], part.Y, baseline="constant", segments=part.segment, stride=1)
        r = errors[name]["ratio_to_constant"]
        label = rows.flight_name(int(f))
        if label in per_flight:
            label = f"{label} (flight {f})"
        per_flight[label] = {"constant_error": errors["constant"]["omega_error"], "ratio_to_constant": r,
                             "met": [x <= targets[h] for h, x in zip(HORIZONS, r)]}
    return per_flight


def baseline_errors(train: RateDesign, held: RateDesign, params: QuadrotorParams, window: int,
                    dt: float = RATE_DT) -> dict[str, dict[str, Any]]:
    """The baselines of :func:`prediction_errors` on ``held`` (every window): ``constant``, ``arx`` (fitted on
    ``train``), ``physics``, ``latest_sample`` when the rows have the block shape, and ``physics_disturbance``
    (observer ``window``); all but ``latest_sample`` see the rows without the block shape."""
    plain, plain_held = train.unshaped, held.unshaped
    regs = plain.regressors
    with_d = PhysicsRates(params, (*regs, *DISTURBANCE), dt)
    X_phys = disturbance_regressors(with_d, plain_held.X, held.Y, held.segment, window)
    common = {"baseline": "constant", "segments": held.segment, "stride": 1}
    table = horizon_table({"constant": ConstantRates(regs), "arx": fit_arx(plain.X, train.Y, regs, RATE_OUTPUTS, dt),
                           "physics": PhysicsRates(params, regs, dt)}, plain_held.X, held.Y, **common)
    if held.regressors != regs:
        table.update(latest_sample=horizon_table({"constant": ConstantRates(held.regressors),
                                                  "latest_sample": LatestSample(held.regressors)},
                                                 held.X, held.Y, **common)["latest_sample"])
    physics_d = horizon_table({"constant": ConstantRates(with_d.regressors),
                               "physics_disturbance": HeldDisturbance(with_d)}, X_phys, held.Y, **common)
    return {**table, "physics_disturbance": physics_d["physics_disturbance"]}


def physics_summary(fit: RateFit) -> list[dict[str, Any]]:
    """Per mode: spectral radius, eigenvalues, torque gains and implied inertia against the reference J."""
    return mode_physics(fit.model, fit.bounds.J)


def model_regressors(model: PWAModel, data: RateDesign, window: int | None) -> np.ndarray:
    """The regressor matrix of ``model`` on ``data`` (its columns, by name): with the estimated disturbance
    columns when it has them."""
    X = data.columns([r for r in model.regressors if r not in DISTURBANCE])
    if not has_disturbance(model):
        return X
    if window is None:
        raise FitError("the model has a disturbance state but no observer window was given")
    return disturbance_regressors(model, X, data.Y, data.segment, window)


def conformance_rows(model: PWAModel, data: RateDesign, window: int | None
                     ) -> tuple[np.ndarray, np.ndarray, np.ndarray, int]:
    """The rows a conformance replay of ``model`` checks: regressors, next-step rates, segments, and how many
    rows were left out.

    With a disturbance state, each segment's first row is left out: the observer has no estimate there
    (:func:`ident.pwa.observer.observed_rows`).
    """
    X = model_regressors(model, data, window)
    keep = observed_rows(data.segment) if has_disturbance(model) else np.ones(len(X), dtype=bool)
    return X[keep], data.Y[keep], data.segment[keep], int(np.sum(~keep))


def held_back_conformance(model: PWAModel, train: RateDesign, held: RateDesign, window: int | None,
                          horizon: int) -> tuple[ConformanceResult, int]:
    """Bounds grown until the training logs conform, then the held-back logs replayed with them unchanged.

    Returns the held-back result and how many held-back rows were left out (:func:`conformance_rows`).
    """
    grown = check_conformance(model, *conformance_rows(model, train, window)[:3], horizon=horizon)
    X, Y, segment, left_out = conformance_rows(model, held, window)
    return check_conformance(grown.model, X, Y, segment, horizon=horizon, max_rounds=0), left_out
