"""The torque path: body torques of a flight from its rotor speeds, or from its PWMs through the motor lag.

For each motor of a log (in the vehicle description's motor order):

* a usable rotor-speed channel gives the thrust directly, ``F_i = k_f omega_i^2``
  (the description's thrust coefficient);
* a broken rotor-speed channel (see :mod:`ident.logs.quality`) is replaced by
  the motor's speed from its PWM (through the base rotor map) with a
  first-order lag and dead time (:class:`ident.rotor.speed.SpeedModel`, fitted
  on this log for the motors whose speed is measured and borrowed from them
  for the others);
* a log without rotor speeds goes the PWM way: ``F_i = g_i lag_i(sqrt(F_base(pwm_i, vbat)))^2``
  (the rotor speed lags, :func:`ident.rotor.fit.rotor_thrust`) with the description's base
  rotor map, per-motor gains, lags and dead times
  (a stuck battery-voltage channel is replaced by its flight's median).

The wrench is ``(F, tau_phi, tau_theta, tau_psi) = M (F_1, .., F_4)`` with the
description's allocation matrix (:meth:`VehicleDescription.allocation`): the
rotors' aerodynamic thrusts and reaction torques, without the reaction of the
rotors' own angular acceleration. :func:`torque_path` does it all from a
:class:`~ident.logs.flightlog.FlightLog`; :func:`body_torques` from an aligned
frame and its :class:`~ident.logs.quality.DataQuality`.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import pandas as pd

from ident.errors import FitError
from ident.logs.flightlog import FlightLog
from ident.logs.quality import DataQuality, check_quality
from ident.rotor.map import RotorMap
from ident.rotor.fit import rotor_thrust
from ident.rotor.speed import SpeedModel, borrowed_model, check_lags, fit_speed_model, speed_drive
from ident.vehicle.description import VehicleDescription, per_motor

#: Canonical columns the vehicle identification reads (those present are taken).
FRAME_COLUMNS = ("gyro_x", "gyro_y", "gyro_z", "acc_x", "acc_y", "acc_z", *(f"pwm_{i}" for i in range(1, 5)),
                 *(f"omega_{i}" for i in range(1, 5)), "vbat", "pos_d", "vel_n", "vel_e", "vel_d")
#: Columns a vehicle identification needs.
IDENTIFICATION_COLUMNS = ("gyro_x", "gyro_y", "gyro_z", "acc_z", *(f"pwm_{i}" for i in range(1, 5)))
#: Columns the torque path needs (the rates are the rate models' outputs).
TORQUE_COLUMNS = ("gyro_x", "gyro_y", "gyro_z", *(f"pwm_{i}" for i in range(1, 5)))
#: The rotor-speed channels.
ROTOR_SPEEDS = tuple(f"omega_{i}" for i in range(1, 5))
#: Highest rate [Hz] a log is resampled to for the vehicle identification.
MAX_RATE_HZ = 500.0
#: Motor lag [s] assumed on the PWM path when neither the description nor the flight gives one.
DEFAULT_TIME_CONSTANT = 0.03


@dataclass(frozen=True)
class TorquePath:
    """Body torques of one flight and where they come from.

    Attributes
    ----------
    torques
        ``(tau_phi, tau_theta, tau_psi)`` [N m], body FRD, shape (n, 3).
    thrust
        Total rotor thrust [N], shape (n,).
    motor_thrusts
        ``F_1..F_4`` [N], shape (n, 4).
    omega
        Rotor speeds used (measured or modelled) [rad/s], shape (n, 4), or
        ``None`` on the PWM path.
    usable
        Rows usable for fits (the quality mask), shape (n,).
    sources
        Per motor, where its thrust comes from.
    speed_models
        The speed models fitted or borrowed on this log (rotor-speed path), else ``()``.
    quality
        The data-quality findings of the frame.
    """

    torques: np.ndarray
    thrust: np.ndarray
    motor_thrusts: np.ndarray
    omega: np.ndarray | None
    usable: np.ndarray
    sources: tuple[str, ...]
    speed_models: tuple[SpeedModel, ...]
    quality: DataQuality


def flight_frame(log: FlightLog, rotor_diameter: float, rate_hz: float | None = None, *,
                 required: Sequence[str] = IDENTIFICATION_COLUMNS, extra: Sequence[str] = (),
                 rotor_speeds: bool = True) -> tuple[pd.DataFrame, float, DataQuality]:
    """The aligned frame of a log for the vehicle identification, its rate and its data quality.

    Columns of :data:`FRAME_COLUMNS` (and ``extra``) present in the log, each
    from its fastest stream, at ``rate_hz`` (default: the fastest rate of the
    ``required`` channels, at most :data:`MAX_RATE_HZ`); the quality check
    (:func:`ident.logs.quality.check_quality`) takes the time gaps from the
    raw time stamps of those streams. ``rotor_speeds=False`` leaves the
    rotor-speed channels out (the torques then go the PWM way).

    Raises
    ------
    FitError
        The log lacks a ``required`` channel (default: the gyro, ``acc_z``, the PWMs).
    """
    present = [c for c in (*FRAME_COLUMNS, *extra) if log.has(c) and (rotor_speeds or c not in ROTOR_SPEEDS)]
    missing = [c for c in required if c not in present]
    if missing:
        what = "a vehicle identification" if tuple(required) == IDENTIFICATION_COLUMNS else "its torques"
        raise FitError(f"{log.meta.source}: the log lacks {', '.join(missing)} for {what}")
    rate = float(rate_hz) if rate_hz else min(MAX_RATE_HZ, max(log.find(c).rate_hz for c in required))
    frame = log.to_frame(rate, columns=present)
    streams = sorted({log.find(c).name for c in present})
    quality = check_quality(frame, rate_hz=rate, times_ns=[log.stream(s).t_ns for s in streams],
                            rotor_diameter=rotor_diameter)
    return frame, rate, quality


def fit_speed_models(frame: pd.DataFrame, quality: DataQuality, rate_hz: float,
                     base: RotorMap) -> tuple[SpeedModel, ...]:
    """Each motor's speed model: fitted where its rotor-speed channel is usable, borrowed from those otherwise.

    The fits take the rows usable for command fits (no motor saturated: a command pinned at a cap is not
    the one the motor's speed follows).

    Returns ``()`` when the frame has no usable rotor-speed channel.
    """
    good = [i for i in range(1, 5) if f"omega_{i}" in frame.columns and quality.good(f"omega_{i}")]
    if not good:
        return ()
    drive = speed_drives(frame, quality, base)
    fitted = check_lags([fit_speed_model(drive[:, i - 1], frame[f"omega_{i}"].to_numpy(dtype=float),
                                         quality.command_usable,
                                         rate_hz=rate_hz, motor=i) for i in good])
    own = {m.motor: m for m in fitted}
    return tuple(own[i] if i in own else borrowed_model(fitted, i) for i in range(1, 5))


def speed_drives(frame: pd.DataFrame, quality: DataQuality, base: RotorMap) -> np.ndarray:
    """:func:`ident.rotor.speed.speed_drive` of the four motors, shape (n, 4)."""
    vbat = battery_voltage(frame, quality)
    return np.column_stack([speed_drive(base, frame[f"pwm_{i}"].to_numpy(dtype=float), vbat, i) for i in range(1, 5)])


def battery_voltage(frame: pd.DataFrame, quality: DataQuality) -> np.ndarray:
    """Battery voltage per row [V]; for a stuck channel its median throughout (a gain absorbs the level)."""
    if "vbat" not in frame.columns:
        raise FitError("the PWM path needs the battery voltage (vbat)")
    v = frame["vbat"].to_numpy(dtype=float)
    return v if quality.good("vbat") else np.full(len(v), float(np.median(v)))


def measured_or_modelled_speeds(frame: pd.DataFrame, quality: DataQuality, models: Sequence[SpeedModel],
                                base: RotorMap, rate_hz: float) -> np.ndarray:
    """Rotor speeds [rad/s], shape (n, 4): measured where the model is the motor's own, modelled otherwise."""
    drive = speed_drives(frame, quality, base)
    return np.column_stack([frame[f"omega_{m.motor}"].to_numpy(dtype=float) if m.measured
                            else m.predict(drive[:, m.motor - 1], rate_hz) for m in models])


def body_torques(frame: pd.DataFrame, vehicle: VehicleDescription, quality: DataQuality, *, rate_hz: float,
                 speed_models: Sequence[SpeedModel] | None = None) -> TorquePath:
    """Body torques of an aligned frame (see the module docstring).

    Parameters
    ----------
    frame
        Canonical columns (:func:`flight_frame`); pwm_1..4 and, where used,
        omega_1..4 and vbat.
    vehicle
        The vehicle: its allocation, and ``thrust_coefficient`` for the
        rotor-speed path or ``rotor_map`` (with ``motor_gains``,
        ``motor_time_constants``, ``motor_dead_times`` where known) for the PWM path.
    quality
        The frame's data quality (:func:`flight_frame`).
    rate_hz
        Sample rate of ``frame``.
    speed_models
        Speed models of this log, when already fitted (else fitted here when
        the frame has a usable rotor-speed channel).

    Raises
    ------
    FitError
        The vehicle lacks what the path needs.
    """
    if vehicle.rotor_map is None:
        raise FitError("the torque path needs the vehicle's rotor map")
    pwm = frame[[f"pwm_{i}" for i in range(1, 5)]].to_numpy(dtype=float)
    models = (tuple(speed_models) if speed_models is not None
              else fit_speed_models(frame, quality, rate_hz, vehicle.rotor_map))
    if models:
        if vehicle.thrust_coefficient is None:
            raise FitError("the rotor-speed path needs the vehicle's thrust coefficient")
        omega = measured_or_modelled_speeds(frame, quality, models, vehicle.rotor_map, rate_hz)
        sources = ["measured rotor speed" if m.measured else f"PWM through the speed model {m.source}"
                   for m in models]
        F = vehicle.thrust_coefficient * omega**2
    else:
        omega = None
        vbat = battery_voltage(frame, quality)
        gains = per_motor(vehicle.motor_gains, 1.0)
        lags = per_motor(vehicle.motor_time_constants, DEFAULT_TIME_CONSTANT)
        dead = per_motor(vehicle.motor_dead_times, 0.0)
        base = vehicle.rotor_map.thrust(pwm, np.repeat(vbat[:, None], 4, axis=1))
        F = np.column_stack([gains[i] * rotor_thrust(base[:, i], lags[i], dead[i], rate_hz) for i in range(4)])
        sources = [f"PWM through the rotor map, gain {gains[i]:.3f}, lag {lags[i] * 1e3:.0f} ms"
                   + (f" + {dead[i] * 1e3:.0f} ms" if dead[i] else "") for i in range(4)]
    wrench = F @ vehicle.allocation().T
    return TorquePath(torques=wrench[:, 1:], thrust=wrench[:, 0], motor_thrusts=F, omega=omega,
                      usable=quality.usable, sources=tuple(sources), speed_models=models, quality=quality)


def torque_path(log: FlightLog, vehicle: VehicleDescription, rate_hz: float | None = None, *,
                extra: Sequence[str] = (), rotor_speeds: bool = True) -> tuple[pd.DataFrame, TorquePath]:
    """The body torques of a log and the rows usable for fits (frame, quality and torques in one call).

    Parameters
    ----------
    log
        The flight (the gyro and the four PWMs needed; rotor speeds, battery
        voltage, height and velocity used when present).
    vehicle
        The identified vehicle (a run's ``vehicle/vehicle.json``, see
        :func:`ident.vehicle.description.load_vehicle`).
    rate_hz
        Rate of the frame (default :func:`flight_frame`'s).
    extra
        More canonical columns to carry in the frame when the log has them
        (e.g. the attitude).
    rotor_speeds
        ``False``: the rotor-speed channels are not read, every torque goes the PWM way.

    Returns
    -------
    frame, path
        The aligned frame and its :class:`TorquePath` (row for row).
    """
    frame, rate, quality = flight_frame(log, vehicle.rotor_diameter, rate_hz, required=TORQUE_COLUMNS, extra=extra,
                                        rotor_speeds=rotor_speeds)
    try:
        return frame, body_torques(frame, vehicle, quality, rate_hz=rate)
    except FitError as exc:  # name the log: the torque path's own messages do not know it
        raise FitError(f"{log.meta.source}: {exc}") from exc
