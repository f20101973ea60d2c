"""The flight simulator against the real jana flights: gyro, PWM spread and spectrum, rotor speeds, yaw D term.

Run ``python -m benchmarks.sim_vs_real [--data DIR] [--json] [--velocity-moment] [--rates]`` from the repository
root (``DIR`` defaults to ``../shared/data``). For each real log a simulated flight of the same kind, on a simulated jana
vehicle (:func:`jana_vehicle`: ``crazyflie21(seed, mass=JANA_MASS, motor=JANA_MOTOR)`` with
``JANA_DISTURBANCES`` and ``JANA_SENSORS``: 34.7 g, rotors lagging 75 ms behind PWM after 4 ms, a
velocity-proportional outside moment fitted to the real figure eights' slow torques, slow and fast random moments, the
frame's vibration on the gyro and the firmware's 80 Hz gyro low-pass, fitted to jana05):

* ``jana02`` (a fast figure eight at 0.25 m, about 1 m x 0.45 m in 5 s): ``figure8``, amplitude 0.95 m,
  period 5 s, 10 s;
* ``jana05`` (hover at 0.5 m yawing at about -135 deg/s with the firmware's PID): ``yaw-spin``, 20 s;
* ``jana11`` (two laps of a circle of 0.28 m at 0.5 m in about 3 s each, 0.6 m/s, with the firmware's PID):
  ``circle``, radius 0.28 m, period 3 s, 10 s.

jana02's controller is not stated; its yaw PWM does not carry the yaw PID's D term (the statistic below), as
jana00's (controller 6, the firmware's out-of-tree slot) does not and every flight flown by the PID does, so the
moving flight flown by the PID that the simulator's firmware flies is jana11.

Each is flown by three controllers (and a fourth column, ``fw-no-noise``: ``firmware-pid`` on the vehicle
without the random moments, the vibration and the gyro low-pass, the simulator before them): ``paper`` (the
paper's pole placement on the nominal J, which ignores the
motor lag; told the true mass, as the firmware's trimmed start is; the lag-aware
:func:`ident.vehicle.control.design_rate_lagged` on these rotors loses the vehicle within 2 s, not pursued),
``fw-ideal`` (the firmware's cascaded PID with an ideal estimator: a fresh, white-noise estimate and set point
every tick) and ``firmware-pid`` (the same with :data:`ident.vehicle.sim.FIRMWARE_TIMING`: smooth estimates
refreshed every other tick, set points at 100 Hz). The simulated flight is written as a uSD log and read back
with the same reader as the real one; the first 3 s (hover and the ramp-in) are left out.

Statistics (airborne rows of the 500 Hz ``fixedFrequency`` stream): gyro standard deviation per axis and mean
yaw rate; PWM mean and per-motor standard deviation; the motors' differential PWM (each minus the collective):
its standard deviation, the share of its power above 50 Hz and its spectral peak above 20 Hz; the rotor-speed
model (:func:`ident.rotor.speed.fit_speed_model`: lag, dead time, rms residual, share of the speed variance
explained; median over the motors); how well the yaw attitude PID's D term (``0.35 * -dyaw/dt``, from the
logged yaw estimate) explains the high-passed (> 30 Hz) yaw differential of the PWM (correlation, counts per
deg/s); the rate tracking (rms of rate reference minus true rate; the real logs carry no rate set point);
the gyro's rms in the bands 5-20, 20-80 and 120-250 Hz; the roll, pitch and yaw torque from the rotor
speeds (``K_F omega^2`` through the X frame's arms, and for yaw times Foerster's reaction torque per
thrust) at 0.1-1 Hz, the slow torque that the controller holds against outside moments; and the velocity
moment that torque answers (:func:`velocity_moment`: its least-squares slopes on the body velocity at 0.1-1 Hz,
in the simulator's ``aero_moment_coeff`` form).

``--velocity-moment``: :func:`velocity_moment` of every real jana flight that moves, from the rotor speeds and
through the torque path (:func:`velocity_moments`).

``--rates``: the rate models of :func:`benchmarks.pwa._rate_rows` (constant predictor, ARX, physics, physics
with the disturbance state, latest gyro sample, quadid) on the real jana05 held back (trained on jana00, jana02,
jana11, as in ``benchmarks.pwa``) next to a simulated spin flight held back (trained on three simulated figure
eights), with and without the noise model: what the simulator must reproduce for a rate model's test on it to
say anything about the real vehicle.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
from scipy import signal

from ident.errors import IdentError
from ident.logs.readers import read_log
from ident.pwa.rates import body_velocity
from ident.rotor.map import published_map
from ident.rotor.speed import fit_speed_model, speed_drive
from ident.vehicle.quadrotor import quaternion_to_euler
from ident.vehicle.scenarios import make_scenario
from ident.vehicle.sim import (
    CF21_NOMINAL,
    JANA_DISTURBANCES,
    JANA_MASS,
    JANA_MOTOR,
    JANA_SENSORS,
    PAPER_TIMING,
    Disturbances,
    Vehicle,
    crazyflie21,
    simulate_flight,
    write_flight,
)

REPO = Path(__file__).resolve().parents[1]
DATA = REPO.parent / "shared" / "data"
#: Real log -> (scenario, keyword arguments of make_scenario, duration [s]).
FLIGHTS = {"jana02": ("figure8", {"amplitude": 0.95, "period": 5.0}, 10.0),
           "jana05": ("yaw-spin", {}, 20.0),
           "jana11": ("circle", {"amplitude": 0.28, "period": 3.0}, 10.0)}
#: Frequency bands of the gyro statistics [Hz].
GYRO_BANDS = ((5.0, 20.0), (20.0, 80.0), (120.0, 250.0))
#: Simulated rows left out at the start [s] (hover and ramp-in).
SKIP_S = 3.0
#: Yaw attitude PID's kd (platform_defaults_cf2.h) for the D-term statistic.
YAW_KD = 0.35
VEHICLE_SEED = 21
#: Least rms body velocity at 0.1-1 Hz [m/s] from which :func:`velocity_moment` gives a slope.
MIN_BAND_VELOCITY = 0.1
INITIAL_SOC = 0.92


#: Thrust coefficient [N s^2/rad^2] that turns both logs' rotor speeds into the torque statistic (the jana
#: vehicle's identified 1.99e-8, rounded), with the firmware's arm.
K_F, ARM = 2.0e-8, 0.046
#: Reaction torque per thrust [m] (Foerster's 0.005964552) for the yaw torque from the rotor speeds.
YAW_K = 0.005964552


def jana_vehicle(noise_model: bool = True) -> Vehicle:
    """The simulated jana vehicle: with :data:`JANA_DISTURBANCES` and :data:`JANA_SENSORS` (``noise_model``),
    else with the velocity moment alone and the default sensors (the simulator before the noise model)."""
    vehicle = crazyflie21(VEHICLE_SEED, mass=JANA_MASS, motor=JANA_MOTOR, initial_soc=INITIAL_SOC)
    if noise_model:
        return replace(vehicle, disturbances=JANA_DISTURBANCES, noise=JANA_SENSORS)
    return replace(vehicle, disturbances=Disturbances(aero_moment_coeff=JANA_DISTURBANCES.aero_moment_coeff))


def _variants() -> dict[str, dict[str, Any]]:
    return {"paper": {"controller": "paper", "nominal": replace(CF21_NOMINAL, m=JANA_MASS)},
            "fw-ideal": {"controller": "firmware-pid", "timing": PAPER_TIMING},
            "firmware-pid": {"controller": "firmware-pid"},
            "fw-no-noise": {"controller": "firmware-pid", "noise_model": False}}


def _band_rms(x: np.ndarray, fs: float, bands: tuple[tuple[float, float], ...], nperseg: int) -> np.ndarray:
    """``(len(bands), k)`` rms of the columns of ``x`` in each frequency band (Welch)."""
    f, psd = signal.welch(x - x.mean(axis=0), fs=fs, nperseg=min(nperseg, len(x)), axis=0)
    return np.array([np.sqrt(psd[(f >= lo) & (f < hi)].sum(axis=0) * (f[1] - f[0])) for lo, hi in bands])


def _yaw(stream) -> np.ndarray:
    """The logged yaw estimate [rad], FRD, unwrapped (from ``yaw`` or the estimate's quaternion)."""
    if "yaw" in stream:
        return np.unwrap(np.asarray(stream["yaw"], dtype=float))
    quat = np.column_stack([stream[f"quat_{a}"] for a in "wxyz"])
    return np.unwrap(np.array([quaternion_to_euler(q)[2] for q in quat]))


def flight_statistics(path: Path, skip_s: float = 0.0) -> dict[str, Any]:
    """The statistics of the module docstring for one uSD log."""
    log = read_log(str(path))
    s = log.find("gyro_x")
    t = (s.t_ns - s.t_ns[0]) * 1e-9
    fs = s.rate_hz
    pwm = np.column_stack([s[f"pwm_{i}"] for i in range(1, 5)]).astype(float)
    rows = (t >= skip_s) & np.all(pwm > 0.1 * 65535, axis=1)
    gyro = np.degrees(np.column_stack([s[f"gyro_{a}"] for a in "xyz"]))[rows]
    P = pwm[rows]
    diff = P - P.mean(axis=1, keepdims=True)
    f, psd = signal.welch(diff - diff.mean(axis=0), fs=fs, nperseg=1024, axis=0)
    total = psd.sum(axis=1)
    yaw_pwm = (P[:, 0] + P[:, 2] - P[:, 1] - P[:, 3]) / 4.0
    yaw_fw = -np.degrees(_yaw(s))[rows]  # the firmware's counter-clockwise yaw [deg]
    d_term = YAW_KD * -np.diff(yaw_fw, prepend=yaw_fw[0]) * fs
    b, a = signal.butter(2, 30.0, "high", fs=fs)
    x, y = signal.filtfilt(b, a, d_term), signal.filtfilt(b, a, yaw_pwm)
    out: dict[str, Any] = {
        "gyro_std_dps": gyro.std(axis=0).tolist(), "yaw_rate_mean_dps": float(gyro[:, 2].mean()),
        "pwm_mean": float(P.mean()), "pwm_std": float(P.std(axis=0).mean()), "pwm_diff_std": float(diff.std(axis=0).mean()),
        "pwm_hf_share": float(total[f > 50].sum() / total.sum()), "pwm_peak_hz": float(f[f > 20][np.argmax(total[f > 20])]),
        "yaw_d_corr": float(np.corrcoef(x, y)[0, 1]), "yaw_d_counts_per_dps": float(np.polyfit(x, y, 1)[0]),
        "vbat_mean": float(np.mean(s["vbat"][rows])),
        "gyro_band_rms_dps": _band_rms(gyro, fs, GYRO_BANDS, 1024).tolist(),
    }
    if log.has("omega_1"):
        base = published_map("firmware_cf21_legacy")
        fits = []
        for i in range(1, 5):
            omega = np.asarray(s[f"omega_{i}"], dtype=float)
            drive = speed_drive(base, pwm[:, i - 1], np.asarray(s["vbat"], dtype=float), i)
            model = fit_speed_model(drive, omega, rows & (omega > 0), rate_hz=fs, motor=i)
            fits.append((model.time_constant.value, model.dead_time, model.rms, 1 - model.rms**2 / omega[rows].var()))
        lag_s, dead_s, rms, r2 = np.median(np.array(fits), axis=0)
        F = K_F * np.column_stack([np.asarray(s[f"omega_{i}"], dtype=float) for i in range(1, 5)])[rows] ** 2
        half = ARM / np.sqrt(2.0)  # X frame: M1 front-right, M2 back-right, M3 back-left, M4 front-left
        torque = np.column_stack([half * (F[:, 2] + F[:, 3] - F[:, 0] - F[:, 1]), half * (F[:, 0] + F[:, 3] - F[:, 1] - F[:, 2]),
                                  YAW_K * (F[:, 0] + F[:, 2] - F[:, 1] - F[:, 3])])
        out.update({"rotor_lag_ms": 1e3 * lag_s, "rotor_dead_ms": 1e3 * dead_s, "rotor_rms_rad_s": rms, "rotor_r2": r2,
                    "omega_mean_rad_s": float(np.mean([np.mean(s[f"omega_{i}"][rows]) for i in range(1, 5)])),
                    "slow_torque_rms_unm": (1e6 * _band_rms(torque, fs, ((0.1, 1.0),), 4096)[0]).tolist()})
        uvw = body_velocity(s.to_frame().loc[rows].astype(float))
        if uvw is not None:
            out["velocity_moment_unm_per_mps"] = [None if k is None else 1e6 * k
                                                  for k in velocity_moment(torque, uvw, fs)]
    return out


def velocity_moment(torque: np.ndarray, uvw: np.ndarray, fs: float) -> list[float | None]:
    """``[k_phi, k_theta, k_psi]`` [N m per m/s]: the outside moment ``(-k_phi v, k_theta u, -k_psi v)`` that
    the torques ``(N, 3)`` answer, from their least-squares slopes on the body velocities ``uvw`` ``(N, 3)``,
    both band-passed to 0.1-1 Hz (where the controller holds the moment and the body barely accelerates).
    ``None`` where the velocity moves less than :data:`MIN_BAND_VELOCITY` there (a hover tells nothing)."""
    b, a = signal.butter(2, (0.1, 1.0), "bandpass", fs=fs)
    tau, vel = signal.filtfilt(b, a, torque, axis=0), signal.filtfilt(b, a, uvw, axis=0)

    def slope(y: np.ndarray, x: np.ndarray, sign: float) -> float | None:
        return sign * float(x @ y / (x @ x)) if x.std() >= MIN_BAND_VELOCITY else None

    return [slope(tau[:, 0], vel[:, 1], 1.0), slope(tau[:, 1], vel[:, 0], -1.0), slope(tau[:, 2], vel[:, 1], 1.0)]


def simulate(real: str, variant: dict[str, Any], folder: Path) -> tuple[dict[str, Any], float]:
    """Fly the simulated counterpart of ``real`` with one controller variant; its statistics and CPU time."""
    name, kwargs, duration = FLIGHTS[real]
    options = dict(variant)
    vehicle = jana_vehicle(options.pop("noise_model", True))
    start = time.process_time()
    try:
        result = simulate_flight(make_scenario(name, duration, seed=1, **kwargs), vehicle, seed=1, **options)
    except IdentError as exc:
        return {"error": str(exc)}, time.process_time() - start
    cpu = time.process_time() - start
    path = folder / f"{real}-{variant['controller']}.usd"
    write_flight(result, path, "usd")
    stats = flight_statistics(path, SKIP_S)
    truth = result.truth[result.truth.t >= SKIP_S]
    err = truth[["ref_p", "ref_q", "ref_r"]].to_numpy() - truth[["gyro_x", "gyro_y", "gyro_z"]].to_numpy()
    stats["rate_tracking_rms_dps"] = np.degrees(np.sqrt(np.mean(err**2, axis=0))).tolist()
    return stats, cpu


ROWS = (
    ("gyro std p [deg/s]", lambda s: s["gyro_std_dps"][0], "{:.1f}"),
    ("gyro std q [deg/s]", lambda s: s["gyro_std_dps"][1], "{:.1f}"),
    ("gyro std r [deg/s]", lambda s: s["gyro_std_dps"][2], "{:.1f}"),
    ("mean yaw rate [deg/s]", lambda s: s["yaw_rate_mean_dps"], "{:.0f}"),
    ("PWM mean", lambda s: s["pwm_mean"], "{:.0f}"),
    ("PWM std per motor", lambda s: s["pwm_std"], "{:.0f}"),
    ("differential PWM std", lambda s: s["pwm_diff_std"], "{:.0f}"),
    ("  power above 50 Hz [%]", lambda s: 100 * s["pwm_hf_share"], "{:.0f}"),
    ("  spectral peak > 20 Hz [Hz]", lambda s: s["pwm_peak_hz"], "{:.1f}"),
    ("rotor lag [ms]", lambda s: s.get("rotor_lag_ms"), "{:.0f}"),
    ("rotor dead time [ms]", lambda s: s.get("rotor_dead_ms"), "{:.0f}"),
    ("rotor speed rms resid [rad/s]", lambda s: s.get("rotor_rms_rad_s"), "{:.0f}"),
    ("rotor speed explained [%]", lambda s: None if s.get("rotor_r2") is None else 100 * s["rotor_r2"], "{:.0f}"),
    ("mean rotor speed [rad/s]", lambda s: s.get("omega_mean_rad_s"), "{:.0f}"),
    ("yaw D term -> yaw PWM corr", lambda s: s["yaw_d_corr"], "{:.2f}"),
    ("  counts per deg/s", lambda s: s["yaw_d_counts_per_dps"], "{:.0f}"),
    ("rate tracking rms p [deg/s]", lambda s: (s.get("rate_tracking_rms_dps") or [None])[0], "{:.1f}"),
    ("rate tracking rms r [deg/s]", lambda s: (s.get("rate_tracking_rms_dps") or [None] * 3)[2], "{:.1f}"),
    ("vbat mean [V]", lambda s: s["vbat_mean"], "{:.2f}"),
    ("gyro p 5-20 Hz rms [deg/s]", lambda s: s["gyro_band_rms_dps"][0][0], "{:.2f}"),
    ("gyro q 5-20 Hz rms [deg/s]", lambda s: s["gyro_band_rms_dps"][0][1], "{:.2f}"),
    ("gyro p 20-80 Hz rms [deg/s]", lambda s: s["gyro_band_rms_dps"][1][0], "{:.2f}"),
    ("gyro q 20-80 Hz rms [deg/s]", lambda s: s["gyro_band_rms_dps"][1][1], "{:.2f}"),
    ("gyro p 120-250 Hz rms [deg/s]", lambda s: s["gyro_band_rms_dps"][2][0], "{:.2f}"),
    ("roll torque 0.1-1 Hz rms [uN m]", lambda s: (s.get("slow_torque_rms_unm") or [None])[0], "{:.1f}"),
    ("pitch torque 0.1-1 Hz rms [uN m]", lambda s: (s.get("slow_torque_rms_unm") or [None, None])[1], "{:.1f}"),
    ("yaw torque 0.1-1 Hz rms [uN m]", lambda s: (s.get("slow_torque_rms_unm") or [None] * 3)[2], "{:.1f}"),
    ("vel. moment k_phi [uN m s/m]", lambda s: (s.get("velocity_moment_unm_per_mps") or [None])[0], "{:.0f}"),
    ("vel. moment k_theta [uN m s/m]", lambda s: (s.get("velocity_moment_unm_per_mps") or [None] * 2)[1], "{:.0f}"),
    ("vel. moment k_psi [uN m s/m]", lambda s: (s.get("velocity_moment_unm_per_mps") or [None] * 3)[2], "{:.0f}"),
)


#: ``--rates``: the real leave-one-out row of ``benchmarks.pwa`` (jana05 held back) and its simulated counterpart,
#: simulated flights (scenario, seed, make_scenario keywords) of the jana vehicle flown by the firmware.
RATE_TRAIN_REAL, RATE_HELD_REAL = ("jana00", "jana02", "jana11"), ("jana05",)
RATE_TRAIN_SIM = (("figure8", 1, {"amplitude": 0.95, "period": 5.0}), ("figure8", 2, {"amplitude": 0.7, "period": 6.0}),
                  ("figure8", 3, {"amplitude": 0.5, "period": 8.0}))
RATE_HELD_SIM = (("yaw-spin", 2, {}),)


def rate_models(data: Path, folder: Path) -> dict[str, Any]:
    """Held-back rate-model errors (:func:`benchmarks.pwa._rate_rows`) on the real jana05 and on a simulated spin
    flight of the jana vehicle with and without the noise model (trained on figure eights)."""
    from benchmarks.pwa import _rate_rows

    description = str(REPO / "models" / "vehicle-cf21-jana.json")
    usd = data / "flights" / "usd"
    out = {"real": _rate_rows("real jana (held back jana05)", [usd / n for n in RATE_TRAIN_REAL],
                              [usd / n for n in RATE_HELD_REAL], thorough=False, description=description)}
    for noise_model in (True, False):
        vehicle = jana_vehicle(noise_model)
        paths = []
        for name, seed, kwargs in RATE_TRAIN_SIM + RATE_HELD_SIM:
            result = simulate_flight(make_scenario(name, 20.0, seed=seed, **kwargs), vehicle, seed=seed,
                                     controller="firmware-pid")
            paths.append(folder / f"rates-{name}-{seed}-{noise_model}.usd")
            write_flight(result, paths[-1], "usd")
        label = "firmware-pid" if noise_model else "fw-no-noise"
        out[label] = _rate_rows(f"simulated jana vehicle, {label} (held back a spin flight)",
                                paths[:len(RATE_TRAIN_SIM)], paths[len(RATE_TRAIN_SIM):], thorough=False,
                                description=description)
    return out


#: ``--velocity-moment``: the real flights whose four rotor speeds are good, and those whose motor 1 the torque path
#: takes from its PWM (its channel drops out and misreads), and the flights the torque path's vehicle is identified on.
VM_ROTOR_SPEEDS, VM_LATER, VM_VEHICLE = ("jana00", "jana02", "jana11"), ("jana24", "jana27", "jana30"), \
    ("jana00", "jana02", "jana05", "jana11")


def velocity_moments(data: Path) -> dict[str, dict[str, list[float | None]]]:
    """:func:`velocity_moment` [uN m per m/s] of the real jana flights that move: from the four rotor speeds
    (``rotor_speeds``, as :func:`flight_statistics`), and through the torque path ``quadid run`` uses
    (``torque_path``: the vehicle of ``models/vehicle-cf21-jana.json`` identified on :data:`VM_VEHICLE`, its
    thrust coefficient and arm, motor 1 of :data:`VM_LATER` from its PWM; the usable rows at 100 Hz)."""
    from ident.pwa.rates import RATE_DT, rate_data
    from ident.vehicle.description import load_vehicle
    from quadid.pipeline.rates import rate_vehicle

    usd = data / "flights" / "usd"
    out: dict[str, dict[str, list[float | None]]] = {"rotor_speeds": {}, "torque_path": {}}
    for name in VM_ROTOR_SPEEDS:
        out["rotor_speeds"][name] = flight_statistics(usd / name)["velocity_moment_unm_per_mps"]
    given = load_vehicle(REPO / "models" / "vehicle-cf21-jana.json")
    vehicle = rate_vehicle([read_log(str(usd / n)) for n in VM_VEHICLE], given, CF21_NOMINAL)
    for name in VM_ROTOR_SPEEDS + VM_LATER:
        frame = rate_data([read_log(str(usd / name))], vehicle.description, dt=RATE_DT,
                          torque_delay=vehicle.torque_delay).frame
        frame = frame[frame["usable"].to_numpy(dtype=bool)]
        k = velocity_moment(frame[["tau_phi", "tau_theta", "tau_psi"]].to_numpy(), frame[["u", "v", "w"]].to_numpy(),
                            1.0 / RATE_DT)
        out["torque_path"][name] = [None if x is None else 1e6 * x for x in k]
    return out


def _velocity_moment_table(moments: dict[str, dict[str, list[float | None]]]) -> str:
    lines = ["velocity moment of the real flights (k_phi, k_theta, k_psi) [uN m per m/s], "
             f"JANA_DISTURBANCES {', '.join(f'{1e6 * k:.0f}' for k in JANA_DISTURBANCES.aero_moment_coeff)}"]
    for path, flights in moments.items():
        lines.append(f"  {path:14s}" + "; ".join(
            f"{n} " + ", ".join("n/a" if x is None else f"{x:.0f}" for x in k) for n, k in flights.items()))
    return "\n".join(lines)


def _rate_table(rates: dict[str, Any]) -> str:
    lines = ["held-back spin flight: constant predictor [rad/s] and every model's error / constant at 1, 10, 50 steps",
             f"  {'model':22s}" + "".join(f"{n:>24s}" for n in rates)]
    for model in rates["real"]["models"]:
        key = "omega_error" if model == "constant" else "ratio_to_constant"
        fmt = "{:.3f}" if model == "constant" else "{:.2f}"
        lines.append(f"  {model:22s}" + "".join(
            f"{', '.join(fmt.format(x) for x in doc['models'][model][key]):>24s}" for doc in rates.values()))
    return "\n".join(lines)


def _table(real: str, columns: dict[str, dict[str, Any]]) -> str:
    names = list(columns)
    lines = [f"{real}: real vs simulated ({FLIGHTS[real][0]})",
             f"  {'statistic':32s}" + "".join(f"{n:>14s}" for n in names)]
    for label, get, fmt in ROWS:
        cells = []
        for n in names:
            v = None if "error" in columns[n] else get(columns[n])
            cells.append(f"{'lost' if 'error' in columns[n] else 'n/a' if v is None else fmt.format(v):>14s}")
        lines.append(f"  {label:32s}" + "".join(cells))
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    """Print the tables (or one JSON document)."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, default=DATA)
    parser.add_argument("--json", action="store_true")
    parser.add_argument("--rates", action="store_true",
                        help="also the rate models on the real jana05 held back and on a simulated spin flight")
    parser.add_argument("--velocity-moment", action="store_true",
                        help="also the velocity moment of every real jana flight that moves (about 1 min)")
    args = parser.parse_args(argv)
    doc: dict[str, Any] = {}
    with tempfile.TemporaryDirectory() as tmp:
        for real in FLIGHTS:
            path = args.data / "flights" / "usd" / real
            if not path.exists():
                print(f"{path}: not found (the real reference data)", file=sys.stderr)
                return 1
            columns = {"real": flight_statistics(path)}
            cpu = {}
            for name, variant in _variants().items():
                columns[name], cpu[name] = simulate(real, variant, Path(tmp))
            doc[real] = {"statistics": columns, "sim_cpu_s": cpu}
            if not args.json:
                print(_table(real, columns))
                for name, stats in columns.items():
                    if "error" in stats:
                        print(f"  {name}: {stats['error']}")
                print("  simulation CPU [s]: " + ", ".join(f"{k} {v:.1f}" for k, v in cpu.items()) + "\n")
        if args.velocity_moment:
            doc["velocity_moment_unm_per_mps"] = velocity_moments(args.data)
            if not args.json:
                print(_velocity_moment_table(doc["velocity_moment_unm_per_mps"]) + "\n")
        if args.rates:
            with contextlib.redirect_stdout(sys.stderr if args.json else sys.stdout):
                doc["rate_models"] = rate_models(args.data, Path(tmp))
            if not args.json:
                print("\n" + _rate_table(doc["rate_models"]))
    if args.json:
        print(json.dumps(doc, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
