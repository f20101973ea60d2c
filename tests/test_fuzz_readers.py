"""Fuzzing every reader with hypothesis: damaged copies of small crafted files.

Each example damages a small valid file of one format (cut short, bytes
flipped, inserted, deleted, zeroed, duplicated or overwritten, one to four
times) and reads it with ``read_log`` and with ``quadid ingest``. What must
hold for every example:

* reading ends in a :class:`FlightLog` or a :class:`LogFormatError`, nothing else;
* the error message, and every issue's, is one printable line;
* a log read exports to Parquet and loads back unchanged (names unique, JSON strict);
* ``quadid ingest`` exits 0 or 1, with exactly one line on stderr when 1;
* no read takes more than :data:`CPU_LIMIT_S` seconds of CPU.

The uSD reader has its own fuzzing in ``test_readers_usd.py``.
"""

from __future__ import annotations

import contextlib
import io
import os
import shutil
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from ident import read_log
from ident.errors import LogFormatError
from ident.logs.flightlog import FlightLog
from ident.logs.writers.cfclient_csv import write_cfclient_csv
from ident.logs.writers.dataflash import flight_types, write_dataflash
from ident.logs.writers.firmware_vars import random_firmware_log
from ident.logs.writers.mcap import McapChannel, flight_channels, write_mcap
from ident.logs.writers.tlog import flight_messages, write_tlog
from ident.logs.writers.ulog import flight_topics, write_ulog
from quadid.cli import main

#: Examples per format (the whole file stays under a minute of CPU); ``QUADID_FUZZ_EXAMPLES`` asks for more,
#: drawn at random instead of the fixed sequence.
EXAMPLES = int(os.environ.get("QUADID_FUZZ_EXAMPLES", "100"))
#: Longest a damaged small file may take to read [s of CPU].
CPU_LIMIT_S = 5.0
FUZZ = settings(max_examples=EXAMPLES, deadline=None, derandomize="QUADID_FUZZ_EXAMPLES" not in os.environ,
                database=None,
                suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])


