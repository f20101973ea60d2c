"""The nano-drone system-identification benchmark (Busetto et al., Control Engineering Practice 2026).

Crazyflie 2.1 Brushless flights in motion capture at 100 Hz (the processed
Parquet files of idsia-robotics/nanodrone-sysid-benchmark, read by the
``nanodrone`` table preset of :mod:`ident.logs.readers.table`). The protocol,
as its code has it (``dataset/dataset.py``, ``utils/metrics_utils.py``): a
window starts at every sample ``i`` of a test flight with ``i < N - 50``; a
model gets the state at ``i`` and the rotor speeds ``u_i .. u_{i+h-1}`` and
predicts the state at ``i + h``; the angular-velocity error at horizon ``h``
is the mean over the windows of the Euclidean norm
``||omega_{i+h} - omega_hat_{i+h}||`` (not an RMS, and over the three axes
together), reported at ``h = 1, 10, 50``. Its rotor speed is the eRPM over
6 pole pairs (``omega = erpm 2 pi / 360``). The paper trains on the square,
random and chirp (multisine) flights and tests on the held-back "melon"
flights, which are not among the files here (``../shared/data``): by default
this script holds back one run of each trajectory (square run 4, random1 and
random2 run 2, multisine run 2) as test flights, and one more training flight
(square run 3) for choosing the number of modes. Numbers on these test
flights are not the paper's test set; the constant predictor's error on them
(0.086 / 0.336 / 0.904 rad/s) is close to the one the paper gives on its test
flights (0.080 / 0.360 / 0.884).

Models (every one gets only the state at ``i`` and the rotor speeds):

* ``constant``: the rates stay as they are at ``i``;
* ``arx``: one affine map of ``(p, q, r, tau_phi, tau_theta, tau_psi)`` by least squares
  (torques from the rotor speeds squared through the mixer, which is linear in them: the torque path
  of :mod:`ident.vehicle.torque` with the benchmark's constants, :data:`BENCHMARK_VEHICLE`; the
  models are fitted on the rows its data-quality check keeps, evaluated on every row);
* ``physics``: Euler's equations with the benchmark's published constants
  (:data:`BENCHMARK_PARAMS`; the benchmark's own physics model has the yaw
  reaction torque with the opposite sign to what these flights show);
* ``quadid``: the physically constrained PWA rate model (:mod:`ident.pwa.refine`)
  with the body velocity as a regressor (rotor drag and blade flapping), the
  velocity and attitude predicted along the window from the state at ``i``
  by the rigid body's translational equations (:class:`ident.pwa.translation.PredictedVelocity`; thrust
  from the rotor speeds, linear drag fitted on the training flights); no disturbance state, since the
  protocol gives no measurements before ``i``. Each mode's torque gain is
  ``lambda dt / J'``: ``J'`` within 0.5-2x the inertia quadid's band-limited
  estimator finds on the training flights (:func:`identified_inertia`),
  ``lambda`` the torques' reliability there (the share of their variance that is
  not eRPM noise, :func:`ident.pwa.refine.torque_reliability`: the
  errors-in-variables attenuation of a prediction gain). The modes are refined
  for 10 and for 50 steps (:data:`REFINE_HORIZONS`); the validation flight
  chooses the refinement horizon and the number of modes.

Run: ``python -m benchmarks.nanodrone [--train FILE... --test FILE... --validate FILE] [--j-from
identified|published] [--no-attenuation] [--json]``. ``--json`` prints ``{"horizons": [1, 10, 50],
"models": {NAME: {"omega_error": [...], "ratio_to_constant": [...]}}, "reference_J": {"J", "from",
"published", "notes", "torque_reliability"}, "quadid": {"modes", "refine_horizon", "mode_physics",
"ratio_to_constant_per_flight"}}`` (``mode_physics`` as :func:`ident.pwa.refine.mode_physics` against
``reference_J.J``: its ``J_ratio`` is ``J' / (lambda J)``).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ident.logs.readers import read_log
from ident.metrics import HORIZONS, horizon_table
from ident.pwa.baselines import ConstantRates, PhysicsRates, fit_arx
from ident.pwa.fit import identify_pwa
from ident.pwa.rates import BODY_VELOCITY, RATE_OUTPUTS, RATE_REGRESSORS, rate_data, rate_design
from ident.pwa.refine import PhysicalBounds, mode_physics, refine_modes, torque_reliability
from ident.pwa.translation import PredictedVelocity, Translation, fit_translation
from ident.rotor.map import published_map
from ident.vehicle.description import VehicleDescription
from ident.vehicle.inertia import estimate_inertia
from ident.vehicle.quadrotor import QuadrotorParams

DATA = Path(__file__).resolve().parents[2] / "shared" / "data" / "flights" / "nanodrone"
TEST = ("square_20251017_run4", "random1_20251017_run2", "random2_20251017_run2", "multisine_20251017_run2")
VALIDATE = "square_20251017_run3"
#: The paper's published ratios to the constant predictor are not in the files; its best hybrid at 50 steps:
PAPER_BEST_50 = 0.677
#: The benchmark's constants (``PhysQuadModel``): thrust ``Kt omega^2`` [N], arm 0.0353 m along x and y,
#: reaction torque ``Kc omega^2`` [N m], mass 0.045 kg, J = diag(2.3951e-5, 2.3951e-5, 3.2347e-6).
KT, KC = 3.72e-8, 7.74e-12
BENCHMARK_SOURCE = "cited: idsia-robotics/nanodrone-sysid-benchmark models/models.py (PhysQuadModel, main())"
BENCHMARK_PARAMS = QuadrotorParams(
    name="crazyflie21-brushless-nanodrone-benchmark", m=0.045, g=9.81, Jx=2.3951e-5, Jy=2.3951e-5, Jz=3.2347e-6,
    arm=0.0353 * np.sqrt(2.0), config="X", yaw_torque_coeff=KC / KT, sources={"all": BENCHMARK_SOURCE})
#: The vehicle whose torque path gives the torques: the benchmark's thrust and reaction constants, the
#: Crazyflie layout; the rotor map only shapes the motor command for the speed models of the torque path.
BENCHMARK_VEHICLE = VehicleDescription(
    name=BENCHMARK_PARAMS.name, mass=BENCHMARK_PARAMS.m, arm=BENCHMARK_PARAMS.arm, rotor_diameter=0.055,
    yaw_torque_coeff=KC / KT, thrust_coefficient=KT, rotor_map=published_map("firmware_cf21_legacy"),
    sources={"thrust_coefficient": BENCHMARK_SOURCE, "yaw_torque_coeff": BENCHMARK_SOURCE, "mass": BENCHMARK_SOURCE,
             "arm": BENCHMARK_SOURCE, "rotor_diameter": "assumed: 55 mm (Crazyflie 2.1 Brushless propellers)",
             "rotor_map": "published: firmware_cf21_legacy (shape of the command only)"})
DT = 0.01
#: The rollout lengths the modes are refined for (one model each; the validation flight chooses) [steps].
REFINE_HORIZONS = (10, 50)
REGRESSORS = RATE_REGRESSORS + BODY_VELOCITY


@dataclass(frozen=True)
class Flight:
    """One flight's rows: regressors (rates, torques, body velocity), next rates, attitude, thrust, usable rows."""

    name: str
    X: np.ndarray
    Y: np.ndarray
    quat: np.ndarray
    thrust: np.ndarray
    usable: np.ndarray


