"""The canonical flight log: named streams of columns on int64-nanosecond clocks.

Every reader returns a :class:`FlightLog`. A log holds one :class:`Stream` per
event type, message type or table of the file (named as in the file, e.g.
``fixedFrequency``), each with its own time column ``t_ns`` (nanoseconds on the
log's own clock) and columns in canonical SI units (see :mod:`ident.logs.schema`),
plus :class:`LogMeta`: where the log came from, its format, the file's sha256,
and the issues found while reading it (dropped records, CRC mismatch, clock
wraps, ...). Readers never print: damage they recover from is listed there.
"""

from __future__ import annotations

import json
import re
from collections.abc import Collection, Iterable, Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from types import MappingProxyType
from typing import Any

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq

from ident.errors import FitError, IdentError, LogFormatError, StrictModeError, one_line
from ident.logs.schema import CANONICAL_UNITS, SignalSpec
from ident.modelio import read_json


@dataclass(frozen=True)
class Column:
    """One column of a stream.

    Attributes
    ----------
    name
        Canonical name (or the file's name where no canonical one applies).
    unit
        SI unit of the stored values (``""`` when unknown).
    raw
        The variable's name in the file.
    """

    name: str
    unit: str
    raw: str


@dataclass(frozen=True)
class LogIssue:
    """Something found wrong while reading a log, and recovered from.

    Attributes
    ----------
    kind
        Short tag: ``truncated``, ``crc_mismatch``, ``dropped_records``,
        ``clock_wrap``, ``unknown_event``, ``non_monotonic``, ``bad_row``, ...
    message
        One human-readable sentence with the counts, on one line (quoted
        file content is escaped, :func:`ident.errors.one_line`).
    offset
        Byte offset (binary formats) or row number (tables), or ``None``.
    """

    kind: str
    message: str
    offset: int | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "message", one_line(self.message))   # it may quote the file

    def to_dict(self) -> dict[str, Any]:
        """``{"kind", "message", "offset"}``."""
        return {"kind": self.kind, "message": self.message, "offset": self.offset}


@dataclass(frozen=True)
class LogMeta:
    """Provenance of a flight log."""

    source: str
    format: str
    sha256: str
    issues: tuple[LogIssue, ...] = ()


#: The time column of every stream's frame and Parquet export; no data column may take this name.
TIME_COLUMN = "t_ns"


def unique_name(name: str, taken: Collection[str]) -> str:
    """``name``, or ``name#2``, ``name#3``, ... whichever is first not in ``taken``."""
    if name not in taken:
        return name
    k = 2
    while f"{name}#{k}" in taken:
        k += 1
    return f"{name}#{k}"


def _frozen(array: np.ndarray) -> np.ndarray:
    out = np.asarray(array)
    if out.flags.writeable:
        out = out.copy()
        out.flags.writeable = False
    return out


