"""DataFlash (.bin) and MAVLink telemetry (.tlog) readers: real log, pymavlink-encoded files, damage, fit."""

from __future__ import annotations

import json
import os
import struct
from pathlib import Path

import numpy as np
import pytest
from pymavlink import mavutil

from ident import read_log
from ident.errors import LogFormatError
from ident.logs.readers import detect_format
from ident.logs.writers.dataflash import DataFlashType, flight_types, write_dataflash
from ident.logs.writers.firmware_vars import random_firmware_log
from ident.logs.writers.tlog import TlogMessage, flight_messages, write_tlog
from damage import read_damaged_copies
from quadid.cli import main

EPOCH_US = 1_700_000_000_000_000


def _frd(log: dict[str, np.ndarray], kind: str, axis: str) -> np.ndarray:
    """What the writers store: SI, FRD, as float64 (before the file's float32)."""
    scale = np.pi / 180.0 if kind == "gyro" else 9.80665
    sign = {"x": 1.0, "y": -1.0, "z": -1.0}[axis]
    return log[f"{kind}.{axis}"].astype(np.float64) * scale * sign


def _as_f32(values: np.ndarray) -> np.ndarray:
    return values.astype(np.float32).astype(np.float64)


def _fit_json(path: Path, vehicle: Path, capsys: pytest.CaptureFixture[str]) -> dict:
    # torques from the PWMs of a given vehicle: the uSD copy also has the rotor speeds, the other formats' copies
    # do not, and identifying the vehicle on them would differ
    assert main(["fit", "pwa", str(path), "--preset", "rates", "--modes", "2", "--torques", "pwm", "--vehicle",
                 str(vehicle), "--torque-delay", "0", "--json"]) == 0
    return json.loads(capsys.readouterr().out)


def _fuzz(path: Path, tmp_path: Path, fmt: str, seed: int, capfd: pytest.CaptureFixture[str]) -> None:
    read_damaged_copies(path, tmp_path, fmt, seed)
    captured = capfd.readouterr()
    assert captured.out == "" and captured.err == ""  # pymavlink's prints (Python and C) are silenced


# ------------------------------------------------------------------ DataFlash: the real log


def test_real_dataflash_streams_units_and_truncation(shared_data: Path) -> None:
    path = shared_data / "mavlink/arduplane_test.BIN"
    assert detect_format(path) == "dataflash"
    log = read_log(path)
    assert log.meta.format == "dataflash"
    imu, rcou, bat = log.stream("IMU"), log.stream("RCOU"), log.stream("BAT")
    assert (imu.rows, rcou.rows, bat.rows, log.stream("PARM").rows) == (45, 23, 8, 809)
    assert int(imu.t_ns[0]) == 81_794_643_000 and np.all(np.diff(imu.t_ns) > 0)
    assert imu["gyro_x"][0] == np.float32(-0.1165708526968956) and imu["acc_z"][0] == np.float32(-9.780994415283203)
    assert [imu.column(c).unit for c in ("gyro_x", "acc_z")] == ["rad/s", "m/s^2"]
    assert rcou.column("pwm_1").raw == "C1" and list(rcou["pwm_1"][:1]) == [1560] and "C14" in rcou
    assert bat.column("vbat").unit == "V" and bat["vbat"][0] == np.float32(12.395659446716309)
    assert log.stream("PARM")["Name"][0] == "FORMAT_VERSION"
    (issue,) = log.issues
    assert issue.kind == "truncated" and issue.offset == 65512 and "AHR2" in issue.message


def test_real_dataflash_cli_json(shared_data: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["ingest", str(shared_data / "mavlink/arduplane_test.BIN"), "--json"]) == 0
    (entry,) = json.loads(capsys.readouterr().out)["files"]
    streams = {s["name"]: {c["name"]: c["unit"] for c in s["columns"]} for s in entry["streams"]}
    assert streams["IMU"]["gyro_x"] == "rad/s" and streams["IMU"]["acc_x"] == "m/s^2"
    assert streams["RCOU"]["pwm_4"] == "count" and streams["BAT"]["vbat"] == "V"
    assert [i["kind"] for i in entry["issues"]] == ["truncated"]


def test_real_dataflash_strict_fails_cleanly(shared_data: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["ingest", str(shared_data / "mavlink/arduplane_test.BIN"), "--strict"]) == 1
    assert "truncated" in capsys.readouterr().err


# ------------------------------------------------------------------ DataFlash: written files


