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
the first ``2^k`` and their images under ``J_k``. Runs of candidates that each
lead to the next one (almost all of a clean log) are contracted to one node
first. Candidates must have a plausible timestamp (its top bytes zero),
which leaves out nearly every false one (an id's bytes inside another record,
frequent with the firmware's small event ids; a record whose timestamp is
implausible is still read where the chain reaches it). When every record
length is even, the chain keeps the parity of its first offset, so only those
offsets are searched unless damage needs resynchronising. Each event type's
records are then gathered, a cache-sized block at a time, viewed through a
packed structured dtype, and written column by column into the stream's
arrays, converted to SI units on the way (the conversions
:func:`ident.logs.flightlog.plan_columns` plans for ``make_stream``).

Damage is recovered from, never hidden: where the chain hits bytes that are no
record (an unknown id, flipped bytes), the reader resynchronises on the next
offset that starts a run of valid, time-ordered records with plausible
timestamps and lists the skipped bytes (the chains' ends and the possible
restarts are found once for the whole file, so many damaged places cost about
as much as one); a truncated last
record, a missing trailer, a CRC mismatch and records whose timestamp is out
of order (per stream; records of different types are written slightly out of
time order, which is normal) are each listed in the log's issues, and so are
names the header declares twice (the repeats are kept under suffixed names).
A header that declares more event types or variables than its bytes could
hold is refused before any work.
"""

from __future__ import annotations

import hashlib
import re
import zlib
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from functools import cached_property, lru_cache
from pathlib import Path

import numpy as np

from ident.errors import LogFormatError
from ident.logs.flightlog import ColumnPlan, FlightLog, LogIssue, LogMeta, Stream, plan_columns
from ident.logs.schema import CRAZYFLIE_SIGNALS
from ident.logs.readers.timing import monotonic_mask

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
    offset
        Byte offset of its declaration in the header (``None`` when not read from a file).
    """

    event_id: int
    name: str
    variables: tuple[str, ...]
    types: tuple[str, ...]
    offset: int | None = None

    def record_dtype(self, version: int) -> np.dtype:
        """Packed dtype of one record: id, timestamp, then the values."""
        return _record_dtype(self.types, version)


@lru_cache(maxsize=256)
def _record_dtype(types: tuple[str, ...], version: int) -> np.dtype:
    fields = [("__id", "<u2"), ("__ts", "<u8" if version >= 2 else "<u4")]
    fields += [(f"v{i}", TYPE_CODES[t]) for i, t in enumerate(types)]
    return np.dtype(fields)


@dataclass(frozen=True)
class UsdHeader:
    """The parsed header of a uSD log and where the records start.

    ``issues`` lists what the header declares twice (a variable name within an
    event type, an event name): the repeats get suffixed names (see
    :func:`unique_names`), so every variable keeps its own column.
    """

    version: int
    events: tuple[EventType, ...]
    data_start: int
    issues: tuple[LogIssue, ...] = ()


#: Fewest header bytes one event type takes (u16 id, empty name, u16 count) and
#: one variable declaration ("x(f)" and its NUL).
_MIN_EVENT_BYTES = 5
_MIN_VARIABLE_BYTES = 5


def unique_names(names: Sequence[str]) -> list[str]:
    """``names`` with every repeat suffixed ``#2``, ``#3``, ... (the n-th occurrence),
    skipping suffixed names that are already taken."""
    taken = set(names)
    seen: dict[str, int] = {}
    out = []
    for name in names:
        if name not in seen:
            seen[name] = 1
            out.append(name)
            continue
        count = seen[name]
        while True:
            count += 1
            suffixed = f"{name}#{count}"
            if suffixed not in taken:
                break
        seen[name] = count
        taken.add(suffixed)
        out.append(suffixed)
    return out


def _repeats(names: Sequence[str], offsets: Sequence[int], what: str, kept_as: str) -> list[LogIssue]:
    """One ``duplicate_name`` issue per name declared more than once (at its
    first repeat), naming what the repeats are kept as (:func:`unique_names`)."""
    kept: dict[str, list[tuple[str, int]]] = {}
    for name, unique, offset in zip(names, unique_names(names), offsets):
        if unique != name:
            kept.setdefault(name, []).append((unique, offset))
    issues = []
    for name, repeats in kept.items():
        shown = ", ".join(repr(unique) for unique, _ in repeats[:3]) + (", ..." if len(repeats) > 3 else "")
        issues.append(LogIssue("duplicate_name", f"{what} {name!r} {len(repeats) + 1} times: the repeats are "
                                                 f"kept as {kept_as}s {shown}", repeats[0][1]))
    return issues


