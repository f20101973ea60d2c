"""Reader for MAVLink telemetry logs (``.tlog``), decoded by ``pymavlink``.

A tlog, as ground stations write it, is a sequence of MAVLink frames (v1
``0xFE`` or v2 ``0xFD``), each preceded by the 8-byte big-endian receive time
in microseconds since the Unix epoch. The reader walks the frames itself, on
the file mapped into memory (so a large file costs no memory of its own): at
each position it reads the receive time and the frame header, checks that the
message id is in ``pymavlink``'s ``all`` dialect and that the length fits that
message, and hands the frame to a MAVLink 2 parser's ``decode`` (CRC checked,
v1 frames too). Bytes that are no valid frame (bad CRC, unknown id, lost
framing) are skipped to the next frame start and counted in the issues; the
first bytes of a frame cut by the end of the file are reported as
``truncated``. The parser is made for this file alone, so reading never
changes ``pymavlink``'s module-wide dialect or protocol: two files read in
one process give independent results.

Each message type becomes a stream (``HIGHRES_IMU``, ``SERVO_OUTPUT_RAW``,
``SYS_STATUS``, ...) on the receive-time clock (int64 ns, exact to the
microsecond), with every field as a column (arrays flattened to
``voltages.0`` ...). When several
systems send the same type, the one that sent most keeps the plain name and
the others get ``TYPE@<sys>.<comp>``. Canonical signals come from
:data:`ident.logs.readers.mavlink_presets.MAVLINK_SIGNALS` and an optional user
``mapping``.
"""

from __future__ import annotations

import array
import mmap
import struct
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from pymavlink.dialects.v20 import all as mavlink2

from ident.errors import LogFormatError
from ident.logs.flightlog import FlightLog, LogIssue, LogMeta, Stream, make_stream
from ident.logs.schema import SignalSpec
from ident.logs.readers.mavlink_presets import BATTERY_TOTAL, MAVLINK_INVALID, MAVLINK_SIGNALS, battery_total_mv
from ident.logs.readers.timing import monotonic_mask
from ident.logs.readers.usermap import signals_for, user_mapping
from ident.modelio import file_sha256


@dataclass
class _Gathered:
    """Messages of one (type, source)."""

    t_us: list[int] = field(default_factory=list)
    rows: list[dict[str, Any]] = field(default_factory=list)
    offsets: list[int] = field(default_factory=list)


_INT64_MAX_US = ((1 << 63) - 1) // 1000
_V1, _V2 = 0xFE, 0xFD
#: Receive time, then the frame; a v2 header is 10 bytes, a v1 header 6, the CRC 2, a signature 13.
_TIME_BYTES, _V1_HEADER, _V2_HEADER, _CRC, _SIGNATURE = 8, 6, 10, 2, 13
#: Message id -> longest payload of its frames (v2 cuts trailing zeros, v1 sends the base fields: never more).
_PAYLOAD = {msg_id: cls.unpacker.size for msg_id, cls in mavlink2.mavlink_map.items()}


def head_problem(head: bytes, path: object = None) -> tuple[str, int] | None:
    """Why ``head`` (the first bytes) cannot start a tlog: no frame start after a receive time in it."""
    if not head:
        return "empty file", 0
    if head.find(bytes([_V1]), _TIME_BYTES) < 0 and head.find(bytes([_V2]), _TIME_BYTES) < 0:
        return f"no MAVLink message found (not a telemetry log? no frame start in the first {len(head)} bytes)", 0
    return None


def _fields(msg: Any) -> dict[str, Any]:
    row: dict[str, Any] = {}
    for name in msg.get_fieldnames():
        value = getattr(msg, name)
        if isinstance(value, (list, tuple, bytes, bytearray, array.array)):
            for i, item in enumerate(value):
                row[f"{name}.{i}"] = item
        else:
            row[name] = value
    return row


