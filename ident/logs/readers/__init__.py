"""Readers of flight-log formats, reached through :func:`read_log`.

Each reader module has ``read(path, *, sha256=None, ...) -> FlightLog`` and,
when its format has a recognisable start, ``head_problem(head, path)``, which
says why the first bytes cannot start such a file (``(reason, offset)``) or
returns ``None``. The format is chosen by magic bytes first, then by the
file's extension, unless named explicitly.

:func:`read_log` checks the first bytes against the format before anything
else (a gigabyte of zeros named ``.bin`` is refused at once, without reading
it), hashes the file in chunks (memory does not grow with its size), and
refuses a file that changed while it was read, so the sha256 recorded is that
of the bytes the reader parsed.
"""

from __future__ import annotations

import hashlib
import importlib
import os
from pathlib import Path
from types import ModuleType
from typing import TYPE_CHECKING

from ident.errors import LogFormatError

if TYPE_CHECKING:
    from ident.logs.flightlog import FlightLog

#: Format name -> reader module (relative to this package).
READERS: dict[str, str] = {
    "usd": "usd",
    "cfclient-csv": "cfclient_csv",
    "table": "table",
    "mcap": "mcap",
    "dataflash": "dataflash",
    "tlog": "tlog",
    "ulog": "ulog",
}
#: (magic prefix, format), checked in order.
MAGIC: tuple[tuple[bytes, str], ...] = (
    (b"\xbc\x01\x00", "usd"),
    (b"\xbc\x02\x00", "usd"),
    (b"Timestamp,", "cfclient-csv"),
    (b"PAR1", "table"),
    (b"\x89MCAP0\r\n", "mcap"),
    (b"ULog\x01\x12\x35", "ulog"),
    (b"\xa3\x95\x80", "dataflash"),
)
#: Bytes :func:`read_log` looks at before reading a file.
HEAD_BYTES = 4096
#: Chunk size of the hash [bytes].
HASH_CHUNK = 1 << 20
#: File extension -> format, when no magic matched.
EXTENSIONS: dict[str, str] = {".usd": "usd", ".csv": "table", ".parquet": "table",
                              ".mcap": "mcap", ".bin": "dataflash", ".tlog": "tlog", ".ulg": "ulog"}


def detect_format(path: str | Path) -> str:
    """The format of a file, by magic bytes first, then by extension.

    Raises
    ------
    LogFormatError
        If the file is empty or of no known format.
    """
    path = Path(path)
    with open(path, "rb") as fh:
        head = fh.read(64)
    if not head:
        raise LogFormatError(str(path), "empty file")
    for magic, name in MAGIC:
        if head.startswith(magic):
            return name
    if path.suffix.lower() in EXTENSIONS:
        return EXTENSIONS[path.suffix.lower()]
    raise LogFormatError(str(path), f"unknown log format (first bytes {head[:8].hex()}); name the format explicitly (--format)")


def _reader(name: str) -> ModuleType:
    if name not in READERS:
        raise LogFormatError("<format>", f"unknown format {name!r}; known: {', '.join(sorted(READERS))}")
    module = READERS[name]
    return importlib.import_module(module if "." in module else f"{__name__}.{module}")


def _identity(st: os.stat_result) -> tuple[int, ...]:
    return (st.st_dev, st.st_ino, st.st_size, st.st_mtime_ns, st.st_ctime_ns)


def read_log(path: str | Path, format: str | None = None, **options) -> FlightLog:
    """Read any supported flight log into a :class:`FlightLog`.

    Parameters
    ----------
    path
        The log file.
    format
        Force a format (a key of :data:`READERS`) instead of detecting it.
    **options
        Passed to the reader (e.g. ``layout=`` for tables).

    Raises
    ------
    LogFormatError
        When the file is unreadable, does not start like its format, or
        changed while it was read; recoverable damage is listed in
        ``log.meta.issues`` instead.
    """
    path = Path(path)
    if path.is_dir():
        raise LogFormatError(str(path), "is a folder, not a log file")
    name = format or detect_format(path)
    reader = _reader(name)
    with open(path, "rb") as fh:
        before = _identity(os.fstat(fh.fileno()))
        head = fh.read(HEAD_BYTES)
        check = getattr(reader, "head_problem", None)
        problem = ("empty file", 0) if not head else None if check is None else check(head, path)
        if problem is not None:
            raise LogFormatError(str(path), *problem)
        digest = hashlib.sha256(head)
        while block := fh.read(HASH_CHUNK):
            digest.update(block)
    log = reader.read(path, sha256=digest.hexdigest(), **options)
    if _identity(os.stat(path)) != before:
        raise LogFormatError(str(path), "the file changed while it was being read; read it again")
    return log
