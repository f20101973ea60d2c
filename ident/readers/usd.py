"""Reader for the Crazyflie uSD-card binary log (firmware ``usddeck``, versions 1 and 2).

Layout (little-endian)::

    u8 0xBC, u16 version, u16 numEventTypes
    per event type: u16 id, name NUL, u16 nVars, nVars x "group.name(T)" NUL
    records:        u16 id, timestamp (v1: u32 ms, v2: u64 us), packed values
    trailer:        u32 zlib CRC32 of every byte before it

Records carry no sync bytes and their length depends only on their event id,
so record boundaries form a chain ``next(o) = o + length(id at o)``. The chain
is followed without a Python loop per record by pointer doubling over the
candidate offsets (every offset that holds a known id whose record fits in the
file): with ``J_k = next^(2^k)`` the first ``2^(k+1)`` chain offsets are those of
the first ``2^k`` and their images under ``J_k``. Each event type's records are
then gathered into a byte matrix and viewed through a packed structured dtype.

Damage is recovered from, never hidden: where the chain hits bytes that are no
record (an unknown id, flipped bytes), the reader resynchronises on the next
offset that starts a run of valid, time-ordered records and lists the skipped
bytes; a truncated last record, a missing trailer, a CRC mismatch and records
whose timestamp is out of order (per stream; records of different types
are written slightly out of time order, which is normal) are each listed in
the log's issues.
"""

from __future__ import annotations

import hashlib
import re
import zlib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import LogFormatError
from ..flightlog import FlightLog, LogIssue, LogMeta, Stream, make_stream
from ..schema import CRAZYFLIE_SIGNALS
from .timing import monotonic_mask

MAGIC = 0xBC
FIXED_FREQUENCY_ID = 0xFFFF
#: Type characters of the firmware's log variables and their numpy dtypes.
TYPE_CODES: dict[str, str] = {
    "B": "<u1", "b": "<i1", "H": "<u2", "h": "<i2", "I": "<u4", "i": "<i4", "f": "<f4", "e": "<f2",
}
_VAR_RE = re.compile(r"^(?P<name>.+)\((?P<type>[A-Za-z])\)$")
#: Records that must follow a resynchronisation point for it to be trusted.
_RESYNC_RUN = 8
#: How far back in time [ns] a record may be written after one of another type.
_RESYNC_SLACK_NS = 1_000_000_000


@dataclass(frozen=True)
class EventType:
    """An event type declared in the header.

    Attributes
    ----------
    event_id
        The u16 id that starts its records (0xFFFF: ``fixedFrequency``).
    name
        Its name, which becomes the stream name.
    variables
        Variable names (``group.name``) in record order.
    types
        Their type characters.
    """

    event_id: int
    name: str
    variables: tuple[str, ...]
    types: tuple[str, ...]

    def record_dtype(self, version: int) -> np.dtype:
        """Packed dtype of one record: id, timestamp, then the values."""
        fields = [("__id", "<u2"), ("__ts", "<u8" if version >= 2 else "<u4")]
        fields += [(f"v{i}", TYPE_CODES[t]) for i, t in enumerate(self.types)]
        return np.dtype(fields)


@dataclass(frozen=True)
class UsdHeader:
    """The parsed header of a uSD log and where the records start."""

    version: int
    events: tuple[EventType, ...]
    data_start: int


def _cstring(data: bytes, pos: int, path: str) -> tuple[str, int]:
    end = data.find(b"\0", pos)
    if end < 0:
        raise LogFormatError(path, "header ends inside a name (no NUL terminator)", pos)
    try:
        return data[pos:end].decode("ascii"), end + 1
    except UnicodeDecodeError:
        raise LogFormatError(path, "header name is not ASCII", pos) from None


def _u16(data: bytes, pos: int, path: str, what: str) -> int:
    if pos + 2 > len(data):
        raise LogFormatError(path, f"header truncated: no room for {what}", pos)
    return int.from_bytes(data[pos : pos + 2], "little")


