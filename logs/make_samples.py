"""Regenerate the sample logs of ``logs/`` (deterministic: same files on every run).

All flights are of one simulated Crazyflie 2.1 (``crazyflie21(VEHICLE_SEED)``:
X frame, 29 g, per-motor variation drawn from the seed) carrying a deck that
raises its inertias by :data:`DECK_INERTIA_FACTOR` over the published nominal
ones (so that the identified model differs from ``models/crazyflie21-nominal.json``
in a known way), flown by :func:`ident.vehicle.sim.simulate_flight`:

* ``cf21-chirp.usd``: 20 s, chirps on the rate references of all three axes
  (identification data), uSD binary v2 at 500 Hz;
* ``cf21-multisine.usd``: 10 s, multisines on the three rate references
  (validation data, the same vehicle, a later battery state);
* ``cf21-hover.csv``: 6 s position hold, cfclient CSV at 100 Hz.

Each log has ``NAME.truth.json`` (true parameters, rotor constants, mixer,
noise levels and biases, controller) and ``NAME.truth.parquet`` (noise-free
states; here every 5th controller tick, i.e. 100 Hz, in float32, to keep the
folder under 2 MB) beside it; see the docstring of :mod:`ident.vehicle.sim`.

Run from the repository root: ``python logs/make_samples.py [--controller paper|firmware-pid] [--out DIR]``
(defaults: the paper's nested controller, into ``logs/``; ``--controller firmware-pid`` flies the firmware's
cascaded PID instead, see :func:`ident.vehicle.sim.simulate_flight`).
"""

from __future__ import annotations

import argparse
from dataclasses import replace
from pathlib import Path

from ident.vehicle.sim import CONTROLLERS, Vehicle, crazyflie21, simulate_flight, write_flight

VEHICLE_SEED = 21
#: Factors on (Jx, Jy, Jz) of the nominal Crazyflie 2.1 (a deck on top).
DECK_INERTIA_FACTOR = (1.15, 1.15, 1.10)
HERE = Path(__file__).resolve().parent

#: (file, scenario, flight seed, duration [s], initial state of charge, format)
SAMPLES = (
    ("cf21-chirp.usd", "chirp", 1, 20.0, 0.95, "usd"),
    ("cf21-multisine.usd", "multisine", 2, 10.0, 0.85, "usd"),
    ("cf21-hover.csv", "hover", 3, 6.0, 0.8, "csv"),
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
    parser.add_argument("--controller", choices=CONTROLLERS, default="paper", help="what flies (default paper)")
    parser.add_argument("--out", type=Path, default=HERE, help="folder to write (default logs/)")
    args = parser.parse_args(argv)
    vehicle = sample_vehicle()
    total = 0
    for name, scenario, seed, duration, soc, fmt in SAMPLES:
        result = simulate_flight(scenario, replace(vehicle, initial_soc=soc), seed=seed, duration=duration,
                                 controller=args.controller)
        paths = write_flight(result, args.out / name, fmt, variables="ident", truth_every=5, truth_float32=True)
        for p in paths:
            size = p.stat().st_size
            total += size
            print(f"{p.name:32s} {size:9d} bytes")
    print(f"{'total':32s} {total:9d} bytes")


if __name__ == "__main__":
    main()
