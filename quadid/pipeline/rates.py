"""The rate-dynamics model of the pipeline: PWA fit, physical refinement, honest prediction errors.

Regressors are the ``rates`` preset's: p, q, r and the three body torques
(from the logged rotor speeds where every channel is plausible, else from the
PWMs through the identified rotor map at the logged battery voltage and
lag), plus the body velocity ``u, v, w`` when every log has velocity and
attitude; outputs are the next-step rates at 100 Hz. The voltage is not a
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
constant predictor, linear ARX on the same regressors and the physics model of
the identified vehicle, as ratios to the constant predictor at 1, 10 and 50
steps, on the held-back logs.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from ident.errors import FitError
from ident.logs.flightlog import FlightLog
from ident.metrics import HORIZONS, horizon_table
from ident.pwa.baselines import ConstantRates, PhysicsRates, fit_arx
from ident.pwa.fit import PWAFit, identify_pwa
from ident.pwa.model import PWAModel
from ident.pwa.observer import OBSERVER_WINDOW, disturbance_regressors, has_disturbance
from ident.pwa.rates import BODY_VELOCITY, RATE_DT, RATE_OUTPUTS, RATE_REGRESSORS, rate_data, rate_design
from ident.pwa.refine import PhysicalBounds, RefinedRates, mode_physics, refine_modes
from ident.rotor.map import RotorMap
from ident.vehicle.quadrotor import QuadrotorParams
from reach.conformance import ConformanceResult, check_conformance

from .vehicle import PLAUSIBLE_RATIO

#: The prediction horizon the modes are refined for and the longest one reported [samples].
HORIZON = max(HORIZONS)
#: A model with more modes must beat the fewest-mode one within this factor of held-back score to be chosen.
SELECTION_TOLERANCE = 1.05
#: Largest ratios to the constant predictor the chosen model must reach (issue 12), per horizon.
TARGET_RATIOS = {1: 1.0, 10: 1.0, 50: 1.0}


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
    """Regressors ``X``, next-step outputs ``Y``, segment ids and battery voltage of some flights' rows."""

    X: np.ndarray
    Y: np.ndarray
    segment: np.ndarray
    vbat: np.ndarray
    sources: tuple[str, ...]
    regressors: tuple[str, ...] = RATE_REGRESSORS
    torque_sources: tuple[str, ...] = ()
    notes: tuple[str, ...] = ()

    @property
    def vbat_range(self) -> tuple[float, float]:
        """Battery voltage range over the rows [V] (NaN when no log had it)."""
        v = self.vbat[np.isfinite(self.vbat)]
        return (float(v.min()), float(v.max())) if v.size else (float("nan"), float("nan"))

    @staticmethod
    def stack(parts: Sequence[RateDesign]) -> RateDesign:
        """The rows of several designs together (of one regressor set)."""
        return RateDesign(np.vstack([d.X for d in parts]), np.vstack([d.Y for d in parts]),
                          np.concatenate([d.segment for d in parts]), np.concatenate([d.vbat for d in parts]),
                          tuple(src for d in parts for src in d.sources), parts[0].regressors,
                          tuple(s for d in parts for s in d.torque_sources), tuple(n for d in parts for n in d.notes))


def regressors_for(logs: Sequence[FlightLog]) -> tuple[str, ...]:
    """The rate model's regressors for these logs: the body velocity joins when every log has velocity and attitude."""
    def has_velocity(log: FlightLog) -> bool:
        return all(log.has(c) for c in ("vel_n", "vel_e", "vel_d")) and (
            all(log.has(c) for c in ("quat_w", "quat_x", "quat_y", "quat_z"))
            or all(log.has(c) for c in ("roll", "pitch", "yaw")))

    return RATE_REGRESSORS + (BODY_VELOCITY if logs and all(has_velocity(g) for g in logs) else ())


def reference_inertia(identified: QuadrotorParams, nominal: QuadrotorParams) -> tuple[tuple[float, ...], str]:
    """The inertias the physical bounds are centred on: the identified ones when plausible, else the nominal ones."""
    ratio = identified.J / nominal.J
    if np.all((ratio >= PLAUSIBLE_RATIO[0]) & (ratio <= PLAUSIBLE_RATIO[1])):
        return tuple(identified.J.tolist()), "identified"
    return tuple(nominal.J.tolist()), (f"nominal (identified J is {', '.join(f'{r:.2f}' for r in ratio)} x nominal: "
                                       "implausible)")


