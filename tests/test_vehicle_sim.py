"""The vehicle identification on a simulated flight with the real disturbances, whose truth is known.

The simulated Crazyflie flies a figure eight (about 0.8 m/s) with small rate multisines, with a
velocity-proportional aerodynamic moment of the real size (about 1.7e-4 N m rms), a constant moment
offset, and motors of 30-40 ms lag plus 4 ms dead time; its log has rotor speeds. The controller balances
the slow moments with differential thrust that accelerates nothing: the all-frequency fit is far off, the
band-limited one is not.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from scipy import signal

from ident.logs.quality import check_quality
from ident.logs.readers import read_log
from ident.modelio import load_model
from ident.rotor.flight import fit_rotor_flight
from ident.rotor.map import published_map
from ident.rotor.motors import MotorParams, varied_motors
from ident.vehicle.description import VehicleDescription
from ident.vehicle.identify import identify_flight
from ident.vehicle.sim import Disturbances, Vehicle, crazyflie21, simulate_flight, write_flight
from ident.vehicle.torque import body_torques, flight_frame

REPO = Path(__file__).resolve().parents[1]
DISTURBANCES = Disturbances(aero_moment_coeff=3e-4, moment_offset=(3e-5, -2e-5, 0.0))


def _vehicle() -> Vehicle:
    motors = varied_motors(np.random.default_rng([5, 7]), MotorParams(time_constant=0.04, dead_time=0.004))
    return replace(crazyflie21(5), motors=motors, disturbances=DISTURBANCES)  # type: ignore[arg-type]


@pytest.fixture(scope="module")
def flight(tmp_path_factory: pytest.TempPathFactory):
    vehicle = _vehicle()
    result = simulate_flight("figure8-multisine", vehicle, seed=3, duration=20.0)
    path = write_flight(result, tmp_path_factory.mktemp("sim") / "disturbed.usd", "usd")[0]
    return vehicle, result, read_log(path)


@pytest.fixture(scope="module")
def identified(flight):
    vehicle, _, log = flight
    nominal = load_model(REPO / "models" / "crazyflie21-nominal.json")
    return identify_flight(log, VehicleDescription(name="sim", mass=vehicle.params.m),
                           published_map("firmware_cf21_legacy"), nominal)


def test_the_outside_moments_have_the_real_size(flight):
    vehicle, result, _ = flight
    truth = result.truth
    moment = np.array([DISTURBANCES.moment(uvw) for uvw in truth[["u", "v", "w"]].to_numpy()])
    rms = np.sqrt(np.mean((moment[:, :2] - moment[:, :2].mean(axis=0)) ** 2, axis=0))
    assert np.all((1.0e-4 < rms) & (rms < 2.5e-4))
    # the truth table's wrench includes them: it differs from the rotors' by exactly the moment
    rotors = truth[[f"thrust_{i}" for i in range(1, 5)]].to_numpy() @ vehicle.allocation().T
    np.testing.assert_allclose(truth[["tau_phi", "tau_theta"]].to_numpy() - rotors[:, 1:3], moment[:, :2], atol=1e-12)


def test_the_all_frequency_fit_is_far_off_and_the_band_limited_one_is_not(flight, identified):
    vehicle, _, log = flight
    frame, rate, _ = flight_frame(log, 0.045)
    old = fit_rotor_flight(frame, published_map("firmware_cf21_legacy"), rate_hz=rate, mass=vehicle.params.m)
    J = vehicle.params.J
    old_J = np.array([vehicle.params.m / e.value for e in old.m_over_J])
    assert np.all(old_J / J[:2] > 2.0), old_J / J[:2]
    for axis, j in zip(identified.inertia.axes, J):
        assert axis.identified, axis.reason
        assert axis.J.value == pytest.approx(j, rel=0.10), (axis.axis, axis.J.value / j)
        # the same torques fitted over all frequencies: the closed-loop bias, not the torque path
        if axis.axis != "z":
            assert axis.all_frequency / j > 2.0


def test_motor_lags_thrust_coefficient_and_gains_come_back(flight, identified):
    vehicle, _, _ = flight
    assert identified.path == "rotor speed"
    for lag, motor in zip(identified.lags, vehicle.motors):
        assert lag.time_constant.value == pytest.approx(motor.time_constant, rel=0.1)
        assert 0.0 <= lag.dead_time <= 0.01
    # F = a rpm^2 per motor: the common k_f in N/(rad/s)^2 is their mean
    k_f = np.mean([m.rpm_coeff for m in vehicle.motors]) * (60 / (2 * np.pi)) ** 2
    assert identified.thrust_coefficient.value == pytest.approx(k_f, rel=0.03)
    # the base map is the simulator's nominal cubic: the gains over it are the motors' efficiencies
    # (seen through the rotor speeds, so times each motor's rpm constant over the mean)
    a = np.array([m.rpm_coeff for m in vehicle.motors])
    expected = np.array([m.thrust_scale for m in vehicle.motors]) * a.mean() / a
    np.testing.assert_allclose([g.value for g in identified.gains], expected, rtol=0.03)


def _slow(x: np.ndarray, rate: float) -> np.ndarray:
    """Below 20 Hz, mean removed (the rotor-speed noise is white; a constant offset is no torque error in band)."""
    slow = signal.sosfiltfilt(signal.butter(4, 20.0, fs=rate, output="sos"), x)
    return slow - slow.mean()


def test_the_torque_path_matches_the_true_rotor_torques(flight, identified):
    vehicle, result, log = flight
    frame, rate, quality = flight_frame(log, 0.045)
    path = body_torques(frame, identified.vehicle, quality, rate_hz=rate)
    truth = result.truth[[f"thrust_{i}" for i in range(1, 5)]].to_numpy() @ vehicle.allocation().T
    n = min(len(truth), len(frame))
    for axis in range(2):
        measured, true = _slow(path.torques[:n, axis], rate), _slow(truth[:n, axis + 1], rate)
        assert np.std(measured - true) < 0.05 * np.std(true)
    assert path.sources == ("measured rotor speed",) * 4


def test_a_broken_rotor_speed_channel_goes_the_pwm_way(flight, identified):
    vehicle, result, log = flight
    frame, rate, quality = flight_frame(log, 0.045)
    broken = frame.copy()
    t = np.arange(len(frame)) / rate
    broken.loc[np.sin(2 * np.pi * 2 * t) > 0.3, "omega_1"] = 0.0
    q = check_quality(broken, rate_hz=rate, times_ns=[frame.index.to_numpy()], rotor_diameter=0.045)
    assert "omega_1" in q.bad_channels
    path = body_torques(broken, identified.vehicle, q, rate_hz=rate)
    assert path.sources[0].startswith("PWM through the speed model borrowed")
    truth = result.truth[[f"thrust_{i}" for i in range(1, 5)]].to_numpy() @ vehicle.allocation().T
    n = min(len(truth), len(frame))
    measured, true = _slow(path.torques[:n, 0], rate), _slow(truth[:n, 1], rate)
    assert np.std(measured - true) < 0.1 * np.std(true)
