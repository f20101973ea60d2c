"""Motor lags on the PWM path (thrust equation) and on the rotor-speed path, on simulated and real flights.

Run ``python -m benchmarks.motor_lag [--data DIR] [--seeds N] [--json]`` from the repository root (``DIR``
defaults to ``../shared/data``).

Simulated: the sample vehicle of ``logs/make_samples.py`` (29 g, the deck's inertias) with its rotors (about
30 ms, no dead time) and with the brushed jana rotors (:data:`ident.vehicle.sim.JANA_MOTOR`: 75 ms + 4 ms),
flown by both controllers (``firmware-pid``, the firmware's cascaded PID, and ``paper``) through a chirp
(12 s, 1.5 rad/s) and a multisine (8 s, 1 rad/s), ``--seeds`` flight seeds each, written as uSD logs with
rotor speeds and read back. Per flight: the thrust equation's lag
(:func:`ident.rotor.flight.fit_rotor_flight`, the rotor speeds ignored) at 500 Hz and on the same log
resampled to 100 Hz (a cfclient or NanoBench log of a 500 Hz loop), with its 95 % interval and dead time, and
whether the interval holds the true mean time constant; the rotor-speed path's lags
(:func:`ident.rotor.speed.fit_speed_model`, per motor, median shown). Dead times are those of the models'
convention: a log row holds the state before that tick's PWM acts, so a motor without dead time shows one row
(2 ms at 500 Hz).

Real (when ``DIR/flights`` is there): every uSD log with rotor speeds (jana: brushed, eckart: brushless) and
the NanoBench flights, the thrust equation's lag next to the lags the rotor speeds give (the reference: that
relation is open loop).
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from ident.errors import IdentError
from ident.logs.readers import read_log
from ident.rotor.flight import fit_rotor_flight
from ident.rotor.map import published_map
from ident.vehicle.description import load_vehicle
from ident.vehicle.scenarios import make_scenario
from ident.vehicle.sim import JANA_MOTOR, crazyflie21, simulate_flight, write_flight
from ident.vehicle.torque import battery_voltage, fit_speed_models, flight_frame
from logs.make_samples import VEHICLE_SEED, sample_vehicle

REPO = Path(__file__).resolve().parents[1]
DATA = REPO.parent / "shared" / "data"
BASE = published_map("firmware_cf21_legacy")
#: (scenario, duration [s], amplitude [rad/s])
FLIGHTS = (("chirp", 12.0, 1.5), ("multisine", 8.0, 1.0))
ROTORS = {"30 ms + 0": None, "75 ms + 4 ms": JANA_MOTOR}


def _pwm_lag(frame: Any, rate: float, quality: Any, mass: float) -> dict[str, Any]:
    fit = fit_rotor_flight(frame.assign(vbat=battery_voltage(frame, quality)), BASE, rate_hz=rate, mass=mass,
                           mask=quality.usable)
    T = fit.time_constant
    return {"T_ms": T.value * 1e3, "T_ci95_ms": [c * 1e3 for c in T.ci], "dead_ms": fit.dead_time.value * 1e3}


def _speed_lags(frame: Any, rate: float, quality: Any) -> list[list[float]]:
    return [[m.time_constant.value * 1e3, m.dead_time * 1e3] for m in fit_speed_models(frame, quality, rate, BASE)]


def simulated(seeds: int, folder: Path) -> list[dict[str, Any]]:
    """One row per simulated flight (see the module docstring)."""
    rows = []
    for rotor, motor in ROTORS.items():
        vehicle = sample_vehicle()
        if motor is not None:
            vehicle = replace(vehicle, motors=crazyflie21(VEHICLE_SEED, motor=motor).motors)
        true_T = float(np.mean([m.time_constant for m in vehicle.motors]))
        true_dead = float(vehicle.motors[0].dead_time)
        for controller in ("firmware-pid", "paper"):
            for scenario, duration, amplitude in FLIGHTS:
                for seed in range(1, seeds + 1):
                    flight = simulate_flight(make_scenario(scenario, duration, seed=seed, amplitude=amplitude),
                                             vehicle, seed=seed, controller=controller)
                    path = write_flight(flight, folder / f"{controller}-{scenario}-{seed}.usd", "usd",
                                        variables="ident-rpm")[0]
                    log = read_log(path)
                    row: dict[str, Any] = {"rotors": rotor, "controller": controller, "scenario": scenario,
                                           "seed": seed, "true_T_ms": true_T * 1e3, "true_dead_ms": true_dead * 1e3}
                    for hz in (500.0, 100.0):
                        frame, rate, quality = flight_frame(log, 0.045, hz)
                        fit = _pwm_lag(frame, rate, quality, vehicle.params.m)
                        fit["holds_truth"] = fit["T_ci95_ms"][0] <= true_T * 1e3 <= fit["T_ci95_ms"][1]
                        row[f"pwm_{int(hz)}hz"] = fit
                        if hz == 500.0:
                            row["speed_lags_ms"] = _speed_lags(frame, rate, quality)
                    rows.append(row)
    return rows


def real(data: Path) -> list[dict[str, Any]]:
    """One row per real log with rotor speeds or from NanoBench."""
    logs = sorted(p for p in (data / "flights" / "usd").glob("*") if p.name.startswith(("jana", "eckart")))
    logs += sorted((data / "flights" / "nanobench").glob("*.csv"))
    vehicles = {"jana": REPO / "models" / "vehicle-cf21-jana.json",
                "eckart": REPO / "models" / "vehicle-cf21-brushless-eckart.json"}
    rows = []
    for path in logs:
        described = next((load_vehicle(str(v)) for k, v in vehicles.items() if path.name.startswith(k)), None)
        mass = described.mass if described is not None and described.mass else 0.029
        frame, rate, quality = flight_frame(read_log(path), 0.045)
        row: dict[str, Any] = {"log": path.stem, "rate_hz": rate}
        try:
            row["pwm"] = _pwm_lag(frame, rate, quality, mass)
        except IdentError as exc:
            row["pwm"] = {"error": str(exc)}
        row["speed_lags_ms"] = _speed_lags(frame, rate, quality) if "omega_1" in frame.columns else []
        rows.append(row)
    return rows


def _lag(fit: dict[str, Any]) -> str:
    if "error" in fit:
        return fit["error"][:40]
    lo, hi = fit["T_ci95_ms"]
    return f"{fit['T_ms']:5.1f} [{lo:5.1f}, {hi:5.1f}] + {fit['dead_ms']:4.1f}"


def _speeds(lags: list[list[float]]) -> str:
    return ", ".join(f"{T:.0f}+{d:.0f}" for T, d in lags) or "-"


def main(argv: list[str] | None = None) -> int:
    """Print the tables (or one JSON document)."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--data", type=Path, default=DATA)
    parser.add_argument("--seeds", type=int, default=2, help="flight seeds per case (default 2)")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        sim = simulated(args.seeds, Path(tmp))
    measured = real(args.data) if (args.data / "flights").is_dir() else []
    if args.json:
        json.dump({"simulated": sim, "real": measured}, sys.stdout, indent=1)
        print()
        return 0
    print("simulated (true mean T + dead time; thrust-equation T [95 %] + dead time [ms]; rotor speeds per motor)")
    print(f"{'rotors':<14}{'controller':<14}{'flight':<12}{'500 Hz':<32}{'100 Hz':<32}speed path (500 Hz)")
    for r in sim:
        marks = ["" if r[k]["holds_truth"] else " *" for k in ("pwm_500hz", "pwm_100hz")]
        print(f"{r['rotors']:<14}{r['controller']:<14}{r['scenario'] + ' ' + str(r['seed']):<12}"
              f"{_lag(r['pwm_500hz']) + marks[0]:<32}{_lag(r['pwm_100hz']) + marks[1]:<32}{_speeds(r['speed_lags_ms'])}")
    for hz in (500, 100):
        held = [r[f"pwm_{hz}hz"]["holds_truth"] for r in sim]
        print(f"{hz} Hz: the interval holds the true T on {sum(held)} of {len(held)} flights (* where not)")
    if measured:
        print("\nreal (thrust equation, rotor speeds ignored; rotor-speed lags per motor, ms)")
        for r in measured:
            print(f"{r['log']:<26}{r['rate_hz']:>5.0f} Hz  {_lag(r['pwm']):<32}{_speeds(r['speed_lags_ms'])}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