def load(path: Path, vehicle: VehicleDescription = BENCHMARK_VEHICLE) -> Flight:
    """A benchmark flight at 100 Hz, every row kept (the benchmark drops none); the quality mask for fits."""
    log = read_log(path)
    data = rate_data([log], vehicle, dt=DT, torque_source="rotor-speed")
    X, Y, _ = rate_design(data, (*REGRESSORS, "F"), RATE_OUTPUTS, usable_only=False)
    usable = data.frame["usable"].to_numpy()
    quat = log.to_frame(1.0 / DT, columns=["quat_w", "quat_x", "quat_y", "quat_z"]).to_numpy()[: len(X)]
    return Flight(path.stem, X[:, :-1], Y, quat / np.linalg.norm(quat, axis=1, keepdims=True), X[:, -1],
                  usable[:-1] & usable[1:])


def _stack(flights: list[Flight], usable_only: bool = False) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Rows of several flights and their segment ids (with ``usable_only``, the usable stretches only)."""
    X, Y = np.vstack([f.X for f in flights]), np.vstack([f.Y for f in flights])
    flight = np.concatenate([np.full(len(f.X), i) for i, f in enumerate(flights)])
    if not usable_only:
        return X, Y, flight
    keep = np.concatenate([f.usable for f in flights])
    seg = np.cumsum(np.r_[True, (flight[1:] != flight[:-1]) | (keep[1:] != keep[:-1])])
    return X[keep], Y[keep], seg[keep]


def fit_flight_translation(flights: list[Flight]) -> Translation:
    """Thrust scale and linear drag per axis (:func:`ident.pwa.translation.fit_translation`) on the flights'
    measured body-frame velocity changes between usable rows."""
    parts, offset = [], 0
    for f in flights:
        segment = offset + np.cumsum(np.r_[0, ~f.usable[:-1]])  # rows k, k + 1 share a segment iff usable[k]
        parts.append((f.X[:, :3], f.X[:, 6:9], f.quat, f.thrust, segment))
        offset = int(segment[-1]) + 1
    w, v, quat, thrust, segment = (np.concatenate(c) for c in zip(*parts))
    return fit_translation(w, v, quat, thrust, segment, BENCHMARK_PARAMS.m, DT)


def _rows(flight: Flight) -> np.ndarray:
    """The regressor rows of a :class:`ident.pwa.translation.PredictedVelocity`: the flight's, its thrust and attitude."""
    return np.hstack([flight.X, flight.thrust[:, None], flight.quat])


