"""PX4 ULog reader: written files (and pyulog's own re-write of them), presets, damage, a flight to fit."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from pyulog import ULog

from ident import read_log
from ident.errors import LogFormatError
from ident.logs.readers import detect_format
from ident.logs.writers.firmware_vars import random_firmware_log
from ident.logs.writers.ulog import UlogTopic, flight_topics, write_ulog
from damage import read_damaged_copies
from quadid.cli import main


def _frd_f32(log: dict[str, np.ndarray], kind: str, axis: str) -> np.ndarray:
    scale = np.pi / 180.0 if kind == "gyro" else 9.80665
    sign = {"x": 1.0, "y": -1.0, "z": -1.0}[axis]
    return (log[f"{kind}.{axis}"].astype(np.float64) * scale * sign).astype(np.float32)


@pytest.fixture()
def written(tmp_path: Path) -> tuple[Path, dict[str, np.ndarray]]:
    log = random_firmware_log(300)
    path = tmp_path / "flight.ulg"
    write_ulog(path, flight_topics(log), start_us=500_000, info={"sys_name": "quadid"})
    return path, log


def _check_flight(path: Path, log: dict[str, np.ndarray]) -> None:
    out = read_log(path)
    assert out.meta.format == "ulog" and out.issues == ()
    assert list(out.streams) == ["actuator_outputs", "battery_status", "sensor_combined"]
    sc = out.stream("sensor_combined")
    assert np.array_equal(sc.t_ns, log["timestamp_us"] * 1000)
    for a in "xyz":
        assert np.array_equal(sc[f"gyro_{a}"], _frd_f32(log, "gyro", a))
        assert np.array_equal(sc[f"acc_{a}"], _frd_f32(log, "acc", a))
    assert sc.column("gyro_x").raw == "gyro_rad[0]" and sc.column("acc_z").unit == "m/s^2"
    ao = out.stream("actuator_outputs")
    for k in range(1, 5):
        assert np.array_equal(ao[f"pwm_{k}"], log[f"motor.m{k}"].astype(np.float32))
    assert np.all(ao["output[15]"] == 0) and np.all(ao["noutputs"] == 4)
    assert np.array_equal(out.stream("battery_status")["vbat"], log["pm.vbat"])


def test_written_ulog_exact(written: tuple[Path, dict[str, np.ndarray]]) -> None:
    path, log = written
    assert detect_format(path) == "ulog"
    _check_flight(path, log)
    parsed = ULog(str(path))
    assert parsed.msg_info_dict["sys_name"] == "quadid" and parsed.start_timestamp == 500_000


def test_pyulog_writer_rewrites_it_byte_for_byte(written: tuple[Path, dict[str, np.ndarray]], tmp_path: Path) -> None:
    path, log = written
    again = tmp_path / "rewritten.ulg"
    ULog(str(path)).write_ulog(str(again))          # pyulog's own writer
    assert again.read_bytes() == path.read_bytes()
    _check_flight(again, log)


def test_cli_json(written: tuple[Path, dict[str, np.ndarray]], capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["ingest", str(written[0]), "--json"]) == 0
    (entry,) = json.loads(capsys.readouterr().out)["files"]
    streams = {s["name"]: s for s in entry["streams"]}
    assert streams["sensor_combined"]["rows"] == 300 and 499 < streams["sensor_combined"]["rate_hz"] < 501
    units = {c["name"]: c["unit"] for c in streams["sensor_combined"]["columns"]}
    assert units["gyro_x"] == "rad/s" and units["acc_y"] == "m/s^2"


def test_instances_attitude_position_and_mapping(tmp_path: Path) -> None:
    t = np.arange(1, 6, dtype=np.int64) * 10_000
    q = np.tile([0.5, 0.5, -0.5, 0.5], (5, 1))
    topics = [
        UlogTopic("vehicle_attitude", (("float[4]", "q"),), t, {"q": q}),
        UlogTopic("vehicle_angular_velocity", (("uint64_t", "timestamp_sample"), ("float[3]", "xyz")), t,
                  {"timestamp_sample": t - 100, "xyz": np.tile([0.5, -0.25, 2.0], (5, 1))}),
        UlogTopic("vehicle_angular_velocity", (("uint64_t", "timestamp_sample"), ("float[3]", "xyz")), t + 5,
                  {"timestamp_sample": t, "xyz": np.zeros((5, 3))}, multi_id=1),
        UlogTopic("vehicle_local_position", (("float", "x"), ("float", "vz")), t,
                  {"x": np.arange(5.0), "vz": np.full(5, -1.5)}),
    ]
    path = tmp_path / "more.ulg"
    write_ulog(path, topics)
    log = read_log(path, mapping=["omega_1=vehicle_local_position.vz*2"])
    assert log.issues == ()
    att = log.stream("vehicle_attitude")
    assert [att[f"quat_{a}"][0] for a in "wxyz"] == [0.5, 0.5, -0.5, 0.5]
    av = log.stream("vehicle_angular_velocity")
    assert list(av["gyro_y"]) == [-0.25] * 5 and list(av["timestamp_sample"]) == list(t - 100)
    assert log.stream("vehicle_angular_velocity[1]").t_ns[0] == 10_005_000
    lp = log.stream("vehicle_local_position")
    assert list(lp["pos_n"]) == [0, 1, 2, 3, 4] and list(lp["omega_1"]) == [-3.0] * 5 and "vel_d" not in lp


def test_truncated_file_keeps_complete_messages(written: tuple[Path, dict[str, np.ndarray]], tmp_path: Path) -> None:
    path, log = written
    data = path.read_bytes()
    cut = tmp_path / "cut.ulg"
    cut.write_bytes(data[:-10])
    out = read_log(cut)
    (issue,) = out.issues
    assert issue.kind == "truncated" and issue.offset < len(data) - 10
    assert sum(s.rows for s in out.streams.values()) == 3 * 300 - 1


def test_not_a_ulog(tmp_path: Path) -> None:
    bad = tmp_path / "x.ulg"
    bad.write_bytes(b"ULog\x01\x12")
    with pytest.raises(LogFormatError, match="not a ULog"):
        read_log(bad)
    bad.write_bytes(b"ULog\x01\x12\x35\x01")
    with pytest.raises(LogFormatError, match="pyulog cannot read it"):
        read_log(bad)


@pytest.mark.parametrize("seed", range(3))
def test_random_damage_never_raises_anything_else(
    written: tuple[Path, dict[str, np.ndarray]], tmp_path: Path, seed: int, capfd: pytest.CaptureFixture[str],
) -> None:
    read_damaged_copies(written[0], tmp_path, "ulog", seed)
    captured = capfd.readouterr()
    assert captured.out == "" and captured.err == ""


def test_simulated_flight_goes_through_quadid_fit_like_usd(tmp_path: Path, pwm_vehicle_file: Path,
                                                           capsys: pytest.CaptureFixture[str]) -> None:
    from ident.vehicle.sim import simulate_flight, write_flight

    flight = simulate_flight("rate-steps", seed=3, duration=6.0)
    usd, ulg = tmp_path / "flight.usd", tmp_path / "flight.ulg"
    write_flight(flight, usd)
    write_ulog(ulg, flight_topics(flight.log))
    docs = []
    for path in (usd, ulg):
        # torques from the PWMs of a given vehicle: the uSD copy also has the rotor speeds, the ULog copy does not
        assert main(["fit", "pwa", str(path), "--preset", "rates", "--modes", "2", "--torques", "pwm", "--vehicle",
                     str(pwm_vehicle_file), "--torque-delay", "0", "--json"]) == 0
        docs.append(json.loads(capsys.readouterr().out))
    ref, got = docs
    assert got["n_modes"] == ref["n_modes"] == 2
    assert got["train_fit_pct"] == pytest.approx(ref["train_fit_pct"], abs=1e-4)
    for m_ref, m_got in zip(ref["modes"], got["modes"]):
        assert m_got["n_train"] == m_ref["n_train"]
        assert np.allclose(m_got["theta"], m_ref["theta"], rtol=1e-5, atol=1e-7)