def test_written_dataflash_exact(tmp_path: Path) -> None:
    log = random_firmware_log(300)
    path = tmp_path / "flight.bin"
    write_dataflash(path, flight_types(log))
    out = read_log(path)
    assert out.issues == () and list(out.streams) == ["FMT", "IMU", "RCOU", "BAT"]
    imu = out.stream("IMU")
    assert np.array_equal(imu.t_ns, log["timestamp_us"] * 1000)
    for a in "xyz":
        assert np.array_equal(imu[f"gyro_{a}"], _as_f32(_frd(log, "gyro", a)))
        assert np.array_equal(imu[f"acc_{a}"], _as_f32(_frd(log, "acc", a)))
    for k in range(1, 5):
        assert np.array_equal(out.stream("RCOU")[f"pwm_{k}"], log[f"motor.m{k}"])
    assert np.array_equal(out.stream("BAT")["vbat"], log["pm.vbat"].astype(np.float64))


def test_dataflash_instances_multipliers_and_text(tmp_path: Path) -> None:
    t = [1000, 2000, 3000, 4000]
    imu = DataFlashType(130, "IMU", "QBff", ("TimeUS", "I", "GyrX", "AccZ"),
                        [(tt, k % 2, 0.25 * k, -9.75) for k, tt in enumerate(t)])
    fmtu = DataFlashType(131, "FMTU", "QBNN", ("TimeUS", "FmtType", "UnitIds", "MultIds"), [(0, 130, b"s#EA", b"F---")])
    att = DataFlashType(132, "ATT", "QccC", ("TimeUS", "Roll", "Pitch", "Yaw"), [(tt, 9000, -4500, 18000) for tt in t])
    msg = DataFlashType(133, "MSG", "QZ", ("TimeUS", "Message"), [(1500, b"ArduCopter V4")])
    path = tmp_path / "inst.bin"
    write_dataflash(path, [fmtu, imu, att, msg])
    log = read_log(path)
    assert log.issues == ()
    assert [log.stream(f"IMU[{i}]").rows for i in (0, 1)] == [2, 2]
    second = log.stream("IMU[1]")
    assert list(second["gyro_x"]) == [0.25, 0.75] and list(second.t_ns) == [2_000_000, 4_000_000]
    a = log.stream("ATT")  # centidegrees (format c/C) -> degrees by pymavlink's multiplier -> rad
    assert np.allclose(a["roll"], np.pi / 2) and np.allclose(a["pitch"], -np.pi / 4)
    assert np.allclose(a["yaw"], np.pi)
    assert list(log.stream("MSG")["Message"]) == ["ArduCopter V4"]


def test_dataflash_user_mapping(tmp_path: Path) -> None:
    path = tmp_path / "f.bin"
    write_dataflash(path, flight_types(random_firmware_log(20)))
    s = read_log(path, mapping=["omega_1=RCOU.C1*0.5"]).stream("RCOU")
    assert np.array_equal(s["omega_1"], random_firmware_log(20)["motor.m1"] * 0.5) and "pwm_1" not in s


def test_dataflash_damage_recovered_with_offsets(tmp_path: Path) -> None:
    path = tmp_path / "f.bin"
    write_dataflash(path, flight_types(random_firmware_log(50)))
    data = path.read_bytes()
    rec = data.find(b"\xa3\x95\x83", 2000)        # an RCOU record (id 131: 3 + 8 + 8 bytes)
    cut = tmp_path / "cut.bin"
    cut.write_bytes(data[: rec + 7])
    log = read_log(cut)
    assert [i.kind for i in log.issues] == ["truncated"] and log.issues[0].offset == rec
    broken = bytearray(data)
    broken[rec] = 0x00
    cut.write_bytes(bytes(broken))
    log = read_log(cut)
    assert [i.kind for i in log.issues] == ["dropped_bytes"] and log.issues[0].offset == rec
    assert log.stream("RCOU").rows == 49 and log.stream("IMU").rows == 50


def test_not_dataflash(tmp_path: Path) -> None:
    bad = tmp_path / "x.bin"
    bad.write_bytes(b"\x00\x01\x02garbage")
    with pytest.raises(LogFormatError, match="not a DataFlash log"):
        read_log(bad)


