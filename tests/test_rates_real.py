"""Rate models on real flights: inputs, the held-back prediction errors against the baselines, conformance."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from ident.logs.readers import read_log
from ident.pwa.rates import RATE_REGRESSORS, rate_frame
from ident.rotor.map import published_map
from ident.vehicle.sim import CF21_NOMINAL
from quadid.pipeline import rates

JANA_TRAIN = ("jana00", "jana02", "jana05")
JANA_HELD = "jana11"


def test_nanodrone_preset_reads_rates_rotor_speeds_and_pose(shared_data):
    path = shared_data / "flights" / "nanodrone" / "random1_20251017_run1.parquet"
    raw = pd.read_parquet(path)
    log = read_log(path)
    assert log.meta.format == "table-nanodrone"
    frame = log.to_frame(100.0, columns=["gyro_x", "gyro_y", "gyro_z", "omega_1", "quat_w", "quat_y", "vel_e"])
    # FLU body / z-up world -> FRD / NED; eRPM over the benchmark's 6 pole pairs -> rad/s
    assert frame["gyro_x"].iloc[1000] == pytest.approx(raw["wx"].iloc[1000])
    assert frame["gyro_y"].iloc[1000] == pytest.approx(-raw["wy"].iloc[1000])
    assert frame["gyro_z"].iloc[1000] == pytest.approx(-raw["wz"].iloc[1000])
    assert frame["omega_1"].iloc[1000] == pytest.approx(raw["m1_erpm"].iloc[1000] * 2 * np.pi / 360)
    assert frame["quat_y"].iloc[1000] == pytest.approx(-raw["qy"].iloc[1000])
    assert frame["vel_e"].iloc[1000] == pytest.approx(-raw["vy"].iloc[1000])


def test_torques_from_rotor_speeds_where_the_rpm_deck_works_else_from_pwm(shared_data):
    usd = shared_data / "flights" / "usd"
    good = rate_frame(read_log(usd / "jana00"))
    assert good.attrs["torque_source"] == "rotor-speed" and good.attrs["note"] == ""
    assert {"u", "v", "w"} <= set(good.columns)          # velocity and attitude are logged
    # hover: the rotor-speed thrust carries the 34.7 g vehicle
    assert np.median(good["F"]) / 9.80665 == pytest.approx(0.0347, rel=0.05)
    broken = rate_frame(read_log(usd / "jana24"), rotor=published_map("firmware_cf21_legacy"))
    assert broken.attrs["torque_source"] == "pwm"
    assert "omega_1" in broken.attrs["note"] and "PWM" in broken.attrs["note"]
    assert "vbat constant at 3.700 V" in broken.attrs["note"]     # the other input of the PWM path is broken too


@pytest.fixture(scope="module")
def jana(shared_data):
    usd = shared_data / "flights" / "usd"
    logs = [read_log(usd / n) for n in (*JANA_TRAIN, JANA_HELD)]
    regressors = rates.regressors_for(logs)
    rotor = published_map("firmware_cf21_legacy")
    train = rates.RateDesign.stack([rates.design([g], rotor, CF21_NOMINAL, 0.075, i, regressors)
                                    for i, g in enumerate(logs[:-1])])
    held = rates.design(logs[-1:], rotor, CF21_NOMINAL, 0.075, 10, regressors)
    fit = rates.fit_rates(train, held, CF21_NOMINAL.J, options=rates.RateOptions(max_modes=1))
    return train, held, fit


def test_held_back_jana_flight_beats_every_baseline(jana):
    train, held, fit = jana
    assert fit.model.regressors[: len(RATE_REGRESSORS)] == RATE_REGRESSORS
    errors = rates.prediction_errors(fit, train, held, fit.refined.X_val, CF21_NOMINAL)
    ratio = {name: np.array(e["ratio_to_constant"]) for name, e in errors["models"].items()}
    # issue 12: at most 1.0x the constant predictor at 10 and 50 steps on the held-back flight (here
    # 0.85 / 0.68 / 0.74 at 1 / 10 / 50 steps); the one-step target of 0.75x is not reached
    assert ratio["quadid"][1] < 0.8 and ratio["quadid"][2] < 0.9 and ratio["quadid"][0] < 0.9
    # the baselines the issue names: ARX on the same regressors and physics both lose to "constant" at 50 steps
    assert ratio["arx"][2] > 1.5 and ratio["physics"][2] > 10.0
    for mode in rates.physics_summary(fit):
        assert mode["stable"] and mode["torque_sign_ok"]


def test_conformance_covers_the_held_back_jana_flight(jana):
    train, held, fit = jana
    window = fit.selection["observer_window"]
    result = rates.held_back_conformance(fit.model, train, held, window, 10)
    assert result.samples + result.unchecked == held.X.shape[0]
    assert result.coverage >= 0.95 and result.inside_fraction >= 0.95, result.to_dict()