def _cstring(data: bytes, pos: int, path: str) -> tuple[str, int]:
    end = data.find(b"\0", pos)
    if end < 0:
        raise LogFormatError(path, "header ends inside a name (no NUL terminator)", pos)
    try:
        return data[pos:end].decode("ascii"), end + 1
    except UnicodeDecodeError:
        raise LogFormatError(path, f"header name {data[pos:end][:40]!r} is not ASCII", pos) from None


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
        that promises more than the file holds (including more event types
        or variables than its remaining bytes could declare).
    """
    if not data:
        raise LogFormatError(path, "empty file")
    if data[0] != MAGIC:
        raise LogFormatError(path, f"not a uSD log: magic byte 0x{data[0]:02X}, expected 0x{MAGIC:02X}", 0)
    version = _u16(data, 1, path, "the version")
    if version not in (1, 2):
        raise LogFormatError(path, f"unsupported uSD log version {version}", 1)
    n_events = _u16(data, 3, path, "the number of event types")
    if n_events * _MIN_EVENT_BYTES > len(data) - 5:
        raise LogFormatError(path, f"header declares {n_events} event types, more than its remaining "
                                   f"{len(data) - 5} bytes can hold", 3)
    pos, events, seen = 5, [], set()
    issues: list[LogIssue] = []
    for _ in range(n_events):
        start = pos
        event_id = _u16(data, pos, path, "an event id")
        name, pos = _cstring(data, pos + 2, path)
        n_vars = _u16(data, pos, path, f"the variable count of {name!r}")
        if n_vars * _MIN_VARIABLE_BYTES > len(data) - pos - 2:
            raise LogFormatError(path, f"event {name!r} declares {n_vars} variables, more than the remaining "
                                       f"{len(data) - pos - 2} bytes can hold", pos)
        pos += 2
        variables, types, offsets = [], [], []
        for _ in range(n_vars):
            offsets.append(pos)
            decl, pos = _cstring(data, pos, path)
            match = _VAR_RE.match(decl)
            if match is None or match["type"] not in TYPE_CODES:
                raise LogFormatError(path, f"bad variable declaration {decl!r} in event {name!r}", offsets[-1])
            variables.append(match["name"])
            types.append(match["type"])
        if event_id in seen:
            raise LogFormatError(path, f"event id {event_id} declared twice", start)
        seen.add(event_id)
        issues += _repeats(variables, offsets, f"event {name!r} declares variable", "column")
        events.append(EventType(event_id, name, tuple(variables), tuple(types), start))
    issues += _repeats([ev.name for ev in events], [ev.offset for ev in events], "the header declares event name",
                       "stream")
    return UsdHeader(version, tuple(events), pos, tuple(issues))


def _doubling_chain(next_of: np.ndarray, start: int) -> np.ndarray:
    """Nodes on the chain from ``start`` to the sink (the last node), by pointer doubling."""
    sink = next_of.shape[0] - 1
    if start == sink:
        return np.empty(0, dtype=next_of.dtype)
    chain = np.array([start], dtype=next_of.dtype)
    jump = next_of
    while True:
        ahead = jump[chain]
        if ahead[-1] == sink:
            chain = np.concatenate([chain, ahead[: int(np.argmax(ahead == sink))]])
            return chain
        chain = np.concatenate([chain, ahead])
        jump = jump[jump]


def _runs(next_of: np.ndarray, start: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Runs of nodes that each lead to the following one: ``first``, ``last`` node
    of each run and ``exits``, the run its last node leads to (the sink: the
    number of runs). Runs begin at node 0, at ``start``, after every node that
    does not lead to the following one and wherever such a node leads."""
    sink = next_of.shape[0] - 1
    index_type = next_of.dtype
    jumps = np.flatnonzero(next_of[:-1] != np.arange(1, sink + 1, dtype=index_type))
    begins = np.zeros(sink + 1, dtype=bool)
    begins[next_of[jumps]] = True
    begins[jumps + 1] = True
    begins[[0, start]] = True
    first = np.flatnonzero(begins[:sink]).astype(index_type)
    last = np.append(first[1:] - 1, sink - 1).astype(index_type)
    exits = np.searchsorted(first, next_of[last]).astype(index_type)   # the sink -> len(first)
    return first, last, exits