def parse_header(data: bytes, path: str) -> UsdHeader:
    """Parse the header of a uSD log.

    Raises
    ------
    LogFormatError
        On an empty file, a wrong magic byte, an unknown version, or a header
        that promises more than the file holds.
    """
    if not data:
        raise LogFormatError(path, "empty file")
    if data[0] != MAGIC:
        raise LogFormatError(path, f"not a uSD log: magic byte 0x{data[0]:02X}, expected 0x{MAGIC:02X}", 0)
    version = _u16(data, 1, path, "the version")
    if version not in (1, 2):
        raise LogFormatError(path, f"unsupported uSD log version {version}", 1)
    n_events = _u16(data, 3, path, "the number of event types")
    pos, events, seen = 5, [], set()
    for _ in range(n_events):
        start = pos
        event_id = _u16(data, pos, path, "an event id")
        name, pos = _cstring(data, pos + 2, path)
        n_vars = _u16(data, pos, path, f"the variable count of {name!r}")
        pos += 2
        variables, types = [], []
        for _ in range(n_vars):
            var_pos = pos
            decl, pos = _cstring(data, pos, path)
            match = _VAR_RE.match(decl)
            if match is None or match["type"] not in TYPE_CODES:
                raise LogFormatError(path, f"bad variable declaration {decl!r} in event {name!r}", var_pos)
            variables.append(match["name"])
            types.append(match["type"])
        if event_id in seen:
            raise LogFormatError(path, f"event id {event_id} declared twice", start)
        seen.add(event_id)
        events.append(EventType(event_id, name, tuple(variables), tuple(types)))
    return UsdHeader(version, tuple(events), pos)


def _record_chain(next_of: np.ndarray, start: int) -> np.ndarray:
    """Indices on the chain ``start, next[start], ...`` until the sink ``len(next_of) - 1``.

    ``next_of`` maps each node to its successor; the last node is the sink and
    maps to itself. Pointer doubling: O(n log L) vectorised work.
    """
    sink = next_of.shape[0] - 1
    if start == sink:
        return np.empty(0, dtype=np.int64)
    chain = np.array([start], dtype=np.int64)
    jump = next_of
    while True:
        ahead = jump[chain]
        if ahead[-1] == sink:
            chain = np.concatenate([chain, ahead[: int(np.argmax(ahead == sink))]])
            return chain
        chain = np.concatenate([chain, ahead])
        jump = jump[jump]


@dataclass(frozen=True)
class _Candidates:
    """Offsets where a record of a known type starts and fits in the file."""

    offsets: np.ndarray   # byte offsets, sorted
    ends: np.ndarray      # offset + record length
    kinds: np.ndarray     # index into header.events
    timestamps: np.ndarray  # raw timestamp ticks (uint64)
    next_index: np.ndarray  # index of the candidate at `ends`, or the sink


def _id_hits(data: bytes, event_id: int, start: int, stop: int) -> np.ndarray:
    """Sorted byte offsets in ``[start, stop)`` where the u16 ``event_id`` is stored."""
    found = []
    for parity in (0, 1):
        length = (len(data) - parity) // 2
        words = np.frombuffer(data, dtype="<u2", count=length, offset=parity)
        found.append(np.flatnonzero(words == event_id) * 2 + parity)
    hits = np.sort(np.concatenate(found))
    return hits[(hits >= start) & (hits < stop)]


def _candidates(data: bytes, buf: np.ndarray, header: UsdHeader) -> _Candidates:
    n = buf.shape[0]
    ts_size = 8 if header.version >= 2 else 4
    offsets_all, kinds_all, lengths_all = [], [], []
    for k, ev in enumerate(header.events):
        length = ev.record_dtype(header.version).itemsize
        hits = _id_hits(data, ev.event_id, header.data_start, n - length + 1)
        offsets_all.append(hits)
        kinds_all.append(np.full(hits.shape, k, dtype=np.int64))
        lengths_all.append(np.full(hits.shape, length, dtype=np.int64))
    offsets = np.concatenate(offsets_all) if offsets_all else np.empty(0, np.int64)
    order = np.argsort(offsets, kind="stable")
    offsets = offsets[order]
    kinds = np.concatenate(kinds_all)[order] if kinds_all else np.empty(0, np.int64)
    ends = offsets + (np.concatenate(lengths_all)[order] if lengths_all else 0)
    ts_bytes = np.lib.stride_tricks.sliding_window_view(buf, ts_size)[offsets + 2] if offsets.size else \
        np.empty((0, ts_size), np.uint8)
    timestamps = ts_bytes.view("<u8" if ts_size == 8 else "<u4").reshape(-1).astype(np.uint64)
    pos = np.searchsorted(offsets, ends)
    hit = pos < offsets.shape[0]
    hit[hit] = offsets[pos[hit]] == ends[hit]
    next_index = np.where(hit, pos, offsets.shape[0])
    return _Candidates(offsets, ends, kinds, timestamps, np.append(next_index, offsets.shape[0]))


