"""The vehicle that actually flew, identified on every real log: inertias, thrust, motor dynamics, data quality.

Run ``python -m benchmarks.vehicle_real [--data DIR] [--json]`` from the repository root. One row per real
log in ``DIR/flights/usd/`` and ``DIR/flights/nanobench/`` (``DIR`` defaults to ``../shared/data``),
identified as ``quadid run`` does it (:func:`ident.vehicle.identify.identify_flight`) with the vehicle
description of its vehicle (``models/vehicle-cf21-jana.json``: 34.7 g brushed; ``models/vehicle-cf21-brushless-
eckart.json``: 37 g brushless; NanoBench: none, so the nominal 29 g) and the firmware's published rotor map;
the thrust coefficient is compared with the Bitcraze 2021 thrust stand's.

Printed per log: mass used; ``J / nominal`` (Crazyflie 2.1, Foerster: 16.57, 16.66, 29.26 e-6 kg m^2) with
95 % intervals, or ``n/i`` (not identified, the reason listed below); the band, its coherence; the in-band
torque RMS (excitation); the baseline, the all-frequency least-squares fit of the same torques; each motor's
lag and dead time; the thrust coefficient and its ratio to the stand's; per-motor thrust gains over the base
map; the data-quality findings; CPU time. Then the issue's checks on the jana logs.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from ident.errors import IdentError
from ident.logs.readers import read_log
from ident.modelio import load_model
from ident.rotor.estimate import pool
from ident.rotor.map import published_map
from ident.rotor.speed import stand_thrust_coefficient
from ident.rotor.stand import read_thrust_stand
from ident.vehicle.description import VehicleDescription, load_vehicle
from ident.vehicle.identify import FlightIdentification, identify_flight

REPO = Path(__file__).resolve().parents[1]
DATA = REPO.parent / "shared" / "data"
NOMINAL = REPO / "models" / "crazyflie21-nominal.json"
VEHICLES = {"jana": REPO / "models" / "vehicle-cf21-jana.json",
            "eckart": REPO / "models" / "vehicle-cf21-brushless-eckart.json"}
STAND = Path("thrust-stand") / "bitcraze2021-cf21-stock-prop.csv"


#: Logs flown with the stand's propellers (the stock brushed Crazyflie 2.1's), whose k_f is compared with it.
STAND_PROPELLERS = ("jana", "B3", "B6")


def _description(name: str, nominal: Any) -> VehicleDescription:
    for prefix, path in VEHICLES.items():
        if name.startswith(prefix):
            return load_vehicle(str(path))
    return VehicleDescription.from_nominal(nominal)


def _row(name: str, ident: FlightIdentification | None, error: str | None, J0: np.ndarray, seconds: float
         ) -> dict[str, Any]:
    if ident is None:
        return {"log": name, "error": error, "seconds": seconds}
    axes = ident.inertia.axes if ident.inertia is not None else ()
    old = ident.flight_fit
    return {
        "log": name, "path": ident.path, "mass_g": ident.mass * 1e3, "mass_source": ident.mass_source,
        "J_ratio": [None if a.J is None else [a.J.value / j, a.J.ci[0] / j, a.J.ci[1] / j] for a, j in zip(axes, J0)],
        "band_hz": [None if a.band is None else list(a.band.band_hz) for a in axes],
        "coherence": [None if a.band is None else a.band.coherence for a in axes],
        "r2": [None if a.band is None else a.band.r2 for a in axes],
        "excitation_nm": [a.excitation.get("torque_rms_nm") for a in axes],
        "all_frequency_ratio": [None if a.all_frequency is None else a.all_frequency / j for a, j in zip(axes, J0)],
        "old_fit_ratio": None if old is None else [ident.mass / e.value / j for e, j in zip(old.m_over_J, J0)],
        "lags_ms": [[lag.motor, lag.time_constant.value * 1e3, lag.dead_time * 1e3, lag.source]
                    for lag in ident.lags],
        "k_f": None if ident.thrust_coefficient is None else ident.thrust_coefficient.value,
        "k_f_to_stand": None if ident.thrust_coefficient is None or ident.stand_thrust_coefficient is None
        else ident.thrust_coefficient.value / ident.stand_thrust_coefficient.value,
        "gains": [None if g is None else g.value for g in ident.gains],
        "findings": [f"{f.kind}({f.channel})" if f.channel else f.kind for f in ident.quality.findings],
        "bad_channels": sorted(ident.quality.bad_channels),
        "not_identified": list(ident.not_identified),
        "seconds": seconds,
    }


def _f(x: float | None, fmt: str = "{:.2f}") -> str:
    return "-" if x is None else fmt.format(x)


def _ratio(r: list[float] | None) -> str:
    return "n/i" if r is None else f"{r[0]:.2f} [{r[1]:.2f},{r[2]:.2f}]"


def _print(rows: list[dict[str, Any]]) -> None:
    w = max(len(r["log"]) for r in rows) + 1
    print(f"{'log':<{w}}{'mass g':>7}  {'Jx/J0 [95%]':<18}{'Jy/J0 [95%]':<18}{'Jz/J0 [95%]':<18}"
          f"{'bands Hz x; y; z':<27}{'coherence':<17}{'exc. 1e-5 N m':<17}{'all-freq Jx,Jy':<16}{'old fit Jx,Jy':<15}"
          f"{'cpu s':>6}")
    for r in rows:
        if "error" in r:
            print(f"{r['log']:<{w}}  not identifiable: {r['error']}")
            continue
        bands = "; ".join("-" if b is None else f"{b[0]:.1f}-{b[1]:.1f}" for b in r["band_hz"])
        coh = ", ".join(_f(c) for c in r["coherence"])
        exc = ", ".join(_f(None if e is None else e * 1e5, "{:.1f}") for e in r["excitation_nm"])
        allf = ", ".join(_f(x, "{:.1f}") for x in r["all_frequency_ratio"][:2])
        old = ", ".join(_f(x, "{:.1f}") for x in (r["old_fit_ratio"] or [None, None]))
        J = (r["J_ratio"] + [None] * 3)[:3] if r["J_ratio"] else [None] * 3
        print(f"{r['log']:<{w}}{r['mass_g']:>7.1f}  {_ratio(J[0]):<18}{_ratio(J[1]):<18}{_ratio(J[2]):<18}"
              f"{bands:<27}{coh:<17}{exc:<17}{allf:<16}{old:<15}{r['seconds']:>6.1f}")
    print()
    print(f"{'log':<{w}}{'path':<12}{'motor lag ms (+dead)':<34}{'k_f 1e-8':>9}{'/stand':>7}  "
          f"{'gains M1..M4':<28}findings")
    for r in rows:
        if "error" in r:
            continue
        lags = ", ".join(f"M{m} {T:.0f}+{d:.0f}" for m, T, d, _ in r["lags_ms"]) or "-"
        gains = ", ".join(_f(g, "{:.3f}") for g in r["gains"])
        print(f"{r['log']:<{w}}{r['path']:<12}{lags:<34}{_f(None if r['k_f'] is None else r['k_f'] * 1e8, '{:.3f}'):>9}"
              f"{_f(r['k_f_to_stand'], '{:.3f}'):>7}  {gains:<28}{', '.join(r['findings']) or 'none'}")
    print()
    print("not identified, and why:")
    for r in rows:
        for note in r.get("not_identified", []):
            print(f"  {r['log']}: {note}")


def _checks(rows: list[dict[str, Any]], idents: dict[str, FlightIdentification]) -> list[str]:
    """The issue's "Done when" checks on the jana logs, one line each."""
    jana = [r for r in rows if r["log"].startswith("jana") and "error" not in r]
    out = []
    for k, axis in enumerate("xy"):
        values = [r["J_ratio"][k] for r in jana]
        inside = all(v is not None and 0.8 <= v[0] <= 1.5 for v in values)
        est = [idents[r["log"]].inertia.axes[k].J for r in jana if r["J_ratio"][k] is not None]
        pooled = pool(est).value / (16.57e-6 if axis == "x" else 16.66e-6) if est else float("nan")
        spread = max(abs(v[0] / pooled - 1) for v in values if v is not None) if est else float("nan")
        out.append(f"J{axis}/nominal on every jana log in 0.8-1.5: {'yes' if inside else 'NO'} "
                   f"({', '.join(_ratio(v) for v in values)}); pooled {pooled:.2f}, largest deviation from it "
                   f"{100 * spread:.0f} % ({'within' if spread <= 0.2 else 'NOT within'} 20 %)")
    z = [r["J_ratio"][2] for r in jana]
    ok = all(v is None or 0.5 <= v[0] <= 2.0 for v in z)
    out.append(f"Jz within 0.5-2x or not identified on every jana log: {'yes' if ok else 'NO'} "
               f"({', '.join(_ratio(v) for v in z)})")
    lags = {r["log"]: [T for _, T, _, _ in r["lags_ms"]] for r in jana}
    out.append("motor lags determined by the rotor speeds, jana logs, in 60-100 ms: "
               + "; ".join(f"{k} " + ", ".join(f"{T:.0f}{'' if 60 <= T <= 100 else ' (OUT)'}" for T in v)
                           + (f" (mean {np.mean(v):.0f}{'' if 60 <= np.mean(v) <= 100 else ', OUT'})" if v else "none")
                           for k, v in lags.items()))
    spread = {r["log"]: max(abs(g / np.mean([x for x in r["gains"] if x is not None]) - 1)
                            for g in r["gains"] if g is not None) for r in jana}
    out.append("per-motor thrust gains from rotor speeds within 10 % of their mean: "
               + ", ".join(f"{k} +-{100 * v:.1f} %{'' if v <= 0.1 else ' (OUT)'}" for k, v in spread.items()))
    for r in jana:
        if r["bad_channels"]:
            ident = idents[r["log"]]
            found = [f.message for f in ident.quality.findings if f.channel in ident.quality.bad_channels]
            unused = [m.motor for m in ident.speed_models if not m.measured]
            out.append(f"{r['log']}: found {'; '.join(found)}; motors on the PWM path: {unused}; "
                       f"gain of motor 1 {'not identified' if r['gains'][0] is None else 'IDENTIFIED'}")
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", default=str(DATA), help="the shared data folder [../shared/data]")
    parser.add_argument("--json", action="store_true", help="print the rows as JSON")
    args = parser.parse_args(argv)
    data = Path(args.data)
    logs = sorted((data / "flights" / "usd").glob("*")) + sorted((data / "flights" / "nanobench").glob("*.csv"))
    if not logs:
        print(f"no real logs under {data}", file=sys.stderr)
        return 1
    nominal = load_model(NOMINAL)
    base = published_map("firmware_cf21_legacy")
    stand = stand_thrust_coefficient(read_thrust_stand(data / STAND)) if (data / STAND).is_file() else None
    rows, idents = [], {}
    for path in logs:
        start = time.process_time()
        ident, error = None, None
        try:
            ident = identify_flight(read_log(path), _description(path.name, nominal), base, nominal,
                                    stand_thrust_coefficient=stand if path.name.startswith(STAND_PROPELLERS)
                                    else None)
            idents[path.name] = ident
        except IdentError as exc:
            error = str(exc)
        rows.append(_row(path.name, ident, error, nominal.J, time.process_time() - start))
    if args.json:
        print(json.dumps({"rows": rows, "checks": _checks(rows, idents)}, indent=1, default=str))
        return 0
    _print(rows)
    print()
    print("checks (issue 11, 'Done when'):")
    for line in _checks(rows, idents):
        print("  " + line)
    return 0


if __name__ == "__main__":
    sys.exit(main())