def _cfclient(path: Path) -> None:
    log = random_firmware_log(25)
    cols = {k: log[k] for k in ("gyro.x", "gyro.y", "gyro.z", "acc.z", "motor.m1", "pm.vbat")}
    write_cfclient_csv(path, (log["timestamp_us"] // 1000).astype(np.int64), cols)


def _table_frame() -> pd.DataFrame:
    t = np.arange(25) * 0.01
    return pd.DataFrame({"t": t, "imu_gyro_x": np.sin(t), "gyro_x": np.cos(t), "raw.gyro_x": t,
                         "motor_motor_m1": np.arange(25) * 100})


def _csv(path: Path) -> None:
    _table_frame().to_csv(path, index=False)


def _parquet(path: Path) -> None:
    _table_frame().to_parquet(path)


def _mcap(path: Path) -> None:
    log = random_firmware_log(12)
    t = np.asarray(log["timestamp_us"], dtype=np.int64) * 1000
    wide = [{"a": {"b": i}, "a.b": -i, "publish_time_ns": i, "x": [1.5] * (i % 4), "s": "t" * i}
            for i in range(len(t))]
    write_mcap(path, [*flight_channels(log)[:2], McapChannel("/json", "json", t, wide)], chunk_size=600)


def _dataflash(path: Path) -> None:
    write_dataflash(path, flight_types(random_firmware_log(12)))


def _tlog(path: Path) -> None:
    write_tlog(path, flight_messages(random_firmware_log(12)))


def _ulog(path: Path) -> None:
    write_ulog(path, flight_topics(random_firmware_log(12)))


#: name -> (file suffix, the format read_log is told, writer of the valid file)
FORMATS = {
    "cfclient-csv": (".csv", "cfclient-csv", _cfclient),
    "table-csv": (".csv", "table", _csv),
    "table-parquet": (".parquet", "table", _parquet),
    "mcap": (".mcap", "mcap", _mcap),
    "dataflash": (".bin", "dataflash", _dataflash),
    "tlog": (".tlog", "tlog", _tlog),
    "ulog": (".ulg", "ulog", _ulog),
}

_where = st.floats(0.0, 1.0)
_MUTATIONS = st.one_of(
    st.tuples(st.just("cut"), _where),
    st.tuples(st.just("flip"), _where, st.integers(1, 255)),
    st.tuples(st.just("insert"), _where, st.binary(min_size=1, max_size=24)),
    st.tuples(st.just("delete"), _where, st.integers(1, 64)),
    st.tuples(st.just("zero"), _where, st.integers(1, 256)),
    st.tuples(st.just("repeat"), _where, st.integers(1, 128)),
    st.tuples(st.just("overwrite"), _where, st.sampled_from([b"\xff" * 8, b"\x00\x00\x00\x80", b"\n\n,",
                                                              b"nan,inf,", b"\xa3\x95\x80", b"\xfd\xff",
                                                              b"99999999999999999999"])),
)


def damage(data: bytes, mutations: list[tuple]) -> bytes:
    """``data`` with the mutations applied in order (positions as fractions of the current length)."""
    blob = bytearray(data)
    for kind, where, *arg in mutations:
        i = min(int(where * len(blob)), max(len(blob) - 1, 0))
        if kind == "cut":
            del blob[max(i, 1):]
        elif kind == "flip" and blob:
            blob[i] ^= arg[0]
        elif kind == "insert":
            blob[i:i] = arg[0]
        elif kind == "delete":
            del blob[i:i + arg[0]]
        elif kind == "zero":
            blob[i:i + arg[0]] = bytes(len(blob[i:i + arg[0]]))
        elif kind == "repeat":
            blob[i:i] = blob[i:i + arg[0]]
        elif kind == "overwrite":
            blob[i:i + len(arg[0])] = arg[0]
    return bytes(blob)


def _one_line(text: str) -> bool:
    return "\n" not in text and "\r" not in text and text.isprintable()


def check_damaged(path: Path, fmt: str, out: Path) -> None:
    """The properties of the module docstring for one damaged file."""
    start = time.process_time()
    try:
        log = read_log(path, format=fmt)
    except LogFormatError as exc:
        assert _one_line(str(exc)), repr(str(exc))
        log = None
    assert time.process_time() - start < CPU_LIMIT_S
    if log is not None:
        assert all(_one_line(i.message) for i in log.issues)
        back = FlightLog.from_parquet(log.to_parquet(out))
        assert list(back.streams) == list(log.streams)
        for name, stream in log.streams.items():
            other = back.stream(name)
            assert [c.name for c in other.columns] == [c.name for c in stream.columns]
            assert np.array_equal(other.t_ns, stream.t_ns)
    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        code = main(["ingest", str(path), "--format", fmt])
    assert code == (1 if log is None else 0)
    if code == 1:
        lines = err.getvalue().splitlines()
        assert len(lines) == 1 and _one_line(lines[0]) and "Traceback" not in lines[0]


class _Files(dict):
    """The valid files' bytes by format (shown short in hypothesis's reports)."""

    def __repr__(self) -> str:
        return f"<valid files of {', '.join(self)}>"


@pytest.fixture(scope="module")
def valid_files(tmp_path_factory: pytest.TempPathFactory) -> _Files:
    folder = tmp_path_factory.mktemp("valid")
    out = _Files()
    for name, (suffix, fmt, write) in FORMATS.items():
        path = folder / f"valid{suffix}"
        write(path)
        assert read_log(path, format=fmt).issues == (), name     # the base file is clean
        out[name] = path.read_bytes()
    return out


@pytest.mark.parametrize("name", list(FORMATS))
@FUZZ
@given(mutations=st.lists(_MUTATIONS, min_size=1, max_size=4))
def test_damaged_files_are_read_or_refused_in_one_line(name, mutations, valid_files, tmp_path) -> None:
    suffix, fmt, _ = FORMATS[name]
    path = tmp_path / f"damaged{suffix}"
    path.write_bytes(damage(valid_files[name], mutations))
    export = tmp_path / "export"
    shutil.rmtree(export, ignore_errors=True)
    check_damaged(path, fmt, export)
