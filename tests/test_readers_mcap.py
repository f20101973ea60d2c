"""MCAP reader: the real rosbag2 file, files written by the mcap writers, presets, damage, a flight to fit."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from mcap.records import Chunk
from mcap.stream_reader import StreamReader, breakup_chunk
from mcap.writer import Writer
from scipy.spatial.transform import Rotation

from ident import read_log
from ident.errors import LogFormatError
from ident.logs.readers import detect_format
from ident.logs.readers.mcap_presets import ros_to_ned_frd_quaternion
from ident.logs.schema import G0
from ident.logs.writers.firmware_vars import random_firmware_log
from ident.logs.writers.mcap import McapChannel, flight_channels, flight_log_vars, write_mcap
from damage import read_damaged_copies
from quadid.cli import main

TOPICS = ("/cf1/imu", "/cf1/battery", "/cf1/motors", "/cf1/motors_json")


def _ingest_json(capsys: pytest.CaptureFixture[str], *args: str) -> dict:
    assert main(["ingest", *args, "--json"]) == 0
    return json.loads(capsys.readouterr().out)


def _chunk_message_counts(path: Path) -> list[tuple[int, int, int]]:
    """(start offset, end offset, messages) of every chunk, found with mcap's own reader."""
    out = []
    with open(path, "rb") as fh:
        start = 8
        for record in StreamReader(fh, emit_chunks=True).records:
            end = fh.tell()
            if isinstance(record, Chunk):
                out.append((start, end, sum(1 for r in breakup_chunk(record) if type(r).__name__ == "Message")))
            start = end
    return out


# ------------------------------------------------------------------ real file


def test_real_talker_topics_counts_and_columns(shared_data: Path) -> None:
    path = shared_data / "mcap/rosbag2_talker.mcap"
    assert detect_format(path) == "mcap"
    log = read_log(path)
    assert log.meta.format == "mcap" and log.issues == ()
    assert [(s.name, s.rows) for s in log.streams.values()] == [("/rosout", 10), ("/parameter_events", 0),
                                                                 ("/topic", 10)]
    topic = log.stream("/topic")
    assert list(topic["data"]) == [f"Hello, world! {i}" for i in range(10)]
    assert topic.t_ns.dtype == np.int64 and np.all(np.diff(topic.t_ns) > 0)
    rosout = log.stream("/rosout")
    assert int(rosout.t_ns[0]) == 1585866235112411371
    assert {"publish_time_ns", "stamp.sec", "stamp.nanosec", "level", "msg", "line"} <= set(rosout.values)
    assert rosout["msg"][0] == "Publishing: 'Hello, world! 0'"
    assert np.array_equal(rosout["publish_time_ns"], rosout.t_ns)


def test_real_talker_cli_json(shared_data: Path, capsys: pytest.CaptureFixture[str]) -> None:
    doc = _ingest_json(capsys, str(shared_data / "mcap/rosbag2_talker.mcap"))
    (entry,) = doc["files"]
    assert entry["format"] == "mcap" and entry["issues"] == []
    streams = {s["name"]: s for s in entry["streams"]}
    assert streams["/topic"]["rows"] == 10 and streams["/rosout"]["rows"] == 10
    assert [c["name"] for c in streams["/topic"]["columns"]] == ["publish_time_ns", "data"]


def test_real_talker_truncated_copies(shared_data: Path, tmp_path: Path) -> None:
    data = (shared_data / "mcap/rosbag2_talker.mcap").read_bytes()
    chunk_end = _chunk_message_counts(shared_data / "mcap/rosbag2_talker.mcap")[0][1]
    cut = tmp_path / "talker.mcap"
    cut.write_bytes(data[: chunk_end + 10])
    log = read_log(cut)
    assert [s.rows for s in log.streams.values()] == [10, 0, 10]
    assert [i.kind for i in log.issues] == ["truncated"] and log.issues[0].offset == chunk_end
    cut.write_bytes(data[: chunk_end - 10])
    log = read_log(cut)
    assert sum(s.rows for s in log.streams.values()) == 0 and log.issues[0].kind == "truncated"


