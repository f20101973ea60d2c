"""Reader for MCAP files (ROS 2 bags and others), through the ``mcap`` library.

Records are read in file order with :class:`mcap.stream_reader.StreamReader`,
so chunked (uncompressed, zstd, lz4) and unindexed files alike are read, and
a file cut short keeps every complete record before the damage. Chunks are
opened one by one (CRC checked), so one damaged chunk costs only its own
messages.

Each channel (topic) becomes a stream named after its topic, on the message
``log_time`` clock (int64 ns, sorted); the ``publish_time`` is kept as the
column ``publish_time_ns`` when the file sets it. Message bodies are decoded:

* ``cdr`` with a ``ros2msg`` schema: by ``mcap-ros2-support`` from the schema
  embedded in the file;
* ``json``: by :mod:`json`;
* anything else: not decoded; the stream has its times only and the channel
  is listed in the issues as ``unsupported_encoding``.

Decoded messages are flattened into columns: nested fields join with ``.``
(``angular_velocity.x``) and array elements get their index
(``orientation_covariance.0``); arrays longer than :data:`MAX_ARRAY_ELEMENTS`
(images, point clouds) are kept as their length only (``data.len``). Fields
a message lacks (variable-length arrays, JSON keys) are NaN, or ``""`` in text
columns; a JSON field whose values mix numbers and text becomes text. A
channel keeps at most :data:`MAX_FIELDS` fields (messages whose keys keep
changing would otherwise cost rows times keys); the rest are listed as
``too_many_fields``.

Canonical signals come from the presets of :mod:`ident.logs.readers.mcap_presets`
(``sensor_msgs/msg/Imu``, ``sensor_msgs/msg/BatteryState``,
``geometry_msgs/msg/PoseStamped``, Crazyswarm2 ``LogDataGeneric``) and from a
user ``mapping``, which wins over the presets.
"""

from __future__ import annotations

import contextlib
import io
import json
import struct
from collections import Counter
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, BinaryIO

import numpy as np
import pandas as pd
import zstandard
from mcap.exceptions import McapError
from mcap.records import Channel, Chunk, DataEnd, Footer, Message, Schema
from mcap.stream_reader import StreamReader, breakup_chunk
from mcap_ros2.decoder import DecoderFactory

from ident.errors import LogFormatError
from ident.modelio import file_sha256
from ident.logs.flightlog import FlightLog, LogIssue, LogMeta, Stream, make_stream, unique_name
from ident.logs.schema import SignalSpec
from ident.logs.readers.mcap_presets import LOG_DATA_GENERIC, SCHEMA_DERIVED, SCHEMA_SIGNALS, rename_generic_values
from ident.logs.readers.usermap import signals_for, user_mapping

MAGIC = b"\x89MCAP0\r\n"
#: Arrays longer than this are kept as their length only.
MAX_ARRAY_ELEMENTS = 64
#: Most fields (columns) one channel keeps; further ones are dropped and listed (``too_many_fields``), so that
#: messages with ever new keys cannot make a small file cost rows x keys cells.
MAX_FIELDS = 512
#: Chunks claiming to decompress to more than this are treated as damaged.
MAX_CHUNK_BYTES = 1 << 32
_INT64_MAX = (1 << 63) - 1
#: What the mcap library and the decoders raise on damaged bytes.
_LIBRARY_ERRORS = (
    McapError, ValueError, RuntimeError, struct.error, zstandard.ZstdError,
    EOFError, IndexError, KeyError, TypeError, OverflowError, MemoryError, RecursionError,
)


def head_problem(head: bytes, path: object = None) -> tuple[str, int] | None:
    """Why ``head`` cannot start an MCAP file (``(reason, offset)``), or ``None``."""
    if not head:
        return "empty file", 0
    return None if head.startswith(MAGIC) else ("not an MCAP file (bad magic)", 0)


class _Truncated(McapError):
    """A read asked for more bytes than the file has left."""

    def __init__(self, offset: int, wanted: int, left: int) -> None:
        self.offset, self.wanted, self.left = offset, wanted, left
        super().__init__(f"needs {wanted} bytes at offset {offset}, {left} left")


