"""Reader for ArduPilot DataFlash binary logs (``.bin``), through ``pymavlink``.

A DataFlash log is a sequence of records ``0xA3 0x95 <type> <body>`` whose
layouts are declared in-band by FMT records (type 0x80). Records are read
with :class:`pymavlink.DFReader.DFReader_binary` and its ``recv_match`` loop,
which returns ``None`` at the end of the file and skips bytes that are no
record; the reader itself tracks record boundaries, so bytes skipped and a
record cut short at the end are listed in the issues with their offsets.

Each message type becomes a stream (``IMU``, ``RCOU``, ``BAT``, ...); types
with an instance field declared by FMTU (``IMU`` with ``I``) get one stream per
instance, ``IMU[0]``, ``IMU[1]``. Times are ``TimeUS`` (or ``TimeMS`` in old
logs) as int64 ns; records without a time field (FMT, UNIT, ...) take the time
of the last timed record before them. Field multipliers of the format
characters (``c``, ``C``, ``e``, ``E``, ``L``) are applied as ``pymavlink``
does; text fields are kept as strings. Canonical signals come from
:data:`ident.logs.readers.mavlink_presets.DATAFLASH_SIGNALS` (FRD and SI already;
attitude degrees to radians) and an optional user ``mapping``.

A FMT record with a format character ``pymavlink`` does not know (a damaged
byte) makes ``pymavlink`` refuse the whole file; this reader keeps the rest:
the records of that type are skipped whole (their length is still known) and
listed as ``bad_format``.

``pymavlink`` prints diagnostics on damaged logs, from Python and from its
compiled indexer (straight to the process's file descriptors); both are
silenced while it reads, never shown (the issues say what was skipped).
"""

from __future__ import annotations

import contextlib
import io
import os
import struct
import sys
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from pymavlink import DFReader

from ident.errors import LogFormatError
from ident.logs.flightlog import FlightLog, LogIssue, LogMeta, Stream, make_stream, unique_name
from ident.modelio import file_sha256
from ident.logs.schema import SignalSpec
from ident.logs.readers.mavlink_presets import DATAFLASH_SIGNALS
from ident.logs.readers.timing import monotonic_mask
from ident.logs.readers.usermap import signals_for, user_mapping

HEAD = b"\xa3\x95"
#: numpy dtypes of the DataFlash format characters (after pymavlink's unpacking).
_DTYPES: dict[str, str] = {
    "b": "i1", "B": "u1", "h": "i2", "H": "u2", "i": "i4", "I": "u4", "q": "i8", "Q": "u8",
    "f": "f4", "d": "f8", "g": "f4", "M": "i1",
    "c": "f8", "C": "f8", "e": "f8", "E": "f8", "L": "f8",
}
_TEXT = set("nNZ")
_TIME_FIELDS = (("TimeUS", 1_000), ("TimeMS", 1_000_000))
_INT64_MAX = (1 << 63) - 1


@dataclass
class _Gathered:
    """Records of one stream: the format they were written with and their values."""

    fmt: Any
    t_ns: list[int] = field(default_factory=list)
    rows: list[list[Any]] = field(default_factory=list)
    offsets: list[int] = field(default_factory=list)


def head_problem(head: bytes, path: object = None) -> tuple[str, int] | None:
    """Why ``head`` cannot start a DataFlash log (``(reason, offset)``), or ``None``."""
    if not head:
        return "empty file", 0
    if not head.startswith(HEAD):
        return f"not a DataFlash log: starts with {head[:2].hex()}, expected a395", 0
    return None


class _TolerantFormat(DFReader.DFFormat):
    """A DataFlash layout that survives a damaged FMT record: its records are then skipped whole.

    A FMT record is damaged when a format character is unknown to
    ``pymavlink`` or its declared record length is not the header plus its
    fields (a length below the header would even send ``pymavlink``'s reader
    backwards, for ever). ``bad`` says what was wrong (``None`` for a good
    layout); a bad layout unpacks each record's body as one opaque field of
    the declared length (at least one byte, so that reading moves on).
    """

    def __init__(self, type: int, name: Any, flen: int, format: Any, columns: Any, oldfmt: Any = None) -> None:
        self.bad: str | None = None
        try:
            super().__init__(type, name, flen, format, columns, oldfmt=oldfmt)
            fields = struct.calcsize(self.msg_struct)
            if int(flen) != 3 + fields:
                raise ValueError(f"declared length {flen}, its fields take 3 + {fields} bytes")
        except Exception as exc:  # noqa: BLE001 - pymavlink raises bare Exception on unknown characters
            super().__init__(type, name, flen, "", "", oldfmt=None)
            self.bad = str(exc)
            self.len = max(int(flen), 4)
            self.msg_struct = f"<{self.len - 3}s"
            self.msg_fmts, self.msg_types, self.msg_mults = ["Z"], [bytes], [None]
            self.columns, self.colhash = ["_body"], {"_body": 0}