def _record_chain(next_of: np.ndarray, start: int) -> np.ndarray:
    """Indices on the chain ``start, next[start], ...`` until the sink ``len(next_of) - 1``.

    ``next_of`` maps each node to another; the last node is the sink and maps
    to itself. Runs of nodes that each lead to the following one are
    contracted to one node first (the chain enters them at their first node
    and leaves at their last), then the contracted chain is found by pointer
    doubling: O(n log L) vectorised work, O(n) on a clean log.
    """
    index_type = next_of.dtype
    if start == next_of.shape[0] - 1:
        return np.empty(0, dtype=index_type)
    first, last, exits = _runs(next_of, start)
    runs = _doubling_chain(np.append(exits, first.shape[0]).astype(index_type),
                           int(np.searchsorted(first, start)))
    lengths = last[runs] - first[runs] + 1
    before = np.cumsum(lengths, dtype=index_type) - lengths
    return np.arange(int(lengths.sum()), dtype=index_type) + np.repeat(first[runs] - before, lengths)


def _chain_ends(next_of: np.ndarray) -> np.ndarray:
    """For every node but the sink, the last node of its chain before the sink
    (runs contracted as in :func:`_record_chain`, then pointer jumping)."""
    if next_of.shape[0] == 1:
        return np.empty(0, dtype=next_of.dtype)
    first, last, exits = _runs(next_of)
    n_runs = first.shape[0]
    end_run = np.where(exits == n_runs, np.arange(n_runs, dtype=exits.dtype), exits)
    while True:
        ahead = end_run[end_run]
        if np.array_equal(ahead, end_run):
            break
        end_run = ahead
    return np.repeat(last[end_run], last - first + 1)


@dataclass(frozen=True)
class _Candidates:
    """Offsets where a record of a known type starts and fits in the file
    (int32 indices unless the file is too large for them)."""

    offsets: np.ndarray     # byte offsets, sorted
    ends: np.ndarray        # offset + record length
    kinds: np.ndarray       # index into header.events (uint16)
    next_index: np.ndarray  # index of the candidate at `ends`, or the sink
    buf: np.ndarray = field(repr=False)  # the file's bytes
    version: int = 2

    @cached_property
    def timestamps(self) -> np.ndarray:
        """Raw timestamp ticks (uint64) of every candidate (only resynchronisation needs them)."""
        ts_size = 8 if self.version >= 2 else 4
        ts_bytes = np.lib.stride_tricks.sliding_window_view(self.buf, ts_size)[self.offsets + 2] \
            if self.offsets.size else np.empty((0, ts_size), np.uint8)
        return ts_bytes.view("<u8" if ts_size == 8 else "<u4").reshape(-1).astype(np.uint64)


#: u16 words compared at a time in the candidate search (the masks stay in cache).
_SEARCH_WORDS = 1 << 17
#: Up to this many ids are compared one at a time; more are looked up in a table.
_COMPARED_IDS = 6


def _plausible_time(version: int) -> tuple[int, int]:
    """``(k, limit)``: a record's u16 word ``k`` words after its id is below ``limit``
    when its timestamp is plausible (below :func:`_tick_limit`)."""
    return (4, 1) if version >= 2 else (2, 256)


def _tick_limit(version: int) -> int:
    """Timestamps at or above this are implausible: v2, 2^48 us (8.9 years) since boot;
    v1, 2^24 ms (4.6 hours)."""
    return 1 << 48 if version >= 2 else 1 << 24