def _full_state_errors(sim: PredictedVelocity, flights: list[Flight], horizons=HORIZONS) -> np.ndarray:
    H = max(horizons)
    norms = [[] for _ in horizons]
    for f in flights:
        rows = _rows(f)
        starts = np.arange(len(f.X) - H + 1)
        pred = sim.simulate(rows[starts], rows[starts[:, None] + np.arange(1, H)[None, :]])
        for j, h in enumerate(horizons):
            norms[j].append(np.linalg.norm(pred[:, h - 1] - f.Y[starts + h - 1], axis=1))
    return np.array([np.concatenate(n).mean() for n in norms])


def identified_inertia(flights: list[Flight]) -> tuple[tuple[float, float, float], list[str]]:
    """The inertias the torque gains are held around: quadid's band-limited estimate on the training flights.

    :func:`ident.vehicle.inertia.estimate_inertia` on the flights' usable rows (no segment spans two flights);
    per axis its best band's ``J`` (the band of highest torque-acceleration coherence), also where the
    estimator's own criteria for calling the axis identified are not met (said so in the description), and the
    published value where that band gives no positive ``J``.

    Returns
    -------
    J, notes
        ``(Jx, Jy, Jz)`` [kg m^2] and per axis where it comes from.
    """
    X = np.vstack([f.X for f in flights])
    usable = np.concatenate([f.usable & (np.arange(len(f.X)) < len(f.X) - 1) for f in flights])
    estimate = estimate_inertia(X[:, :3], X[:, 3:6], usable, rate_hz=1.0 / DT)
    J, notes = [], []
    for axis, published in zip(estimate.axes, BENCHMARK_PARAMS.J):
        band = axis.band
        if band is None or not (np.isfinite(band.J) and band.J > 0):
            J.append(float(published))
            notes.append(f"J{axis.axis} published ({axis.reason})")
            continue
        J.append(float(band.J))
        notes.append(f"J{axis.axis} {band.J / published:.2f} x published, band {band.band_hz[0]:.1f}-"
                     f"{band.band_hz[1]:.1f} Hz, coherence {band.coherence:.2f}"
                     + ("" if axis.identified else f" (not identified by the estimator's criteria: {axis.reason})"))
    return (J[0], J[1], J[2]), notes