class _FrameScan:
    """One pass over the frames of a tlog (see the module docstring)."""

    def __init__(self, data: Any, size: int) -> None:
        self.data, self.size = data, size
        self.mav = mavlink2.MAVLink(None)
        self.gathered: dict[tuple[str, int, int], _Gathered] = {}
        self.bad_bytes, self.bad_first = 0, None
        self.unknown, self.bad_time = 0, 0
        self.end = 0
        self._next = {_V1: -1, _V2: -1}

    def _next_start(self, pos: int) -> int:
        """The next position >= ``pos`` whose frame byte (after the receive time) is a frame start, or -1."""
        found = []
        for stx in (_V1, _V2):
            at = self._next[stx]
            if at != -2 and at < pos + _TIME_BYTES:
                at = self.data.find(bytes([stx]), pos + _TIME_BYTES)
                self._next[stx] = -2 if at < 0 else at
            if at >= 0:
                found.append(at - _TIME_BYTES)
        return min(found) if found else -1

    def _frame_length(self, pos: int) -> int | None:
        """Length of the frame at ``pos + 8`` if its header is plausible, else ``None``."""
        data, at = self.data, pos + _TIME_BYTES
        stx = data[at]
        if stx == _V2:
            if at + _V2_HEADER > self.size:
                return 0
            length, incompat = data[at + 1], data[at + 2]
            if incompat & ~1:
                return None
            msg_id = data[at + 7] | (data[at + 8] << 8) | (data[at + 9] << 16)
            extra = _V2_HEADER + _CRC + (_SIGNATURE if incompat & 1 else 0)
        elif stx == _V1:
            if at + _V1_HEADER > self.size:
                return 0
            length, msg_id = data[at + 1], data[at + 5]
            extra = _V1_HEADER + _CRC
        else:
            return None
        longest = _PAYLOAD.get(msg_id)
        if longest is not None and length > longest:
            return None
        return extra + length           # an id outside the dialect is decoded as unknown and skipped whole

    def run(self) -> None:
        pos, pending, pending_at = 0, 0, None
        while pos + _TIME_BYTES < self.size:
            flen = self._frame_length(pos)
            if flen == 0 or (flen is not None and pos + _TIME_BYTES + flen > self.size):
                break                                        # a frame cut by the end of the file
            msg = None
            if flen is not None:
                buf = bytearray(self.data[pos + _TIME_BYTES:pos + _TIME_BYTES + flen])
                try:
                    msg = self.mav.decode(buf)
                except (mavlink2.MAVError, struct.error, ValueError, TypeError, IndexError):
                    msg = None
            if msg is None:
                nxt = self._next_start(pos + 1)
                if nxt < 0:
                    break
                pending_at = pos if pending_at is None else pending_at
                pending += nxt - pos
                pos = nxt
                continue
            if pending:
                self.bad_bytes += pending
                self.bad_first = pending_at if self.bad_first is None else self.bad_first
            pending, pending_at = 0, None
            self._add(msg, pos)
            pos += _TIME_BYTES + flen
            self.end = pos

    def _add(self, msg: Any, pos: int) -> None:
        if msg.get_type().startswith("UNKNOWN_"):   # valid framing, id not in the dialect
            self.unknown += 1
            return
        (t_us,) = struct.unpack_from(">Q", self.data, pos)
        if t_us > _INT64_MAX_US:
            self.bad_time += 1
            return
        key = (msg.get_type(), int(msg.get_srcSystem()), int(msg.get_srcComponent()))
        g = self.gathered.get(key)
        if g is None:
            g = self.gathered[key] = _Gathered()
        g.t_us.append(t_us)
        g.rows.append(_fields(msg))
        g.offsets.append(pos)

    def issues(self) -> list[LogIssue]:
        issues = []
        if self.bad_bytes:
            issues.append(LogIssue(
                "dropped_bytes",
                f"{self.bad_bytes} bytes did not parse as MAVLink frames (bad CRC, unknown message id or lost "
                f"framing; first near offset {self.bad_first}) and were skipped",
                self.bad_first,
            ))
        if self.unknown:
            issues.append(LogIssue(
                "unknown_message",
                f"{self.unknown} message(s) with an id unknown to the MAVLink dialect were skipped",
            ))
        if self.bad_time:
            issues.append(LogIssue(
                "bad_time",
                f"{self.bad_time} message(s) with a receive time beyond the int64-ns range were dropped",
            ))
        return issues