def design(logs: Sequence[FlightLog], rotor: RotorMap, params: QuadrotorParams, time_constant: float,
           segment_offset: int = 0, regressors: Sequence[str] = RATE_REGRESSORS,
           torque_source: str = "auto") -> RateDesign:
    """The regressor matrix of ``logs`` (airborne rows only, segments split at landings)."""
    data = rate_data(list(logs), dt=RATE_DT, rotor=rotor, params=params, time_constant=time_constant,
                     torque_source=torque_source)
    X, Y, seg = rate_design(data, (*regressors, "vbat"), RATE_OUTPUTS, params=params)
    return RateDesign(X[:, :-1], Y, seg + segment_offset, X[:, -1], data.sources, tuple(regressors),
                      data.torque_sources, data.notes)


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


def _score(refined: RefinedRates, data: RateDesign, X: np.ndarray) -> float:
    """The largest over the horizons of the model's error ratio to the constant predictor on ``data``."""
    model = refined.model
    table = horizon_table({"constant": ConstantRates(model.regressors), "model": refined.predictor}, X, data.Y,
                          baseline="constant", segments=data.segment, stride=5)
    return float(np.max(table["model"]["ratio_to_constant"]))


def fit_rates(train: RateDesign, validation: RateDesign | None, J: Sequence[float], *,
              modes: int | str = "auto", options: RateOptions = RateOptions(), seed: int = 0) -> RateFit:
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
    for k in counts:
        try:
            clustering = identify_pwa(train.X, train.Y, n_modes=k, regressors=train.regressors,
                                      outputs=RATE_OUTPUTS, dt=RATE_DT, random_state=seed)
        except FitError:
            if modes != "auto":
                raise
            continue
        for window in windows:
            refined = refine_modes(clustering.model, train.X, train.Y, train.segment, bounds=bounds,
                                   horizon=HORIZON, stride=options.stride, observer_window=window,
                                   max_nfev=options.max_nfev,
                                   validation=None if validation is None else
                                   (validation.X, validation.Y, validation.segment))
            fits[(k, window)] = (clustering, refined)
            scores[(k, window)] = _score(refined, held, refined.X_val if validation is not None else refined.X)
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
    equations with ``params``.
    """
    regs = train.regressors
    base = horizon_table({"constant": ConstantRates(regs), "arx": fit_arx(train.X, train.Y, regs, RATE_OUTPUTS, RATE_DT),
                          "physics": PhysicsRates(params, regs, RATE_DT)},
                         held.X, held.Y, baseline="constant", segments=held.segment, stride=5)
    ours = horizon_table({"constant": ConstantRates(fit.model.regressors), "quadid": fit.refined.predictor},
                         X_held, held.Y,
                         baseline="constant", segments=held.segment, stride=5)
    table = {**base, "quadid": ours["quadid"]}
    ratios = table["quadid"]["ratio_to_constant"]
    return {"horizons": list(HORIZONS), "models": table,
            "targets": {str(h): {"ratio": r, "at_most": TARGET_RATIOS[h], "met": r <= TARGET_RATIOS[h]}
                        for h, r in zip(HORIZONS, ratios)}}


def physics_summary(fit: RateFit) -> list[dict[str, Any]]:
    """Per mode: spectral radius, eigenvalues, torque gains and implied inertia against the reference J."""
    return mode_physics(fit.model, fit.bounds.J)


def model_regressors(model: PWAModel, data: RateDesign, window: int | None) -> np.ndarray:
    """The regressor matrix of ``model`` on ``data``: with the estimated disturbance columns when it has them."""
    if not has_disturbance(model):
        return data.X
    if window is None:
        raise FitError("the model has a disturbance state but no observer window was given")
    return disturbance_regressors(model, data.X, data.Y, data.segment, window)


def held_back_conformance(model: PWAModel, train: RateDesign, held: RateDesign, window: int | None,
                          horizon: int) -> ConformanceResult:
    """Bounds grown until the training logs conform, then the held-back logs replayed with them unchanged."""
    grown = check_conformance(model, model_regressors(model, train, window), train.Y, train.segment, horizon=horizon)
    return check_conformance(grown.model, model_regressors(model, held, window), held.Y, held.segment,
                             horizon=horizon, max_rounds=0)
