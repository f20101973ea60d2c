"""Work done per flight log, in a worker process: ingest, export, and the vehicle identification of the log.

One worker per log (on the local cores); each returns only small, picklable
results (the per-row torques are dropped), and its peak memory, so that
``quadid run`` over a folder of logs can pool them afterwards and document the
memory a log costs.
"""

from __future__ import annotations

import resource
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from ident.errors import IdentError
from ident.logs.flightlog import FlightLog
from ident.logs.readers import read_log
from ident.rotor.estimate import Estimate
from ident.rotor.flight import FlightRotorFit
from ident.rotor.map import RotorMap
from ident.vehicle.description import VehicleDescription
from ident.vehicle.identify import FlightIdentification, identify_flight
from ident.vehicle.quadrotor import QuadrotorParams


@dataclass(frozen=True)
class LogWork:
    """What one log gave.

    Attributes
    ----------
    path
        The log file.
    summary
        ``FlightLog.summary()`` (the ``quadid ingest --json`` entry).
    parquet
        Name of the folder of its canonical Parquet export.
    identification
        The log's vehicle identification (data quality, rotors, inertias), or
        ``None`` when the log does not support one.
    identification_error
        Why not, when it does not.
    peak_rss_mb
        Peak resident memory of the worker process [MB] (includes the
        interpreter and libraries, about 150 MB).
    """

    path: str
    summary: dict[str, Any]
    parquet: str
    identification: FlightIdentification | None
    identification_error: str | None
    peak_rss_mb: float

    @property
    def flight_fit(self) -> FlightRotorFit | None:
        """The accelerometer (thrust-equation) fit of the log, or ``None``."""
        return None if self.identification is None else self.identification.flight_fit

    def to_dict(self) -> dict[str, Any]:
        """The log's entry of ``run.json``."""
        ident = self.identification
        fit = self.flight_fit
        return {"path": self.path, "parquet": self.parquet, "summary": self.summary,
                "flight_fit": None if fit is None else fit.to_dict(),
                "flight_fit_error": None if fit is not None else
                (self.identification_error or "; ".join(n for n in ident.not_identified if "thrust-equation" in n)
                 or "no thrust-equation fit"),
                "vehicle": None if ident is None else ident.to_dict(),
                "peak_rss_mb": self.peak_rss_mb}


def process_log(path: str, folder: str, base: RotorMap, description: VehicleDescription, nominal: QuadrotorParams,
                stand_thrust_coefficient: Estimate | None) -> LogWork:
    """Read one log, export it to Parquet into ``folder``, identify the vehicle on it.

    Raises
    ------
    IdentError
        When the log cannot be read at all (a damaged but recoverable log is
        read, with its issues listed).
    """
    log = read_log(path)
    log.to_parquet(folder)
    return identify_log(log, str(path), Path(folder).name, base, description, nominal, stand_thrust_coefficient)


def identify_log(log: FlightLog, path: str, parquet: str, base: RotorMap, description: VehicleDescription,
                 nominal: QuadrotorParams, stand_thrust_coefficient: Estimate | None) -> LogWork:
    """The vehicle identification of a log already read (from its file, or from its Parquet export)."""
    ident, error = None, None
    try:
        ident = replace(identify_flight(log, description, base, nominal,
                                        stand_thrust_coefficient=stand_thrust_coefficient), torques=None)
    except IdentError as exc:
        error = str(exc)
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0   # Linux: kB
    return LogWork(path, log.summary(), parquet, ident, error, peak)
