"""The Crazyflie firmware's rate PID: its gains, its simulated loop, and the verified flowpipe containing it."""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest

from ident.errors import ModelFileError
from ident.logs.flightlog import FlightLog, LogMeta, make_stream
from ident.modelio import load_model
from ident.vehicle.firmware_pid import (
    FirmwareRateGains,
    MotorModel,
    logged_rate_gains,
    motor_model_from_maps,
    read_gains,
    simulate_firmware_loop,
)
from ident.rotor.flight import scaled_map
from quadid.cli import main
from reach.solve import verify_firmware

#: An initial set whose trajectories hit every corner of the loop: roll and pitch outputs saturated
#: (int16), the integrals pushed into their clamps, motor 1 over full PWM on a low battery (the cap)
#: and motor 3 below THRUST_MIN (PWM 0).
SATURATING = "p=1.4:1.5,q=-1.5:-1.4,r=-0.05:0.05,I_roll=-33.3:-32.5,I_pitch=32.5:33.3,I_yaw=-5:5"
LOW_BATTERY = (3.0, 3.1)


@pytest.fixture(scope="module")
def cf21(repo_root):
    return load_model(repo_root / "models" / "crazyflie21-nominal.json")


def test_gains_are_the_firmware_defaults_and_read_from_files(tmp_path):
    g = FirmwareRateGains()
    assert g.kp == (250.0, 250.0, 120.0) and g.ki == (500.0, 500.0, 16.7) and g.kd == (2.5, 2.5, 0.0)
    assert g.i_limit == (33.3, 33.3, 166.7) and g.rate_hz == 500.0 and g.d_filter_hz is None
    path = tmp_path / "gains.json"
    path.write_text(json.dumps({"pid_rate.roll_kp": 200, "yaw_ki": 20, "i_limit": [30, 30, 150]}))
    read = read_gains(path)
    assert read.kp == (200.0, 250.0, 120.0) and read.ki == (500.0, 500.0, 20.0) and read.i_limit == (30.0, 30.0, 150.0)
    path.write_text(json.dumps({"roll_kq": 1}))
    with pytest.raises(ModelFileError, match="roll_kq"):
        read_gains(path)
    # lpf2pSetCutoffFreq at 500 Hz, 30 Hz: a unit DC gain
    b0, b1, b2, a1, a2 = replace(g, d_filter_hz=30.0).filter_coefficients()
    assert (b0 + b1 + b2) / (1 + a1 + a2) == pytest.approx(1.0)


def test_logged_parameters_override_the_defaults():
    t = np.arange(3) * 10_000_000
    stream = make_stream("params", t, {"pid_rate.pitch_kd": np.full(3, 3.0), "gyro.x": np.zeros(3)}, {})
    log = FlightLog(streams={"params": stream}, meta=LogMeta("x.csv", "table", "0"))
    gains = logged_rate_gains([log])
    assert gains.kd == (2.5, 3.0, 0.0) and "pid_rate.pitch_kd" in gains.source
    plain = FlightLog(streams={"s": make_stream("s", t, {"gyro.x": np.zeros(3)}, {})}, meta=LogMeta("y.csv", "table", "0"))
    assert logged_rate_gains([plain]) is None


def test_battery_compensation_inverts_the_firmware_map():
    m = MotorModel()
    command = np.array([12000.0, 30000.0, 41417.0, 60000.0])
    for vbat in (3.0, 3.7, 4.2):
        pwm = m.compensated_pwm(command, vbat)
        assert m.firmware_map.thrust(pwm, vbat) == pytest.approx(command * m.per_count, rel=1e-9)
    assert m.compensated_pwm(np.array([1000.0]), 3.7)[0] == 0.0  # below THRUST_MIN: PWM 0
    refined = scaled_map(m.firmware_map, [1.1, 0.9, 1.0, 1.05])
    assert motor_model_from_maps(refined, m.firmware_map, (3.0, 4.2), 0.03).gain.tolist() == pytest.approx(
        [1.1, 0.9, 1.0, 1.05])


def test_firmware_loop_needs_the_rotor_lag(cf21):
    """With the rotors' lag the loop settles; without it the D term's kd/dt makes the 500 Hz loop oscillate."""
    w0 = [[0.6, -0.7, 0.8]]
    lagged = simulate_firmware_loop(cf21, FirmwareRateGains(), MotorModel(), w0, 2.0)
    assert np.abs(lagged.omega[-1, 0]).max() < 0.01 and not lagged.hit_int16[0]
    instant = simulate_firmware_loop(cf21, FirmwareRateGains(), replace(MotorModel(), time_constant=0.0), w0, 2.0)
    assert np.abs(instant.omega[-250:, 0, :2]).max() > 0.1 and instant.hit_int16[0]


