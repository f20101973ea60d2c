"""Reachset-conformance benchmark: wall time, rounds, bounds and margins of :func:`reach.conformance.check_conformance`.

Prints one table (format kept stable), one row per case:

* ``synthetic-N-xS``: a known 3-mode rate model (slabs of ``p``), ``N`` rows of
  closed-loop-like flights with uniform noise of ``S`` times the model's bound
  (``S <= 1``: conformant as given; ``S > 1``: the bounds must grow, towards ``S``);
* ``logs/sim``: ``models/pwa-rates-sim.json`` replayed on the shipped sample
  logs ``logs/cf21-*.usd`` (the pipeline's default run);
* ``nanobench``: ``models/pwa-rates-nanobench.json`` on the NanoBench flights,
  when ``../shared/data/flights/nanobench`` exists.

Columns: rows, modes, horizon, wall time [s], rounds, worst margin before and
after, largest bound before and after, checked samples, unchecked samples
(the replay left the model's domain), conformant.

Run: ``python -m benchmarks.conformance``.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from ident.modelio import load_model
from ident.pwa.model import PWAModel
from ident.pwa.examples import excited_flights, gain_slab_model
from ident.pwa.rates import nominal_vehicle, rate_data, rate_design
from ident.vehicle.sim import CF21_NOMINAL
from ident.logs.readers import read_log
from reach.conformance import check_conformance

ROOT = Path(__file__).resolve().parents[1]
J = np.array([1.66e-5, 1.66e-5, 2.93e-5])
DT = 0.01
BOUND = 2e-3


def synthetic_model() -> PWAModel:
    """Three modes in slabs of ``p``: torque gain +-15 %, small coupling and offsets, residual bound ``BOUND``."""
    return gain_slab_model(3, BOUND, 4.0, J, DT)


def synthetic_flights(model: PWAModel, noise: float, n: int, seed: int = 0):
    """Rate feedback plus multisine torques, 4 flights, uniform noise in ``[-noise, noise]``."""
    return excited_flights(model, noise, n, 4, seed, J)


def cases():
    model = synthetic_model()
    for n in (500, 2000, 8000):
        for scale in (0.95, 2.0):
            X, Y, S = synthetic_flights(model, scale * BOUND, n)
            yield f"synthetic-{n}-x{scale:g}", model, (X, Y, S), 50
    logs = sorted((ROOT / "logs").glob("cf21-*.usd"))
    sim = ROOT / "models" / "pwa-rates-sim.json"
    if logs and sim.is_file():
        data = rate_design(rate_data([read_log(p) for p in logs], nominal_vehicle(CF21_NOMINAL, 0.03)))
        for h in (10, 50):
            yield "logs/sim", load_model(sim), data, h
    nb = ROOT.parent / "shared" / "data" / "flights" / "nanobench"
    nbm = ROOT / "models" / "pwa-rates-nanobench.json"
    if nb.is_dir() and nbm.is_file():
        data = rate_design(rate_data([read_log(p) for p in sorted(nb.glob("*.csv"))],
                                         nominal_vehicle(CF21_NOMINAL, 0.03)))
        for h in (10, 50):
            yield "nanobench", load_model(nbm), data, h


def main() -> int:
    head = (f"{'case':<22} {'rows':>6} {'modes':>5} {'hor':>4} {'time_s':>7} {'rounds':>6} {'margin0':>10} "
            f"{'margin':>10} {'bound0':>9} {'bound':>9} {'checked':>7} {'uncheck':>7} conformant")
    print(head)
    print("-" * len(head))
    for name, model, (X, Y, S), horizon in cases():
        t0 = time.perf_counter()
        res = check_conformance(model, X, Y, S, horizon=horizon)
        dt = time.perf_counter() - t0
        print(f"{name:<22} {X.shape[0]:>6} {model.n_modes:>5} {horizon:>4} {dt:>7.2f} {res.rounds:>6} "
              f"{res.worst_margin_before:>10.3g} {res.worst_margin:>10.3g} {res.bound_before.max():>9.3g} "
              f"{res.bound_after.max():>9.3g} {res.samples:>7} {res.unchecked:>7} {res.conformant}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
