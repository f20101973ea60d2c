"""Work done per flight log, in a worker process: ingest, export, and the in-flight rotor fit.

One worker per log (on the local cores); each returns only small, picklable
results, and its peak memory, so that ``quadid run`` over a folder of logs can
pool them afterwards and document the memory a log costs.
"""

from __future__ import annotations

import resource
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ident.errors import IdentError
from ident.logs.readers import read_log
from ident.rotor.map import RotorMap
from ident.rotor.flight import FlightRotorFit, fit_rotor_flight

#: Highest rate [Hz] at which a log is resampled for the in-flight fit.
FLIGHT_FIT_MAX_HZ = 500.0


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
    flight_fit
        The in-flight rotor fit, or ``None`` when the log does not support one.
    flight_fit_error
        Why not, when it does not.
    peak_rss_mb
        Peak resident memory of the worker process [MB] (includes the
        interpreter and libraries, about 150 MB).
    """

    path: str
    summary: dict[str, Any]
    parquet: str
    flight_fit: FlightRotorFit | None
    flight_fit_error: str | None
    peak_rss_mb: float


def process_log(path: str, folder: str, base: RotorMap, mass: float, arm: float, config: str) -> LogWork:
    """Read one log, export it to Parquet into ``folder``, fit the rotors in flight.

    Raises
    ------
    IdentError
        When the log cannot be read at all (a damaged but recoverable log is
        read, with its issues listed).
    """
    log = read_log(path)
    log.to_parquet(folder)
    rate = min(FLIGHT_FIT_MAX_HZ, max((s.rate_hz for s in log.streams.values()), default=0.0))
    fit, error = None, None
    try:
        if not rate > 0:
            raise IdentError("no stream has two records or more: nothing to fit")
        fit = fit_rotor_flight(log.to_frame(rate), base, rate_hz=rate, mass=mass, arm=arm, config=config)
    except IdentError as exc:
        error = str(exc)
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0   # Linux: kB
    return LogWork(str(path), log.summary(), Path(folder).name, fit, error, peak)