def test_flowpipe_contains_10000_firmware_trajectories(cf21):
    motors = replace(MotorModel(), vbat_range=LOW_BATTERY)
    verdict = verify_firmware(cf21, x0=SATURATING, box={k: (-3.0, 3.0) for k in "pqr"}, horizon=1.0, motors=motors)
    fp = verdict.flowpipe
    X0 = verdict.initial
    lo, hi = X0.lo[:6], X0.hi[:6]
    rng = np.random.default_rng(7)
    n = 10_000
    starts = lo + rng.random((n, 6)) * (hi - lo)
    starts[:64] = lo + np.array([[(b >> i) & 1 for i in range(6)] for b in range(64)]) * (hi - lo)
    hits = np.zeros(4, dtype=int)
    sim_lo, sim_hi = np.full(3, np.inf), np.full(3, -np.inf)
    for chunk in np.array_split(np.arange(n), 4):
        trace = simulate_firmware_loop(cf21, FirmwareRateGains(), motors, starts[chunk, :3], 1.0,
                                       integral0=starts[chunk, 3:], substeps=2,
                                       vbat=rng.uniform(*LOW_BATTERY, (500, chunk.size)))
        row = np.searchsorted(fp.t_hi, trace.t - 1e-12).clip(0, fp.t_hi.size - 1)
        inside = (trace.omega >= fp.lo[row, None, :3]) & (trace.omega <= fp.hi[row, None, :3])
        assert inside.all(), f"{(~inside).sum()} rate samples outside the flowpipe"
        tick = np.searchsorted(fp.t_hi, trace.t_tick - 1e-12).clip(0, fp.t_hi.size - 1)
        integ = (trace.integral >= fp.lo[tick, None, 3:6]) & (trace.integral <= fp.hi[tick, None, 3:6])
        assert integ.all(), f"{(~integ).sum()} integral samples outside the flowpipe"
        hits += [trace.hit_integral_clamp.sum(), trace.hit_int16.sum(), trace.hit_pwm_low.sum(),
                 trace.hit_pwm_cap.sum()]
        sim_lo = np.minimum(sim_lo, trace.omega.min(axis=(0, 1)))
        sim_hi = np.maximum(sim_hi, trace.omega.max(axis=(0, 1)))
    clamp, int16, low, cap = hits
    assert clamp > 1000 and int16 > 1000 and low > 1000 and cap > 1000
    extent_fp = np.array([verdict.bounds[v][1] - verdict.bounds[v][0] for v in "pqr"])
    assert np.all(extent_fp <= 1.3 * (sim_hi - sim_lo))  # tight: the enclosures of the corners stay small
    assert verdict.details["saturations_met_ticks"]["pwm_cap"] > 0


def test_verify_firmware_pid_on_the_nominal_model(repo_root, capsys, tmp_path):
    model = str(repo_root / "models" / "crazyflie21-nominal.json")
    assert main(["verify", model, "--rate-controller", "firmware-pid", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["verdict"] == "proved" and doc["controller"]["name"] == "firmware-pid"
    assert doc["controller"]["gains"]["kp"] == [250.0, 250.0, 120.0]
    assert doc["bounds"]["p"][1] >= 1.0 and doc["bounds_last_period"]["p"][1] < 0.3
    gains = tmp_path / "gains.json"
    gains.write_text(json.dumps({"kp": [200, 200, 100]}))
    assert main(["verify", model, "--rate-controller", "firmware-pid", "--gains", str(gains), "--horizon", "0.1",
                 "--json"]) == 3
    assert json.loads(capsys.readouterr().out)["controller"]["gains"]["kp"] == [200.0, 200.0, 100.0]
    assert main(["verify", model, "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["controller"]["name"] == "paper"


@pytest.mark.parametrize("extra", [["--controller", "firmware-pid"], ["--gains", "g.json"],
                                   ["--rate-controller", "firmware-pid", "--step", "0.001"],
                                   ["--rate-controller", "firmware-pid", "--spaceex", "x.xml"],
                                   ["--cfg", "x.cfg"], ["--actuator", "a.json"]])
def test_options_that_do_not_apply_are_errors(repo_root, capsys, extra):
    assert main(["verify", str(repo_root / "models" / "crazyflie21-nominal.json"), *extra]) == 1
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "does not apply" in err and "Traceback" not in err
