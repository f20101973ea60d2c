"""Identify the vehicle that flew one log: data quality, rotors, torques, inertias.

:func:`identify_flight` runs, on one log:

1. the data-quality check (:mod:`ident.logs.quality`): what is airborne, which
   channels are broken, which rows to leave out;
2. the rotors. With rotor speeds (:mod:`ident.rotor.speed`): each motor's
   PWM-to-speed lag and dead time (borrowed from the other motors for a broken
   channel), the thrust coefficient ``k_f`` from the accelerometer with the
   given mass (compared with a thrust stand's when one is given), and the
   per-motor thrust gains over the base rotor map. Without: the in-flight fit of
   :func:`ident.rotor.flight.fit_rotor_flight` (thrust gains over the base map
   from the accelerometer, the lag from the thrust equation), or the
   description's motor lags when it states them;
3. the body torques (:func:`ident.vehicle.torque.body_torques`);
4. the inertias, band-limited (:func:`ident.vehicle.inertia.estimate_inertia`);
   on the PWM path with the thrust equation's lag, their intervals include the
   change of ``J`` over the lag's 95 % interval (in the band the torque goes
   with ``1 / T``: a lag the log hardly determines leaves ``J`` undetermined too).

Everything not identified carries its reason. The result's ``vehicle`` is the
description completed with what this flight measured (inertias excepted:
those are pooled over flights by the caller).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
import pandas as pd

from ident.errors import FitError
from ident.logs.flightlog import FlightLog
from ident.logs.quality import DataQuality
from ident.rotor.estimate import Estimate
from ident.rotor.flight import FlightRotorFit, fit_rotor_flight
from ident.rotor.map import RotorMap
from ident.rotor.speed import MAX_LAG_HALF_WIDTH, SpeedModel, fit_thrust_coefficient, speed_gains
from ident.vehicle.description import VehicleDescription
from ident.vehicle.inertia import InertiaEstimate, estimate_inertia
from ident.vehicle.quadrotor import QuadrotorParams
from ident.vehicle.torque import (TorquePath, battery_voltage, body_torques, fit_speed_models, flight_frame,
                                  measured_or_modelled_speeds)

#: Per-motor gains from the accelerometer are used only when each 95 % half-width is within this fraction.
MAX_GAIN_HALF_WIDTH = 0.05
#: ``MotorLag.source`` of the lag the thrust equation (accelerometer) gives on the PWM path.
THRUST_EQUATION = "thrust equation (accelerometer)"


@dataclass(frozen=True)
class MotorLag:
    """A motor's lag as one flight determines it.

    Attributes
    ----------
    motor
        1-based.
    time_constant
        First-order time constant [s] (with its interval where known).
    dead_time
        Dead time [s].
    source
        ``"rotor speed"``, ``"borrowed ..."``, ``"thrust equation (accelerometer)"``,
        ``"vehicle description"``.
    """

    motor: int
    time_constant: Estimate
    dead_time: float
    source: str

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready fields."""
        return {"motor": self.motor, "time_constant_s": self.time_constant.to_dict(), "dead_time_s": self.dead_time,
                "source": self.source}


