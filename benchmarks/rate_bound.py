"""What an exact open-loop rate model can reach on a closed-loop flight, against "the rates stay constant".

On simulated flights of the jana vehicle (:func:`benchmarks.sim_vs_real.jana_vehicle`, with the noise model
whose slow torques match the real jana05 and figure eights, flown by the firmware's PID) everything is known: the
true rates, each rotor's thrust, the outside moment (the truth's torque minus the rotors'), the inertia. This
script rolls Euler's equations out from every 100 Hz row, driven by the true rotor torques, with the outside
moment taken in four ways, and gives the mean error norm of the rates at 1, 10 and 50 steps (0.01, 0.1, 0.5 s)
as a ratio to the constant predictor's on the same windows:

* ``known along the window``: the true moment at every step, not a predictor (it checks the rollout: what is
  left is the integration's error);
* ``held from the start``: its value at the window's start, held (what a disturbance state does);
* ``best forecast``: its velocity part (and any constant offset) from the true body velocity along the window
  (the velocity given exactly) and its random parts' expectation given their sum at the start, each decaying at
  its correlation time (the least-squares forecast of a Gauss-Markov moment: nothing before the start tells
  more);
* ``none``: no outside moment.

The rates are the true ones, without gyro noise, at start and target, which favours the models. The controller
answers the outside moment with the rotor torques that the rollout is given, so the rates barely move, while a
rollout that does not know the moment's change integrates the torque that answers it. ``--scaled`` also tries
every torque gain of :data:`GAINS`, roll and pitch damping rate of :data:`DAMPINGS` and yaw damping rate of
:data:`YAW_DAMPINGS` (the moment held or forecast) and gives per flight the rollout best at 0.5 s, and the one
setting whose worst ratio over the three flights and the three horizons is least (for each way of taking the
moment). Run: ``python -m benchmarks.rate_bound [--scaled] [--json]`` (25 s; 40 s
with ``--scaled``).
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Callable, Sequence

import numpy as np
import pandas as pd
from numpy.typing import ArrayLike

from benchmarks.sim_vs_real import jana_vehicle
from ident.vehicle.scenarios import make_scenario
from ident.vehicle.sim import Vehicle, simulate_flight

#: Simulated flights: label -> (scenario, keyword arguments of make_scenario).
FLIGHTS = {"spin (as jana05)": ("yaw-spin", {}),
           "circle (as jana11)": ("circle", {"amplitude": 0.28, "period": 3.0}),
           "figure eight (as jana02)": ("figure8", {"amplitude": 0.95, "period": 5.0})}
#: Horizons [s].
HORIZONS_S = (0.01, 0.1, 0.5)
#: Seconds left out at the start (hover and ramp-in), and spacing of the windows' starts [s].
SKIP_S, EVERY_S = 3.0, 0.01
CASES = ("known along the window", "held from the start", "best forecast", "none")
#: ``--scaled``: the torque gains, the roll and pitch damping rates and the yaw damping rates [1/s] tried.
GAINS = (1.0, 0.75, 0.5, 0.35, 0.25, 0.15)
DAMPINGS, YAW_DAMPINGS = (0.0, 2.0, 5.0, 10.0, 20.0, 40.0), (0.0, 2.0, 5.0)
#: ``--scaled``: the ways of taking the outside moment tried.
SCALED_CASES = ("held from the start", "best forecast")


def outside_moment(truth: pd.DataFrame, vehicle: Vehicle) -> tuple[np.ndarray, np.ndarray]:
    """``(N, 3)`` rotor torques and ``(N, 3)`` outside moment [N m] of a flight's ground truth."""
    thrust = truth[[f"thrust_{i}" for i in range(1, 5)]].to_numpy()
    rotor = (vehicle.allocation() @ thrust.T).T[:, 1:]
    return rotor, truth[["tau_phi", "tau_theta", "tau_psi"]].to_numpy() - rotor