@dataclass(frozen=True, eq=False)
class Stream:
    """One stream of a log: a time column and named columns of equal length.

    Attributes
    ----------
    name
        The stream's name in the file (event type, message type, topic, table).
    t_ns
        int64 nanoseconds on the log's own clock, shape (rows,).
    columns
        Column descriptions, in file order.
    values
        Column name -> array of shape (rows,), in the column's unit.
    """

    name: str
    t_ns: np.ndarray
    columns: tuple[Column, ...]
    values: Mapping[str, np.ndarray] = field(repr=False)

    def __post_init__(self) -> None:
        t_ns = _frozen(np.asarray(self.t_ns, dtype=np.int64))
        names = [c.name for c in self.columns]
        if len(set(names)) != len(names):
            raise ValueError(f"stream {self.name!r} has duplicate column names")
        if set(names) != set(self.values):
            raise ValueError(f"stream {self.name!r}: columns and values disagree")
        values = {}
        for name in names:
            arr = _frozen(np.asarray(self.values[name]))
            if arr.shape != t_ns.shape:
                raise ValueError(f"stream {self.name!r}, column {name!r}: {arr.shape} != {t_ns.shape}")
            values[name] = arr
        object.__setattr__(self, "t_ns", t_ns)
        object.__setattr__(self, "values", MappingProxyType(values))

    @property
    def rows(self) -> int:
        """Number of records."""
        return int(self.t_ns.shape[0])

    @property
    def duration_s(self) -> float:
        """Time from the first to the last record [s]."""
        return float(self.t_ns[-1] - self.t_ns[0]) * 1e-9 if self.rows > 1 else 0.0

    @property
    def rate_hz(self) -> float:
        """Mean sample rate [Hz]: (rows - 1) / duration, 0 for fewer than 2 rows."""
        return (self.rows - 1) / self.duration_s if self.duration_s > 0 else 0.0

    def __getitem__(self, name: str) -> np.ndarray:
        return self.values[name]

    def __contains__(self, name: object) -> bool:
        return name in self.values

    def column(self, name: str) -> Column:
        """The description of column ``name``."""
        for col in self.columns:
            if col.name == name:
                return col
        raise KeyError(name)

    def to_frame(self) -> pd.DataFrame:
        """The stream as a DataFrame with an int64 ``t_ns`` column first."""
        data: dict[str, np.ndarray] = {"t_ns": self.t_ns}
        data.update({c.name: self.values[c.name] for c in self.columns})
        return pd.DataFrame(data)

    def summary(self) -> dict[str, Any]:
        """``{"name", "rows", "rate_hz", "columns": [{"name", "unit", "raw"}]}``."""
        return {
            "name": self.name,
            "rows": self.rows,
            "rate_hz": round(self.rate_hz, 6),
            "columns": [{"name": c.name, "unit": c.unit, "raw": c.raw} for c in self.columns],
        }


@dataclass(frozen=True)
class ColumnPlan:
    """How :func:`make_stream` turns one raw variable into a column.

    Attributes
    ----------
    column
        The column's description.
    scale
        Factor to the column's unit, applied in float64 (the column is then
        float64); ``None`` when the values are kept as they are, in their dtype.
    """

    column: Column
    scale: float | None


def plan_columns(raw_dtypes: Mapping[str, np.dtype], signals: Mapping[str, SignalSpec]) -> tuple[ColumnPlan, ...]:
    """The columns :func:`make_stream` builds from raw variables of the given dtypes.

    Parameters
    ----------
    raw_dtypes
        File variable name -> dtype of its raw values, in file order.
    signals
        File variable name -> canonical signal, as for :func:`make_stream`.

    Returns
    -------
    tuple of ColumnPlan
        One per raw variable, in order.
    """
    plans: list[ColumnPlan] = []
    taken: set[str] = {TIME_COLUMN}
    for raw, dtype in raw_dtypes.items():
        spec = signals.get(raw)
        if spec is not None and spec.name not in taken:
            convert = spec.scale != 1.0 or not np.issubdtype(dtype, np.number)
            plan = ColumnPlan(Column(spec.name, spec.unit, raw), spec.scale if convert else None)
        else:
            key = f"raw.{raw}" if raw in CANONICAL_UNITS or raw == TIME_COLUMN else raw
            plan = ColumnPlan(Column(unique_name(key, taken), "", raw), None)
        taken.add(plan.column.name)
        plans.append(plan)
    return tuple(plans)


def make_stream(
    name: str,
    t_ns: np.ndarray,
    raw_columns: Mapping[str, np.ndarray],
    signals: Mapping[str, SignalSpec],
) -> Stream:
    """Build a stream from raw file columns, converting mapped ones to SI.

    Parameters
    ----------
    name
        Stream name.
    t_ns
        Time column, int64 nanoseconds.
    raw_columns
        File variable name -> raw values (in the file's units and frame).
    signals
        File variable name -> canonical signal (see :mod:`ident.logs.schema`).
        Unmapped variables keep their name and values, with unit ``""``
        (prefixed ``raw.`` if their name is a canonical one or ``t_ns``). A
        canonical name already taken in this stream falls back to the raw
        name; a name taken twice gets ``#2``, ``#3``, ... so every column
        has its own name (and keeps the file's in ``raw``).

    Returns
    -------
    Stream
    """
    arrays = {raw: np.asarray(array) for raw, array in raw_columns.items()}
    plans = plan_columns({raw: arr.dtype for raw, arr in arrays.items()}, signals)
    values: dict[str, np.ndarray] = {}
    for plan, (raw, array) in zip(plans, raw_columns.items()):
        arr = arrays[raw]
        if plan.scale is not None:
            arr = np.multiply(arr, plan.scale, dtype=np.float64)
        if arr is array or arr.base is not None:
            arr = np.array(arr)          # a private, contiguous copy
        arr.flags.writeable = False      # so Stream keeps it without copying again
        values[plan.column.name] = arr
    return Stream(name, t_ns, tuple(plan.column for plan in plans), values)