@contextlib.contextmanager
def _tolerant_formats() -> Iterator[None]:
    """Let ``pymavlink`` build :class:`_TolerantFormat` layouts while the block runs."""
    saved = DFReader.DFFormat
    DFReader.DFFormat = _TolerantFormat
    try:
        yield
    finally:
        DFReader.DFFormat = saved


@contextlib.contextmanager
def _silenced() -> Iterator[None]:
    """Discard what is printed meanwhile, by Python code and by C code (fds 1 and 2)."""
    for stream in (sys.stdout, sys.stderr):
        stream.flush()
    saved = [os.dup(1), os.dup(2)]
    try:
        with open(os.devnull, "wb") as null:
            os.dup2(null.fileno(), 1)
            os.dup2(null.fileno(), 2)
        with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
            yield
    finally:
        os.dup2(saved[0], 1)
        os.dup2(saved[1], 2)
        for fd in saved:
            os.close(fd)


def _column(fmt: Any, index: int, rows: list[list[Any]]) -> dict[str, np.ndarray]:
    """One field of all records as arrays (a ``a`` field gives 32 int16 columns)."""
    char, name = fmt.msg_fmts[index], fmt.columns[index]
    values = [r[index] for r in rows]
    if char in _TEXT:
        return {name: np.array([DFReader.null_term(v) for v in values], dtype=object)}
    if char == "a":
        cells = np.frombuffer(b"".join(values), dtype="<i2").reshape(len(values), 32)
        return {f"{name}.{i}": cells[:, i] for i in range(32)}
    arr = np.asarray(values, dtype=_DTYPES[char])
    mult = fmt.msg_mults[index]
    if mult is not None:
        arr = arr / (1.0 / mult) if 0.0 < mult < 1.0 else arr * mult
    return {name: arr}


def _stream_name(fmt: Any, elements: list[Any]) -> str:
    if fmt.instance_field is None:
        return fmt.name
    return f"{fmt.name}[{elements[fmt.colhash[fmt.instance_field]]}]"


def _scan(reader: Any) -> tuple[dict[str, _Gathered], list[LogIssue], int]:
    """Read every record; returns the streams, issues and the end of the last record."""
    streams: dict[str, _Gathered] = {}
    issues: list[LogIssue] = []
    gaps: list[tuple[int, int]] = []
    prev_end, last_t = 0, -1
    changed: dict[str, int] = {}
    bad_format: dict[str, tuple[int, int, str]] = {}
    bad_time, bad_time_at = 0, None
    while True:
        try:
            msg = reader.recv_match()
        except Exception as exc:  # noqa: BLE001 - pymavlink raises bare Exception on damaged formats
            issues.append(LogIssue(
                "dropped_bytes",
                f"unreadable record after offset {prev_end} ({type(exc).__name__}: {exc}); "
                "the rest of the file was dropped",
                prev_end,
            ))
            break
        if msg is None:
            break
        fmt, elements = msg.fmt, msg._elements
        end = int(reader.offset)
        start = end - int(fmt.len)
        if start > prev_end:
            gaps.append((prev_end, start - prev_end))
        prev_end = end
        if getattr(fmt, "bad", None) is not None:
            count, first, why = bad_format.get(fmt.name, (0, start, fmt.bad))
            bad_format[fmt.name] = (count + 1, first, why)
            continue
        t_ns = None
        for name, scale in _TIME_FIELDS:
            if name in fmt.colhash:
                t_ns = int(elements[fmt.colhash[name]]) * scale
                break
        if t_ns is None:
            t_ns = last_t
        elif t_ns > _INT64_MAX:  # a damaged time field
            bad_time += 1
            bad_time_at = start if bad_time_at is None else bad_time_at
            continue
        else:
            last_t = t_ns
        name = _stream_name(fmt, elements)
        gathered = streams.get(name)
        if gathered is None:
            gathered = streams[name] = _Gathered(fmt)
        elif gathered.fmt is not fmt and (gathered.fmt.columns != fmt.columns or gathered.fmt.format != fmt.format):
            changed[name] = changed.get(name, 0) + 1
            continue
        gathered.t_ns.append(t_ns)
        gathered.rows.append(list(elements))
        gathered.offsets.append(start)
    # records before the first timed one take its time (0 in a log without times)
    first_t = min((t for g in streams.values() for t in g.t_ns if t >= 0), default=0)
    for g in streams.values():
        g.t_ns = [first_t if t < 0 else t for t in g.t_ns]
    if gaps:
        total = sum(n for _, n in gaps)
        issues.append(LogIssue(
            "dropped_bytes",
            f"{total} bytes in {len(gaps)} place(s) are no valid record (first: {gaps[0][1]} bytes at "
            f"offset {gaps[0][0]}); skipped to the next record",
            gaps[0][0],
        ))
    if bad_time:
        issues.append(LogIssue(
            "bad_time",
            f"{bad_time} record(s) with a time beyond the int64-ns range were dropped (first at offset "
            f"{bad_time_at})",
            bad_time_at,
        ))
    for name, count in changed.items():
        issues.append(LogIssue(
            "format_changed",
            f"stream {name!r}: {count} record(s) written with a redefined layout were dropped",
        ))
    for name, (count, first, why) in bad_format.items():
        issues.append(LogIssue(
            "bad_format",
            f"message type {name!r} has a damaged FMT record ({why}); its {count} record(s) were skipped "
            f"(first at offset {first})",
            first,
        ))
    return streams, issues, prev_end