@dataclass(frozen=True)
class FlightIdentification:
    """What one log identifies about the vehicle (see the module docstring).

    Attributes
    ----------
    source
        The log.
    rate_hz
        Rate of the frame fitted.
    mass, mass_source
        Mass used [kg] and where it comes from.
    quality
        The data-quality findings and masks.
    path
        ``"rotor speed"`` or ``"PWM"``.
    speed_models
        Per-motor speed models (rotor-speed path), else ``()``.
    thrust_coefficient
        ``k_f`` [N/(rad/s)^2] (rotor-speed path), else ``None``.
    stand_thrust_coefficient
        The thrust stand's ``k_f`` for comparison, or ``None``.
    gains
        Per-motor thrust gains over the base map, ``None`` where not identified.
    rotor_notes
        Why some gains or lags are not identified, or how they were obtained.
    lags
        Per-motor lags.
    inertia
        The band-limited inertia estimate, or ``None``.
    flight_fit
        The accelerometer fit (PWM-path gains and lag; its all-frequency
        inertia ratios are the baseline), or ``None``.
    not_identified
        Reasons for everything this flight does not identify.
    vehicle
        The description completed with this flight's rotor values.
    torque_sources
        Per motor, where its thrust comes from (measured speed or PWM path).
    torques
        The torque path of the flight (not saved).
    seconds
        CPU time of the identification [s].
    """

    source: str
    rate_hz: float
    mass: float
    mass_source: str
    quality: DataQuality
    path: str
    speed_models: tuple[SpeedModel, ...]
    thrust_coefficient: Estimate | None
    stand_thrust_coefficient: Estimate | None
    gains: tuple[Estimate | None, ...]
    rotor_notes: tuple[str, ...]
    lags: tuple[MotorLag, ...]
    inertia: InertiaEstimate | None
    flight_fit: FlightRotorFit | None
    not_identified: tuple[str, ...]
    vehicle: VehicleDescription
    torque_sources: tuple[str, ...]
    torques: TorquePath | None
    seconds: float

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready summary (without the per-row arrays)."""
        kf, stand = self.thrust_coefficient, self.stand_thrust_coefficient
        return {
            "source": self.source, "rate_hz": self.rate_hz, "mass_kg": self.mass, "mass_source": self.mass_source,
            "quality": self.quality.to_dict(), "path": self.path,
            "torque_sources": list(self.torque_sources),
            "speed_models": [m.to_dict() for m in self.speed_models],
            "thrust_coefficient": None if kf is None else kf.to_dict(),
            "stand_thrust_coefficient": None if stand is None else stand.to_dict(),
            "thrust_coefficient_ratio_to_stand": None if kf is None or stand is None else kf.value / stand.value,
            "thrust_gains": [None if g is None else g.to_dict() for g in self.gains],
            "rotor_notes": list(self.rotor_notes),
            "motor_lags": [lag.to_dict() for lag in self.lags],
            "inertia": None if self.inertia is None else self.inertia.to_dict(),
            "not_identified": list(self.not_identified),
            "seconds": self.seconds,
        }


def _lags_of_speed(models: tuple[SpeedModel, ...]) -> tuple[MotorLag, ...]:
    """The lags the rotor speeds determine (borrowed and undetermined ones left out)."""
    return tuple(MotorLag(m.motor, m.time_constant, m.dead_time, m.source) for m in models
                 if m.measured and m.undetermined is None)


def _lags_of_pwm_path(description: VehicleDescription, fit: FlightRotorFit | None) -> tuple[MotorLag, ...]:
    """The description's motor lags when it states them, else the thrust equation's (one for all motors)."""
    if description.motor_time_constants is not None:
        dead = description.motor_dead_times or (0.0,) * 4
        return tuple(MotorLag(i + 1, Estimate(t, 0.0, "s"), d, "vehicle description")
                     for i, (t, d) in enumerate(zip(description.motor_time_constants, dead)))
    assert fit is not None
    return tuple(MotorLag(i + 1, fit.time_constant, fit.dead_time.value, THRUST_EQUATION) for i in range(4))


def _lag_alternatives(frame: pd.DataFrame, vehicle: VehicleDescription, quality: DataQuality, rate: float,
                      lags: tuple[MotorLag, ...]) -> list[np.ndarray]:
    """PWM-path torques at the ends of the thrust equation's lag interval (none for other lags)."""
    if not lags or any(lag.source != THRUST_EQUATION for lag in lags):
        return []
    out = []
    for end in (0, 1):
        T = tuple(max(lag.time_constant.ci[end], 1.0 / rate) for lag in lags)
        out.append(body_torques(frame, replace(vehicle, motor_time_constants=T), quality, rate_hz=rate,
                                speed_models=()).torques)
    return out


