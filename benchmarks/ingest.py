"""Ingest throughput: the numpy uSD reader against a naive per-record ``struct`` decoder.

Two per-record references: a minimal one (one ``struct.unpack_from`` per record,
rows converted to arrays at the end) and one decoding as Bitcraze's
``cfusdlog.py`` does (values appended to per-variable lists). Runs on the largest
real log in ../shared/data/flights/usd (when present) and on two multi-MB logs
that this script writes: a fixedFrequency one (500 Hz fixedFrequency with 25
variables and a 100 Hz pose event, like a real flight) and an event-based one
like the firmware's Lighthouse test log ``log30`` (3.37 MB: gyroscope and
accelerometer events at 1 kHz interleaved with Lighthouse sweep-angle events and
a 100 Hz state estimate). Prints MB/s of each decoder and the ratios, then the CPU
time of crafted files (many damaged records, a header of 65,001 event types)
against the clean log. Usage:
``python -m benchmarks.ingest [--minutes-of-flight M]``.
"""

from __future__ import annotations

import argparse
import struct
import sys
import tempfile
import time
import zlib
from pathlib import Path

import numpy as np

from ident.logs.readers import usd
from ident.logs.writers.usd import UsdEvent, write_usd

SHARED = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "flights" / "usd"


def _naive_layouts(data: bytes, path: Path):
    header = usd.parse_header(data, str(path))
    ts_fmt = "Q" if header.version >= 2 else "I"
    layouts = {e.event_id: (e, struct.Struct("<H" + ts_fmt + "".join(e.types))) for e in header.events}
    return header, layouts


def naive_decode(path: Path) -> dict[str, int]:
    """Minimal reference: one ``struct.unpack_from`` per record, rows to arrays at the end, CRC checked."""
    data = path.read_bytes()
    header, layouts = _naive_layouts(data, path)
    zlib.crc32(data[:-4])
    rows: dict[str, list[tuple]] = {e.name: [] for e in header.events}
    pos, end = header.data_start, len(data) - 4
    while pos + 2 <= end:
        event_id = struct.unpack_from("<H", data, pos)[0]
        if event_id not in layouts:
            break
        event, layout = layouts[event_id]
        if pos + layout.size > end:
            break
        rows[event.name].append(layout.unpack_from(data, pos))
        pos += layout.size
    return {name: len(np.array(records, dtype=np.float64)) for name, records in rows.items()}


def cfusdlog_style_decode(path: Path) -> dict[str, int]:
    """Per-record decoding as Bitcraze's ``cfusdlog.py`` does it: unpack each record and
    append every value to its variable's list, then convert the lists to arrays."""
    data = path.read_bytes()
    header, layouts = _naive_layouts(data, path)
    zlib.crc32(data[:-4])
    result = {e.name: {"timestamp": [], **{v: [] for v in e.variables}} for e in header.events}
    pos, end = header.data_start, len(data) - 4
    while pos + 2 <= end:
        event_id = struct.unpack_from("<H", data, pos)[0]
        if event_id not in layouts:
            break
        event, layout = layouts[event_id]
        if pos + layout.size > end:
            break
        fields = layout.unpack_from(data, pos)
        columns = result[event.name]
        columns["timestamp"].append(fields[1])
        for name, value in zip(event.variables, fields[2:]):
            columns[name].append(value)
        pos += layout.size
    arrays = {n: {k: np.array(v) for k, v in cols.items()} for n, cols in result.items()}
    return {n: len(cols["timestamp"]) for n, cols in arrays.items()}


def synthetic_log(path: Path, minutes: float) -> None:
    """Write a flight-like uSD v2 log of ``minutes`` minutes."""
    n = int(minutes * 60 * 500)
    t = np.arange(n, dtype=np.int64) * 2000
    rng = np.random.default_rng(0)
    names = [f"stateEstimate.{v}(f)" for v in ("x", "y", "z", "qx", "qy", "qz", "qw", "vx", "vy", "vz")]
    names += [f"gyro.{a}(f)" for a in "xyz"] + [f"acc.{a}(f)" for a in "xyz"]
    names += [f"rpm.m{i}(H)" for i in range(1, 5)] + [f"pwm.m{i}_pwm(H)" for i in range(1, 4)]
    names += ["pwm.m4_pwm(I)", "pm.vbatMV(H)"]
    values = rng.normal(size=(n, len(names)))
    values[:, 16:] = rng.integers(0, 60000, size=(n, len(names) - 16))
    pose = UsdEvent("estPose", 8, tuple(f"locSrv.{v}(f)" for v in ("x", "y", "z", "qx", "qy", "qz", "qw")),
                    t[::5] + 7, rng.normal(size=(len(t[::5]), 7)))
    write_usd(path, [UsdEvent("fixedFrequency", 0xFFFF, tuple(names), t, values), pose])