def _tail_issue(path: str, size: int, end: int, formats: Mapping[int, Any]) -> LogIssue | None:
    left = size - end
    if left <= 0:
        return None
    with open(path, "rb") as fh:
        fh.seek(end)
        head = fh.read(3)
    if head[:2] == HEAD and len(head) == 3 and head[2] in formats:
        fmt = formats[head[2]]
        return LogIssue(
            "truncated",
            f"the file ends {left} bytes into a record of type {fmt.name} ({fmt.len} bytes) at offset {end}; "
            "it was dropped",
            end,
        )
    return LogIssue("trailing_bytes", f"{left} bytes after the last complete record are no record", end)


def _build(name: str, gathered: _Gathered, signals: Mapping[str, SignalSpec],
           issues: list[LogIssue]) -> Stream:
    fmt = gathered.fmt
    t_ns = np.asarray(gathered.t_ns, dtype=np.int64)
    keep = monotonic_mask(t_ns)
    rows = gathered.rows
    if not keep.all():
        issues.append(LogIssue(
            "non_monotonic",
            f"stream {name!r}: {int((~keep).sum())} record(s) with a timestamp out of order were dropped",
            gathered.offsets[int(np.argmin(keep))],
        ))
        rows = [r for r, k in zip(rows, keep) if k]
        t_ns = t_ns[keep]
    raw: dict[str, np.ndarray] = {}
    time_fields = {n for n, _ in _TIME_FIELDS}
    for i, column in enumerate(fmt.columns):
        if column not in time_fields and i < len(fmt.msg_fmts):
            for field_name, values in _column(fmt, i, rows).items():
                raw[unique_name(field_name, raw)] = values      # a FMT may name two fields alike
    return make_stream(name, t_ns, raw, signals)


def read(
    path: str | Path,
    *,
    sha256: str | None = None,
    mapping: Mapping[str, SignalSpec] | Sequence[str] | None = None,
) -> FlightLog:
    """Read an ArduPilot DataFlash binary log.

    Parameters
    ----------
    path
        The ``.bin`` file.
    sha256
        The file's sha256, if the caller already computed it.
    mapping
        User map to canonical signals (``{"<TYPE>.<field>": SignalSpec}``
        or ``canonical=<TYPE>.<field>[*scale]`` entries), winning over
        :data:`~ident.logs.readers.mavlink_presets.DATAFLASH_SIGNALS`.

    Returns
    -------
    FlightLog
        One stream per message type (and instance); format ``dataflash``.

    Raises
    ------
    LogFormatError
        When the file is empty, does not start like a DataFlash log, or
        ``pymavlink`` cannot open it.
    """
    path = str(path)
    size = Path(path).stat().st_size
    with open(path, "rb") as fh:
        problem = head_problem(fh.read(len(HEAD)))
    if problem is not None:
        raise LogFormatError(path, *problem)
    user = user_mapping(mapping)
    with _silenced(), _tolerant_formats():
        try:
            reader = DFReader.DFReader_binary(path, zero_time_base=False)
        except Exception as exc:  # noqa: BLE001 - pymavlink raises bare Exception on damaged formats
            raise LogFormatError(path, f"pymavlink cannot open it as DataFlash ({type(exc).__name__}: {exc})",
                                 0) from None
        try:
            gathered, issues, end = _scan(reader)
            formats = dict(reader.formats)
        finally:
            reader.close()
    tail = _tail_issue(path, size, end, formats)
    if tail is not None:
        issues.append(tail)
    streams: dict[str, Stream] = {}
    for name, g in gathered.items():
        signals = signals_for((name, g.fmt.name), DATAFLASH_SIGNALS.get(g.fmt.name, {}), user)
        streams[name] = _build(name, g, signals, issues)
    if sha256 is None:
        sha256 = file_sha256(path)
    return FlightLog(streams, LogMeta(path, "dataflash", sha256, tuple(issues)))