# ------------------------------------------------------------------ written files


@pytest.mark.parametrize("compression", ["zstd", "lz4", "none"])
@pytest.mark.parametrize("chunked,indexed", [(True, True), (True, False), (False, False)])
def test_written_imu_and_json_channels_exact(tmp_path: Path, compression: str, chunked: bool, indexed: bool) -> None:
    log = random_firmware_log(300)
    path = tmp_path / "flight.mcap"
    write_mcap(path, flight_channels(log), compression=compression, chunked=chunked, indexed=indexed,
               chunk_size=4096)
    out = read_log(path, log_vars=flight_log_vars(), mapping=["pwm_1=/cf1/motors_json.m1*1"])
    assert out.issues == () and tuple(out.streams) == TOPICS
    t_ns = log["timestamp_us"] * 1000
    imu = out.stream("/cf1/imu")
    assert np.array_equal(imu.t_ns, t_ns) and np.array_equal(imu["publish_time_ns"], t_ns)
    sign = {"x": 1.0, "y": -1.0, "z": -1.0}
    for a in "xyz":
        assert np.array_equal(imu[f"gyro_{a}"], sign[a] * (log[f"gyro.{a}"].astype(np.float64) * (np.pi / 180)))
        assert np.array_equal(imu[f"acc_{a}"], sign[a] * (log[f"acc.{a}"].astype(np.float64) * G0))
    assert imu.column("gyro_y").unit == "rad/s" and imu.column("gyro_y").raw == "angular_velocity.y"
    assert "quat_w" not in imu  # orientation_covariance[0] == -1: no orientation estimate
    assert np.array_equal(imu["header.stamp.sec"], t_ns // 10**9)
    assert np.array_equal(out.stream("/cf1/battery")["vbat"], log["pm.vbat"].astype(np.float64))
    motors = out.stream("/cf1/motors")
    for k in range(1, 5):
        assert np.array_equal(motors[f"pwm_{k}"], log[f"motor.m{k}"])
        assert motors.column(f"pwm_{k}").raw == f"motor.m{k}"
    js = out.stream("/cf1/motors_json")
    assert np.array_equal(js["pwm_1"], log["motor.m1"]) and np.array_equal(js["m4"], log["motor.m4"])


def test_written_file_through_cli(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "flight.mcap"
    write_mcap(path, flight_channels(random_firmware_log(50)))
    (entry,) = _ingest_json(capsys, str(path))["files"]
    streams = {s["name"]: s for s in entry["streams"]}
    assert [s for s in streams] == list(TOPICS) and all(s["rows"] == 50 for s in streams.values())
    cols = {c["name"]: c for c in streams["/cf1/imu"]["columns"]}
    assert cols["gyro_x"]["unit"] == "rad/s" and cols["acc_z"]["raw"] == "linear_acceleration.z"
    motors = [c["name"] for c in streams["/cf1/motors"]["columns"]]
    assert "values.0" in motors and "pwm_1" not in motors  # no names without log_vars


def test_unsupported_encoding_is_an_issue_not_a_failure(tmp_path: Path) -> None:
    path = tmp_path / "mixed.mcap"
    with open(path, "wb") as fh:
        w = Writer(fh)
        w.start()
        proto = w.register_channel("/proto", "protobuf", w.register_schema("pkg.Msg", "protobuf", b"\x00"))
        js = w.register_channel("/json", "json", 0)
        for i in range(5):
            w.add_message(proto, log_time=100 + i, publish_time=0, data=b"\x08\x01")
            doc = {"a": {"b": i}, "c": [i, 2], "s": "x" if i % 2 else 1, "ok": bool(i % 2)} if i else {"a": {"b": 0}}
            w.add_message(js, log_time=100 + i, publish_time=0, data=json.dumps(doc).encode())
        w.finish()
    log = read_log(path)
    out = log.to_parquet(tmp_path / "parquet")      # mixed JSON values still export
    assert (out / "meta.json").exists()
    assert log.stream("/proto").rows == 5 and log.stream("/proto").columns == ()
    j = log.stream("/json")
    assert list(j["a.b"]) == [0, 1, 2, 3, 4] and list(j["c.1"][1:]) == [2] * 4 and np.isnan(j["c.1"][0])
    assert list(j["s"]) == ["", "x", "1", "x", "1"] and list(j["ok"][1:]) == [1.0, 0.0, 1.0, 0.0]
    assert "publish_time_ns" not in j  # publish time 0: not set
    assert [i.kind for i in log.issues] == ["unsupported_encoding"] and "/proto" in log.issues[0].message


def test_generic_log_values_named_by_log_vars_use_firmware_units(tmp_path: Path) -> None:
    t = np.arange(4, dtype=np.int64) * 10_000_000
    msgs = [{"header": {"stamp": {"sec": 0, "nanosec": 0}, "frame_id": ""}, "values": [90.0, 180.0, 3700.0]}] * 4
    path = tmp_path / "generic.mcap"
    write_mcap(path, [McapChannel("/cf1/rates", "crazyflie_interfaces/msg/LogDataGeneric", t, msgs)])
    s = read_log(path, log_vars={"/cf1/rates": ["gyro.x", "gyro.y", "pm.vbatMV"]}).stream("/cf1/rates")
    assert np.allclose(s["gyro_x"], np.pi / 2) and np.allclose(s["gyro_y"], -np.pi) and np.allclose(s["vbat"], 3.7)
    unnamed = read_log(path).stream("/cf1/rates")
    assert list(unnamed["values.1"]) == [180.0] * 4


def test_bad_user_mapping_is_a_log_format_error(tmp_path: Path) -> None:
    path = tmp_path / "f.mcap"
    write_mcap(path, flight_channels(random_firmware_log(5)))
    with pytest.raises(LogFormatError, match="canonical"):
        read_log(path, mapping=["not_a_signal=/cf1/imu.angular_velocity.x"])


# ------------------------------------------------------------------ frames


def test_imu_orientation_and_pose_to_ned_frd(tmp_path: Path) -> None:
    q_enu_flu = Rotation.from_euler("ZYX", [0.3, 0.2, -0.1])
    x, y, z, w = q_enu_flu.as_quat()
    header = {"stamp": {"sec": 1, "nanosec": 0}, "frame_id": "world"}
    imu = {"header": header, "orientation": {"x": x, "y": y, "z": z, "w": w}, "orientation_covariance": [0.0] * 9,
           "angular_velocity": {"x": 0.0, "y": 0.0, "z": 0.0}, "angular_velocity_covariance": [0.0] * 9,
           "linear_acceleration": {"x": 0.0, "y": 0.0, "z": 9.81}, "linear_acceleration_covariance": [0.0] * 9}
    pose = {"header": header, "pose": {"position": {"x": 1.0, "y": 2.0, "z": 3.0},
                                       "orientation": {"x": x, "y": y, "z": z, "w": w}}}
    t = np.array([1_000_000_000], dtype=np.int64)
    path = tmp_path / "pose.mcap"
    write_mcap(path, [McapChannel("/cf1/imu", "sensor_msgs/msg/Imu", t, [imu]),
                      McapChannel("/cf1/pose", "geometry_msgs/msg/PoseStamped", t, [pose])])
    log = read_log(path)
    expected = ros_to_ned_frd_quaternion(*(np.array([v]) for v in (w, x, y, z)))
    for name in ("/cf1/imu", "/cf1/pose"):
        s = log.stream(name)
        assert [s[f"quat_{a}"][0] for a in "wxyz"] == [expected[a][0] for a in "wxyz"]
    p = log.stream("/cf1/pose")
    assert (p["pos_n"][0], p["pos_e"][0], p["pos_d"][0]) == (2.0, 1.0, -3.0)
    assert log.stream("/cf1/imu")["acc_z"][0] == -9.81  # specific force at rest: -g in FRD


@pytest.mark.parametrize("seed", range(5))
def test_ros_orientation_to_ned_frd_matches_rotation_matrices(seed: int) -> None:
    q_enu_flu = Rotation.random(random_state=seed)
    x, y, z, w = q_enu_flu.as_quat()
    q = ros_to_ned_frd_quaternion(np.array([w]), np.array([x]), np.array([y]), np.array([z]))
    got = Rotation.from_quat([q["x"][0], q["y"][0], q["z"][0], q["w"][0]]).as_matrix()
    ned_enu = np.array([[0, 1, 0], [1, 0, 0], [0, 0, -1]])
    flu_frd = np.diag([1, -1, -1])
    assert np.allclose(got, ned_enu @ q_enu_flu.as_matrix() @ flu_frd, atol=1e-12)
    assert q["w"][0] >= 0


def test_ros_identity_orientation_faces_east_in_ned() -> None:
    q = ros_to_ned_frd_quaternion(*(np.array([v]) for v in (1.0, 0.0, 0.0, 0.0)))
    yaw = Rotation.from_quat([q["x"][0], q["y"][0], q["z"][0], q["w"][0]]).as_euler("ZYX")[0]
    assert yaw == pytest.approx(np.pi / 2)


# ------------------------------------------------------------------ damage


@pytest.fixture()
def chunked_file(tmp_path: Path) -> Path:
    path = tmp_path / "chunks.mcap"
    write_mcap(path, flight_channels(random_firmware_log(200)), compression="zstd", chunk_size=8192)
    return path


def test_truncated_file_recovers_every_complete_chunk(chunked_file: Path, tmp_path: Path) -> None:
    data = chunked_file.read_bytes()
    chunks = _chunk_message_counts(chunked_file)
    assert len(chunks) >= 4
    for k in (1, 2, len(chunks) - 1):
        start, end, _ = chunks[k]
        cut = tmp_path / "cut.mcap"
        cut.write_bytes(data[: (start + end) // 2])
        log = read_log(cut)
        assert sum(s.rows for s in log.streams.values()) == sum(n for _, _, n in chunks[:k])
        assert [i.kind for i in log.issues] == ["truncated"] and log.issues[0].offset == start


def test_damaged_chunk_is_dropped_alone(chunked_file: Path, tmp_path: Path) -> None:
    data = bytearray(chunked_file.read_bytes())
    chunks = _chunk_message_counts(chunked_file)
    start, end, lost = chunks[1]
    data[(start + end) // 2] ^= 0xFF
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(bytes(data))
    log = read_log(bad)
    assert sum(s.rows for s in log.streams.values()) == sum(n for _, _, n in chunks) - lost
    assert [i.kind for i in log.issues] == ["bad_chunk"] and log.issues[0].offset == start


def test_not_mcap_and_empty(tmp_path: Path) -> None:
    bad = tmp_path / "x.mcap"
    bad.write_bytes(b"\x89MCAX0\r\nrest")
    with pytest.raises(LogFormatError, match="magic"):
        read_log(bad, format="mcap")
    bad.write_bytes(b"")
    with pytest.raises(LogFormatError, match="empty"):
        read_log(bad)


@pytest.mark.parametrize("seed", range(3))
def test_random_damage_never_raises_anything_else(
    chunked_file: Path, tmp_path: Path, seed: int, capfd: pytest.CaptureFixture[str],
) -> None:
    read_damaged_copies(chunked_file, tmp_path, "mcap", seed, trials=25)
    captured = capfd.readouterr()
    assert captured.out == "" and captured.err == ""


def test_damaged_schema_text_is_an_issue_and_silent(tmp_path: Path, capfd: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "schema.mcap"
    write_mcap(path, flight_channels(random_firmware_log(5)), compression="none", chunked=False)
    data = path.read_bytes()
    bad = tmp_path / "bad_schema.mcap"
    bad.write_bytes(data.replace(b"float32 voltage", b"float32 vOltage", 1))
    log = read_log(bad)
    assert [i.kind for i in log.issues] == ["bad_schema"] and "BatteryState" in log.issues[0].message
    assert log.stream("/cf1/battery").rows == 5 and log.stream("/cf1/battery").columns[0].name == "publish_time_ns"
    assert log.stream("/cf1/imu").rows == 5 and "gyro_x" in log.stream("/cf1/imu")
    captured = capfd.readouterr()
    assert captured.out == "" and captured.err == ""


# ------------------------------------------------------------------ a flight to fit


def test_simulated_flight_fits_like_the_usd_log(tmp_path: Path) -> None:
    from ident.pwa.fit import identify_pwa
    from ident.pwa.rates import nominal_vehicle, rate_data, rate_design
    from ident.vehicle.sim import CF21_NOMINAL, simulate_flight, write_flight

    flight = simulate_flight("rate-steps", seed=3, duration=6.0)
    usd, mcap = tmp_path / "flight.usd", tmp_path / "flight.mcap"
    write_flight(flight, usd)
    write_mcap(mcap, flight_channels(flight.log))
    logs = [read_log(usd), read_log(mcap, log_vars=flight_log_vars())]
    vehicle = nominal_vehicle(CF21_NOMINAL, 0.03)
    frames = [rate_data([lg], vehicle, torque_source="pwm").frame for lg in logs]   # the MCAP copy has no rotor speeds
    assert len(frames[0]) == len(frames[1]) > 400
    for col in ("p", "q", "r", "tau_phi", "tau_theta", "tau_psi", "F", "vbat"):
        assert np.allclose(frames[0][col], frames[1][col], rtol=1e-6, atol=1e-9), col
    fits = [identify_pwa(*rate_design(rate_data([lg], vehicle, torque_source="pwm"))[:2], n_modes=2, random_state=0)
            for lg in logs]
    assert fits[0].n_modes == fits[1].n_modes == 2
    for m0, m1 in zip(fits[0].model.modes, fits[1].model.modes):
        assert m0.n_train == m1.n_train
        assert np.allclose(m0.theta, m1.theta, rtol=1e-4, atol=1e-6)


def test_quadid_fit_reads_an_mcap_flight_with_log_vars(tmp_path: Path, capsys) -> None:
    """From the command line: `quadid fit pwa X.mcap --log-vars ...` fits like the uSD copy."""
    import json

    from ident.modelio import save_model
    from ident.pwa.rates import nominal_vehicle
    from ident.vehicle.sim import CF21_NOMINAL, simulate_flight, write_flight
    from quadid.cli import main

    flight = simulate_flight("rate-steps", seed=3, duration=6.0)
    usd, mcap = tmp_path / "flight.usd", tmp_path / "flight.mcap"
    write_flight(flight, usd)
    write_mcap(mcap, flight_channels(flight.log))
    names = ",".join(flight_log_vars()["/cf1/motors"])
    # one complete vehicle for both copies (identified on each, the uSD copy's rotor speeds would tell more)
    vehicle = save_model(nominal_vehicle(CF21_NOMINAL, 0.03), tmp_path / "vehicle.json")
    docs = []
    for path, extra in ((usd, []), (mcap, ["--log-vars", f"/cf1/motors={names}"])):
        assert main(["fit", "pwa", str(path), "--preset", "rates", "--modes", "1", "--torques", "pwm", "--json",
                     "--vehicle", str(vehicle), "--torque-delay", "0", *extra]) == 0
        docs.append(json.loads(capsys.readouterr().out))
    assert np.allclose(docs[0]["modes"][0]["theta"], docs[1]["modes"][0]["theta"], rtol=1e-4, atol=1e-6)
    assert main(["fit", "pwa", str(mcap), "--preset", "rates", "--json"]) == 1   # no motor names: clear error
    assert "pwm_1" in capsys.readouterr().err