def event_log(path: Path, seconds: float = 52.5, ids: tuple[int, int, int] = (7, 3, 9)) -> None:
    """Write an event-based uSD v2 log like the firmware's Lighthouse test log ``log30``.

    Four event types, as the firmware's estimator triggers them: ``estGyroscope``
    and ``estAcceleration`` (3 floats each) at 1 kHz, ``estSweepAngle``
    (``sensorId``, ``basestationId``, ``sweepId`` as u8, ``t`` and ``sweepAngle``
    as floats: 21-byte records) for 4 sensors, 2 sweeps per rotor turn and 2
    Lighthouse V2 base stations turning at about 50 Hz (800 events/s), and a
    100 Hz ``fixedFrequency`` state estimate (position and attitude). 52.5 s
    make 3.37 MB, the size of log30. ``ids`` are the gyroscope, accelerometer
    and sweep-angle event ids: the firmware numbers event types by their place
    in its table of triggers (log05 has 1, 3, 4, 7 and 11), so 0 occurs, and
    with id 0 every zero word of a timestamp looks like the start of a record.
    """
    rng = np.random.default_rng(1)
    imu_t = 1_000_000 + np.arange(int(seconds * 1000), dtype=np.int64) * 1000
    gyro = UsdEvent("estGyroscope", ids[0], ("gyro.x(f)", "gyro.y(f)", "gyro.z(f)"), imu_t,
                    rng.normal(0.0, 20.0, (imu_t.size, 3)))
    acc = UsdEvent("estAcceleration", ids[1], ("acc.x(f)", "acc.y(f)", "acc.z(f)"), imu_t + 3,
                   rng.normal(0.0, 0.05, (imu_t.size, 3)) + [0.0, 0.0, 1.0])
    sweeps_t, sweeps = [], []
    for station, turn_hz in enumerate((50.0, 50.6)):
        turns = 1_000_000 + np.arange(int(seconds * turn_hz)) * (1e6 / turn_hz) + station * 3_100.0
        for sweep, phase_us in enumerate((2_600.0, 7_300.0)):
            t = np.rint(turns + phase_us + rng.normal(0.0, 150.0, turns.size)).astype(np.int64)
            for sensor in range(4):
                sweeps_t.append(t)
                sweeps.append(np.c_[np.full((t.size, 3), (sensor, station, sweep)), (t % 1_000_000) * 1e-6,
                                    rng.uniform(-1.0, 1.0, t.size)])
    sweep = UsdEvent("estSweepAngle", ids[2], ("sensorId(B)", "basestationId(B)", "sweepId(B)", "t(f)", "sweepAngle(f)"),
                     np.concatenate(sweeps_t), np.concatenate(sweeps))
    state_t = imu_t[::10] + 500
    state = UsdEvent("fixedFrequency", 0xFFFF, tuple(f"stateEstimate.{v}(f)" for v in ("x", "y", "z", "roll", "pitch",
                                                                                         "yaw")),
                     state_t, rng.normal(size=(state_t.size, 6)))
    write_usd(path, [gyro, acc, sweep, state])


def bench(path: Path, label: str) -> None:
    """Print MB/s of the numpy reader and of both per-record decoders, with the ratios."""
    size_mb = path.stat().st_size / 1e6
    sha = usd.hashlib.sha256(path.read_bytes()).hexdigest()
    fast = min(_timed(lambda: usd.read(path, sha256=sha)) for _ in range(5))
    naive = min(_timed(lambda: naive_decode(path)) for _ in range(2))
    style = min(_timed(lambda: cfusdlog_style_decode(path)) for _ in range(2))
    fast_rows = sum(s.rows for s in usd.read(path).streams.values())
    assert fast_rows == sum(naive_decode(path).values()) == sum(cfusdlog_style_decode(path).values())
    print(f"{label:<24} {size_mb:7.2f} {fast_rows:>8d} {size_mb / fast:9.1f} {size_mb / naive:9.1f} "
          f"{size_mb / style:9.1f} {naive / fast:9.1f} {style / fast:9.1f}")


