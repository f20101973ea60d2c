"""The flight simulator flying the firmware's cascaded PID (``controller="firmware-pid"``).

It hovers and tracks its scenarios; its rate stage is the one of ``simulate_firmware_loop`` (same inputs, same
PWM); and the flowpipe ``verify_firmware`` proves for the simulated vehicle contains the simulated rates.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from ident.rotor.map import RotorMap, published_map
from ident.rotor.motors import CF21_THRUST_CUBIC
from ident.vehicle.control import Setpoint
from ident.vehicle.firmware_cascade import FirmwarePidController, FirmwarePidGains
from ident.vehicle.firmware_pid import (
    FirmwareRateGains,
    MotorModel,
    hover_command,
    motor_model_from_maps,
    motor_pwm,
    simulate_firmware_loop,
)
from ident.vehicle.scenarios import HOVER_HEIGHT, YAW_SPIN_RATE, Scenario, make_scenario
from ident.vehicle.sim import SensorNoise, crazyflie21, simulate_flight
from reach.solve import verify_firmware


def test_firmware_flight_hovers():
    truth = simulate_flight("hover", seed=2, duration=4.0, controller="firmware-pid").truth
    assert np.abs(truth[["pos_n", "pos_e"]].to_numpy()).max() < 0.03
    assert np.abs(-truth.pos_d.to_numpy() - HOVER_HEIGHT).max() < 0.03
    assert np.degrees(np.abs(truth[["roll", "pitch", "yaw"]].to_numpy())).max() < 2.0


def test_firmware_flight_tracks_a_figure_eight_half_a_second_late():
    """controllerPid holds a position without velocity feed-forward: it follows the lemniscate about 0.4 s late."""
    sc = make_scenario("figure8", 12.0, seed=1)
    truth = simulate_flight(sc, seed=1, controller="firmware-pid").truth
    late = truth.t.to_numpy() > 4.0
    pos = truth[["pos_n", "pos_e"]].to_numpy()[late]

    def error(delay: float) -> float:
        ref = np.array([sc.setpoint(t - delay).position[:2] for t in truth.t.to_numpy()[late]])
        return float(np.hypot(*(pos - ref).T).max())

    assert error(0.4) < 0.15 < 0.4 < error(0.0)
    assert np.ptp(pos[:, 0]) > 1.8 and np.ptp(pos[:, 1]) > 0.9
    assert np.abs(-truth.pos_d.to_numpy() - HOVER_HEIGHT).max() < 0.03


def test_firmware_flight_follows_a_yaw_spin():
    truth = simulate_flight("yaw-spin", seed=1, duration=8.0, controller="firmware-pid").truth
    spin = (truth.t > 4.0) & (truth.t < 6.5)
    assert truth.gyro_z[spin].mean() == pytest.approx(YAW_SPIN_RATE, rel=0.03)
    assert np.abs(truth[["pos_n", "pos_e"]].to_numpy()).max() < 0.05


def test_rate_stage_of_the_flight_controller_is_simulate_firmware_loops():
    """Same rates, same collective, set point zero: the flight controller's rate stage gives the loop's PWM."""
    params = crazyflie21(0, variation=False).params
    motors = MotorModel()
    rng = np.random.default_rng(3)
    w0 = np.array([[2.5, -2.4, 1.0], [-0.6, 0.7, -0.8], [0.05, 0.0, 2.0], [-1.5, -1.0, 0.3]])
    K = 150
    base = hover_command(params, motors) + rng.uniform(-3000.0, 3000.0, (K, 4))
    trace = simulate_firmware_loop(params, FirmwareRateGains(), motors, w0, K / 500.0, base_command=base, vbat=3.7,
                                   substeps=4)
    assert trace.hit_int16.any()  # the comparison reaches the saturations
    for i in range(4):
        ctrl = FirmwarePidController(FirmwarePidGains(), np.full(4, base[0, i]))
        ctrl.rate_state.integ[:] = 0.0
        for k in range(K):
            commands, _ = ctrl.rate_stage(trace.omega[4 * k, i], np.zeros(3), base[k, i])
            pwm, _, _ = motor_pwm(motors, commands[None], np.array([[3.7]]))
            np.testing.assert_array_equal(pwm[0], trace.pwm[k, i])


def test_verify_firmware_contains_the_simulated_rates():
    """The flight simulator flies its firmware in rate mode (rates held at zero) from disturbed rates; the reach
    set proved for the simulated vehicle's rate loop contains the roll, pitch and yaw rates it flies.

    Why only so: controllerPid keeps its yaw *angle* PID in the loop even in rate mode, so a yaw rate
    disturbance moves the yaw angle and the yaw rate set point away from zero, which the verified loop (set
    point zero) does not model: from r0 = 0.02 rad/s (inside the verified initial set) the flown yaw rate leaves
    the flowpipe after that PID asked for a yaw rate; from r0 = 0 it stays inside.
    """
    vehicle = replace(crazyflie21(0, variation=False), noise=SensorNoise(*(0.0,) * 9))
    # the simulator's rotors are the firmware's cubic rounded to 5 digits: enclosed, not assumed equal
    motors = motor_model_from_maps(RotorMap(family="cubic_vmotor", coef=[list(CF21_THRUST_CUBIC)], source="sim"),
                                   published_map("firmware_cf21_legacy"), (3.0, 4.2), 0.03)
    x0 = "p=0.4:0.6,q=-0.6:-0.4,r=-0.02:0.02,tau_phi_s=0:0,tau_theta_s=0:0,tau_psi_s=0:0"
    verdict = verify_firmware(vehicle.params, x0=x0, motors=motors, base_command=(40000.0, 43000.0))
    assert verdict.verdict == "proved"
    fp = verdict.flowpipe
    hold = Scenario("rate-hold", 1.5, lambda t: Setpoint("rate", position=(0.0, 0.0, HOVER_HEIGHT)), "rates at 0")

    def flown(w0):
        truth = simulate_flight(hold, vehicle, seed=0, controller="firmware-pid", initial_rates=w0).truth
        base = truth.cmd_F.to_numpy() / 4.0 / MotorModel().per_count
        assert 40000.0 < base.min() and base.max() < 43000.0
        row = np.searchsorted(fp.t_hi, truth.t.to_numpy() - 1e-12)
        w = truth[["gyro_x", "gyro_y", "gyro_z"]].to_numpy()
        return truth, (w >= fp.lo[row, :3]) & (w <= fp.hi[row, :3])

    for w0 in [(0.4, -0.6, 0.0), (0.6, -0.4, 0.0), (0.6, -0.6, 0.0), (0.4, -0.4, 0.0)]:
        assert flown(w0)[1].all(), w0
    truth, inside = flown((0.5, -0.5, 0.02))
    assert inside[:, :2].all() and not inside[:, 2].all()
    first_out = int(np.argmax(~inside[:, 2]))
    assert np.abs(truth.ref_r.to_numpy()[:first_out]).max() > 1e-3  # the yaw angle PID asked for a yaw rate


def _yaw_pwm_spectrum(pwm: np.ndarray, fs: float) -> tuple[float, float]:
    """Standard deviation of the yaw differential of the PWM, ``(m1 + m3 - m2 - m4)/4``, and its peak above 20 Hz."""
    from scipy import signal

    pwm = np.asarray(pwm, dtype=float)
    yaw = (pwm[:, 0] + pwm[:, 2] - pwm[:, 1] - pwm[:, 3]) / 4.0
    f, p = signal.welch(yaw - yaw.mean(), fs=fs, nperseg=1024)
    return float(yaw.std()), float(f[f > 20][np.argmax(p[f > 20])])


def test_simulated_yaw_spin_oscillates_as_the_real_jana05(shared_data):
    """jana05 yaws at -135 deg/s: the yaw PID's D term on the 100 Hz set-point steps shakes its PWM at 100 Hz.

    The firmware-flown simulation of the jana vehicle shows the same oscillation; the paper's controller
    (and the firmware with an ideal estimator and set points every tick) does not.
    """
    from ident.logs.readers import read_log
    from ident.vehicle.sim import JANA_DISTURBANCES, JANA_MASS, JANA_MOTOR, PAPER_TIMING

    real = read_log(str(shared_data / "flights" / "usd" / "jana05")).stream("fixedFrequency")
    real_std, real_peak = _yaw_pwm_spectrum(np.column_stack([real[f"pwm_{i}"] for i in range(1, 5)]), real.rate_hz)
    vehicle = replace(crazyflie21(21, mass=JANA_MASS, motor=JANA_MOTOR, initial_soc=0.92), disturbances=JANA_DISTURBANCES)

    def simulated(**kw):
        truth = simulate_flight("yaw-spin", vehicle, seed=1, duration=8.0, controller="firmware-pid", **kw).truth
        return _yaw_pwm_spectrum(truth[[f"pwm_{i}" for i in range(1, 5)]].to_numpy()[truth.t > 3.0], 500.0)

    sim_std, sim_peak = simulated()
    ideal_std, ideal_peak = simulated(timing=PAPER_TIMING)
    assert 95.0 < real_peak < 105.0 and 95.0 < sim_peak < 105.0
    assert 0.6 < sim_std / real_std < 1.4
    assert ideal_std < 0.3 * real_std and not 95.0 < ideal_peak < 105.0
