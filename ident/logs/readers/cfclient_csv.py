"""Reader for cfclient CSV logs: ``Timestamp,<group.name>,...``.

The timestamp is the firmware's 24-bit millisecond tick, which wraps after
2**24 ms (about 4.66 h). The reader unwraps it (adding 2**24 wherever the tick
steps back by more than half its range) and lists every wrap as an issue.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ident.errors import LogFormatError
from ident.modelio import file_sha256
from ident.logs.flightlog import FlightLog, LogIssue, LogMeta, make_stream
from ident.logs.schema import CRAZYFLIE_SIGNALS
from ident.logs.writers.cfclient_csv import TICK_MODULUS
from ident.logs.readers.csvtable import head_problem as csv_head_problem
from ident.logs.readers.csvtable import read_csv_table
from ident.logs.readers.timing import drop_out_of_order

TIME_COLUMN = "Timestamp"


def head_problem(head: bytes, path: object = None) -> tuple[str, int] | None:
    """Why ``head`` cannot start a cfclient log: it is no text."""
    return csv_head_problem(head, path)


def read(path: str | Path, *, sha256: str | None = None) -> FlightLog:
    """Read a cfclient CSV log into one stream named after the file.

    Returns
    -------
    FlightLog
        One stream (the file's stem, as cfclient names its log configurations)
        on the unwrapped clock in ns, values converted by
        :data:`ident.logs.schema.CRAZYFLIE_SIGNALS`.
    """
    path = str(path)
    table = read_csv_table(path)
    frame = table.frame
    if TIME_COLUMN not in frame.columns:
        raise LogFormatError(path, f"no {TIME_COLUMN!r} column: not a cfclient log", 1)
    issues = list(table.issues)
    ticks = frame[TIME_COLUMN].to_numpy()
    bad_tick = ~np.isfinite(ticks.astype(float)) | (ticks < 0) | (ticks >= TICK_MODULUS)
    if bad_tick.any():
        lines = table.line_numbers[bad_tick]
        issues.append(LogIssue("bad_row", f"{int(bad_tick.sum())} row(s) dropped: timestamp is no "
                                          f"24-bit tick (first at line {lines[0]})", int(lines[0])))
        frame, ticks = frame[~bad_tick], ticks[~bad_tick]
        line_numbers = table.line_numbers[~bad_tick]
    else:
        line_numbers = table.line_numbers
    ticks = ticks.astype(np.int64)
    steps = np.diff(ticks)
    wraps = np.flatnonzero(steps < -TICK_MODULUS // 2)
    for w in wraps:
        issues.append(LogIssue("clock_wrap", f"24-bit ms timestamp wrapped after line {line_numbers[w]}; "
                                             "unwrapped", int(line_numbers[w + 1])))
    unwrapped = ticks + TICK_MODULUS * np.concatenate([[0], np.cumsum(steps < -TICK_MODULUS // 2)])
    keep, issue = drop_out_of_order(unwrapped, line_numbers)
    if issue is not None:
        issues.append(issue)
        frame, unwrapped = frame[keep], unwrapped[keep]
    raw = {name: frame[name].to_numpy() for name in frame.columns if name != TIME_COLUMN}
    stream = make_stream(Path(path).stem, unwrapped * 1_000_000, raw, CRAZYFLIE_SIGNALS)
    if sha256 is None:
        sha256 = file_sha256(path)
    return FlightLog({stream.name: stream}, LogMeta(path, "cfclient-csv", sha256, tuple(issues)))