def damage_rows(tmp: Path, minutes: float = 6.0, damaged: int = 10_000, event_types: int = 65_001) -> None:
    """CPU time of reading crafted files against the clean log: ``damaged`` fixedFrequency records
    of a ``minutes`` log given an unknown event id (one resynchronisation each), and a header of
    ``event_types`` event types followed by 200,000 one-byte records of random types."""
    clean = tmp / "clean.usd"
    synthetic_log(clean, minutes)
    data = bytearray(clean.read_bytes())
    header = usd.parse_header(bytes(data), str(clean))
    ff, pose = (ev.record_dtype(header.version).itemsize for ev in header.events)
    cycle = 5 * ff + pose             # synthetic_log: five fixedFrequency records, then a pose, in time order
    cycles = (len(data) - header.data_start) // cycle
    for at in header.data_start + cycle * np.random.default_rng(2).choice(cycles, damaged, replace=False) + ff + pose:
        data[at : at + 2] = (0x1234).to_bytes(2, "little")
    bad = tmp / "damaged.usd"
    bad.write_bytes(bytes(data))
    rng = np.random.default_rng(3)
    types = bytearray([usd.MAGIC]) + (2).to_bytes(2, "little") + event_types.to_bytes(2, "little")
    for k in range(event_types):
        types += k.to_bytes(2, "little") + f"e{k}".encode() + b"\0\x01\x00v.b(B)\0"
    records = np.zeros(200_000, np.dtype([("id", "<u2"), ("ts", "<u8"), ("v", "u1")]))
    records["id"] = rng.integers(0, event_types, records.size)
    records["ts"] = np.arange(records.size) * 100
    types += records.tobytes()
    many = tmp / "types.usd"
    many.write_bytes(bytes(types) + zlib.crc32(types).to_bytes(4, "little"))
    clean_s = min(_timed(lambda: usd.read(clean, sha256="-")) for _ in range(3))
    print(f"\nuSD reader on crafted files (CPU s, best of 3; against the clean {minutes:g}-minute log)")
    print(f"{'case':<34} {'MB':>7} {'records':>8} {'issues':>7} {'cpu_s':>8} {'x clean':>8}")
    for label, path in (("clean", clean), (f"{damaged} records damaged", bad), (f"{event_types} event types", many)):
        cpu = min(_timed(lambda: usd.read(path, sha256="-")) for _ in range(3))
        log = usd.read(path, sha256="-")
        ratio = f"{cpu / clean_s:8.1f}" if path is not many else f"{'-':>8}"
        print(f"{label:<34} {path.stat().st_size / 1e6:7.2f} {sum(s.rows for s in log.streams.values()):>8d} "
              f"{len(log.issues):>7d} {cpu:8.3f} {ratio}")


def _timed(fn) -> float:
    start = time.process_time()
    fn()
    return time.process_time() - start


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--minutes-of-flight", type=float, default=3.0)
    args = parser.parse_args(argv)
    print("uSD reader throughput (MB/s of CPU time, best of several runs; sha256 given, CRC checked by all three)")
    print(f"{'log':<24} {'MB':>7} {'records':>8} {'numpy':>9} {'struct':>9} {'cfusdlog':>9} "
          f"{'x struct':>9} {'x cfusdl':>9}")
    if SHARED.is_dir():
        largest = max(SHARED.iterdir(), key=lambda p: p.stat().st_size)
        bench(largest, f"real:{largest.name}")
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "synthetic.usd"
        synthetic_log(path, args.minutes_of_flight)
        bench(path, f"synthetic:{args.minutes_of_flight:g}min")
        events = Path(tmp) / "events.usd"
        for ids in ((7, 3, 9), (0, 1, 2)):
            event_log(events, ids=ids)
            bench(events, f"events-log30:ids{','.join(map(str, ids))}")
        damage_rows(Path(tmp))
    from benchmarks import ingest_formats

    return ingest_formats.main([])


if __name__ == "__main__":
    sys.exit(main())
