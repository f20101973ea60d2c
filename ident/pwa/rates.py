"""Regressors for the angular-rate dynamics of a quadrotor, from flight logs (``--preset rates``).

The discrete-time rate dynamics at sample time ``dt`` (Euler's equations with
the correct coupling signs, body FRD)::

    p_{k+1} = p_k + dt (((Jy - Jz)/Jx) q_k r_k + tau_phi,k / Jx)    (and q, r alike)

are affine in the torques and, away from large rates, nearly linear in the
rates; a PWA model over ``phi_k = (p, q, r, tau_phi, tau_theta, tau_psi)_k``
captures the bilinear coupling, the rotor saturation and the battery
dependence region by region. Outputs are ``(p, q, r)_{k+1}``.

Torques come from the four logged PWM commands: per-motor thrust ``F_i`` and
reaction torque ``t_i`` from a :class:`ident.rotor.map.RotorMap` at the logged
battery voltage, then the X mixer geometry of
:func:`ident.vehicle.quadrotor.allocation_matrix` (rotor ``i`` at ``(x_i, y_i)``
gives ``tau_phi = -y_i F_i``, ``tau_theta = x_i F_i``, ``tau_psi = s_i t_i``),
which reproduces the firmware mixer's signs in FRD.

What matters (checked with ``benchmarks/pwa.py`` and one-mode fits, simulated
chirp -> multisine flights, validation RMS): the rotor lag. Without it the
one-step error is (0.12, 0.13, 0.06) rad/s and the 50-step error 52 rad/s;
with the simulator's 30 ms lag (0.017, 0.021, 0.013) and 0.23 rad/s; 20 or 50 ms
are 2x worse. Adding ``vbat`` as a regressor changes nothing (the rotor map
already takes the voltage). On the real NanoBench flights (100 Hz logs) the lag
does not help and ``vbat`` helps one axis and hurts another, so the preset
keeps the six regressors and the lag is an option (``--rotor-lag``).

Torque source (``torque_source``): measured rotor speeds where the log has
them (``omega_1..4``: the RPM deck's ``rpm.m*``, the nano-drone benchmark's
eRPM) and every channel passes :func:`check_rotor_speeds`, else the PWM
commands through the rotor map and the motor lag. Rotor speeds carry what the
rotors did, not what they were told: no lag, no battery dependence. The one
conversion from rotor speeds to the wrench is :func:`torque_from_rotor_speeds`
(thrust ``k_f omega^2`` per rotor through the mixer geometry), so that a
vehicle identification's own torque path can replace it in one place.

Body velocity: when the log has the velocity (``vel_n, vel_e, vel_d``) and
the attitude (quaternion, else Euler angles), the frame also holds the
velocity in body axes ``u, v, w`` [m/s]. On real flights the rotors' drag
and blade flapping make a moment that grows with it (on the nano-drone
flights it explains about 90 % of the slow part of the torque that does not
accelerate the body), so it is a regressor of the rate model when present.

Resampling: logs faster than the model rate (the 500 Hz uSD logs) are put on
a clock of an integer multiple of the model rate; the rates are taken at the
model's sample instants and the torques are averaged over each sample
interval (the PWM is held between controller ticks, so the mean torque over
``[t_k, t_{k+1})`` is what drives ``p_k -> p_{k+1}``). Logs at the model rate
are used as they are.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np
import pandas as pd
from scipy.signal import lfilter

from ident.errors import FitError
from ident.logs.flightlog import FlightLog
from ident.pwa.model import parse_regressor_name
from ident.vehicle.quadrotor import (QuadrotorParams, YAW_SIGNS, allocation_matrix, euler_to_quaternion,
                                     quaternion_to_rotation)
from ident.rotor.map import RotorMap, published_map
from ident.rotor.motors import CF21_RPM_COEFF
from ident.vehicle.sim import CF21_NOMINAL

#: Regressors of the ``rates`` preset.
RATE_REGRESSORS: tuple[str, ...] = ("p", "q", "r", "tau_phi", "tau_theta", "tau_psi")
#: Outputs of the ``rates`` preset (at the next step).
RATE_OUTPUTS: tuple[str, ...] = ("p", "q", "r")
#: Model sample time of the preset [s].
RATE_DT = 0.01
#: Default rotor time constant [s] (Crazyflie 2.x brushed motors, about 30 ms).
MOTOR_TIME_CONSTANT = 0.03

#: Body-frame velocity columns of the frame (when the log has velocity and attitude).
BODY_VELOCITY: tuple[str, ...] = ("u", "v", "w")
#: Default thrust per squared rotor speed [N s^2 / rad^2]: the Bitcraze 2021 stand's
#: ``F = a rpm^2`` (:data:`ident.rotor.motors.CF21_RPM_COEFF`) in rad/s.
THRUST_COEFF = CF21_RPM_COEFF * (60.0 / (2.0 * np.pi)) ** 2
#: Torque sources of :func:`rate_frame`.
TORQUE_SOURCES: tuple[str, ...] = ("auto", "rotor-speed", "pwm")

_GYRO = {"p": "gyro_x", "q": "gyro_y", "r": "gyro_z"}
_PWM = ("pwm_1", "pwm_2", "pwm_3", "pwm_4")
_OMEGA = ("omega_1", "omega_2", "omega_3", "omega_4")
_VEL = ("vel_n", "vel_e", "vel_d")
_QUAT = ("quat_w", "quat_x", "quat_y", "quat_z")
_EULER = ("roll", "pitch", "yaw")


def default_rotor_map() -> RotorMap:
    """The rotor map used when none is given: the CF2.1 firmware's cubic in ``vbat * PWM``."""
    return published_map("firmware_cf21_legacy")


