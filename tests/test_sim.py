"""Tests of the flight simulator (ident.vehicle.sim) and its rotor and battery models."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest
from scipy import signal

from ident.rotor.battery import BatteryParams
from ident.vehicle.control import design_rate
from ident.vehicle.scenarios import SETTLE_S, make_scenario
from ident.rotor.motors import CF21_THRUST_CUBIC, PWM_MAX, MotorParams
from ident.logs.readers import read_log
from ident.logs.schema import G0
from ident.vehicle.sim import (
    CF21_NOMINAL,
    CONTROLLERS,
    TRUTH_COLUMNS,
    crazyflie21,
    load_truth,
    simulate_flight,
    simulate_thrust_stand,
    write_flight,
)


@pytest.fixture(scope="module")
def hover():
    return simulate_flight("hover", seed=3, duration=3.0)


def test_motor_map_inverse_and_plausibility():
    m = MotorParams()
    pwm = np.linspace(10000, PWM_MAX, 40)  # the cubic is 0 below v ~ 0.33 V
    for vbat in (3.0, 3.7, 4.1):
        F = m.steady_thrust(pwm, vbat)
        assert np.all(np.diff(F) > 0)
        np.testing.assert_allclose(m.pwm_for_thrust(F, vbat), pwm, rtol=1e-9)
    # ~0.1-0.16 N per motor at full PWM, between the loaded (3.0 V) and unloaded (3.4 V) battery
    assert 0.10 < float(m.steady_thrust(PWM_MAX, 3.0)) < 0.16
    assert m.pwm_for_thrust(-0.01, 3.7) == 0.0
    assert m.pwm_for_thrust(1.0, 3.7) == PWM_MAX


def test_cubic_matches_the_bitcraze_thrust_stand(shared_data):
    d = pd.read_csv(shared_data / "thrust-stand/bitcraze2021-cf21-stock-prop.csv")
    d = d[d.pwm > 10000]
    model = MotorParams().steady_thrust(d.pwm, d["vbat[V]"])
    measured = d["weight[g]"] * 1e-3 * G0 / 4
    rms = float(np.sqrt(np.mean((model - measured) ** 2)))
    assert rms < 0.01  # N per motor
    assert CF21_THRUST_CUBIC[0] < 0


def test_battery_sags_with_load_and_drains():
    b = BatteryParams()
    assert b.voltage(0.9, 3.0) < b.voltage(0.9, 1.0) < b.ocv(0.9)
    assert b.ocv(0.5) < b.ocv(0.9)
    assert b.current([0.1] * 4) > b.current([0.05] * 4) > b.idle_current
    assert b.soc_rate(2.0) == pytest.approx(-2.0 / 900.0)


def test_hover_needs_m_g_within_the_rotor_and_battery_model(hover):
    tr = hover.truth
    m = hover.vehicle.params.m
    steady = tr[tr.t > 1.0]
    assert steady.F.mean() == pytest.approx(m * G0, rel=2e-3)
    # the rotor model at the PWM commanded and the true vbat gives the same total thrust
    F_map = sum(
        mot.steady_thrust(steady[f"pwm_{i + 1}"], steady.vbat) for i, mot in enumerate(hover.vehicle.motors)
    )
    assert float(np.mean(F_map)) == pytest.approx(m * G0, rel=1e-2)
    assert np.max(np.abs(tr.pos_d + 1.0)) < 0.02 and np.max(np.hypot(tr.pos_n, tr.pos_e)) < 0.05
    assert 30000 < steady.pwm_1.mean() < 60000
    # the battery drains and sags below its open-circuit voltage
    assert tr.soc.iloc[-1] < tr.soc.iloc[0]
    assert np.all(tr.vbat < hover.vehicle.battery.ocv(tr.soc))


def test_reproducible_and_seed_dependent():
    a = simulate_flight("rate-steps", seed=5, duration=2.5)
    b = simulate_flight("rate-steps", seed=5, duration=2.5)
    c = simulate_flight("rate-steps", seed=6, duration=2.5)
    pd.testing.assert_frame_equal(a.truth, b.truth)
    for k in a.log:
        np.testing.assert_array_equal(a.log[k], b.log[k])
    assert not np.allclose(a.log["gyro.x"], c.log["gyro.x"])
    # per-motor variation is part of the vehicle drawn from the seed
    assert len({m.thrust_scale for m in a.vehicle.motors}) == 4
    assert a.vehicle.motors != c.vehicle.motors


def test_usd_round_trip_through_read_log(hover, tmp_path):
    log_path, json_path, table_path = write_flight(hover, tmp_path / "hover.usd")
    lg = read_log(log_path)
    s = lg.stream("fixedFrequency")
    tr = hover.truth
    assert s.rows == len(tr)
    assert s.rate_hz == pytest.approx(500.0, rel=1e-9)
    np.testing.assert_allclose(np.diff(s.t_ns), 2_000_000)
    noise = hover.vehicle.noise
    bias = np.array(hover.sensors["gyro_bias_rads_frd"])
    for i, a in enumerate("xyz"):
        err = s[f"gyro_{a}"] - tr[f"gyro_{a}"]
        assert np.mean(err) == pytest.approx(bias[i], abs=4 * np.radians(noise.gyro_std_dps) / np.sqrt(len(err)) + 1e-6)
        assert np.std(err) == pytest.approx(np.radians(noise.gyro_std_dps), rel=0.05)
    assert np.mean(s["acc_z"]) == pytest.approx(-G0, rel=0.02)  # FRD specific force at hover
    for name in ("roll", "pitch", "yaw", "pos_n", "pos_e", "pos_d", "vel_n", "vel_e", "vel_d"):
        assert np.max(np.abs(s[name] - tr[name])) < 0.03, name
    for i in range(1, 5):
        np.testing.assert_array_equal(s[f"pwm_{i}"], tr[f"pwm_{i}"])
        assert np.median(np.abs(s[f"omega_{i}"] - tr[f"omega_{i}"])) < 10.0  # rad/s
    assert np.max(np.abs(s["vbat"] - tr.vbat)) < 6 * noise.vbat_std
    doc, table = load_truth(log_path)
    assert doc["format"] == "quadid-sim-truth" and doc["log_rate_hz"] == 500.0
    assert list(table.columns) == list(TRUTH_COLUMNS)
    assert len(doc["vehicle"]["motors"]) == 4 and doc["mixer"]["config"] == "X"
    np.testing.assert_allclose(doc["mixer"]["allocation_matrix"], hover.vehicle.allocation())
    assert json.loads(json_path.read_text())["truth_table"] == table_path.name


def test_csv_round_trip_at_100_hz(hover, tmp_path):
    log_path, _, _ = write_flight(hover, tmp_path / "hover.csv", "csv", variables="ident")
    lg = read_log(log_path)
    s = lg.find("gyro_x")
    assert s.rate_hz == pytest.approx(100.0, rel=1e-6)
    tr = hover.truth.iloc[::5].reset_index(drop=True)
    assert s.rows == len(tr)
    assert np.max(np.abs(s["yaw"] - tr.yaw)) < 0.01
    np.testing.assert_array_equal(s["pwm_3"], tr.pwm_3)


def test_chirp_excites_all_axes_without_saturating():
    flights = {c: simulate_flight("chirp", seed=2, duration=7.0, controller=c) for c in CONTROLLERS}
    for controller, flight in flights.items():
        tr = flight.truth[flight.truth.t > 2.5]
        assert np.all(tr[["gyro_x", "gyro_y", "gyro_z"]].std() > [0.4, 0.4, 0.2]), controller
        pwm = tr[[f"pwm_{i}" for i in range(1, 5)]].to_numpy()
        assert np.mean(pwm >= PWM_MAX) < 0.01, controller
    r = flights["paper"]
    # the rates follow the references as the paper's rate loop does once the rotors' first-order
    # lag T is added: J w' = tau_act, T tau_act' = -K_I x_I - K_f w - tau_act, x_I' = w - w_ref
    gains = design_rate(CF21_NOMINAL.J)
    T = float(np.mean([m.time_constant for m in r.vehicle.motors]))
    t = r.truth.t.to_numpy()
    for i, (axis, ref) in enumerate((("gyro_x", "ref_p"), ("gyro_y", "ref_q"), ("gyro_z", "ref_r"))):
        J = r.vehicle.params.J[i]
        A = [[0, 1 / J, 0], [-gains.K_f[i] / T, -1 / T, -gains.K_I[i] / T], [1, 0, 0]]
        model = signal.StateSpace(A, [[0], [0], [-1]], [[1, 0, 0]], [[0]])
        _, y, _ = signal.lsim(model, r.truth[ref].to_numpy(), t)
        late = t > 2.5
        assert np.corrcoef(r.truth[axis][late], y[late])[0, 1] > 0.97, axis


def test_figure8_tracks_and_plus_frame_flies():
    """The paper's controller, with the velocity and acceleration feed-forward the firmware's lacks."""
    r = simulate_flight("figure8", seed=1, duration=12.0, controller="paper")
    tr = r.truth
    assert np.ptp(tr.pos_n) > 1.0 and np.ptp(tr.pos_e) > 0.5
    ref = np.array([r.scenario.setpoint(t).position[:2] for t in tr.t])
    assert np.mean(np.hypot(tr.pos_n - ref[:, 0], tr.pos_e - ref[:, 1])) < 0.25
    plus = simulate_flight("attitude-steps", crazyflie21(0, config="+"), seed=0, duration=4.0, controller="paper")
    assert plus.vehicle.params.config == "+"
    roll = plus.truth.roll[(plus.truth.t > 2.7) & (plus.truth.t < 3.0)]
    assert roll.mean() == pytest.approx(np.radians(10), abs=np.radians(1.5))


def test_the_firmware_flies_the_circle_of_its_scenario():
    """The circle (jana11's: 0.28 m in 3 s) through the start, its feed-forward the path's derivatives."""
    scenario = make_scenario("circle", 10.0, amplitude=0.28, period=3.0)
    t = 5.3  # past the 2 s ramp-in
    sp = scenario.setpoint(t)
    w = 2 * np.pi / 3.0
    tau = t - SETTLE_S
    np.testing.assert_allclose(sp.position[:2], [0.28 * (np.cos(w * tau) - 1), 0.28 * np.sin(w * tau)], atol=1e-9)
    np.testing.assert_allclose(sp.velocity[:2], [-0.28 * w * np.sin(w * tau), 0.28 * w * np.cos(w * tau)], rtol=1e-5)
    np.testing.assert_allclose(sp.acceleration[:2], -w**2 * np.array(sp.position[:2]) - [w**2 * 0.28, 0], atol=1e-3)
    with pytest.raises(ValueError, match="period"):
        make_scenario("hover", period=3.0)
    r = simulate_flight(scenario, seed=2, controller="firmware-pid")
    lap = r.truth[(r.truth.t > 4.5) & (r.truth.t < 7.5)]  # one lap between the ramps
    radius = np.hypot(lap.pos_n + 0.28, lap.pos_e)
    assert radius.mean() == pytest.approx(0.28, rel=0.05) and radius.std() < 0.02
    assert np.median(np.hypot(lap.vel_n, lap.vel_e)) == pytest.approx(0.28 * w, rel=0.1)


def test_thrust_stand_sweep():
    df = simulate_thrust_stand(seed=4, pwm_levels=range(0, 65001, 13000), initial_socs=(0.95, 0.4), hold_s=0.5)
    assert list(df.columns[:7]) == ["weight[g]", "pwm", "vbat[V]", "rpm1", "rpm2", "rpm3", "rpm4"]
    steady = df.groupby(["sweep", "pwm"]).tail(1)
    full = steady[steady.pwm == 65000]
    assert np.all(full["vbat[V]"] < 3.6) and np.all(full["weight[g]"].between(35, 70))
    idle = steady[steady.pwm == 0]
    assert np.all(np.abs(idle["weight[g]"]) < 0.5)
    # a drained battery gives less thrust at the same PWM
    w = full.set_index("sweep")["weight[g]"]
    assert w.loc[1] < w.loc[0]
    # rows in the first samples after a step show the motor transient
    assert df["weight[g]"].diff().abs().max() < 40


@pytest.mark.parametrize("name", ["cf21-chirp.usd", "cf21-multisine.usd", "cf21-hover.usd"])
def test_sample_logs_read_back_and_match_their_truth(repo_root, name):
    path = repo_root / "logs" / name
    doc, truth = load_truth(path)
    assert doc["log_file"] == name and doc["vehicle"]["params"]["config"] == "X"
    s = read_log(path).find("gyro_x")
    step = round(doc["log_rate_hz"] * doc["truth_every"] / doc["controller_hz"])
    gyro = s["gyro_x"][::step] if step >= 1 else s["gyro_x"]
    rows = min(len(gyro), len(truth))
    assert rows >= len(truth) - 1
    err = gyro[:rows] - truth.gyro_x.to_numpy()[:rows]
    assert abs(np.mean(err) - doc["sensors"]["gyro_bias_rads_frd"][0]) < 2e-3
    assert np.std(err) < 3 * np.radians(doc["sensors"]["gyro_std_dps"])


def test_ground_effect_and_outside_moments():
    from ident.vehicle.sim import Disturbances

    d = Disturbances(aero_moment_coeff=3e-4, moment_offset=(1e-5, 0.0, -2e-5), rotor_radius=0.0225)
    # Cheeseman-Bennett: 1 / (1 - (R / 4h)^2), negligible at two diameters, capped at 1.5 near the floor
    assert d.ground_factor(0.09) == pytest.approx(1.0 / (1.0 - (0.0225 / 0.36) ** 2))
    assert 1.0 < d.ground_factor(0.09) < 1.005 and d.ground_factor(0.005) == 1.5
    assert Disturbances().ground_factor(0.01) == 1.0 and not Disturbances().active
    np.testing.assert_allclose(d.moment(np.array([1.0, -2.0, 0.3])), [6e-4 + 1e-5, 3e-4, -2e-5])
    # per axis: roll and yaw answer the side velocity v, pitch the forward velocity u
    axes = Disturbances(aero_moment_coeff=(4e-4, 6e-4, 3e-5))
    np.testing.assert_allclose(axes.moment(np.array([1.0, -2.0, 0.3])), [8e-4, 6e-4, 6e-5])
    assert axes.to_dict()["aero_moment_coeff"] == [4e-4, 6e-4, 3e-5] and d.aero_moment_coeff == (3e-4, 3e-4, 0.0)
    with pytest.raises(ValueError, match="three"):
        Disturbances(aero_moment_coeff=(1e-4, 2e-4))


def test_a_motor_dead_time_delays_the_thrust_by_whole_controller_periods():
    from dataclasses import replace

    from ident.rotor.speed import fit_speed_model

    vehicle = crazyflie21(2, variation=False)
    vehicle = replace(vehicle, motors=(MotorParams(dead_time=0.01),) * 4)
    truth = simulate_flight("rate-steps", vehicle, seed=1, duration=6.0).truth
    drive = np.sqrt(MotorParams().steady_thrust(truth["pwm_1"], truth["vbat"]))
    # thrust goes with speed squared: sqrt(F) follows the drive with the lag and the dead time
    model = fit_speed_model(drive, np.sqrt(truth["thrust_1"].to_numpy()), np.ones(len(truth), bool),
                            rate_hz=500.0, motor=1)
    assert model.time_constant.value == pytest.approx(0.03, rel=0.1)
    assert 0.010 <= model.dead_time <= 0.014
