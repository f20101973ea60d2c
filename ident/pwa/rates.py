"""Regressors for the angular-rate dynamics of a quadrotor, from flight logs (``--preset rates``).

The discrete-time rate dynamics at sample time ``dt`` (Euler's equations with
the correct coupling signs, body FRD)::

    p_{k+1} = p_k + dt (((Jy - Jz)/Jx) q_k r_k + tau_phi,k / Jx)    (and q, r alike)

are affine in the torques and, away from large rates, nearly linear in the
rates; a PWA model over ``phi_k = (p, q, r, tau_phi, tau_theta, tau_psi)_k``
captures the bilinear coupling, the rotor saturation and the battery
dependence region by region. Outputs are ``(p, q, r)_{k+1}``.

Torques: the vehicle's torque path (:func:`ident.vehicle.torque.torque_path`,
the one the vehicle identification uses): from the measured rotor speeds where
the channel is good (``F_i = k_f omega_i^2`` with the vehicle's identified
thrust coefficient), else from the PWMs through the vehicle's rotor map, gains
and motor lags; the rows usable for fits are the data-quality mask
(:mod:`ident.logs.quality`: airborne, out of ground effect, no dropout or
time gap) without the stretches where a motor is saturated, even where its
rotor speed is measured (``DataQuality.command_usable``: kept, those
stretches took the nano-drone model from 0.92 to 1.05x the constant
predictor at 10 steps on its test flights, and ARX from 1.25 to 1.77x).
``torque_source="pwm"`` takes every torque from the PWMs.

Timing (``torque_delay``): the logged gyro lags the torque that accelerates
the body (the firmware's gyro low-pass, the thrust's build-up); a delay
``d`` moves the torques that much later, ``tau(t - d)`` (a fractional delay,
interpolated at the log's rate), before they are averaged over each sample
interval.

Body velocity: when the log has the velocity (``vel_n, vel_e, vel_d``) and
the attitude (quaternion, else Euler angles), the frame also holds the
velocity in body axes ``u, v, w`` [m/s]. On real flights the rotors' drag
and blade flapping make a moment that grows with it (on the nano-drone
flights it explains about 90 % of the slow part of the torque that does not
accelerate the body), so it is a regressor of the rate model when present.

Resampling: logs faster than the model rate (the 500 Hz uSD logs) are put on
a clock of ``m`` samples per model step. The rate at row ``k`` is the mean
of the ``m`` gyro samples up to and including ``t_k`` (the block ending at
``t_k``: causal, and no sample shared with row ``k + 1``'s), not the sample
at ``t_k`` alone: a 500 Hz gyro carries 50-80 Hz vibration that a point
sample at 100 Hz aliases into the rate sequence as noise that the 100 Hz
rates cannot predict (the block mean halves it at 60 Hz and takes a quarter
of it at 80 Hz). How the block's samples lie about its mean is kept as well
(the block shape ``p_b0, ...``, :mod:`ident.pwa.block_shape`): measured
before ``t_k``, it tells the next step what the mean hides. The block mean's
centre lies ``(m - 1) / 2`` native samples before ``t_k``, so the torques
are moved that much later as well (on top of ``torque_delay``) before they
are averaged over each interval: for a rigid body the change of the rates'
block mean from row ``k`` to ``k + 1`` is then the interval mean torque over
``J`` up to the torque's curvature within 10 ms (the exact weighting is a
triangle over two intervals; on the jana flights it moves the chosen model's
error ratios by at most 0.002). Logs at the model rate (``m = 1``) are used
as they are.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import pandas as pd

from ident.errors import FitError
from ident.logs.flightlog import FlightLog
from ident.pwa.block_shape import BLOCK_SHAPE_SAMPLES, block_shape, block_shape_names
from ident.pwa.model import parse_regressor_name
from ident.rotor.map import published_map
from ident.vehicle.description import VehicleDescription
from ident.vehicle.quadrotor import QuadrotorParams, euler_to_quaternion, quaternion_to_rotation
from ident.vehicle.torque import MAX_RATE_HZ, ROTOR_SPEEDS, TORQUE_COLUMNS, torque_path

#: Regressors of the ``rates`` preset.
RATE_REGRESSORS: tuple[str, ...] = ("p", "q", "r", "tau_phi", "tau_theta", "tau_psi")
#: Outputs of the ``rates`` preset (at the next step).
RATE_OUTPUTS: tuple[str, ...] = ("p", "q", "r")
#: Model sample time of the preset [s].
RATE_DT = 0.01
#: Body-frame velocity columns of the frame (when the log has velocity and attitude).
BODY_VELOCITY: tuple[str, ...] = ("u", "v", "w")
#: Torque sources of :func:`rate_frame`.
TORQUE_SOURCES: tuple[str, ...] = ("auto", "rotor-speed", "pwm")

_GYRO = {"p": "gyro_x", "q": "gyro_y", "r": "gyro_z"}
_VEL = ("vel_n", "vel_e", "vel_d")
_QUAT = ("quat_w", "quat_x", "quat_y", "quat_z")
_EULER = ("roll", "pitch", "yaw")


def nominal_vehicle(params: QuadrotorParams, time_constant: float) -> VehicleDescription:
    """A vehicle description from a nominal model alone: its frame and mass, the firmware's CF2.1 rotor map, one lag.

    For simulated logs (whose vehicle is that) and for the PWM path when
    nothing was identified; real flights take the identified vehicle.
    """
    base = VehicleDescription.from_nominal(params)
    return VehicleDescription(
        name=base.name, mass=params.m, config=base.config, arm=base.arm, motor_order=base.motor_order,
        yaw_torque_coeff=params.yaw_torque_coeff, rotor_map=published_map("firmware_cf21_legacy"),
        motor_time_constants=(float(time_constant),) * 4,
        sources={**base.sources, "rotor_map": "published: firmware_cf21_legacy",
                 "motor_time_constants": f"assumed: {time_constant * 1e3:.0f} ms"})


def attitude(frame: pd.DataFrame) -> np.ndarray | None:
    """``(N, 4)`` attitude quaternions ``(w, x, y, z)``, body FRD -> NED, from quaternion or Euler columns, or ``None``."""
    if all(c in frame.columns for c in _QUAT):
        return frame[list(_QUAT)].to_numpy(dtype=float)
    if all(c in frame.columns for c in _EULER):
        return euler_to_quaternion(frame[list(_EULER)].to_numpy(dtype=float))
    return None


def body_velocity(frame: pd.DataFrame) -> np.ndarray | None:
    """``(N, 3)`` velocity in FRD body axes from NED velocity and attitude columns, or ``None``."""
    quat = attitude(frame)
    if quat is None or not all(c in frame.columns for c in _VEL):
        return None
    R = quaternion_to_rotation(quat)  # body -> NED
    return np.einsum("nji,nj->ni", R, frame[list(_VEL)].to_numpy(dtype=float))


@dataclass(frozen=True)
class RateData:
    """Rate-dynamics samples of one or more flights on the model's clock.

    Attributes
    ----------
    frame
        Columns ``t`` [s] (the sample instants), ``p, q, r`` [rad/s] (the
        mean over the block ending at each instant), ``tau_phi, tau_theta,
        tau_psi`` [N m] and ``F`` [N] averaged over each interval, ``vbat``
        [V] (NaN when not logged), ``u, v, w`` [m/s] (at the instants) when
        every flight has them, the block shape ``p_b0, ...`` (deviations of
        the latest native gyro samples from the block mean,
        :mod:`ident.pwa.block_shape`) when the gyro is faster than the model,
        ``usable`` (every native row of the rates'
        block and of the interval usable for fits) and ``segment`` (the
        flight index). See the module docstring for the timing.
    dt
        Sample time [s].
    sources
        The flights, in segment order.
    torque_sources
        Per flight, ``"rotor-speed"`` (with the motors modelled from their
        PWM named) or ``"pwm"``.
    notes
        Per flight, what the data-quality check found.
    torque_shifts
        Per flight, how much later than the rates' instants the torques were
        taken [s]: ``torque_delay`` plus the rates' block mean's half-width
        (the delay a closed loop on this model must give its torques,
        :class:`reach.controller.Actuator`).
    """

    frame: pd.DataFrame
    dt: float
    sources: tuple[str, ...]
    torque_sources: tuple[str, ...] = ()
    notes: tuple[str, ...] = ()
    torque_shifts: tuple[float, ...] = ()


def _delayed(values: np.ndarray, rows: float) -> np.ndarray:
    """``values`` (rows = samples) ``rows`` samples later, ``x(k - rows)``, linearly interpolated; the first row held."""
    if rows == 0:
        return values
    k = np.arange(len(values)) - rows
    lo = np.clip(np.floor(k).astype(np.int64), 0, len(values) - 1)
    hi = np.clip(lo + 1, 0, len(values) - 1)
    frac = np.clip(k - np.floor(k), 0.0, 1.0)[:, None]
    frac[k < 0] = 0.0
    return (1.0 - frac) * values[lo] + frac * values[hi]


def _ending_blocks(values: np.ndarray, sub: int, n: int, fill: bool | None = None) -> np.ndarray:
    """``(n, sub, ...)``: for each ``k < n`` the rows ``k*sub - sub + 1 .. k*sub`` of ``values``.

    The rows before the first are ``fill`` (``None``: the first row repeated).
    """
    head = np.repeat(values[:1], sub - 1, axis=0)
    if fill is not None:
        head[...] = fill
    return np.concatenate([head, values])[: n * sub].reshape(n, sub, *values.shape[1:])


def native_samples(log: FlightLog, dt: float = RATE_DT) -> int:
    """Native samples per model step of ``log``'s torque inputs (at most :data:`MAX_RATE_HZ`), at least 1.

    1 for a log without any (it has no rate rows: :func:`rate_frame` says why).
    """
    inputs = [c for c in (*TORQUE_COLUMNS, *ROTOR_SPEEDS, "vbat") if log.has(c)]
    if not inputs:
        return 1
    native = min(MAX_RATE_HZ, max(log.find(c).rate_hz for c in inputs))
    return max(1, int(round(native * dt)))


def block_shape_count(log: FlightLog, dt: float = RATE_DT) -> int:
    """Native gyro samples per axis the frame's block shape keeps (:mod:`ident.pwa.block_shape`).

    ``min(m - 1, BLOCK_SHAPE_SAMPLES)`` for ``m`` native samples per step when
    the gyro is logged at the native rate itself (a slower gyro, put on the
    native clock, has no shape of its own), else 0.
    """
    sub = native_samples(log, dt)
    if sub < 2 or not log.has("gyro_x") or log.find("gyro_x").rate_hz < 0.9 * sub / dt:
        return 0
    return min(sub - 1, BLOCK_SHAPE_SAMPLES)


def rate_frame(
    log: FlightLog,
    vehicle: VehicleDescription,
    *,
    dt: float = RATE_DT,
    torque_source: str = "auto",
    torque_delay: float = 0.0,
) -> pd.DataFrame:
    """Rates, torques, voltage, body velocity and usable rows of one flight on a clock of period ``dt``.

    Parameters
    ----------
    log
        The flight.
    vehicle
        The vehicle whose torque path gives the torques (identified: a run's
        ``vehicle/vehicle.json``; needs a rotor map, and the thrust
        coefficient for rotor speeds).
    dt
        Model sample time [s].
    torque_source
        ``"auto"`` (the torque path's choice: measured rotor speeds where
        good, else PWM), ``"rotor-speed"`` (an error when no rotor-speed
        channel is usable) or ``"pwm"``.
    torque_delay
        Delay of the gyro behind the torques [s], on top of the rates' block
        mean's own (see the module docstring).

    Returns
    -------
    pandas.DataFrame
        See :class:`RateData`; ``attrs["torque_source"]`` and ``attrs["note"]``
        say where the torques come from and what the quality check found,
        ``attrs["torque_shift_s"]`` how much later the torques were taken.

    Raises
    ------
    FitError
        If the log lacks the gyro or the PWMs, the vehicle lacks what its
        torque path needs, or the torque source is not available.
    """
    if torque_source not in TORQUE_SOURCES:
        raise FitError(f"torque source must be one of {', '.join(TORQUE_SOURCES)}, not {torque_source!r}")
    missing = [c for c in TORQUE_COLUMNS if not log.has(c)]
    if torque_source == "rotor-speed":
        missing += [c for c in ROTOR_SPEEDS if not log.has(c)]
    if missing:
        raise FitError(f"{log.meta.source}: the rates preset needs columns {', '.join(missing)}")
    sub = native_samples(log, dt)
    frame, path = torque_path(log, vehicle, rate_hz=sub / dt, extra=(*_QUAT, *_EULER),
                              rotor_speeds=torque_source != "pwm")
    if torque_source == "rotor-speed" and path.omega is None:
        raise FitError(f"{log.meta.source}: no usable rotor-speed channel for the torques")
    n = len(frame) // sub
    if n < 3:
        raise FitError(f"{log.meta.source}: too short for the rates preset ({len(frame)} rows)")
    wrench = _delayed(np.column_stack([path.thrust, path.torques]), torque_delay * sub / dt + (sub - 1) / 2)
    blocks = wrench[: n * sub].reshape(n, sub, 4).mean(axis=1)
    take = np.arange(n) * sub
    gyro = _ending_blocks(frame[list(_GYRO.values())].to_numpy(dtype=float), sub, n)
    rates = gyro.mean(axis=1)
    fit_rows = path.quality.command_usable
    rates_usable = _ending_blocks(fit_rows, sub, n, fill=False).all(axis=1)
    vbat = (frame["vbat"].to_numpy()[: n * sub].reshape(n, sub).mean(axis=1) if "vbat" in frame.columns
            else np.full(n, np.nan))
    out = pd.DataFrame({
        "t": (frame.index.to_numpy()[take] - frame.index[0]) * 1e-9,
        **{name: rates[:, i] for i, name in enumerate(_GYRO)},
        "tau_phi": blocks[:, 1], "tau_theta": blocks[:, 2], "tau_psi": blocks[:, 3], "F": blocks[:, 0],
        "vbat": vbat,
        "usable": fit_rows[: n * sub].reshape(n, sub).all(axis=1) & rates_usable,
    })
    count = block_shape_count(log, dt)
    if count:
        out[list(block_shape_names(count))] = block_shape(gyro, count)
    velocity = body_velocity(frame.iloc[take])
    if velocity is not None:
        out[list(BODY_VELOCITY)] = velocity
        out[list(_QUAT)] = attitude(frame.iloc[take])
    modelled = [i + 1 for i, s in enumerate(path.sources) if path.omega is not None and not s.startswith("measured")]
    source = "pwm" if path.omega is None else "rotor-speed" + (
        f" (motor {', '.join(map(str, modelled))} from its PWM through the speed model)" if modelled else "")
    note = "; ".join(f.message for f in path.quality.findings if f.kind != "not_airborne")
    out.attrs.update(torque_source=source, note=note, torque_shift_s=float(torque_delay + (sub - 1) / 2 * dt / sub))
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


def rate_data(logs: Sequence[FlightLog], vehicle: VehicleDescription, *, dt: float = RATE_DT,
              torque_source: str = "auto", torque_delay: float = 0.0) -> RateData:
    """:func:`rate_frame` of several flights of one vehicle, stacked with a ``segment`` column.

    Body velocity columns are kept only when every flight has them.
    """
    frames = []
    for i, log in enumerate(logs):
        f = rate_frame(log, vehicle, dt=dt, torque_source=torque_source, torque_delay=torque_delay)
        f["segment"] = i
        frames.append(f)
    frame = pd.concat(frames, ignore_index=True)
    if not all(set(BODY_VELOCITY) <= set(f.columns) for f in frames):
        frame = frame.drop(columns=[c for c in BODY_VELOCITY if c in frame.columns])
    return RateData(frame=frame, dt=dt, sources=tuple(str(log.meta.source) for log in logs),
                    torque_sources=tuple(f.attrs["torque_source"] for f in frames),
                    notes=tuple(f.attrs["note"] for f in frames),
                    torque_shifts=tuple(f.attrs["torque_shift_s"] for f in frames))


def rate_design(
    data: RateData,
    regressors: Sequence[str] = RATE_REGRESSORS,
    outputs: Sequence[str] = RATE_OUTPUTS,
    *,
    usable_only: bool = True,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(X, Y, segment)`` of the rates preset (see :func:`lagged_design`).

    With ``usable_only`` only the rows the data-quality check keeps enter (on
    the ground, before take-off and after landing, the contact forces are not
    in the model; a saturated motor, a dropout or a time gap spoil the
    torques); each contiguous usable stretch of a flight is its own segment,
    so no regressor row, and no multi-step window, spans a landing or a gap.
    Without, every row of every flight is kept (one segment per flight).
    """
    frame = data.frame
    keep = frame["usable"].to_numpy(dtype=bool) if usable_only else np.ones(len(frame), dtype=bool)
    flight = frame["segment"].to_numpy()
    change = np.r_[True, (flight[1:] != flight[:-1]) | (keep[1:] != keep[:-1])]
    stretch = np.cumsum(change)
    kept = frame.loc[keep].reset_index(drop=True)
    if kept.empty:
        raise FitError(f"no usable airborne rows in {', '.join(data.sources)}")
    return lagged_design(kept, regressors, outputs, stretch[keep])