def _scale_error(kf: Estimate | None, fit: FlightRotorFit | None, path: str) -> float:
    """Relative 95 % half-width of the torques' scale: ``k_f`` (rotor speeds) or the mean thrust gain (PWM)."""
    if path == "rotor speed" and kf is not None:
        return kf.half_width / abs(kf.value)
    if fit is not None and "mean_gain" in fit.physical:
        g = fit.physical["mean_gain"]
        return g.half_width / abs(g.value)
    return 0.0


def _rotor_speed_path(frame: pd.DataFrame, quality: DataQuality, models: tuple[SpeedModel, ...],
                      description: VehicleDescription, base: RotorMap, mass: float, rate: float
                      ) -> tuple[Estimate, tuple[Estimate | None, ...], tuple[MotorLag, ...], VehicleDescription,
                                 list[str]]:
    """Thrust coefficient, gains, lags and the completed description from the rotor speeds; and the notes."""
    usable = quality.usable
    pwm = frame[[f"pwm_{i}" for i in range(1, 5)]].to_numpy(dtype=float)
    omega = measured_or_modelled_speeds(frame, quality, models, base, rate)
    kf = fit_thrust_coefficient(omega, frame["acc_z"].to_numpy(dtype=float), mass, usable)
    measured = [m for m in models if m.measured]
    found = dict(zip([m.motor for m in measured],
                     speed_gains(omega, pwm, battery_voltage(frame, quality), base, measured, kf.value,
                                 quality.command_usable, rate)))
    notes = [f"thrust gain of motor {m.motor}: not identified (its rotor-speed channel is not usable)"
             for m in models if not m.measured]
    if not quality.good("vbat"):
        notes.append("thrust gains relative to the base map at a constant voltage (the vbat channel is stuck)")
    notes += [f"lag of motor {m.motor}: not determined ({m.undetermined})" for m in models if m.undetermined]
    notes += [f"lag of motor {m.motor}: not identified (its rotor-speed channel is not usable; the median of the "
              "others is used)" for m in models if not m.measured]
    mean_gain = float(np.mean([g.value for g in found.values()]))
    vehicle = replace(description, mass=mass, rotor_map=base, thrust_coefficient=kf.value,
                      motor_time_constants=tuple(m.time_constant.value for m in models),
                      motor_dead_times=tuple(m.dead_time for m in models),
                      motor_gains=tuple(found[i].value if i in found else mean_gain for i in range(1, 5)))
    return kf, tuple(found.get(i) for i in range(1, 5)), _lags_of_speed(models), vehicle, notes


def _pwm_path(fit: FlightRotorFit | None, description: VehicleDescription, base: RotorMap, mass: float
              ) -> tuple[tuple[Estimate | None, ...], tuple[MotorLag, ...], VehicleDescription, list[str]]:
    """Gains, lags and the completed description without rotor speeds (thrust equation, description); notes."""
    if fit is None and description.motor_time_constants is None:
        return ((None,) * 4, (), replace(description, mass=mass, rotor_map=base),
                ["motor lags and gains: no rotor speeds, none in the description, and no thrust-equation fit"])
    notes = []
    lags = _lags_of_pwm_path(description, fit)
    T = lags[0].time_constant
    if lags[0].source == THRUST_EQUATION and not T.half_width <= MAX_LAG_HALF_WIDTH * T.value:
        notes.append(f"motor lag: not determined by this log ({T.value * 1e3:.0f} ms +- "
                     f"{T.half_width * 1e3:.0f} ms from the thrust equation; the inertias' intervals include it)")
    per_motor = () if fit is None else tuple(fit.physical[f"gain_{i}"] for i in range(1, 5))
    if per_motor and all(g.half_width <= MAX_GAIN_HALF_WIDTH * abs(g.value) for g in per_motor):
        gains: tuple[Estimate | None, ...] = per_motor
        used = tuple(g.value for g in per_motor)
    else:
        gains = (None,) * 4
        mean = (fit.physical["mean_gain"].value,) * 4 if fit is not None else (1.0,) * 4
        used = description.motor_gains or mean
        notes.append("per-motor thrust gains not identified: the accelerometer sees only the four thrusts together "
                     f"(gains {', '.join(f'{g:.3f}' for g in used)} used)")
    vehicle = replace(description, mass=mass, rotor_map=base, motor_gains=used,
                      motor_time_constants=tuple(lag.time_constant.value for lag in lags),
                      motor_dead_times=tuple(lag.dead_time for lag in lags))
    return gains, lags, vehicle, notes


