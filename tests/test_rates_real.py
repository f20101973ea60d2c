"""Rate models on real flights: inputs, the held-back prediction errors against the baselines, conformance."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from dataclasses import replace
from pathlib import Path

from ident.logs.readers import read_log
from ident.pwa.block_shape import without_block_shape
from ident.pwa.rates import RATE_REGRESSORS, rate_frame
from ident.vehicle.description import load_vehicle
from ident.vehicle.sim import CF21_NOMINAL
from ident.vehicle.torque import torque_path
from quadid.pipeline import rates

REPO = Path(__file__).resolve().parents[1]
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


def test_rate_rows_leave_a_saturated_motor_out_even_with_its_rotor_speed_measured(shared_data):
    from benchmarks.nanodrone import BENCHMARK_VEHICLE

    log = read_log(shared_data / "flights" / "nanodrone" / "square_20251017_run1.parquet")
    frame = rate_frame(log, BENCHMARK_VEHICLE, torque_source="rotor-speed")
    _, path = torque_path(log, BENCHMARK_VEHICLE, rate_hz=100.0)
    saturated = path.quality.usable & ~path.quality.command_usable
    # the quality mask keeps these rows (the rotor speeds are measured); the rate model does not fit on them
    assert saturated.mean() > 0.02 and "saturated at full PWM" in frame.attrs["note"]
    assert not frame["usable"].to_numpy()[saturated[: len(frame)]].any()
    assert frame["usable"].mean() > 0.5


@pytest.fixture(scope="module")
def jana_vehicle(shared_data):
    """The jana vehicle identified on the training flights, as ``quadid fit pwa --preset rates`` does."""
    usd = shared_data / "flights" / "usd"
    logs = [read_log(usd / n) for n in JANA_TRAIN]
    return rates.rate_vehicle(logs, load_vehicle(str(REPO / "models" / "vehicle-cf21-jana.json")), CF21_NOMINAL)


def test_torques_from_the_identified_torque_path(shared_data, jana_vehicle):
    usd = shared_data / "flights" / "usd"
    vehicle = jana_vehicle.description
    # the identified thrust coefficient (1.9-2.0e-8 on these flights), not a thrust stand's
    assert vehicle.thrust_coefficient == pytest.approx(1.95e-8, rel=0.05)
    good = rate_frame(read_log(usd / "jana00"), vehicle)
    assert good.attrs["torque_source"] == "rotor-speed"
    assert {"u", "v", "w"} <= set(good.columns)          # velocity and attitude are logged
    # hover: the rotor-speed thrust carries the 34.7 g vehicle
    assert np.median(good["F"][good["usable"]]) / 9.80665 == pytest.approx(0.0347, rel=0.05)
    doubled = rate_frame(read_log(usd / "jana00"), replace(vehicle, thrust_coefficient=2 * vehicle.thrust_coefficient))
    assert np.allclose(doubled["tau_phi"], 2 * good["tau_phi"])
    broken = rate_frame(read_log(usd / "jana24"), vehicle)
    # rpm.m1 reads zero a fifth of the time: motor 1 from its PWM through its speed model, the others measured
    assert broken.attrs["torque_source"] == "rotor-speed (motor 1 from its PWM through the speed model)"
    assert "omega_1 reads zero" in broken.attrs["note"] and "vbat stuck at 3.7" in broken.attrs["note"]
    assert rate_frame(read_log(usd / "jana24"), vehicle, torque_source="pwm").attrs["torque_source"] == "pwm"
    # the delay the band-limited inertia fits measure: the gyro's filter and the thrust's build-up, a few ms
    assert 0.002 <= jana_vehicle.torque_delay <= 0.01


@pytest.fixture(scope="module")
def jana(shared_data, jana_vehicle):
    usd = shared_data / "flights" / "usd"
    logs = [read_log(usd / n) for n in (*JANA_TRAIN, JANA_HELD)]
    regressors = rates.regressors_for(logs)
    v = jana_vehicle
    train = rates.RateDesign.stack([rates.design([g], v.description, i, regressors, torque_delay=v.torque_delay)
                                    for i, g in enumerate(logs[:-1])])
    held = rates.design(logs[-1:], v.description, 10, regressors, torque_delay=v.torque_delay)
    fit = rates.fit_rates(train, held, v.J, options=rates.RateOptions(max_modes=1), mass=v.params.m)
    return train, held, fit, v


def test_held_back_jana_flight_beats_every_baseline(jana):
    train, held, fit, vehicle = jana
    assert fit.model.regressors[: len(RATE_REGRESSORS)] == RATE_REGRESSORS
    errors = rates.prediction_errors(fit, train, held, fit.refined.X_val, vehicle.params)
    ratio = {name: np.array(e["ratio_to_constant"]) for name, e in errors["models"].items()}
    # issue 12: at most 0.75x the constant predictor at one step and 1.0x at 10 and 50 steps on the held-back
    # flight (here about 0.60 / 0.60 / 0.52 at 1 / 10 / 50 steps): the block shape, not the latest gyro sample
    # alone (0.80 at one step), makes the one-step target; the body velocity predicted along each window (0.72
    # at 50 steps with the logged velocity read, 2.5 with it held at the start) carries the 50-step one
    assert errors["body_velocity"]["along_the_window"] == "predicted"
    assert ratio["quadid"][0] < 0.7 and ratio["quadid"][1] < 0.8 and ratio["quadid"][2] < 0.65
    assert errors["targets"]["1"]["at_most"] == 0.75 and all(t["met"] for t in errors["targets"].values())
    assert ratio["quadid"][0] < ratio["latest_sample"][0] - 0.1 and ratio["latest_sample"][2] > 0.95
    # the baselines the issue names: ARX on the same regressors and physics (identified vehicle) both lose to
    # "constant" at 50 steps; the disturbance state helps the physics at every horizon (here 6.8 -> 1.2 at one
    # step, 33 -> 15 at 50) but does not make it a predictor: the constrained, refined modes do the rest
    assert ratio["arx"][2] > 1.5 and ratio["physics"][2] > 10.0
    assert np.all(ratio["physics_disturbance"] < ratio["physics"]) and ratio["physics_disturbance"][0] < 2.0
    assert np.all(ratio["quadid"] < ratio["physics_disturbance"])
    for mode in rates.physics_summary(fit):
        assert mode["stable"] and mode["torque_sign_ok"]


def test_conformance_covers_the_held_back_jana_flight(jana):
    train, held, fit, _ = jana
    window = fit.selection["observer_window"]
    # the pipeline's conformance replays the model without the block shape (what every step after the first is)
    result, left_out = rates.held_back_conformance(without_block_shape(fit.model), train, held, window, 10)
    # each segment's first row has no disturbance estimate (the observer has no past there): not replayed
    assert left_out == np.unique(held.segment).size
    assert result.samples + result.unchecked + left_out == held.X.shape[0]
    assert result.coverage >= 0.95 and result.inside_fraction >= 0.95, result.to_dict()


def test_a_flight_with_a_dropped_rotor_speed_is_predicted_from_the_working_ones(shared_data, jana):
    train, _, fit, v = jana
    log = read_log(shared_data / "flights" / "usd" / "jana24")
    window = fit.selection["observer_window"]

    def ratios(torques: str) -> np.ndarray:
        d = rates.design([log], v.description, 20, train.regressors, torques, v.torque_delay)
        errors = rates.prediction_errors(fit, train, d, rates.model_regressors(fit.model, d, window), v.params)
        return np.array(errors["models"]["quadid"]["ratio_to_constant"])

    # rpm.m1 drops out on jana24: the torque path keeps motors 2-4 measured and takes motor 1 from its PWM
    # (here about 0.54 / 0.61 / 0.78 at 1 / 10 / 50 steps); every torque from the PWMs loses at every horizon:
    # the measured rotor speeds carry what the motor model does not
    mixed, pwm = ratios("auto"), ratios("pwm")
    assert mixed[0] < 0.6 and mixed[1] < 0.7 and mixed[2] < 1.0
    assert np.all(mixed < pwm - 0.1)