def _id_tables(ids: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Lookup tables over every u16: the index of the id in ``ids`` (0 if none) and whether it is one."""
    kind_of = np.zeros(1 << 16, dtype=np.uint16)
    kind_of[ids] = np.arange(ids.shape[0])
    is_id = np.zeros(1 << 16, dtype=bool)
    is_id[ids] = True
    return kind_of, is_id


def _id_hits(data: bytes, ids: np.ndarray, start: int, index_type: type,
             time_check: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
    """Byte offsets ``o >= start``, ``o = start (mod 2)`` where one of the u16
    ``ids`` is stored and the word ``k`` words further is below ``limit``
    (``time_check = (k, limit)``, see :func:`_plausible_time`), sorted, and the
    index into ``ids`` of the id found there.
    """
    # a file cut right after its header (the parity may put ``start`` one byte past its end) has no records
    words = np.frombuffer(data, dtype="<u2", count=max(len(data) - start, 0) // 2, offset=min(start, len(data)))
    mask = np.empty(min(_SEARCH_WORDS, words.shape[0]), dtype=bool)
    scratch = np.empty_like(mask)
    kind_of, is_id = _id_tables(ids)
    found, kinds = [], []
    for first in range(0, words.shape[0], _SEARCH_WORDS):
        part = words[first : first + _SEARCH_WORDS]
        if ids.shape[0] <= _COMPARED_IDS:
            hit = np.equal(part, ids[0], out=mask[: part.shape[0]])
            for event_id in ids[1:]:
                hit |= np.equal(part, event_id, out=scratch[: part.shape[0]])
        else:
            hit = np.take(is_id, part, out=mask[: part.shape[0]])
        k, limit = time_check
        ahead = words[first + k : first + k + part.shape[0]]
        hit[: ahead.shape[0]] &= np.less(ahead, limit, out=scratch[: ahead.shape[0]])
        hit[ahead.shape[0] :] = False
        index = np.flatnonzero(hit)
        if ids.shape[0] > 1:
            kinds.append(np.take(kind_of, part[index]))
        found.append(index.astype(index_type) * 2 + (start + 2 * first))
    offsets = np.concatenate(found) if found else np.empty(0, index_type)
    kind = np.concatenate(kinds) if kinds else np.zeros(offsets.shape, np.uint16)
    return offsets, kind


def _candidates(data: bytes, buf: np.ndarray, header: UsdHeader, parities: tuple[int, ...] = (0, 1)) -> _Candidates:
    """Every candidate record start after the header with a plausible timestamp,
    or only those at offsets of the given ``parities`` (the chain from an offset
    keeps its parity when all record lengths are even)."""
    n = buf.shape[0]
    lengths = [ev.record_dtype(header.version).itemsize for ev in header.events]
    index_type = np.int32 if n + max(lengths, default=0) < 2**31 else np.int64
    lengths = np.array(lengths, dtype=index_type)
    ids = np.array([ev.event_id for ev in header.events], dtype=np.uint16)
    if ids.size:
        start = header.data_start
        time_check = _plausible_time(header.version)
        found = [_id_hits(data, ids, start + (parity - start) % 2, index_type, time_check) for parity in parities]
        offsets, kinds = found[0]
        if len(found) > 1:
            offsets = np.concatenate([f[0] for f in found])
            order = np.argsort(offsets, kind="stable")
            offsets, kinds = offsets[order], np.concatenate([f[1] for f in found])[order]
        ends = np.take(lengths, kinds)
        ends += offsets
        fits = ends <= n
        if not fits.all():
            offsets, kinds, ends = offsets[fits], kinds[fits], ends[fits]
    else:
        offsets = ends = np.empty(0, index_type)
        kinds = np.empty(0, np.uint16)
    m = offsets.shape[0]
    # mostly the next candidate; search for the others
    next_index = np.arange(1, m + 2, dtype=index_type)
    next_index[-2:] = m
    if m:
        np.copyto(next_index[:-2], m, where=offsets[1:] != ends[:-1])
        other = np.flatnonzero(next_index[:-1] == m)
        pos = np.searchsorted(offsets, ends[other])
        at = np.minimum(pos, m - 1)
        next_index[other] = np.where(offsets[at] == ends[other], pos, m)
    return _Candidates(offsets, ends, kinds, next_index, buf, header.version)


def _trusted_starts(cands: _Candidates, size: int, slack: int, bridge_end: np.ndarray) -> np.ndarray:
    """Whether each candidate starts a run of ``_RESYNC_RUN`` chained records (or a
    shorter run that ends exactly at the file's end or its 4-byte trailer) whose
    timestamps never go back by more than ``slack`` ticks: where resynchronisation
    may resume. Records of different event types are written slightly out of
    time order, hence the slack.

    ``bridge_end`` is, per candidate, the end of a record with an implausible
    timestamp that starts where the candidate ends (0: none). Such a record
    continues the run as it would among all candidates: later than any before
    it, it may be the run's last record or end the file, and nothing after it
    is within the slack.
    """
    sink = cands.offsets.shape[0]
    ts = np.append(cands.timestamps.astype(np.float64), np.inf)
    cur = np.arange(sink, dtype=cands.next_index.dtype)
    prev_ts = ts[:sink]
    ok = np.ones(sink, dtype=bool)
    ended = np.zeros(sink, dtype=bool)
    for step in range(_RESYNC_RUN - 1):
        nxt = cands.next_index[cur]
        stop = ~ended & (nxt == sink)
        bridged = bridge_end[cur]
        ok &= ~stop | (cands.ends[cur] >= size - 4) | (
            (bridged > 0) & ((step == _RESYNC_RUN - 2) | (bridged >= size - 4)))
        ended |= stop
        ok &= ended | (ts[nxt] >= prev_ts - slack)
        cur = np.where(ended, cur, nxt)
        prev_ts = ts[cur]
    return ok


def _bridge_ends(cands: _Candidates, lengths: np.ndarray, kind_of: np.ndarray, is_id: np.ndarray) -> np.ndarray:
    """Per candidate, the end of the record of a known type that starts where the
    candidate ends and fits, when that record is no candidate (its timestamp is
    implausible); 0 elsewhere."""
    buf = cands.buf
    out = np.zeros(cands.offsets.shape[0], dtype=cands.ends.dtype)
    at = np.flatnonzero((cands.next_index[:-1] == cands.offsets.shape[0]) & (cands.ends + 2 <= buf.shape[0]))
    start = cands.ends[at]
    word = buf[start].astype(np.uint16) | (buf[start + 1].astype(np.uint16) << 8)
    end = start + np.take(lengths, np.take(kind_of, word))
    known = np.take(is_id, word) & (end <= buf.shape[0])
    out[at[known]] = end[known]
    return out


def _walk(data: bytes, cands: _Candidates, header: UsdHeader, issues: list[LogIssue]) -> tuple[np.ndarray, np.ndarray]:
    """Offsets and kinds of the records, following the chain from the header and
    resynchronising after damage (each skip is listed in ``issues``).

    ``cands`` holds the candidates with a plausible timestamp, at every offset.
    Where the chain stops, a record of a known type that starts there and fits
    is still read (the record, its timestamp implausible, is dropped with an
    ``implausible_time`` issue, as a chain among all candidates would have it); elsewhere
    reading resumes at the first later candidate that starts a trusted run
    (:func:`_trusted_starts`) and is not earlier than the last record read by
    more than the slack (never at a record with an implausible timestamp:
    those are bytes of something else). Every chain's end and every trusted start are found
    once for the whole file, and the pieces are linked into one chain, so the
    work stays near-linear in the file's size however many places are damaged.
    """
    sink = cands.offsets.shape[0]
    tick_ns = 1000 if header.version >= 2 else 1_000_000
    ts_size = 8 if header.version >= 2 else 4
    slack = _RESYNC_SLACK_NS // tick_ns
    lengths = np.array([ev.record_dtype(header.version).itemsize for ev in header.events], dtype=cands.ends.dtype)
    kind_of, is_id = _id_tables(np.array([ev.event_id for ev in header.events], dtype=np.uint16))
    bridge_end = _bridge_ends(cands, lengths, kind_of, is_id)
    chain_end = _chain_ends(cands.next_index)
    trusted = np.flatnonzero(_trusted_starts(cands, len(data), slack, bridge_end))
    trusted_offsets = cands.offsets[trusted]
    ts = cands.timestamps.astype(np.float64)
    offset_type = cands.offsets.dtype.type    # a scalar of another type would make searchsorted copy the array
    starts: list[int] = []
    lasts: list[int] = []
    others: list[tuple[int, int]] = []        # (offset, kind) of records with an implausible timestamp
    pos, last_ts = header.data_start, 0.0
    while len(data) - pos > 4:
        first = int(np.searchsorted(cands.offsets, offset_type(pos)))
        if first < sink and cands.offsets[first] == pos:
            last = int(chain_end[first])
            starts.append(first)
            lasts.append(last)
            last_ts = ts[last]
            pos = int(cands.ends[last])
            continue
        word = int.from_bytes(data[pos : pos + 2], "little")
        if is_id[word] and pos + int(lengths[kind_of[word]]) <= len(data):
            others.append((pos, int(kind_of[word])))
            last_ts = float(int.from_bytes(data[pos + 2 : pos + 2 + ts_size], "little"))
            pos += int(lengths[kind_of[word]])
            continue
        resume = _resync(trusted, int(np.searchsorted(trusted_offsets, offset_type(pos + 1))), ts, last_ts - slack)
        if resume is None:
            break
        issues.append(LogIssue(
            "dropped_bytes",
            f"{int(cands.offsets[resume]) - pos} bytes at offset {pos} are no valid record "
            f"(unknown event id or corrupted data); skipped to the next valid record",
            pos,
        ))
        pos = int(cands.offsets[resume])
    offsets, kinds = cands.offsets[:0], cands.kinds[:0]
    if starts:
        linked = cands.next_index.copy()
        linked[lasts[:-1]] = starts[1:]
        chain = _record_chain(linked, starts[0])
        offsets, kinds = cands.offsets[chain], cands.kinds[chain]
    if others:
        at, kind = np.array(others).T
        where = np.searchsorted(offsets, at)
        offsets, kinds = np.insert(offsets, where, at), np.insert(kinds, where, kind)
    return offsets, kinds


def _resync(trusted: np.ndarray, first: int, ts: np.ndarray, earliest: float) -> int | None:
    """The first of ``trusted[first:]`` whose timestamp is at least ``earliest``,
    looked for in growing windows (what is passed over is never looked at again)."""
    width = 16
    while first < trusted.shape[0]:
        window = trusted[first : first + width]
        ok = np.flatnonzero(ts[window] >= earliest)
        if ok.size:
            return int(window[ok[0]])
        first += width
        width *= 4
    return None


def _clean_chain(data: bytes, cands: _Candidates, header: UsdHeader) -> np.ndarray | None:
    """The chain from the header when it runs to the trailer without damage
    (what :func:`_walk` would find, without the timestamps), else ``None``."""
    if len(data) - header.data_start <= 4:
        return np.empty(0, dtype=np.int64)
    first = int(np.searchsorted(cands.offsets, header.data_start))
    if first == cands.offsets.shape[0] or cands.offsets[first] != header.data_start:
        return None
    chain = _record_chain(cands.next_index, first)
    return chain if len(data) - int(cands.ends[chain[-1]]) <= 4 else None


#: Bytes of records gathered at a time, so that their columns are split off in cache.
_BLOCK_BYTES = 1 << 19


def _decode(buf: np.ndarray, offsets: np.ndarray, dtype: np.dtype,
            plans: tuple[ColumnPlan, ...]) -> tuple[np.ndarray, list[np.ndarray]]:
    """The timestamps and the columns of the records at ``offsets``, the values
    converted as ``plans`` say (as :func:`ident.logs.flightlog.make_stream` would).

    The records are gathered a block at a time and each column is written from
    the block while it is in cache.
    """
    n = offsets.shape[0]
    ticks = np.empty(n, dtype["__ts"])
    columns = [np.empty(n, dtype[f"v{i}"] if plan.scale is None else np.float64) for i, plan in enumerate(plans)]
    if n:
        # every offset as the start of one opaque record (copied whole by a gather)
        at_offset = np.ndarray((buf.shape[0] - dtype.itemsize + 1,), np.dtype((np.void, dtype.itemsize)), buf,
                               strides=(1,))
        block = max(1, _BLOCK_BYTES // dtype.itemsize)
        for start in range(0, n, block):
            records = at_offset[offsets[start : start + block]].view(dtype)
            stop = start + records.shape[0]
            ticks[start:stop] = records["__ts"]
            for i, (plan, column) in enumerate(zip(plans, columns)):
                if plan.scale is None:
                    column[start:stop] = records[f"v{i}"]
                else:
                    np.multiply(records[f"v{i}"], plan.scale, out=column[start:stop], dtype=np.float64)
    return ticks, columns


def _members(kinds: np.ndarray, n_types: int) -> list[np.ndarray | None]:
    """Per event type, the positions in ``kinds`` of its records (``None``: all of them)."""
    if n_types <= 1:
        return [None] * n_types
    if n_types <= 8:    # a mask per type costs less than sorting
        return [np.flatnonzero(kinds == k) for k in range(n_types)]
    order = np.argsort(kinds, kind="stable")
    bounds = np.searchsorted(kinds[order], np.arange(n_types + 1))
    return [order[bounds[k] : bounds[k + 1]] for k in range(n_types)]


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
        to canonical SI units by :data:`ident.logs.schema.CRAZYFLIE_SIGNALS`.

    Raises
    ------
    LogFormatError
        When the header cannot be read (nothing is recoverable then).
    """
    path = str(path)
    data = Path(path).read_bytes()
    header = parse_header(data, path)
    buf = np.frombuffer(data, dtype=np.uint8)
    issues: list[LogIssue] = list(header.issues)
    # First the chain from the header, at its parity when all record lengths are
    # even; unless it runs to the trailer, every offset is searched and the walk
    # resynchronises after the damage.
    even = all(ev.record_dtype(header.version).itemsize % 2 == 0 for ev in header.events)
    cands = _candidates(data, buf, header, (header.data_start % 2,) if even else (0, 1))
    chain = _clean_chain(data, cands, header)
    if chain is None:
        if even:
            cands = _candidates(data, buf, header)
        offsets, kinds = _walk(data, cands, header, issues)
    elif chain.shape[0] == cands.offsets.shape[0]:   # every candidate is a record (the chain is in order)
        offsets, kinds = cands.offsets, cands.kinds
    else:
        offsets, kinds = cands.offsets[chain], cands.kinds[chain]
    lengths = [ev.record_dtype(header.version).itemsize for ev in header.events]
    end = int(offsets[-1]) + lengths[int(kinds[-1])] if offsets.size else header.data_start
    tail = len(data) - end
    if tail == 4:
        stored = int.from_bytes(data[end:], "little")
        computed = zlib.crc32(memoryview(data)[:end])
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

    tick_ns = 1000 if header.version >= 2 else 1_000_000
    streams: dict[str, Stream] = {}
    for ev, name, members in zip(header.events, unique_names([ev.name for ev in header.events]),
                                 _members(kinds, len(header.events))):
        at = offsets if members is None else offsets[members]
        dtype = ev.record_dtype(header.version)
        columns = unique_names(ev.variables)
        plans = plan_columns({column: dtype[f"v{i}"] for i, column in enumerate(columns)}, CRAZYFLIE_SIGNALS)
        if columns != list(ev.variables):   # suffixed repeats keep the file's name as their raw name
            plans = tuple(replace(plan, column=replace(plan.column, raw=var)) for plan, var in zip(plans, ev.variables))
        ticks, values = _decode(buf, at, dtype, plans)
        implausible = ticks >= _tick_limit(header.version)
        if implausible.any():        # a damaged timestamp where the chain ends (elsewhere a clock spike)
            issues.append(LogIssue(
                "implausible_time",
                f"stream {name!r}: {int(implausible.sum())} record(s) with a timestamp beyond "
                f"{_tick_limit(header.version)} ticks since boot were dropped",
                int(at[np.argmax(implausible)]),
            ))
            ticks, values = ticks[~implausible], [column[~implausible] for column in values]
        if not np.all(ticks[1:] >= ticks[:-1]):    # else monotonic_mask keeps every record
            keep = monotonic_mask(ticks)
            issues.append(LogIssue(
                "non_monotonic",
                f"stream {name!r}: {int((~keep).sum())} record(s) with a timestamp out of order "
                "were dropped",
                int(at[np.argmin(keep)]),
            ))
            ticks, values = ticks[keep], [column[keep] for column in values]
        t_ns = ticks.astype(np.int64)
        t_ns *= tick_ns
        by_name = {}
        for plan, column in zip(plans, values):
            column.flags.writeable = False          # private arrays: the Stream keeps them as they are
            by_name[plan.column.name] = column
        t_ns.flags.writeable = False
        streams[name] = Stream(name, t_ns, tuple(plan.column for plan in plans), by_name)
    if sha256 is None:
        sha256 = hashlib.sha256(data).hexdigest()
    return FlightLog(streams, LogMeta(path, f"usd-v{header.version}", sha256, tuple(issues)))