def identify_flight(log: FlightLog, description: VehicleDescription, base: RotorMap, nominal: QuadrotorParams, *,
                    stand_thrust_coefficient: Estimate | None = None,
                    rate_hz: float | None = None) -> FlightIdentification:
    """Identify the vehicle of one log (see the module docstring).

    Parameters
    ----------
    log
        The flight.
    description
        What is known about the vehicle (mass, layout, rotor diameter, lags).
    base
        The base rotor map (thrust stand or published), unless the description has one.
    nominal
        The nominal model (its mass is used when the description gives none).
    stand_thrust_coefficient
        ``k_f`` of a thrust stand, for comparison.
    rate_hz
        Rate of the frame (default: the log's fastest, at most 500 Hz).

    Raises
    ------
    FitError
        The log lacks the gyro, ``acc_z`` or a PWM channel.
    """
    started = time.process_time()
    base = description.rotor_map or base
    frame, rate, quality = flight_frame(log, description.rotor_diameter, rate_hz)
    mass, mass_source = description.mass_or(nominal)
    notes: list[str] = []
    fit = models = None
    if "vbat" not in frame.columns:
        notes.append("rotors: the log has no battery voltage, which the rotor map needs")
    else:
        try:
            fit = fit_rotor_flight(frame.assign(vbat=battery_voltage(frame, quality)), base, rate_hz=rate,
                                   mass=mass, arm=description.arm, config=description.config, mask=quality.usable)
        except FitError as exc:
            notes.append(f"thrust-equation fit: {exc}")
        try:
            models = fit_speed_models(frame, quality, rate, base)
        except FitError as exc:
            notes.append(f"rotor speeds: {exc}")
    models = models or ()
    kf = None
    if models:
        path = "rotor speed"
        kf, gains, lags, vehicle, rotor_notes = _rotor_speed_path(frame, quality, models, description, base, mass,
                                                                  rate)
    else:
        path = "PWM"
        notes.append("thrust coefficient k_f: the log has no usable rotor speeds")
        gains, lags, vehicle, rotor_notes = _pwm_path(fit, description, base, mass)
    torques = inertia = None
    if lags or models:
        torques = body_torques(frame, vehicle, quality, rate_hz=rate, speed_models=models)
        alternatives = _lag_alternatives(frame, vehicle, quality, rate, lags)
        try:
            inertia = estimate_inertia(frame[["gyro_x", "gyro_y", "gyro_z"]].to_numpy(dtype=float),
                                       torques.torques, quality.usable, rate_hz=rate,
                                       torque_scale_error=_scale_error(kf, fit, path),
                                       torque_alternatives=alternatives)
            notes.extend(f"J{a.axis}: {a.reason}" for a in inertia.axes if a.reason)
        except FitError as exc:
            notes.append(f"Jx, Jy, Jz: {exc}")
    else:
        notes.append("Jx, Jy, Jz: no torques without motor lags")
    return FlightIdentification(
        source=log.meta.source, rate_hz=rate, mass=mass, mass_source=mass_source, quality=quality, path=path,
        speed_models=models, thrust_coefficient=kf, stand_thrust_coefficient=stand_thrust_coefficient,
        gains=gains, rotor_notes=tuple(rotor_notes), lags=lags, inertia=inertia, flight_fit=fit,
        not_identified=tuple(notes + rotor_notes), vehicle=vehicle,
        torque_sources=() if torques is None else torques.sources, torques=torques,
        seconds=time.process_time() - started)