def _names(keys: Sequence[tuple[str, int, int]], counts: Mapping[tuple[str, int, int], int]) -> dict:
    names = {}
    for key in keys:
        rivals = [k for k in keys if k[0] == key[0]]
        top = max(rivals, key=lambda k: (counts[k], -k[1], -k[2]))
        names[key] = key[0] if key == top else f"{key[0]}@{key[1]}.{key[2]}"
    return names


def _build(name: str, mtype: str, g: _Gathered, signals: Mapping[str, SignalSpec],
           issues: list[LogIssue]) -> Stream:
    t_ns = np.asarray(g.t_us, dtype=np.int64) * 1000
    keep = monotonic_mask(t_ns)
    rows = g.rows
    if not keep.all():
        issues.append(LogIssue(
            "non_monotonic",
            f"stream {name!r}: {int((~keep).sum())} message(s) with a timestamp out of order were dropped",
            g.offsets[int(np.argmin(keep))],
        ))
        rows = [r for r, k in zip(rows, keep) if k]
        t_ns = t_ns[keep]
    columns = list(dict.fromkeys(k for r in rows for k in r))
    raw: dict[str, np.ndarray] = {}
    for col in columns:
        values = [r.get(col) for r in rows]
        if all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in values):
            arr = np.asarray(values)
            invalid = MAVLINK_INVALID.get((mtype, col))
            if invalid is not None:
                arr = np.where(arr == invalid, np.nan, arr.astype(np.float64))
            raw[col] = arr
        else:
            cells = np.empty(len(values), dtype=object)
            cells[:] = ["" if v is None else v for v in values]
            raw[col] = cells
    if mtype == "BATTERY_STATUS":
        total = battery_total_mv(raw)
        if total is not None:
            raw[BATTERY_TOTAL] = total
    return make_stream(name, t_ns, raw, signals)


def read(
    path: str | Path,
    *,
    sha256: str | None = None,
    mapping: Mapping[str, SignalSpec] | Sequence[str] | None = None,
) -> FlightLog:
    """Read a MAVLink telemetry log.

    Parameters
    ----------
    path
        The ``.tlog`` file.
    sha256
        The file's sha256, if the caller already computed it.
    mapping
        User map to canonical signals (``{"<TYPE>.<field>": SignalSpec}``
        or ``canonical=<TYPE>.<field>[*scale]`` entries), winning over
        :data:`~ident.logs.readers.mavlink_presets.MAVLINK_SIGNALS`.

    Returns
    -------
    FlightLog
        One stream per message type (and source); format ``tlog``.

    Raises
    ------
    LogFormatError
        When the file is empty or holds no MAVLink message at all.
    """
    path = str(path)
    size = Path(path).stat().st_size
    if not size:
        raise LogFormatError(path, "empty file")
    user = user_mapping(mapping)
    with open(path, "rb") as fh, mmap.mmap(fh.fileno(), 0, access=mmap.ACCESS_READ) as data:
        scan = _FrameScan(data, size)
        scan.run()
    if not scan.gathered:
        raise LogFormatError(path, "no MAVLink message found (not a telemetry log?)", 0)
    issues = scan.issues()
    if scan.end < size:
        issues.append(LogIssue(
            "truncated",
            f"{size - scan.end} bytes after the last complete message at offset {scan.end} "
            "(a message cut short, or garbage) were dropped",
            scan.end,
        ))
    counts = {k: len(g.t_us) for k, g in scan.gathered.items()}
    names = _names(list(scan.gathered), counts)
    streams: dict[str, Stream] = {}
    for key, g in scan.gathered.items():
        name, mtype = names[key], key[0]
        signals = signals_for((name, mtype), MAVLINK_SIGNALS.get(mtype, {}), user)
        streams[name] = _build(name, mtype, g, signals, issues)
    if sha256 is None:
        sha256 = file_sha256(path)
    return FlightLog(streams, LogMeta(path, "tlog", sha256, tuple(issues)))