class _ExactFile:
    """A read-only file whose reads return exactly what is asked or raise.

    ``mcap``'s stream accepts short reads silently, which would turn a file
    cut inside a record into garbage instead of an end.
    """

    def __init__(self, fh: BinaryIO, size: int) -> None:
        self._fh, self.size = fh, size

    def tell(self) -> int:
        return self._fh.tell()

    def read(self, n: int = -1) -> bytes:
        pos = self._fh.tell()
        if n is None or n < 0:
            return self._fh.read()
        if n > self.size - pos:
            raise _Truncated(pos, n, self.size - pos)
        return self._fh.read(n)


@dataclass
class _ChannelData:
    """Messages gathered for one channel."""

    channel: Channel
    schema: Schema | None
    decode: Callable[[bytes], Any] | None
    log_time: list[int] = field(default_factory=list)
    publish_time: list[int] = field(default_factory=list)
    rows: list[dict[str, Any]] = field(default_factory=list)
    fields: set[str] = field(default_factory=set)
    dropped_fields: set[str] = field(default_factory=set)
    failed: int = 0
    first_failure: str = ""
    failure_offset: int | None = None


_LEAVES = (float, int, str, bool)
_SEQUENCES = (list, tuple, bytes, bytearray)
#: Message class -> its field names (``__slots__`` of mcap-ros2-support's classes).
_SLOTS: dict[type, tuple[str, ...]] = {}


def _flatten(value: Any, prefix: str, out: dict[str, Any]) -> None:
    """Flatten a decoded message (slots object, dict, list, scalar) into ``out``."""
    kind = type(value)
    if kind in _LEAVES:
        out[prefix or "value"] = value
        return
    slots = _SLOTS.get(kind)
    if slots is None and kind not in _SEQUENCES and kind is not dict:
        found = getattr(kind, "__slots__", None)
        if found is not None:
            slots = _SLOTS[kind] = tuple(found)
    if slots is not None:
        head = f"{prefix}." if prefix else ""
        for name in slots:
            item = getattr(value, name, None)
            if type(item) in _LEAVES:
                out[head + name] = item
            else:
                _flatten(item, head + name, out)
    elif kind is dict:
        head = f"{prefix}." if prefix else ""
        for name, item in value.items():
            _flatten(item, head + str(name), out)
    elif kind in _SEQUENCES or hasattr(value, "tobytes"):
        if len(value) > MAX_ARRAY_ELEMENTS:
            out[f"{prefix}.len"] = len(value)
        else:
            for i, item in enumerate(value):
                _flatten(item, f"{prefix}.{i}", out)
    elif value is None:
        out[prefix or "value"] = np.nan
    else:
        out[prefix or "value"] = value


def _missing(value: Any) -> bool:
    return value is None or (isinstance(value, float) and value != value)


def _object_column(values: np.ndarray) -> np.ndarray:
    """A column of mixed Python values: float64 if every present value is a
    number (bools as 0/1), else text with ``""`` where missing."""
    present = [v for v in values if not _missing(v)]
    if all(isinstance(v, (int, float, np.number)) for v in present):
        return np.array([np.nan if _missing(v) else float(v) for v in values], dtype=np.float64)
    text = np.empty(len(values), dtype=object)
    text[:] = ["" if _missing(v) else str(v) for v in values]
    return text


def _columns(rows: list[dict[str, Any]]) -> dict[str, np.ndarray]:
    """Rows of flattened fields -> one array per field (NaN, or ``""`` for text, where missing)."""
    if not rows:
        return {}
    frame = pd.DataFrame.from_records(rows)
    out: dict[str, np.ndarray] = {}
    for name in frame.columns:
        col = frame[name]
        if col.dtype == object or pd.api.types.is_string_dtype(col.dtype):
            out[str(name)] = _object_column(col.to_numpy(dtype=object))
        else:
            out[str(name)] = col.to_numpy()
    return out