def wrench_from_pwm(
    pwm: np.ndarray,
    vbat: np.ndarray,
    rotor: RotorMap | None = None,
    params: QuadrotorParams = CF21_NOMINAL,
    *,
    time_constant: float = 0.0,
    dt: float | None = None,
) -> np.ndarray:
    """Total thrust and body torques from the four PWM commands.

    Parameters
    ----------
    pwm
        ``(N, 4)`` PWM counts of motors M1..M4.
    vbat
        ``(N,)`` battery voltage [V].
    rotor
        Rotor map (default :func:`default_rotor_map`).
    params
        Vehicle geometry (arm length, configuration).
    time_constant
        First-order lag [s] of the rotors: each motor's thrust follows its
        steady value ``f(PWM, vbat)`` as ``F' = (f - F) / T`` (exactly
        discretised at the row period ``dt``); 0 means no lag.
    dt
        Row period [s] (needed with a lag).

    Returns
    -------
    numpy.ndarray
        ``(N, 4)``: ``F`` [N] and ``tau_phi, tau_theta, tau_psi`` [N m], body FRD.
    """
    rotor = rotor or default_rotor_map()
    P = np.asarray(pwm, dtype=float)
    V = np.asarray(vbat, dtype=float)[:, None] * np.ones((1, P.shape[1]))
    F = np.maximum(rotor.thrust(P, V), 0.0)
    t = rotor.torque(P, V) * (F > 0)
    if time_constant > 0:
        if dt is None:
            raise ValueError("a rotor lag needs the row period dt")
        a = 1.0 - np.exp(-dt / time_constant)
        F = lfilter([a], [1.0, a - 1.0], F, axis=0, zi=(1.0 - a) * F[:1])[0]
        t = lfilter([a], [1.0, a - 1.0], t, axis=0, zi=(1.0 - a) * t[:1])[0]
    M = allocation_matrix(replace(params, yaw_torque_coeff=1.0))
    out = F @ M.T
    out[:, 3] = t @ YAW_SIGNS
    return out


def torque_from_rotor_speeds(omega: np.ndarray, params: QuadrotorParams = CF21_NOMINAL,
                             thrust_coeff: float = THRUST_COEFF) -> np.ndarray:
    """Total thrust and body torques from the four rotor speeds.

    Each rotor pushes ``F_i = k_f omega_i^2`` and its reaction torque is
    ``params.yaw_torque_coeff F_i``; the mixer geometry of
    :func:`ident.vehicle.quadrotor.allocation_matrix` gives the wrench.

    Parameters
    ----------
    omega
        ``(N, 4)`` rotor speeds of M1..M4 [rad/s].
    params
        Vehicle geometry (arm length, configuration, yaw torque coefficient).
    thrust_coeff
        ``k_f`` [N s^2 / rad^2] (default :data:`THRUST_COEFF`).

    Returns
    -------
    numpy.ndarray
        ``(N, 4)``: ``F`` [N] and ``tau_phi, tau_theta, tau_psi`` [N m], body FRD.
    """
    F = thrust_coeff * np.asarray(omega, dtype=float) ** 2
    return F @ allocation_matrix(params).T