def _file_stem(stream_name: str) -> str:
    stem = re.sub(r"[^A-Za-z0-9_.-]+", "_", stream_name).strip("_.")
    return stem or "stream"


@dataclass(frozen=True, eq=False)
class FlightLog:
    """A flight log: streams by name plus provenance.

    Attributes
    ----------
    streams
        Stream name -> :class:`Stream`, in file order.
    meta
        Source, format, sha256 and the issues found while reading.
    """

    streams: Mapping[str, Stream]
    meta: LogMeta

    def __post_init__(self) -> None:
        object.__setattr__(self, "streams", MappingProxyType(dict(self.streams)))

    def stream(self, name: str) -> Stream:
        """The stream called ``name``."""
        try:
            return self.streams[name]
        except KeyError:
            raise IdentError(f"{self.meta.source}: no stream {name!r} (has {list(self.streams)})") from None

    @property
    def issues(self) -> tuple[LogIssue, ...]:
        """Issues found while reading."""
        return self.meta.issues

    @property
    def duration_s(self) -> float:
        """From the earliest to the latest record over all streams [s]."""
        firsts = [s.t_ns[0] for s in self.streams.values() if s.rows]
        lasts = [s.t_ns[-1] for s in self.streams.values() if s.rows]
        return float(max(lasts) - min(firsts)) * 1e-9 if firsts else 0.0

    def find(self, column: str) -> Stream:
        """The stream holding ``column``; the fastest one if several do."""
        holders = [s for s in self.streams.values() if column in s and s.rows]
        if not holders:
            raise IdentError(f"{self.meta.source}: no stream has a column {column!r}")
        return max(holders, key=lambda s: s.rate_hz)

    def has(self, column: str) -> bool:
        """Whether any non-empty stream holds ``column``."""
        return any(column in s and s.rows for s in self.streams.values())

    def with_issues(self, extra: Iterable[LogIssue]) -> FlightLog:
        """A copy with more issues appended to the metadata."""
        return FlightLog(self.streams, replace(self.meta, issues=self.meta.issues + tuple(extra)))

    def check_strict(self) -> None:
        """Raise :class:`StrictModeError` if reading recorded any issue."""
        if self.meta.issues:
            first = self.meta.issues[0]
            raise StrictModeError(
                f"{self.meta.source}: {len(self.meta.issues)} issue(s) while reading, "
                f"first: {first.kind}: {first.message}"
            )

    def to_frame(
        self,
        rate_hz: float,
        columns: Sequence[str] | None = None,
        streams: Sequence[str] | None = None,
    ) -> pd.DataFrame:
        """Columns of several streams on one clock, linearly interpolated.

        Parameters
        ----------
        rate_hz
            Sample rate of the common clock [Hz].
        columns
            Canonical column names to include; each is taken from the fastest
            stream holding it (see :meth:`find`). Default: every numeric
            column of ``streams``.
        streams
            With ``columns=None``: the streams to take all columns from
            (default all). Names present in several streams are prefixed
            ``"<stream>."``.

        Returns
        -------
        pandas.DataFrame
            Index ``t_ns`` (int64 ns on the log's clock) over the time span
            that all chosen streams cover, one float column per signal.

        Raises
        ------
        FitError
            If ``rate_hz`` is not a positive finite number.
        IdentError
            If a column is missing or the chosen streams do not overlap in time.
        """
        if not (rate_hz > 0 and np.isfinite(rate_hz)):    # e.g. the rate of a stream with one record
            raise FitError(f"{self.meta.source}: cannot put the log on a clock of {rate_hz} Hz (a rate needs "
                           "streams of two records or more)")
        picks: list[tuple[str, Stream, str]] = []
        if columns is not None:
            picks = [(name, self.find(name), name) for name in columns]
        else:
            chosen = [self.stream(n) for n in streams] if streams is not None else list(self.streams.values())
            counts: dict[str, int] = {}
            for s in chosen:
                for c in s.columns:
                    counts[c.name] = counts.get(c.name, 0) + 1
            for s in chosen:
                for c in s.columns:
                    if s.rows and np.issubdtype(s[c.name].dtype, np.number):
                        label = c.name if counts[c.name] == 1 else f"{s.name}.{c.name}"
                        picks.append((label, s, c.name))
        if not picks:
            raise IdentError(f"{self.meta.source}: nothing to put in a frame")
        start = max(int(s.t_ns[0]) for _, s, _ in picks)
        end = min(int(s.t_ns[-1]) for _, s, _ in picks)
        if end < start:
            raise IdentError(f"{self.meta.source}: the chosen streams do not overlap in time")
        step = 1e9 / rate_hz
        grid = start + np.round(np.arange(int(np.floor((end - start) / step)) + 1) * step).astype(np.int64)
        data = {}
        for label, s, name in picks:
            data[label] = np.interp(grid.astype(np.float64), s.t_ns.astype(np.float64), s[name].astype(np.float64))
        return pd.DataFrame(data, index=pd.Index(grid, name="t_ns"))

    def summary(self) -> dict[str, Any]:
        """The ``quadid ingest --json`` document of this log (one entry of ``files``)."""
        return {
            "path": self.meta.source,
            "format": self.meta.format,
            "sha256": self.meta.sha256,
            "duration_s": round(self.duration_s, 9),
            "streams": [s.summary() for s in self.streams.values()],
            "issues": [i.to_dict() for i in self.meta.issues],
        }

    def to_parquet(self, outdir: str | Path) -> Path:
        """Write ``<stream>.parquet`` per stream and ``meta.json`` into ``outdir``.

        Each Parquet file has the int64 column ``t_ns`` and one column per
        canonical name, with ``unit`` and ``raw`` kept as field metadata;
        ``meta.json`` holds :meth:`summary` plus the file name of each stream.
        """
        out = Path(outdir)
        out.mkdir(parents=True, exist_ok=True)
        doc = self.summary()
        used: set[str] = set()
        for entry, s in zip(doc["streams"], self.streams.values()):
            stem = _file_stem(s.name)
            while stem in used or stem == "meta":
                stem += "_"
            used.add(stem)
            fields = [pa.field("t_ns", pa.int64())]
            arrays = [pa.array(s.t_ns)]
            for c in s.columns:
                arr = pa.array(s[c.name])
                fields.append(pa.field(c.name, arr.type, metadata={"unit": c.unit, "raw": c.raw}))
                arrays.append(arr)
            table = pa.Table.from_arrays(arrays, schema=pa.schema(fields, metadata={"stream": s.name}))
            pq.write_table(table, out / f"{stem}.parquet")
            entry["file"] = f"{stem}.parquet"
        (out / "meta.json").write_text(json.dumps(doc, indent=2, allow_nan=False) + "\n")
        return out

    @classmethod
    def from_parquet(cls, outdir: str | Path) -> FlightLog:
        """Load a log written by :meth:`to_parquet`, losing nothing."""
        root = Path(outdir)
        try:
            doc = read_json(root / "meta.json", ValueError)
            streams = {}
            for entry in doc["streams"]:
                if Path(entry["file"]).name != entry["file"]:
                    raise ValueError(f"stream file {entry['file']!r} is not a file of the folder")
                table = pq.read_table(root / entry["file"])
                columns, values = [], {}
                for f in table.schema:
                    if f.name == "t_ns":
                        continue
                    md = {k.decode(): v.decode() for k, v in (f.metadata or {}).items()}
                    columns.append(Column(f.name, md.get("unit", ""), md.get("raw", f.name)))
                    values[f.name] = table.column(f.name).to_numpy()
                t_ns = table.column("t_ns").to_numpy()
                streams[entry["name"]] = Stream(entry["name"], t_ns, tuple(columns), values)
            issues = tuple(LogIssue(i["kind"], i["message"], i["offset"]) for i in doc["issues"])
            meta = LogMeta(doc["path"], doc["format"], doc["sha256"], issues)
        except (OSError, KeyError, ValueError, TypeError, AttributeError, pa.ArrowException) as exc:
            raise LogFormatError(str(root), f"not a quadid Parquet log folder ({exc})") from None
        return cls(streams, meta)