class _McapScan:
    """One pass over the records of a file, collecting messages per channel."""

    def __init__(self) -> None:
        self.factory = DecoderFactory()
        self.schemas: dict[int, Schema] = {}
        self.channels: dict[int, _ChannelData] = {}
        self.issues: list[LogIssue] = []
        self.unknown_channel = 0
        self.bad_time = 0

    def _decoder(self, channel: Channel, schema: Schema | None) -> Callable[[bytes], Any] | None:
        encoding = channel.message_encoding
        if encoding == "json":
            return json.loads
        if encoding == "cdr" and schema is not None and schema.encoding == "ros2msg":
            try:
                with contextlib.redirect_stderr(io.StringIO()):  # the ROS IDL parser prints its complaints
                    return self.factory.decoder_for(encoding, schema)
            except Exception as exc:  # noqa: BLE001 - the vendored ROS IDL parser raises its own types
                self.issues.append(LogIssue(
                    "bad_schema",
                    f"topic {channel.topic!r}: schema {schema.name!r} cannot be parsed ({exc}); "
                    "its messages keep their times only",
                ))
                return None
        what = f"message encoding {encoding!r}" + (f" with schema encoding {schema.encoding!r}" if schema else "")
        self.issues.append(LogIssue(
            "unsupported_encoding",
            f"topic {channel.topic!r}: {what} is not supported; its messages keep their times only",
        ))
        return None

    def add(self, record: Any, offset: int) -> None:
        if isinstance(record, Schema):
            self.schemas[record.id] = record
        elif isinstance(record, Channel):
            if record.id not in self.channels:
                schema = self.schemas.get(record.schema_id)
                self.channels[record.id] = _ChannelData(record, schema, self._decoder(record, schema))
        elif isinstance(record, Message):
            data = self.channels.get(record.channel_id)
            if data is None:
                self.unknown_channel += 1
                return
            if record.log_time > _INT64_MAX or record.publish_time > _INT64_MAX:
                self.bad_time += 1
                return
            row: dict[str, Any] = {}
            if data.decode is not None:
                try:
                    _flatten(data.decode(record.data), "", row)
                except Exception as exc:  # noqa: BLE001 - a decoder given damaged bytes may raise anything
                    data.failed += 1
                    if data.failure_offset is None:
                        data.first_failure, data.failure_offset = f"{type(exc).__name__}: {exc}", offset
                    return
            new = row.keys() - data.fields
            if new:
                room = MAX_FIELDS - len(data.fields)
                if len(new) > room:
                    extra = [k for k in row if k in new][room:]
                    data.dropped_fields.update(extra)
                    for k in extra:
                        del row[k]
                data.fields.update(row)
            data.log_time.append(record.log_time)
            data.publish_time.append(record.publish_time)
            data.rows.append(row)

    def chunk(self, chunk: Chunk, offset: int) -> None:
        if chunk.uncompressed_size > MAX_CHUNK_BYTES:
            raise ValueError(f"chunk claims {chunk.uncompressed_size} uncompressed bytes")
        for record in breakup_chunk(chunk, validate_crc=True):
            self.add(record, offset)


def _scan(path: str, size: int) -> _McapScan:
    scan = _McapScan()
    with open(path, "rb") as fh:
        exact = _ExactFile(fh, size)
        reader = StreamReader(exact, emit_chunks=True, validate_crcs=False, record_size_limit=None)
        records = reader.records
        start, complete = len(MAGIC), False
        while True:
            try:
                record = next(records)
            except StopIteration:
                complete, start = True, exact.tell()
                break
            except _Truncated as exc:
                where = (f"at offset {start} after a complete record, before the end of the file (footer or closing "
                         "magic missing)" if exc.offset == start
                         and exc.left == 0 else
                         f"inside the record at offset {start}; its {size - start} bytes were dropped")
                scan.issues.append(LogIssue("truncated", f"the file ends {where} (cut short)", start))
                break
            except _LIBRARY_ERRORS as exc:
                scan.issues.append(LogIssue(
                    "dropped_bytes",
                    f"unreadable record at offset {start} ({type(exc).__name__}: {exc}); "
                    f"the {size - start} bytes from there were dropped",
                    start,
                ))
                break
            if isinstance(record, Chunk):
                try:
                    scan.chunk(record, start)
                except _LIBRARY_ERRORS as exc:
                    scan.issues.append(LogIssue(
                        "bad_chunk",
                        f"chunk at offset {start} is damaged ({type(exc).__name__}: {exc}); "
                        "its messages were dropped",
                        start,
                    ))
            elif not isinstance(record, (DataEnd, Footer)):
                scan.add(record, start)
            start = exact.tell()
        if complete and start < size:
            scan.issues.append(LogIssue("trailing_bytes", f"{size - start} bytes after the footer", start))
    return scan