def _resync(cands: _Candidates, after: int, last_ts: int, size: int, slack: int) -> int | None:
    """Index of the first candidate at or after byte ``after`` that starts a
    run of ``_RESYNC_RUN`` chained records (or a shorter run that ends exactly at
    the file's end or its 4-byte trailer) whose timestamps never go back by more
    than ``slack`` ticks, starting from ``last_ts``. Records of different event
    types are written slightly out of time order, hence the slack."""
    first = int(np.searchsorted(cands.offsets, after))
    idx = np.arange(first, cands.offsets.shape[0])
    if idx.size == 0:
        return None
    sink = cands.offsets.shape[0]
    ts = np.append(cands.timestamps.astype(np.float64), np.inf)
    ok = ts[idx] >= last_ts - slack
    cur, prev_ts = idx, ts[idx]
    ended = np.zeros(idx.shape, dtype=bool)
    for _ in range(_RESYNC_RUN - 1):
        nxt = cands.next_index[cur]
        stop = ~ended & (nxt == sink)
        ok &= ~stop | (cands.ends[cur] >= size - 4)
        ended |= stop
        ok &= ended | (ts[nxt] >= prev_ts - slack)
        cur = np.where(ended, cur, nxt)
        prev_ts = ts[cur]
    good = np.flatnonzero(ok)
    return int(idx[good[0]]) if good.size else None


def read(path: str | Path, *, sha256: str | None = None) -> FlightLog:
    """Read a Crazyflie uSD-card binary log.

    Parameters
    ----------
    path
        The log file.
    sha256
        The file's sha256, if the caller already computed it.

    Returns
    -------
    FlightLog
        One stream per declared event type (including empty ones), times in
        int64 ns (v1 ms ticks and v2 us timestamps scaled), values converted
        to canonical SI units by :data:`ident.schema.CRAZYFLIE_SIGNALS`.

    Raises
    ------
    LogFormatError
        When the header cannot be read (nothing is recoverable then).
    """
    path = str(path)
    data = Path(path).read_bytes()
    header = parse_header(data, path)
    buf = np.frombuffer(data, dtype=np.uint8)
    issues: list[LogIssue] = []
    cands = _candidates(data, buf, header)
    sink = cands.offsets.shape[0]

    tick_ns = 1000 if header.version >= 2 else 1_000_000
    slack = _RESYNC_SLACK_NS // tick_ns
    pieces: list[np.ndarray] = []
    pos, last_ts = header.data_start, 0
    while len(data) - pos > 4:
        first = int(np.searchsorted(cands.offsets, pos))
        if first < sink and cands.offsets[first] == pos:
            chain = _record_chain(cands.next_index, first)
            pieces.append(chain)
            last_ts = int(cands.timestamps[chain[-1]])
            pos = int(cands.ends[chain[-1]])
            continue
        resume = _resync(cands, pos + 1, last_ts, len(data), slack)
        if resume is None:
            break
        issues.append(LogIssue(
            "dropped_bytes",
            f"{int(cands.offsets[resume]) - pos} bytes at offset {pos} are no valid record "
            f"(unknown event id or corrupted data); skipped to the next valid record",
            pos,
        ))
        pos = int(cands.offsets[resume])
    chain = np.concatenate(pieces) if pieces else np.empty(0, dtype=np.int64)
    end = int(cands.ends[chain[-1]]) if chain.size else header.data_start
    tail = len(data) - end
    if tail == 4:
        stored = int.from_bytes(data[end:], "little")
        computed = zlib.crc32(data[:end])
        if stored != computed:
            issues.append(LogIssue(
                "crc_mismatch",
                f"CRC32 trailer 0x{stored:08X} does not match the data (0x{computed:08X}): "
                "the file is corrupted somewhere",
                end,
            ))
    elif tail == 0:
        issues.append(LogIssue("truncated", "no CRC32 trailer: the file ends after a complete record", end))
    else:
        issues.append(LogIssue(
            "truncated",
            f"the file ends {tail} bytes into an incomplete record (or trailer); those bytes were dropped",
            end,
        ))

    streams: dict[str, Stream] = {}
    for k, ev in enumerate(header.events):
        dtype = ev.record_dtype(header.version)
        offsets = cands.offsets[chain[cands.kinds[chain] == k]]
        windows = np.lib.stride_tricks.sliding_window_view(buf, dtype.itemsize) if offsets.size else \
            np.empty((0, dtype.itemsize), np.uint8)
        records = windows[offsets].reshape(-1).view(dtype)
        keep = monotonic_mask(records["__ts"])
        if not keep.all():
            issues.append(LogIssue(
                "non_monotonic",
                f"stream {ev.name!r}: {int((~keep).sum())} record(s) with a timestamp out of order "
                "were dropped",
                int(offsets[np.argmin(keep)]),
            ))
            records = records[keep]
        t_ns = records["__ts"].astype(np.int64) * tick_ns
        raw = {var: records[f"v{i}"] for i, var in enumerate(ev.variables)}
        name = ev.name if ev.name not in streams else f"{ev.name}#{ev.event_id}"
        streams[name] = make_stream(name, t_ns, raw, CRAZYFLIE_SIGNALS)
    if sha256 is None:
        sha256 = hashlib.sha256(data).hexdigest()
    return FlightLog(streams, LogMeta(path, f"usd-v{header.version}", sha256, tuple(issues)))