def fit_quadid(train: list[Flight], validate: list[Flight], translation: Translation, bounds: PhysicalBounds,
               max_modes: int, log=print) -> tuple[PredictedVelocity, int, int]:
    """Clustering and physical refinement for each refinement horizon of :data:`REFINE_HORIZONS`; the number of
    modes and the refinement horizon are those whose validation score (the largest of the error ratios to the
    constant predictor at 1, 10, 50 steps) is within 5 % of the best, fewest modes first, then the best score."""
    X, Y, seg = _stack(train, usable_only=True)
    const = _constant_errors(validate)
    fits = {}
    for k in range(1, max_modes + 1):
        clustering = identify_pwa(X, Y, n_modes=k, regressors=REGRESSORS, outputs=RATE_OUTPUTS, dt=DT)
        for horizon in REFINE_HORIZONS:
            t0 = time.process_time()
            refined = refine_modes(clustering.model, X, Y, seg, bounds=bounds, horizon=horizon, stride=10,
                                   observer_window=None, max_nfev=40)
            sim = PredictedVelocity(refined.model, translation, DT)
            ratio = _full_state_errors(sim, validate) / const
            fits[(k, horizon)] = (float(ratio.max()), sim)
            physics = ", ".join(f"radius {m['spectral_radius']:.3f}, J/J_published "
                                f"{np.round(np.asarray(m['implied_J']) / BENCHMARK_PARAMS.J, 2).tolist()}"
                                for m in mode_physics(refined.model, bounds.J))
            log(f"  quadid {k} mode(s), refined for {horizon} steps: validation ratios "
                f"{np.round(ratio, 3).tolist()}; {physics} ({time.process_time() - t0:.0f} s CPU)")
    best = min(score for score, _ in fits.values())
    k, horizon = min((key for key, (score, _) in fits.items() if score <= 1.05 * best),
                     key=lambda key: (key[0], fits[key][0]))
    return fits[(k, horizon)][1], k, horizon


def _constant_errors(flights: list[Flight]) -> np.ndarray:
    X, Y, seg = _stack(flights)
    table = horizon_table({"constant": ConstantRates(REGRESSORS)}, X, Y, baseline="constant", segments=seg,
                          max_windows=10**7)
    return np.asarray(table["constant"]["omega_error"])