@dataclass(frozen=True)
class RotorSpeedCheck:
    """The outcome of :func:`check_rotor_speeds` for one log.

    Attributes
    ----------
    usable
        Whether every channel is good enough to give the torques.
    omega
        ``(N, 4)`` the speeds with isolated bad samples replaced by linear interpolation.
    bad_fraction
        ``(4,)`` fraction of airborne samples flagged per channel.
    message
        What was found (empty when nothing was).
    """

    usable: bool
    omega: np.ndarray
    bad_fraction: np.ndarray
    message: str


#: Largest fraction of airborne samples of one rotor-speed channel that may be repaired.
MAX_BAD_FRACTION = 0.01


def check_rotor_speeds(omega: np.ndarray, *, max_bad_fraction: float = MAX_BAD_FRACTION) -> RotorSpeedCheck:
    """Per-channel plausibility of logged rotor speeds.

    A sample of channel ``i`` is bad when the other three channels spin (their
    median above 30 % of its airborne median) and channel ``i`` reads below
    a fifth or above three times their median: a rotor cannot stop or triple
    while the others carry the vehicle. (The RPM deck of the jana24/27/30
    flights reads zero on M1 21-76 % of the time; the eRPM of one nano-drone
    flight spikes to 6 million.) Channels with at most ``max_bad_fraction``
    bad samples are repaired by interpolation; with more the log's rotor
    speeds are not usable.
    """
    W = np.asarray(omega, dtype=float)
    out = W.copy()
    bad_fraction = np.zeros(4)
    notes = []
    for i in range(4):
        others = np.median(np.delete(W, i, axis=1), axis=1)
        spinning = others > 0.3 * np.median(others[others > 0]) if np.any(others > 0) else np.zeros(len(W), bool)
        bad = spinning & ((W[:, i] < 0.2 * others) | (W[:, i] > 3.0 * others) | ~np.isfinite(W[:, i]))
        bad_fraction[i] = bad.sum() / max(1, spinning.sum())
        if bad.any():
            notes.append(f"omega_{i + 1}: {bad.sum()} implausible sample(s) ({100 * bad_fraction[i]:.1f} % of the "
                         "airborne ones)")
            good = np.flatnonzero(~bad)
            if good.size:
                out[bad, i] = np.interp(np.flatnonzero(bad), good, W[good, i])
    usable = bool(np.all(bad_fraction <= max_bad_fraction))
    return RotorSpeedCheck(usable, out, bad_fraction, "; ".join(notes))


def body_velocity(frame: pd.DataFrame) -> np.ndarray | None:
    """``(N, 3)`` velocity in FRD body axes from NED velocity and attitude columns, or ``None``."""
    if not all(c in frame.columns for c in _VEL):
        return None
    if all(c in frame.columns for c in _QUAT):
        quat = frame[list(_QUAT)].to_numpy(dtype=float)
    elif all(c in frame.columns for c in _EULER):
        quat = euler_to_quaternion(frame[list(_EULER)].to_numpy(dtype=float))
    else:
        return None
    R = quaternion_to_rotation(quat)  # body -> NED
    return np.einsum("nji,nj->ni", R, frame[list(_VEL)].to_numpy(dtype=float))


@dataclass(frozen=True)
class RateData:
    """Rate-dynamics samples of one or more flights on the model's clock.

    Attributes
    ----------
    frame
        Columns ``p, q, r`` [rad/s] at the sample instants, ``tau_phi,
        tau_theta, tau_psi`` [N m] and ``F`` [N] averaged over each interval,
        ``vbat`` [V] (NaN when not logged), ``u, v, w`` [m/s] when every
        flight has them, ``segment`` (the flight index).
    dt
        Sample time [s].
    sources
        The flights, in segment order.
    torque_sources
        ``"rotor-speed"`` or ``"pwm"`` per flight.
    notes
        Per flight, what the rotor-speed check found (or why PWM was used).
    """

    frame: pd.DataFrame
    dt: float
    sources: tuple[str, ...]
    torque_sources: tuple[str, ...] = ()
    notes: tuple[str, ...] = ()