@pytest.mark.parametrize("seed", range(2))
def test_dataflash_random_damage(tmp_path: Path, seed: int, capfd: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "f.bin"
    write_dataflash(path, flight_types(random_firmware_log(100)))
    _fuzz(path, tmp_path, "dataflash", seed, capfd)


def test_real_dataflash_random_damage(shared_data: Path, tmp_path: Path, capfd: pytest.CaptureFixture[str]) -> None:
    _fuzz(shared_data / "mavlink/arduplane_test.BIN", tmp_path, "dataflash", 7, capfd)


# ------------------------------------------------------------------ tlog


@pytest.mark.parametrize("mavlink1", [False, True])
def test_written_tlog_exact(tmp_path: Path, mavlink1: bool) -> None:
    log = random_firmware_log(300)
    path = tmp_path / "flight.tlog"
    write_tlog(path, flight_messages(log, epoch_us=EPOCH_US), mavlink1=mavlink1)
    assert path.read_bytes()[8] == (0xFE if mavlink1 else 0xFD)
    out = read_log(path)
    assert out.meta.format == "tlog" and out.issues == ()
    assert list(out.streams) == ["HIGHRES_IMU", "SERVO_OUTPUT_RAW", "SYS_STATUS"]
    imu = out.stream("HIGHRES_IMU")
    assert np.array_equal(imu.t_ns, (EPOCH_US + log["timestamp_us"]) * 1000)  # exact to the microsecond
    assert np.array_equal(imu["time_usec"], log["timestamp_us"])
    for a in "xyz":
        assert np.array_equal(imu[f"gyro_{a}"], _as_f32(_frd(log, "gyro", a)))
        assert np.array_equal(imu[f"acc_{a}"], _as_f32(_frd(log, "acc", a)))
    for k in range(1, 5):
        assert np.array_equal(out.stream("SERVO_OUTPUT_RAW")[f"pwm_{k}"], log[f"motor.m{k}"])
    expected_v = np.rint(log["pm.vbat"].astype(np.float64) * 1000) * 1e-3
    assert np.array_equal(out.stream("SYS_STATUS")["vbat"], expected_v)


def test_tlog_does_not_leak_pymavlink_state(tmp_path: Path) -> None:
    a, b = tmp_path / "a.tlog", tmp_path / "b.tlog"
    write_tlog(a, flight_messages(random_firmware_log(40, seed=1), epoch_us=EPOCH_US), mavlink1=True)
    write_tlog(b, flight_messages(random_firmware_log(60, seed=2), epoch_us=EPOCH_US + 10**9))
    dialect, env, glob = mavutil.mavlink, os.environ.get("MAVLINK20"), mavutil.mavfile_global
    first = read_log(a)
    other = read_log(b)
    again = read_log(a)
    assert mavutil.mavlink is dialect and os.environ.get("MAVLINK20") == env and mavutil.mavfile_global is glob
    assert other.stream("HIGHRES_IMU").rows == 60 and other.stream("HIGHRES_IMU").t_ns[0] > first.duration_s
    for name, s in first.streams.items():
        t = again.stream(name)
        assert np.array_equal(s.t_ns, t.t_ns) and all(np.array_equal(s[c], t[c]) for c in s.values)


def test_tlog_sources_battery_cells_and_invalid_voltage(tmp_path: Path) -> None:
    cells = [3700, 3650, 3600] + [65535] * 7
    battery = dict(id=0, battery_function=0, type=0, temperature=0, voltages=cells, current_battery=-1,
                   current_consumed=-1, energy_consumed=-1, battery_remaining=-1)
    sys_status = dict(onboard_control_sensors_present=0, onboard_control_sensors_enabled=0,
                      onboard_control_sensors_health=0, load=0, voltage_battery=65535, current_battery=-1,
                      battery_remaining=-1, drop_rate_comm=0, errors_comm=0, errors_count1=0, errors_count2=0,
                      errors_count3=0, errors_count4=0)
    att = dict(time_boot_ms=0, roll=0.1, pitch=-0.2, yaw=0.3, rollspeed=1.0, pitchspeed=2.0, yawspeed=3.0)
    p1, p2 = tmp_path / "p1.tlog", tmp_path / "p2.tlog"
    write_tlog(p1, [TlogMessage(EPOCH_US + i, n, f) for i in range(3)
                    for n, f in (("battery_status", battery), ("sys_status", sys_status), ("attitude", att))])
    write_tlog(p2, [TlogMessage(EPOCH_US + 10 + i, "attitude", att) for i in range(2)], src_system=2)
    path = tmp_path / "both.tlog"
    path.write_bytes(p1.read_bytes() + p2.read_bytes())
    log = read_log(path)
    assert log.issues == ()
    assert np.allclose(log.stream("BATTERY_STATUS")["vbat"], 10.95)
    assert np.isnan(log.stream("SYS_STATUS")["vbat"]).all()
    assert log.stream("ATTITUDE").rows == 3 and log.stream("ATTITUDE@2.1").rows == 2
    assert np.allclose(log.stream("ATTITUDE")["gyro_y"], 2.0) and np.allclose(log.stream("ATTITUDE")["pitch"], -0.2)


def test_tlog_scaled_imu_actuator_outputs_and_quaternion(tmp_path: Path) -> None:
    imu = dict(time_boot_ms=5, xacc=1000, yacc=-500, zacc=-1000, xgyro=100, ygyro=-200, zgyro=300,
               xmag=0, ymag=0, zmag=0)
    act = dict(time_usec=5, active=4, actuator=[1100.0, 1200.0, 1300.0, 1400.0] + [0.0] * 28)
    quat = dict(time_boot_ms=5, q1=0.5, q2=0.5, q3=-0.5, q4=0.5, rollspeed=0.0, pitchspeed=0.0, yawspeed=0.0)
    path = tmp_path / "more.tlog"
    kinds = (("scaled_imu", imu), ("actuator_output_status", act), ("attitude_quaternion", quat))
    write_tlog(path, [TlogMessage(EPOCH_US + i, n, f) for i in range(2) for n, f in kinds])
    log = read_log(path)
    s = log.stream("SCALED_IMU")      # mG and mrad/s
    assert np.allclose(s["acc_x"], 9.80665) and np.allclose(s["acc_y"], -9.80665 / 2)
    assert np.allclose(s["gyro_y"], -0.2) and np.allclose(s["gyro_z"], 0.3)
    a = log.stream("ACTUATOR_OUTPUT_STATUS")
    assert [a[f"pwm_{k}"][0] for k in range(1, 5)] == [1100.0, 1200.0, 1300.0, 1400.0]
    q = log.stream("ATTITUDE_QUATERNION")
    assert [q[f"quat_{c}"][0] for c in "wxyz"] == [0.5, 0.5, -0.5, 0.5]


def test_tlog_damage_recovered(tmp_path: Path) -> None:
    path = tmp_path / "f.tlog"
    write_tlog(path, flight_messages(random_firmware_log(30), epoch_us=EPOCH_US))
    data = path.read_bytes()
    cut = tmp_path / "cut.tlog"
    cut.write_bytes(data[:-5])
    log = read_log(cut)
    assert [i.kind for i in log.issues] == ["truncated"] and log.stream("SYS_STATUS").rows == 29
    broken = bytearray(data)
    frame = data.find(b"\xfd", 2000)
    broken[frame + 15] ^= 0x55               # inside a payload: bad CRC
    cut.write_bytes(bytes(broken))
    log = read_log(cut)
    assert "dropped_bytes" in [i.kind for i in log.issues]
    assert sum(s.rows for s in log.streams.values()) == 89


def test_not_a_tlog(tmp_path: Path) -> None:
    bad = tmp_path / "x.tlog"
    bad.write_bytes(struct.pack(">Q", EPOCH_US) + b"no mavlink here" * 10)
    with pytest.raises(LogFormatError, match="no MAVLink message"):
        read_log(bad)


@pytest.mark.parametrize("seed", range(2))
def test_tlog_random_damage(tmp_path: Path, seed: int, capfd: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "f.tlog"
    write_tlog(path, flight_messages(random_firmware_log(60), epoch_us=EPOCH_US))
    _fuzz(path, tmp_path, "tlog", seed, capfd)


# ------------------------------------------------------------------ a flight to fit


@pytest.fixture(scope="module")
def flight():
    from ident.vehicle.sim import simulate_flight

    return simulate_flight("rate-steps", seed=3, duration=6.0)


@pytest.mark.parametrize("fmt", ["bin", "tlog"])
def test_simulated_flight_goes_through_quadid_fit_like_usd(
    flight, tmp_path: Path, fmt: str, pwm_vehicle_file: Path, capsys: pytest.CaptureFixture[str],
) -> None:
    from dataclasses import replace

    from ident.vehicle.sim import write_flight

    usd, other = tmp_path / "flight.usd", tmp_path / f"flight.{fmt}"
    if fmt == "bin":
        write_dataflash(other, flight_types(flight.log))
    else:
        write_tlog(other, flight_messages(flight.log))
        # the tlog's SYS_STATUS carries vbat in whole millivolts: the uSD reference gets the same rounding
        flight = replace(flight, log={**flight.log, "pm.vbat": np.rint(flight.log["pm.vbat"] * 1000.0) / 1000.0})
    write_flight(flight, usd)
    capsys.readouterr()
    ref, got = _fit_json(usd, pwm_vehicle_file, capsys), _fit_json(other, pwm_vehicle_file, capsys)
    rtol, atol = 1e-5, 1e-7
    assert got["n_modes"] == ref["n_modes"] == 2
    assert got["train_fit_pct"] == pytest.approx(ref["train_fit_pct"], abs=1e-3)
    for m_ref, m_got in zip(ref["modes"], got["modes"]):
        assert m_got["n_train"] == m_ref["n_train"]
        assert np.allclose(m_got["theta"], m_ref["theta"], rtol=rtol, atol=atol)