def _stream(name: str, data: _ChannelData, signals: Mapping[str, SignalSpec],
            log_vars: Sequence[str] | None) -> Stream:
    t_ns = np.asarray(data.log_time, dtype=np.int64)
    order = np.argsort(t_ns, kind="stable")
    raw = _columns(data.rows)
    publish = np.asarray(data.publish_time, dtype=np.int64)
    if publish.size and publish.any():
        raw = {unique_name("publish_time_ns", raw): publish, **raw}
    schema_name = data.schema.name if data.schema is not None else ""
    if schema_name == LOG_DATA_GENERIC and log_vars:
        raw = rename_generic_values(raw, log_vars)
    derive = SCHEMA_DERIVED.get(schema_name)
    if derive is not None:
        raw.update(derive(raw))
    raw = {k: v[order] for k, v in raw.items()}
    return make_stream(name, t_ns[order], raw, signals)


def read(
    path: str | Path,
    *,
    sha256: str | None = None,
    mapping: Mapping[str, SignalSpec] | Sequence[str] | None = None,
    log_vars: Mapping[str, Sequence[str]] | None = None,
) -> FlightLog:
    """Read an MCAP file.

    Parameters
    ----------
    path
        The ``.mcap`` file.
    sha256
        The file's sha256, if the caller already computed it.
    mapping
        User map to canonical signals, ``{"<topic>.<field>": SignalSpec}``
        (or ``{"<field>": ...}`` for every topic), or a list of
        ``canonical=<topic>.<field>[*scale]`` entries; wins over the presets.
    log_vars
        Topic -> names of the values of a Crazyswarm2 ``LogDataGeneric``
        topic (the ``vars`` of its log configuration), e.g.
        ``{"/cf1/imu_raw": ["gyro.x", "gyro.y", "gyro.z"]}``.

    Returns
    -------
    FlightLog
        One stream per channel, in the order channels appear; format ``mcap``.

    Raises
    ------
    LogFormatError
        When the file is not MCAP at all (bad magic, nothing readable).
    """
    path = str(path)
    size = Path(path).stat().st_size
    with open(path, "rb") as fh:
        problem = head_problem(fh.read(len(MAGIC)))
    if problem is not None:
        raise LogFormatError(path, *problem)
    user = user_mapping(mapping)
    scan = _scan(path, size)
    issues = list(scan.issues)
    streams: dict[str, Stream] = {}
    shared = Counter(d.channel.topic for d in scan.channels.values())
    for data in scan.channels.values():
        topic = data.channel.topic
        name = unique_name(topic if shared[topic] == 1 else f"{topic}#{data.channel.id}", streams)
        schema_name = data.schema.name if data.schema is not None else ""
        vars_ = (log_vars or {}).get(topic)
        signals = signals_for((name, topic), SCHEMA_SIGNALS.get(schema_name, {}), user)
        streams[name] = _stream(name, data, signals, vars_)
        if data.dropped_fields:
            issues.append(LogIssue(
                "too_many_fields",
                f"topic {topic!r}: its messages have more than {MAX_FIELDS} distinct fields; "
                f"{len(data.dropped_fields)} field(s) beyond the first {MAX_FIELDS} were dropped",
            ))
        if data.failed:
            issues.append(LogIssue(
                "decode_error",
                f"topic {topic!r}: {data.failed} message(s) could not be decoded and were dropped "
                f"(first: {data.first_failure})",
                data.failure_offset,
            ))
    if scan.unknown_channel:
        issues.append(LogIssue(
            "unknown_channel",
            f"{scan.unknown_channel} message(s) on a channel never declared were dropped",
        ))
    if scan.bad_time:
        issues.append(LogIssue(
            "bad_time",
            f"{scan.bad_time} message(s) with a time beyond the int64-ns range were dropped",
        ))
    if sha256 is None:
        sha256 = file_sha256(path)
    return FlightLog(streams, LogMeta(path, "mcap", sha256, tuple(issues)))