def rate_frame(
    log: FlightLog,
    *,
    dt: float = RATE_DT,
    rotor: RotorMap | None = None,
    params: QuadrotorParams = CF21_NOMINAL,
    time_constant: float = MOTOR_TIME_CONSTANT,
    torque_source: str = "auto",
    thrust_coeff: float = THRUST_COEFF,
) -> pd.DataFrame:
    """Rates, torques, voltage and body velocity of one flight on a clock of period ``dt``.

    ``torque_source`` is ``"auto"`` (rotor speeds when logged and
    plausible, else PWM), ``"rotor-speed"`` or ``"pwm"``; the one used and
    what the rotor-speed check found are in ``frame.attrs["torque_source"]``
    and ``frame.attrs["note"]``. ``time_constant`` is the rotors' lag applied
    to the PWM-derived thrusts (see :func:`wrench_from_pwm`); ``thrust_coeff``
    converts rotor speeds (:func:`torque_from_rotor_speeds`).

    Raises
    ------
    FitError
        If the log lacks gyro columns, or the columns of every usable torque source.
    """
    if torque_source not in TORQUE_SOURCES:
        raise FitError(f"torque source must be one of {', '.join(TORQUE_SOURCES)}, not {torque_source!r}")
    gyro = list(_GYRO.values())
    missing = [c for c in gyro if not log.has(c)]
    has_speeds = all(log.has(c) for c in _OMEGA)
    pwm_missing = [c for c in (*_PWM, "vbat") if not log.has(c)]
    if torque_source == "rotor-speed" and not has_speeds:
        missing += [c for c in _OMEGA if not log.has(c)]
    if torque_source == "pwm" or (torque_source == "auto" and not has_speeds):
        missing += pwm_missing
    if missing:
        raise FitError(f"{log.meta.source}: the rates preset needs columns {', '.join(missing)}")
    extra = [c for c in (*_VEL, *_QUAT, *_EULER) if log.has(c)]
    inputs = [c for c in (*_OMEGA, *_PWM, "vbat") if log.has(c)]
    native = max(log.find(c).rate_hz for c in gyro + inputs)
    sub = max(1, int(round(native * dt)))
    fine = log.to_frame(rate_hz=sub / dt, columns=gyro + inputs + extra)
    n = len(fine) // sub
    if n < 3:
        raise FitError(f"{log.meta.source}: too short for the rates preset ({len(fine)} rows)")
    note, source = "", "pwm"
    if has_speeds and torque_source != "pwm":
        check = check_rotor_speeds(fine[list(_OMEGA)].to_numpy())
        note = check.message
        if check.usable or torque_source == "rotor-speed":
            source = "rotor-speed"
            wrench = torque_from_rotor_speeds(check.omega, params, thrust_coeff)
        elif pwm_missing:
            raise FitError(f"{log.meta.source}: rotor speeds not usable ({note}) and no {', '.join(pwm_missing)}")
        else:
            note += "; torques from the PWM commands instead"
    if source == "pwm":
        vbat = fine["vbat"].to_numpy()
        if np.ptp(vbat) == 0.0:
            note = "; ".join(filter(None, [note, f"vbat constant at {vbat[0]:.3f} V (stuck?): the PWM torques "
                                                 "assume that voltage"]))
        wrench = wrench_from_pwm(fine[list(_PWM)].to_numpy(), vbat, rotor, params,
                                 time_constant=time_constant, dt=dt / sub)
    blocks = wrench[: n * sub].reshape(n, sub, 4).mean(axis=1)
    take = np.arange(n) * sub
    vbat = (fine["vbat"].to_numpy()[: n * sub].reshape(n, sub).mean(axis=1) if "vbat" in fine.columns
            else np.full(n, np.nan))
    out = pd.DataFrame(
        {
            "t": (fine.index.to_numpy()[take] - fine.index[0]) * 1e-9,
            **{name: fine[col].to_numpy()[take] for name, col in _GYRO.items()},
            "tau_phi": blocks[:, 1],
            "tau_theta": blocks[:, 2],
            "tau_psi": blocks[:, 3],
            "F": blocks[:, 0],
            "vbat": vbat,
        }
    )
    velocity = body_velocity(fine.iloc[take])
    if velocity is not None:
        out[list(BODY_VELOCITY)] = velocity
    out.attrs.update(torque_source=source, note=note)
    return out