def benchmark(train_paths: list[Path], test_paths: list[Path], validate_paths: list[Path], max_modes: int = 2,
              j_from: str = "identified", j_ratio: tuple[float, float] = (0.5, 2.0),
              damping: tuple[float, float] = (0.1, 10.0), attenuation: bool = True, log=print) -> dict:
    """The benchmark's table: every model's angular-velocity error at 1, 10, 50 steps and its ratio to constant.

    Each quadid mode's torque gain is ``lambda dt / J'`` with ``J'`` within ``j_ratio`` of the reference ``J``
    (``"identified"`` on the training flights, :func:`identified_inertia`, or ``"published"``) and, with
    ``attenuation``, ``lambda`` the torques' reliability on the training flights
    (:func:`ident.pwa.refine.torque_reliability`; else 1); each rate's damping within ``damping``.
    """
    train = [load(p) for p in train_paths]
    validate = [load(p) for p in validate_paths]
    test = [load(p) for p in test_paths]
    translation = fit_flight_translation(train)
    log(f"translation: thrust scale {translation.thrust_scale:.3f}, drag {np.round(translation.drag, 3).tolist()} 1/s")
    X, Y, seg = _stack(train, usable_only=True)
    base_regs = RATE_REGRESSORS
    Xt, Yt, segt = _stack(test)
    arx = fit_arx(X[:, :6], Y, base_regs, RATE_OUTPUTS, DT)
    table = horizon_table({"constant": ConstantRates(base_regs), "arx": arx,
                           "physics": PhysicsRates(BENCHMARK_PARAMS, base_regs, DT)},
                          Xt[:, :6], Yt, baseline="constant", segments=segt, max_windows=10**7)
    published = tuple(BENCHMARK_PARAMS.J.tolist())
    J, notes = identified_inertia(train) if j_from == "identified" else (published, ["published"] * 3)
    log(f"reference J ({j_from}): {np.round(np.asarray(J) * 1e6, 2).tolist()} e-6 kg m^2 (published "
        f"{np.round(np.asarray(published) * 1e6, 2).tolist()}); " + "; ".join(notes))
    reliability = torque_reliability(X[:, 3:6], X[:, [0, 1, 2, 6, 7, 8]], seg) if attenuation else np.ones(3)
    gain_J = tuple((np.asarray(J) / reliability).tolist())
    log(f"torque reliability (errors-in-variables attenuation of the gains) {np.round(reliability, 3).tolist()}")
    sim, k, horizon = fit_quadid(train, validate, translation, PhysicalBounds(gain_J, j_ratio, damping), max_modes,
                                 log)
    ours = _full_state_errors(sim, test)
    per_flight = {f.name: (_full_state_errors(sim, [f]) / _constant_errors([f])).tolist() for f in test}
    for name, ratio in per_flight.items():
        log(f"  quadid on {name}: {np.round(ratio, 3).tolist()} x constant")
    const = np.asarray(table["constant"]["omega_error"])
    models = {name: {"omega_error": e["omega_error"], "ratio_to_constant": e["ratio_to_constant"]}
              for name, e in table.items()}
    models["quadid"] = {"omega_error": ours.tolist(), "ratio_to_constant": (ours / const).tolist()}
    log(f"quadid: {k} mode(s), refined for {horizon} steps")
    return {"horizons": list(HORIZONS), "models": models,
            "reference_J": {"J": list(J), "from": j_from, "published": list(published), "notes": notes,
                            "torque_reliability": reliability.tolist()},
            "quadid": {"modes": k, "refine_horizon": horizon, "mode_physics": mode_physics(sim.inner, J),
                       "ratio_to_constant_per_flight": per_flight}}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--train", nargs="+", type=Path, help="training flights [the shared ones but the test flights]")
    ap.add_argument("--test", nargs="+", type=Path, help=f"test flights [{', '.join(TEST)}]")
    ap.add_argument("--validate", nargs="+", type=Path,
                    help=f"held-back training flights for choosing the number of modes [{VALIDATE}]")
    ap.add_argument("--max-modes", type=int, default=2, help="largest number of modes tried [2]")
    ap.add_argument("--j-from", choices=("identified", "published"), default="identified",
                    help="the inertia the torque gains are held around: quadid's band-limited estimate on the "
                         "training flights or the benchmark's published one [identified]")
    ap.add_argument("--j-ratio", nargs=2, type=float, default=(0.5, 2.0), metavar=("LO", "HI"),
                    help="each mode's implied inertia within [LO, HI] x the reference one [0.5 2]")
    ap.add_argument("--damping", nargs=2, type=float, default=(0.1, 10.0), metavar=("LO", "HI"),
                    help="each rate's damping rate within [LO, HI] 1/s [0.1 10]")
    ap.add_argument("--no-attenuation", action="store_true",
                    help="torque gains around dt / J alone, without the torques' reliability factor")
    ap.add_argument("--json", action="store_true", help="print the table as one JSON document")
    args = ap.parse_args(argv)
    if args.train is None or args.test is None:
        if not DATA.is_dir():
            print(f"no benchmark data in {DATA}; give --train and --test", file=sys.stderr)
            return 1
    test = args.test or [DATA / f"{n}.parquet" for n in TEST]
    validate = args.validate or ([DATA / f"{VALIDATE}.parquet"] if args.train is None else [])
    train = args.train or [p for p in sorted(DATA.glob("*.parquet")) if p.stem not in TEST and p not in validate]
    if not validate:
        validate, train = train[-1:], train[:-1]
    log = (lambda *a, **k: print(*a, file=sys.stderr, **k)) if args.json else print
    log(f"train {[p.stem for p in train]}, validate {[p.stem for p in validate]}, test {[p.stem for p in test]}")
    doc = benchmark(train, test, validate, args.max_modes, args.j_from, tuple(args.j_ratio), tuple(args.damping),
                    not args.no_attenuation, log)
    if args.json:
        print(json.dumps(doc))
        return 0
    print(f"\n{'model':<10}" + "".join(f"{f'{h}-step [rad/s]':>16}" for h in doc["horizons"])
          + "".join(f"{f'{h}-step / const':>16}" for h in doc["horizons"]))
    for name, e in doc["models"].items():
        print(f"{name:<10}" + "".join(f"{x:>16.4f}" for x in e["omega_error"])
              + "".join(f"{x:>16.3f}" for x in e["ratio_to_constant"]))
    print(f"(the paper's best hybrid model: {PAPER_BEST_50} x the constant predictor at 50 steps, on its melon "
          "test flights)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
