"""Reader for PX4 ULog files (``.ulg``), through ``pyulog``.

Every logged topic instance becomes a stream: ``sensor_combined`` for
instance 0, ``sensor_combined[1]`` for instance 1, ... on its ``timestamp``
field (microseconds since boot) as int64 ns. Fields keep ``pyulog``'s names,
array elements included (``gyro_rad[0]``); canonical signals come from
:data:`ULOG_SIGNALS` (PX4 already logs FRD/NED in SI units) and an optional
user ``mapping``.

``pyulog`` skips what it cannot parse and only sets a flag; this reader also
walks the message framing itself, so a file cut inside a message is reported
with the offset of that message. Logger dropouts recorded in the file are
listed as issues too. ``pyulog``'s prints are captured, never shown.
"""

from __future__ import annotations

import contextlib
import io
import mmap
import struct
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
from pyulog import ULog

from ident.errors import LogFormatError
from ident.logs.flightlog import FlightLog, LogIssue, LogMeta, Stream, make_stream, unique_name
from ident.logs.schema import SignalSpec
from ident.logs.readers.timing import monotonic_mask
from ident.logs.readers.usermap import signals_for, user_mapping
from ident.modelio import file_sha256

MAGIC = b"ULog\x01\x12\x35"
_HEADER_BYTES = 16
#: Type bytes of ULog messages (flag bits, format, info, multi info, parameter, default, add/remove
#: subscription, data, logging, tagged logging, sync, dropout).
_MESSAGE_TYPES = frozenset(b"BFIMPQARDLCSO")


def _vector(field: str, target: str, n: int = 3) -> dict[str, SignalSpec]:
    return {f"{field}[{i}]": SignalSpec(f"{target}_{a}") for i, a in enumerate("xyz"[:n])}


#: ULog topic -> {field: canonical signal}.
ULOG_SIGNALS: Mapping[str, Mapping[str, SignalSpec]] = {
    "sensor_combined": {**_vector("gyro_rad", "gyro"), **_vector("accelerometer_m_s2", "acc")},
    "vehicle_angular_velocity": _vector("xyz", "gyro"),
    "actuator_outputs": {f"output[{i - 1}]": SignalSpec(f"pwm_{i}") for i in range(1, 5)},
    "battery_status": {"voltage_v": SignalSpec("vbat"), "voltage_filtered_v": SignalSpec("vbat")},
    "vehicle_attitude": {f"q[{i}]": SignalSpec(f"quat_{a}") for i, a in enumerate("wxyz")},
    "vehicle_local_position": {
        **{a: SignalSpec(f"pos_{b}") for a, b in zip("xyz", "ned")},
        **{f"v{a}": SignalSpec(f"vel_{b}") for a, b in zip("xyz", "ned")},
    },
}


def head_problem(head: bytes, path: object = None) -> tuple[str, int] | None:
    """Why ``head`` cannot start a ULog file (``(reason, offset)``), or ``None``."""
    if not head:
        return "empty file", 0
    if not head.startswith(MAGIC):
        return f"not a ULog file (first bytes {head[:len(MAGIC)].hex()})", 0
    return None


def _framing_end(path: str, size: int) -> int | None:
    """Offset where a message cut by the end of the file starts, or ``None`` when none is.

    The walk stops at the first header whose type is no ULog message type:
    from there on the file is damaged (``pyulog`` resynchronises and says so),
    not cut, and walking damaged bytes three at a time would cost more than
    reading them. The file is mapped, not read.
    """
    if size <= _HEADER_BYTES:
        return None
    pos = _HEADER_BYTES
    with open(path, "rb") as fh, mmap.mmap(fh.fileno(), 0, access=mmap.ACCESS_READ) as data:
        unpack = struct.Struct("<HB").unpack_from
        while pos + 3 <= size:
            msg_size, msg_type = unpack(data, pos)
            if msg_type not in _MESSAGE_TYPES:
                return None
            if pos + 3 + msg_size > size:
                return pos
            pos += 3 + msg_size
    return pos if pos < size else None


def read(
    path: str | Path,
    *,
    sha256: str | None = None,
    mapping: Mapping[str, SignalSpec] | Sequence[str] | None = None,
) -> FlightLog:
    """Read a PX4 ULog file.

    Parameters
    ----------
    path
        The ``.ulg`` file.
    sha256
        The file's sha256, if the caller already computed it.
    mapping
        User map to canonical signals (``{"<topic>.<field>": SignalSpec}``
        or ``canonical=<topic>.<field>[*scale]`` entries), winning over
        :data:`ULOG_SIGNALS`.

    Returns
    -------
    FlightLog
        One stream per topic instance, in order of name and instance; format ``ulog``.

    Raises
    ------
    LogFormatError
        When the header is missing or invalid, or ``pyulog`` rejects the file.
    """
    path = str(path)
    size = Path(path).stat().st_size
    with open(path, "rb") as fh:
        problem = head_problem(fh.read(len(MAGIC)))
    if problem is not None:
        raise LogFormatError(path, *problem)
    user = user_mapping(mapping)
    captured = io.StringIO()
    with contextlib.redirect_stdout(captured), contextlib.redirect_stderr(captured):
        try:
            ulog = ULog(path, disable_str_exceptions=True)
        except Exception as exc:  # noqa: BLE001 - pyulog raises anything on a damaged definitions section
            raise LogFormatError(path, f"pyulog cannot read it ({type(exc).__name__}: {exc})", 0) from None
    issues: list[LogIssue] = []
    if ulog.file_corruption:
        issues.append(LogIssue(
            "corrupted",
            "pyulog found corrupted messages and skipped them (to the next sync marker where there is one)",
        ))
    end = _framing_end(path, size)
    if end is not None:
        issues.append(LogIssue(
            "truncated",
            f"the file ends {size - end} bytes into a message at offset {end}; it was dropped",
            end,
        ))
    if ulog.dropouts:
        lost_ms = sum(int(d.duration) for d in ulog.dropouts)
        issues.append(LogIssue(
            "dropouts",
            f"the logger recorded {len(ulog.dropouts)} dropout(s), {lost_ms} ms of data lost in total",
        ))
    streams: dict[str, Stream] = {}
    for d in sorted(ulog.data_list, key=lambda d: (d.name, d.multi_id)):
        name = unique_name(d.name if d.multi_id == 0 else f"{d.name}[{d.multi_id}]", streams)
        if "timestamp" not in d.data:
            issues.append(LogIssue("no_time", f"topic {name!r} has no timestamp field and was skipped"))
            continue
        t_ns = d.data["timestamp"].astype(np.int64) * 1000
        keep = monotonic_mask(t_ns)
        if not keep.all():
            issues.append(LogIssue(
                "non_monotonic",
                f"stream {name!r}: {int((~keep).sum())} message(s) with a timestamp out of order were dropped",
            ))
        raw = {k: np.asarray(v)[keep] for k, v in d.data.items() if k != "timestamp"}
        signals = signals_for((name, d.name), ULOG_SIGNALS.get(d.name, {}), user)
        streams[name] = make_stream(name, t_ns[keep], raw, signals)
    if sha256 is None:
        sha256 = file_sha256(path)
    return FlightLog(streams, LogMeta(path, "ulog", sha256, tuple(issues)))