def lagged_design(
    frame: pd.DataFrame,
    regressors: Sequence[str],
    outputs: Sequence[str],
    segment: np.ndarray | None = None,
    *,
    output_lead: int = 1,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Regressor matrix and outputs from a table.

    Row ``k`` of the result holds the regressors at table row ``k`` (an entry
    ``"x[-j]"`` is column ``x`` at row ``k - j``) and the outputs at row
    ``k + output_lead``: the next row for a time series (the default), the
    same row for a static regression (``output_lead=0``). Rows whose lags or
    output row would cross a change of ``segment`` (a new flight) are left out.

    Returns
    -------
    X, Y, seg
        ``(M, n)``, ``(M, m)`` and the segment id of each row.

    Raises
    ------
    FitError
        If a column is missing, ``output_lead`` is negative, or nothing is left.
    """
    if output_lead < 0:
        raise FitError(f"output_lead must be 0 or positive, got {output_lead}")
    parsed = [parse_regressor_name(r) for r in regressors]
    missing = sorted({b for b, _ in parsed if b not in frame.columns} | {o for o in outputs if o not in frame.columns})
    if missing:
        raise FitError(f"columns not in the data: {', '.join(missing)} (have: {', '.join(map(str, frame.columns))})")
    n = len(frame)
    seg = np.zeros(n, dtype=np.int64) if segment is None else np.asarray(segment)
    max_lag = max((lag for _, lag in parsed), default=0)
    rows = np.arange(max_lag, n - output_lead)
    ok = (seg[rows + output_lead] == seg[rows]) & (seg[rows - max_lag] == seg[rows])
    rows = rows[ok]
    if rows.size == 0:
        raise FitError("no complete regressor row in the data")
    X = np.column_stack([frame[b].to_numpy(dtype=float)[rows - lag] for b, lag in parsed])
    Y = np.column_stack([frame[o].to_numpy(dtype=float)[rows + output_lead] for o in outputs])
    return X, Y, seg[rows]


def rate_data(
    logs: Sequence[FlightLog], *, dt: float = RATE_DT, rotor: RotorMap | None = None,
    params: QuadrotorParams = CF21_NOMINAL, time_constant: float = MOTOR_TIME_CONSTANT,
    torque_source: str = "auto", thrust_coeff: float = THRUST_COEFF,
) -> RateData:
    """:func:`rate_frame` of several flights, stacked with a ``segment`` column.

    Body velocity columns are kept only when every flight has them.
    """
    frames = []
    for i, log in enumerate(logs):
        f = rate_frame(log, dt=dt, rotor=rotor, params=params, time_constant=time_constant,
                       torque_source=torque_source, thrust_coeff=thrust_coeff)
        f["segment"] = i
        frames.append(f)
    frame = pd.concat(frames, ignore_index=True)
    if not all(set(BODY_VELOCITY) <= set(f.columns) for f in frames):
        frame = frame.drop(columns=[c for c in BODY_VELOCITY if c in frame.columns])
    return RateData(frame=frame, dt=dt, sources=tuple(str(log.meta.source) for log in logs),
                    torque_sources=tuple(f.attrs["torque_source"] for f in frames),
                    notes=tuple(f.attrs["note"] for f in frames))


def rate_design(
    data: RateData,
    regressors: Sequence[str] = RATE_REGRESSORS,
    outputs: Sequence[str] = RATE_OUTPUTS,
    *,
    min_thrust_ratio: float = 0.5,
    params: QuadrotorParams = CF21_NOMINAL,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(X, Y, segment)`` of the rates preset (see :func:`lagged_design`).

    Only airborne rows enter: total thrust ``F >= min_thrust_ratio * m g``
    (on the ground, before take-off and after landing, the contact forces
    are not in the model). Each contiguous airborne stretch of a flight is
    its own segment, so no regressor row, and no multi-step window, spans a
    landing.
    """
    frame = data.frame
    airborne = frame["F"].to_numpy() >= min_thrust_ratio * params.m * params.g
    flight = frame["segment"].to_numpy()
    change = np.r_[True, (flight[1:] != flight[:-1]) | (airborne[1:] != airborne[:-1])]
    stretch = np.cumsum(change)
    kept = frame.loc[airborne].reset_index(drop=True)
    if kept.empty:
        raise FitError(f"no airborne rows (total thrust >= {min_thrust_ratio} m g) in {', '.join(data.sources)}")
    return lagged_design(kept, regressors, outputs, stretch[airborne])
