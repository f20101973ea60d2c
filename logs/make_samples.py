"""Regenerate the sample logs of ``logs/`` (deterministic: same files on every run).

All flights are of one simulated Crazyflie 2.1 (``crazyflie21(VEHICLE_SEED)``:
X frame, 29 g, per-motor variation drawn from the seed) carrying a deck that
raises its inertias by :data:`DECK_INERTIA_FACTOR` over the published nominal
ones (so that the identified model differs from ``models/crazyflie21-nominal.json``
in a known way), flown by :func:`ident.vehicle.sim.simulate_flight` with the
firmware's cascaded PID, as real Crazyflies fly:

* ``cf21-chirp.usd``: 20 s, chirps of 1.8 rad/s on the rate references of all
  three axes (identification data), uSD binary v2 at 500 Hz with the RPM deck's
  rotor speeds ``rpm.m1..m4`` (variable set ``ident-rpm``);
* ``cf21-multisine.usd``: 10 s, multisines of 1 rad/s (rms 0.71 rad/s) on the
  three rate references (validation data, the same vehicle, a later battery
  state, inside the chirp's range of rates and torques, where the rate model is
  valid), likewise;
* ``cf21-hover.usd``: 6 s position hold, uSD binary v2 at 500 Hz without rotor
  speeds (variable set ``ident``), so that ``quadid run`` exercises the PWM path.
  Not a cfclient CSV: at its 100 Hz the PWM samples alias the firmware's PWM
  pattern of the commander's 100 Hz set points (always the same tick of five),
  and the torques from them are noise 5x the true ones in a hover, which the
  rate model's refinement, weighing a calm flight as much as an aggressive one,
  then fits (quadid's errors at 1, 10, 50 steps 0.40, 0.36, 0.45 of the constant
  predictor's with such a CSV, 0.06, 0.05, 0.11 with this log).

Each log has ``NAME.truth.json`` (true parameters, rotor constants, mixer,
noise levels and biases, controller) and ``NAME.truth.parquet`` (noise-free
states; here every 5th controller tick, i.e. 100 Hz, in float32, to keep the
folder near 2 MB) beside it; see the docstring of :mod:`ident.vehicle.sim`.

Run from the repository root: ``python logs/make_samples.py [--controller firmware-pid|paper] [--out DIR]``
(defaults: the firmware's cascaded PID, into ``logs/``; ``--controller paper`` flies the reference paper's
nested pole placement instead, see :func:`ident.vehicle.sim.simulate_flight`).
"""

from __future__ import annotations

import argparse
from dataclasses import replace
from pathlib import Path

from ident.vehicle.scenarios import make_scenario
from ident.vehicle.sim import CONTROLLERS, Vehicle, crazyflie21, simulate_flight, write_flight

VEHICLE_SEED = 21
#: Factors on (Jx, Jy, Jz) of the nominal Crazyflie 2.1 (a deck on top).
DECK_INERTIA_FACTOR = (1.15, 1.15, 1.10)
HERE = Path(__file__).resolve().parent

#: (file, scenario, excitation amplitude [rad/s] or None, flight seed, duration [s], initial state of charge,
#: format, logged variables)
SAMPLES = (
    ("cf21-chirp.usd", "chirp", 1.8, 1, 20.0, 0.95, "usd", "ident-rpm"),
    ("cf21-multisine.usd", "multisine", 1.0, 2, 10.0, 0.85, "usd", "ident-rpm"),
    ("cf21-hover.usd", "hover", None, 3, 6.0, 0.8, "usd", "ident"),
)


def sample_vehicle() -> Vehicle:
    """The simulated vehicle of every sample log."""
    vehicle = crazyflie21(VEHICLE_SEED)
    fx, fy, fz = DECK_INERTIA_FACTOR
    p = vehicle.params
    return replace(vehicle, params=replace(p, name=f"{p.name}-deck", Jx=p.Jx * fx, Jy=p.Jy * fy, Jz=p.Jz * fz))


def main(argv: list[str] | None = None) -> None:
    """Write every sample and print its files and sizes."""
    parser = argparse.ArgumentParser(description="regenerate the sample logs")
    parser.add_argument("--controller", choices=CONTROLLERS, default="firmware-pid",
                        help="what flies (default firmware-pid)")
    parser.add_argument("--out", type=Path, default=HERE, help="folder to write (default logs/)")
    args = parser.parse_args(argv)
    vehicle = sample_vehicle()
    total = 0
    for name, scenario, amplitude, seed, duration, soc, fmt, variables in SAMPLES:
        flight = make_scenario(scenario, duration, seed=seed, amplitude=amplitude)
        result = simulate_flight(flight, replace(vehicle, initial_soc=soc), seed=seed, controller=args.controller)
        paths = write_flight(result, args.out / name, fmt, variables=variables, truth_every=5, truth_float32=True)
        for p in paths:
            size = p.stat().st_size
            total += size
            print(f"{p.name:32s} {size:9d} bytes")
    print(f"{'total':32s} {total:9d} bytes")


if __name__ == "__main__":
    main()