def bound_ratios(truth: pd.DataFrame, vehicle: Vehicle, gain: float = 1.0, damping: ArrayLike = 0.0,
                 cases: Sequence[str] = CASES) -> dict[str, list[float]]:
    """Each case of :data:`CASES`: the rollouts' mean error norm over the constant predictor's at :data:`HORIZONS_S`.

    Parameters
    ----------
    truth
        A simulated flight's ground truth (:attr:`ident.vehicle.sim.FlightResult.truth`), from its controller rate.
    vehicle
        The vehicle that flew it.
    gain
        Factor on the torques (rotors' and outside moment) in the rollout: 1 is the rigid body.
    damping
        Damping rate added to the rates in the rollout [1/s], one or per axis (roll, pitch, yaw): 0 is the rigid
        body.
    cases
        The ways of taking the outside moment, of :data:`CASES`.

    Returns
    -------
    dict
        Each case of ``cases`` -> ratios, and ``"constant"`` -> the constant predictor's mean error norms [rad/s].
    """
    truth = truth[truth.t >= SKIP_S].reset_index(drop=True)
    dt = float(np.median(np.diff(truth.t)))
    steps = [max(1, round(h / dt)) for h in HORIZONS_S]
    H = max(steps)
    starts = np.arange(0, len(truth) - H, max(1, round(EVERY_S / dt)))
    J = vehicle.params.J
    w = truth[["gyro_x", "gyro_y", "gyro_z"]].to_numpy()
    rotor, moment = outside_moment(truth, vehicle)
    steady = vehicle.disturbances.moment(truth[["u", "v", "w"]].to_numpy())  # the velocity moment and the offset
    noises = vehicle.disturbances.moment_noise
    variance = np.array([np.square(n.rms) for n in noises]).reshape(-1, 3)   # (K, 3)
    share = variance / np.maximum(variance.sum(axis=0), 1e-300)              # E[part | sum] = share * sum
    random0 = moment[starts] - steady[starts]

    def forecast(k: int) -> np.ndarray:
        decay = np.array([np.exp(-k * dt / n.correlation_s) for n in noises])  # (K,)
        return steady[starts + k] + random0 * (share * decay[:, None]).sum(axis=0)

    moments: dict[str, Callable[[int], np.ndarray]] = {
        "known along the window": lambda k: moment[starts + k],
        "held from the start": lambda k: moment[starts],
        "best forecast": forecast,
        "none": lambda k: np.zeros((starts.size, 3)),
    }
    constant = np.array([np.linalg.norm(w[starts + n] - w[starts], axis=1).mean() for n in steps])
    out: dict[str, list[float]] = {"constant": constant.tolist()}
    damping = np.broadcast_to(np.asarray(damping, dtype=float), (3,))
    for name in cases:
        taken = moments[name]
        x, errors = w[starts].copy(), []
        for k in range(H):
            torque = rotor[starts + k] + taken(k)
            x = x + dt * ((gain * torque - np.cross(x, x * J)) / J - damping * x)
            if k + 1 in steps:
                errors.append(np.linalg.norm(x - w[starts + k + 1], axis=1).mean())
        out[name] = (np.array(errors) / constant).tolist()
    return out


def main(argv: list[str] | None = None) -> int:
    """Print the table (or one JSON document)."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", action="store_true")
    parser.add_argument("--scaled", action="store_true",
                        help="also the rollouts with every torque gain of GAINS, roll and pitch damping of DAMPINGS "
                             "and yaw damping of YAW_DAMPINGS, the moment held or forecast: per flight the best at "
                             "0.5 s, and the one setting whose worst ratio over the flights and horizons is least")
    args = parser.parse_args(argv)
    vehicle = jana_vehicle()
    doc: dict[str, dict] = {}
    tried: dict[tuple, dict[str, list[float]]] = {}
    for label, (name, kwargs) in FLIGHTS.items():
        truth = simulate_flight(make_scenario(name, 20.0, seed=2, **kwargs), vehicle, seed=2,
                                controller="firmware-pid").truth
        doc[label] = bound_ratios(truth, vehicle)
        if args.scaled:
            for gain in GAINS:
                for damping in DAMPINGS:
                    for yaw in YAW_DAMPINGS:
                        ratios = bound_ratios(truth, vehicle, gain, (damping, damping, yaw), SCALED_CASES)
                        for case in SCALED_CASES:
                            tried.setdefault((gain, damping, yaw, case), {})[label] = ratios[case]
    scaled = _scaled(tried) if tried else {}
    if args.json:
        print(json.dumps({"horizons_s": list(HORIZONS_S), "flights": doc, **({"scaled": scaled} if scaled else {})}))
        return 0
    print("exact rigid body, true rotor torques, outside moment taken as below: mean error norm / constant "
          f"predictor's at {', '.join(f'{h:g}' for h in HORIZONS_S)} s")
    for label, rows in doc.items():
        print(f"\n{label}: constant predictor {', '.join(f'{x:.4f}' for x in rows['constant'])} rad/s")
        for case in CASES:
            print(f"  {case:<24}" + "".join(f"{x:>9.3f}" for x in rows[case]))
    if scaled:
        print("\nscaled rollouts (--scaled): per flight the best at 0.5 s, then the best setting for all three")
        for label, best in scaled["per_flight"].items():
            print(f"  {label:<26}" + "".join(f"{x:>9.3f}" for x in best["ratio_to_constant"]) + f"   {_setting(best)}")
        for common in scaled["common"].values():
            print(f"  one setting: {_setting(common)}")
            for label, ratios in common["ratio_to_constant"].items():
                print(f"    {label:<24}" + "".join(f"{x:>9.3f}" for x in ratios))
    return 0


def _scaled(tried: dict[tuple, dict[str, list[float]]]) -> dict[str, dict]:
    """Per flight the setting best at 0.5 s, and per way of taking the moment the setting whose worst ratio over
    every flight and horizon is least."""
    def setting(key: tuple) -> dict:
        gain, damping, yaw, case = key
        return {"gain": gain, "damping_per_s": [damping, damping, yaw], "moment": case}

    per_flight = {}
    for label in FLIGHTS:
        key = min(tried, key=lambda k: tried[k][label][-1])
        per_flight[label] = {"ratio_to_constant": tried[key][label], **setting(key)}
    common = {}
    for case in SCALED_CASES:
        key = min((k for k in tried if k[3] == case), key=lambda k: max(max(r) for r in tried[k].values()))
        common[case] = {"ratio_to_constant": tried[key], **setting(key)}
    return {"per_flight": per_flight, "common": common}


def _setting(row: dict) -> str:
    return (f"gain x{row['gain']:g}, damping {', '.join(f'{d:g}' for d in row['damping_per_s'])} 1/s, "
            f"moment {row['moment']}")


if __name__ == "__main__":
    sys.exit(main())
