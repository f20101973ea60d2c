"""Each hostile input of the audit (issue 15), crafted here: recovered and listed, or refused in one line."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
import tracemalloc
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

import ident.logs.readers.table as table_reader
from ident.logs.readers.table import TableLayout
from ident import read_log
from ident.errors import LogFormatError
from ident.logs.flightlog import FlightLog
from ident.logs.writers.dataflash import DataFlashType, write_dataflash
from ident.logs.writers.firmware_vars import random_firmware_log
from ident.logs.writers.mcap import McapChannel, write_mcap
from ident.logs.writers.tlog import flight_messages, write_tlog
from quadid.cli import main

REPO = Path(__file__).resolve().parents[1]


def _kinds(log: FlightLog) -> list[str]:
    return [i.kind for i in log.issues]


def _round_trip(log: FlightLog, folder: Path) -> FlightLog:
    back = FlightLog.from_parquet(log.to_parquet(folder))
    for name, s in log.streams.items():
        assert [c.name for c in back.stream(name).columns] == [c.name for c in s.columns]
    return back


# ----------------------------------------------------------------------------- CSV


def test_csv_time_beyond_int64_is_dropped_as_bad_time_not_wrapped(tmp_path: Path) -> None:
    path = tmp_path / "t.csv"
    path.write_text("t,x\n0.0,1\n0.01,2\n99999999999999999999,3\n9223372037,4\n0.04,5\n")
    log = read_log(path)
    assert _kinds(log) == ["bad_time"] and log.issues[0].offset == 4
    assert log.stream("t").rows == 3 and list(log.stream("t")["x"]) == [1, 2, 5]
    ns = tmp_path / "ns.csv"                              # 19-digit times in ns fit, one more does not
    ns.write_text("t_ns,x\n1772421674099759102,1\n9223372036854775807,2\n9223372036854775808,3\n")
    log = read_log(ns)
    assert list(log.stream("ns").t_ns) == [1772421674099759102, 9223372036854775807] and _kinds(log) == ["bad_time"]


def test_one_bad_byte_costs_one_row(tmp_path: Path) -> None:
    path = tmp_path / "enc.csv"
    path.write_bytes(b"t,x\n0.0,1\n0.01,\xff\xfe2\n0.02,3\n")
    log = read_log(path)
    assert _kinds(log) == ["bad_encoding"] and log.issues[0].offset == 3
    assert list(log.stream("enc")["x"]) == [1, 3]
    header = tmp_path / "header.csv"
    header.write_bytes(b"t,\xffx\n0.0,1\n")
    with pytest.raises(LogFormatError, match="header line is not UTF-8"):
        read_log(header)


def test_a_csv_cut_inside_its_last_cell_drops_that_row(tmp_path: Path) -> None:
    path = tmp_path / "cut.csv"
    path.write_text("t,x\n0.0,1.2345\n0.01,2.3456\n0.02,3.4")
    log = read_log(path)
    assert _kinds(log) == ["truncated"] and log.issues[0].offset == 4
    assert list(log.stream("cut")["x"]) == [1.2345, 2.3456]


def test_colliding_names_are_made_unique_in_csv_parquet_mcap_and_dataflash(tmp_path: Path) -> None:
    csv = tmp_path / "c.csv"
    csv.write_text("t,raw.gyro_x#2,gyro_x,raw.gyro_x,t_ns,x,x,\n" + "".join(f"{i / 100},1,2,3,4,5,6,7\n"
                                                                          for i in range(5)))
    log = read_log(csv)
    names = [c.name for c in log.stream("c").columns]
    assert len(set(names)) == len(names) == 7 and "renamed_column" in _kinds(log)
    _round_trip(log, tmp_path / "c")

    pqt = tmp_path / "p.parquet"
    pq.write_table(pa.Table.from_arrays([pa.array([0.0, 0.01, 0.02]), pa.array([1, 2, 3]), pa.array([4, 5, 6]),
                                         pa.array([7, 8, 9])], names=["t", "t_ns", "x", "x"]), pqt)
    log = read_log(pqt, layout=TableLayout("t"))
    assert sorted(c.name for c in log.stream("p").columns) == ["raw.t_ns", "x", "x#2"]
    _round_trip(log, tmp_path / "p")

    mcap = tmp_path / "m.mcap"
    msgs = [{"a": {"b": i}, "a.b": -i, "publish_time_ns": 5, "gyro_x": 1, "raw.gyro_x": 2} for i in range(4)]
    write_mcap(mcap, [McapChannel("/j", "json", np.arange(1, 5) * 1000, msgs, np.arange(1, 5) * 10),
                      McapChannel("/j#1", "json", np.arange(1, 5) * 1000, msgs)])
    log = read_log(mcap)
    assert len(log.streams) == 2
    j = log.stream("/j")
    names = [c.name for c in j.columns]
    assert len(set(names)) == len(names) and "publish_time_ns" in names and "publish_time_ns#2" in names
    _round_trip(log, tmp_path / "m")

    df = tmp_path / "d.bin"
    write_dataflash(df, [DataFlashType(130, "ABC", "Qfff", ("TimeUS", "V", "V", "V.0"),
                                       [(i * 1000, 1.0, 2.0, 3.0) for i in range(5)])])
    log = read_log(df)
    assert [c.name for c in log.stream("ABC").columns] == ["V", "V#2", "V.0"]
    assert list(log.stream("ABC")["V#2"]) == [2.0] * 5
    _round_trip(log, tmp_path / "d")


# ----------------------------------------------------------------------------- Parquet


@pytest.mark.parametrize("column, rows, kinds", [
    (pa.array(["0.0", "0.01", "x", "0.03"]), 3, ["bad_row"]),
    (pa.array(pd.to_datetime(["2024-01-01", "2024-01-02", None, "2024-01-04"])), 3, ["bad_row"]),
    (pa.array(pd.to_datetime(["2024-01-01", "2024-01-02", "2024-01-03", "2024-01-04"]).tz_localize("UTC")), 4, []),
    (pa.array(np.array([0, 1, 2, 2**64 - 1], dtype=np.uint64)), 3, ["bad_time"]),
], ids=["string", "timestamp", "timestamp-tz", "uint64"])
def test_parquet_time_columns_of_any_type(tmp_path: Path, column, rows: int, kinds: list[str]) -> None:
    path = tmp_path / "t.parquet"
    pq.write_table(pa.table({"t": column, "x": [1.0, 2.0, 3.0, 4.0]}), path)
    log = read_log(path)
    assert log.stream("t").rows == rows and _kinds(log) == kinds


def test_a_parquet_time_column_of_lists_is_refused_in_one_line(tmp_path: Path) -> None:
    path = tmp_path / "l.parquet"
    pq.write_table(pa.table({"t": pa.array([[1], [2]]), "x": [1.0, 2.0]}), path)
    with pytest.raises(LogFormatError, match="time column 't' holds ndarray values"):
        read_log(path)


@pytest.mark.parametrize("metadata", [b'{"index_columns": ["gone"], "columns": 5}', b"\xff\xfe{", b"[" * 5000])
def test_damaged_pandas_metadata_is_ignored_and_listed(tmp_path: Path, metadata: bytes) -> None:
    path = tmp_path / "m.parquet"
    pq.write_table(pa.table({"t": [0.0, 0.01, 0.02], "x": [1.0, 2.0, 3.0]}).replace_schema_metadata(
        {b"pandas": metadata}), path)
    log = read_log(path)
    assert _kinds(log) == ["bad_metadata"] and list(log.stream("m")["x"]) == [1.0, 2.0, 3.0]


# ----------------------------------------------------------------------------- DataFlash, MCAP, tlog


def test_one_bad_fmt_record_costs_its_type_only(tmp_path: Path) -> None:
    path = tmp_path / "f.bin"
    write_dataflash(path, [DataFlashType(130, "IMU", "Qff", ("TimeUS", "GyrX", "GyrY"),
                                         [(i * 1000, 0.1 * i, 0.2) for i in range(20)]),
                           DataFlashType(131, "BAT", "Qf", ("TimeUS", "Volt"), [(i * 1000 + 5, 4.0) for i in range(20)])])
    data = bytearray(path.read_bytes())
    data[data.find(b"Qff") + 1] = ord("!")                  # a format character pymavlink does not know
    path.write_bytes(bytes(data))
    log = read_log(path)
    assert _kinds(log) == ["bad_format"] and "IMU" in log.issues[0].message
    assert log.stream("BAT").rows == 20 and "IMU" not in log.streams
    data = bytearray(path.read_bytes())
    data[data.find(b"Q!f") + 1] = ord("f")
    data[data.find(b"\xa3\x95\x80\x82") + 4] = 0          # IMU's FMT declares 0 bytes: pymavlink looped for ever
    path.write_bytes(bytes(data))
    log = read_log(path)
    assert "bad_format" in _kinds(log) and "declared length 0" in log.issues[-1].message
    assert log.stream("BAT").rows == 20


def test_wide_json_messages_cost_bounded_time_and_memory(tmp_path: Path) -> None:
    path = tmp_path / "wide.mcap"
    write_mcap(path, [McapChannel("/w", "json", np.arange(1, 301) * 1000,
                                  [{f"k{i}_{j}": 0 for j in range(300)} for i in range(300)])])
    assert path.stat().st_size < 70_000
    tracemalloc.start()
    start = time.process_time()
    log = read_log(path)
    seconds = time.process_time() - start
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    assert _kinds(log) == ["too_many_fields"] and len(log.stream("/w").columns) == 512 + 1   # + publish time
    assert seconds < 5.0 and peak < 100e6                   # was 20 s and 709 MB


def test_tlog_reads_at_megabytes_per_second(tmp_path: Path) -> None:
    path = tmp_path / "f.tlog"
    write_tlog(path, flight_messages(random_firmware_log(3000)))
    read_log(path)
    best = min(_cpu(lambda: read_log(path)) for _ in range(2))
    assert path.stat().st_size / best > 1.5e6              # was 0.8 MB/s through pymavlink's parser


def _cpu(fn) -> float:
    start = time.process_time()
    fn()
    return time.process_time() - start


# ----------------------------------------------------------------------------- large files


@pytest.mark.parametrize("suffix", [".bin", ".ulg", ".mcap", ".parquet", ".csv", ".tlog"])
def test_a_gigabyte_of_zeros_is_refused_at_once(tmp_path: Path, suffix: str) -> None:
    path = tmp_path / f"zeros{suffix}"
    with open(path, "wb") as fh:
        fh.truncate(1 << 30)                                # sparse: no disk used
    tracemalloc.start()
    start = time.process_time()
    with pytest.raises(LogFormatError) as info:
        read_log(path)
    seconds = time.process_time() - start
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    assert seconds < 1.0 and peak < 20e6 and "\n" not in str(info.value)


def test_a_large_file_is_hashed_in_chunks(tmp_path: Path) -> None:
    """A valid start then a gigabyte more: hashed without holding it, the rest reported."""
    small = tmp_path / "small.tlog"
    write_tlog(small, flight_messages(random_firmware_log(10)))
    path = tmp_path / "large.tlog"
    path.write_bytes(small.read_bytes())
    with open(path, "r+b") as fh:
        fh.truncate(1 << 30)
    tracemalloc.start()
    log = read_log(path)
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    assert peak < 20e6 and _kinds(log) == ["truncated"] and log.stream("HIGHRES_IMU").rows == 10
    assert len(log.meta.sha256) == 64


def test_a_log_that_changes_while_read_is_refused(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    path = tmp_path / "live.csv"
    path.write_text("t,x\n0.0,1\n0.01,2\n")
    reader = table_reader.read

    def read_then_append(*args, **kwargs):
        log = reader(*args, **kwargs)
        with open(path, "a") as fh:
            fh.write("0.02,3\n")
        return log

    monkeypatch.setattr(table_reader, "read", read_then_append)
    with pytest.raises(LogFormatError, match="changed while it was being read"):
        read_log(path)


# ----------------------------------------------------------------------------- JSON loaders, messages


def test_every_json_loader_refuses_deep_nesting_in_one_line(tmp_path: Path, capsys, repo_root: Path) -> None:
    deep = "[" * 100_000 + "]" * 100_000
    bad = tmp_path / "deep.json"
    bad.write_text(deep)
    log_csv = tmp_path / "l.csv"
    log_csv.write_text("t,x\n0.0,1\n0.01,2\n")
    paper = str(repo_root / "models" / "crazyflie1-paper.json")
    pwa = str(repo_root / "models" / "pwa-rates-sim.json")
    for argv in (["verify", str(bad)], ["design", "rate", "--model", str(bad)],
                 ["ingest", str(log_csv), "--map-file", str(bad)],
                 ["verify", pwa, "--controller", paper, "--actuator", str(bad)],
                 ["compare", str(bad), str(bad)]):
        assert main(argv) == 1, argv
        err = capsys.readouterr().err
        assert len(err.splitlines()) == 1 and "deep" in err and "Traceback" not in err, argv
    folder = tmp_path / "export"
    read_log(log_csv).to_parquet(folder)
    (folder / "meta.json").write_text(deep)
    with pytest.raises(LogFormatError, match="nested too deeply"):
        FlightLog.from_parquet(folder)
    mcap = tmp_path / "deep.mcap"
    write_mcap(mcap, [McapChannel("/d", "json", [1000, 2000], [{"ok": 1}, {"ok": 2}])], chunked=False)
    data = mcap.read_bytes().replace(b'{"ok": 2}', b'[[[[[[[[]')        # same length: a damaged message
    mcap.write_bytes(data)
    assert "decode_error" in _kinds(read_log(mcap))


def test_file_content_and_names_never_break_the_line(tmp_path: Path, capsys) -> None:
    odd = tmp_path / "two\nlines\x1b[31m.csv"
    odd.write_bytes(b"t\nx\x00\n")
    assert main(["ingest", str(odd)]) == 1
    err = capsys.readouterr().err
    assert len(err.splitlines()) == 1 and "\\n" in err and "\x1b" not in err


def test_run_on_a_one_record_log_is_a_one_line_error(tmp_path: Path) -> None:
    path = tmp_path / "one.csv"
    path.write_text("Timestamp,gyro.x,gyro.y,gyro.z,acc.x,acc.y,acc.z,motor.m1,motor.m2,motor.m3,motor.m4,pm.vbat\n"
                    "1000,0,0,0,0,0,1,30000,30000,30000,30000,4\n")
    res = subprocess.run([sys.executable, "-m", "quadid.cli", "run", str(path), "--out", str(tmp_path / "r")],
                         capture_output=True, text=True, cwd=REPO, env={**os.environ, "MPLBACKEND": "Agg"})
    assert res.returncode == 1 and len(res.stderr.splitlines()) == 1, res.stderr
    assert "no log supports a vehicle identification" in res.stderr and "one.csv" in res.stderr


def test_nonfinite_intervals_are_refused(capsys, repo_root: Path) -> None:
    paper = str(repo_root / "models" / "crazyflie1-paper.json")
    for argv, message in ((["verify", paper, "--x0", "p=-inf:inf"], "not finite"),
                          (["verify", paper, "--monitor", "target:p=nan:1"], "--monitor"),
                          (["verify", paper, "--box", "p=-1:1,p=-2:2"], "given twice")):
        assert main(argv) == 1
        err = capsys.readouterr().err
        assert message in err and len(err.splitlines()) == 1
    assert json.loads(json.dumps({"ok": True}))


def test_a_flight_too_short_for_its_speed_models_is_named_in_one_line(tmp_path: Path, repo_root: Path) -> None:
    """1.5 s of flight leave a second of rotor-speed rows: too few to fit the motors' speed models. The error
    names the log, whether it is a validation log of ``fit pwa`` or the only log of ``run`` (which draws its
    figures first and must not warn about an empty legend)."""
    from ident.vehicle.sim import simulate_flight, write_flight

    short = tmp_path / "short.usd"
    write_flight(simulate_flight("rate-steps", seed=2, duration=1.5), short, "usd")
    chirp = str(repo_root / "logs" / "cf21-chirp.usd")
    env = {**os.environ, "MPLBACKEND": "Agg"}
    for argv in (["fit", "pwa", chirp, "--preset", "rates", "--modes", "1", "--validate", str(short)],
                 ["run", str(short), "--out", str(tmp_path / "r")]):
        res = subprocess.run([sys.executable, "-m", "quadid.cli", *argv], capture_output=True, text=True, cwd=REPO,
                             env=env)
        assert res.returncode == 1 and len(res.stderr.splitlines()) == 1, res.stderr
        assert f"{short}: motor 1: only 1.0 s of usable rotor-speed rows" in res.stderr, res.stderr
