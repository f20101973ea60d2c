"""The simulator's noise model: random outside moments, the frame's vibration and the firmware's gyro low-pass.

Without them a simulated jana flight is far calmer than the real one (its gyro above 120 Hz twice as loud,
its slow torque a tenth, its constant predictor's one-step error half); the real-data test holds the
simulated spin flight to the real jana05.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from scipy import signal

from ident.vehicle.sim import MomentNoise, SensorNoise, crazyflie21, random_moments, simulate_flight


def test_random_moments_are_stationary_first_order_gauss_markov_processes():
    rate, n = 500.0, 200_000
    m = random_moments((MomentNoise((2e-5, 1e-5, 0.0), 0.1),), n, rate, np.random.default_rng(4))
    np.testing.assert_allclose(m[:, :2].std(axis=0), [2e-5, 1e-5], rtol=0.05)
    assert not np.any(m[:, 2])
    for lag in (5, 50, 100):  # correlation exp(-lag / (rate tau))
        assert np.corrcoef(m[:-lag, 0], m[lag:, 0])[0, 1] == pytest.approx(np.exp(-lag / 50.0), abs=0.03)
    # two processes add; the first sample is already stationary (no start-up from zero)
    both = random_moments((MomentNoise((1.0, 1.0, 1.0), 0.5), MomentNoise((1.0, 1.0, 1.0), 0.002)), 4000, rate,
                          np.random.default_rng(5))
    starts = np.array([random_moments((MomentNoise((1.0, 1.0, 1.0), 0.5),), 1, rate,
                                      np.random.default_rng(s))[0] for s in range(400)])
    assert both.std() == pytest.approx(np.sqrt(2.0), rel=0.2) and starts.std() == pytest.approx(1.0, rel=0.1)
    with pytest.raises(ValueError):
        MomentNoise((1.0, 1.0), 0.1)
    with pytest.raises(ValueError):
        MomentNoise((1.0, -1.0, 0.0), 0.1)


def _band_rms(x: np.ndarray, lo: float, hi: float, fs: float = 500.0) -> np.ndarray:
    f, psd = signal.welch(x - x.mean(axis=0), fs=fs, nperseg=512, axis=0)
    return np.sqrt(psd[(f >= lo) & (f < hi)].sum(axis=0) * (f[1] - f[0]))


def test_the_gyro_low_pass_takes_out_the_vibration_above_its_cut_off_and_keeps_the_motion_below():
    base = crazyflie21(2)
    loud = SensorNoise(gyro_vibration_dps=(3.0, 3.0, 3.0))
    gyro = {}
    for name, noise in (("raw", loud), ("filtered", replace(loud, gyro_lpf_hz=80.0))):
        log = simulate_flight("rate-steps", replace(base, noise=noise), seed=3, duration=4.0).log
        gyro[name] = np.column_stack([log[f"gyro.{a}"] for a in "xyz"])[500:]
    high = _band_rms(gyro["filtered"], 150.0, 250.0) / _band_rms(gyro["raw"], 150.0, 250.0)
    low = _band_rms(gyro["filtered"], 0.5, 10.0) / _band_rms(gyro["raw"], 0.5, 10.0)
    assert np.all(high < 0.3), high  # a two-pole 80 Hz low-pass: (80 / 200)^2 at 200 Hz, less near Nyquist
    assert np.all(np.abs(low - 1.0) < 0.1), low


def test_the_jana_noise_model_makes_the_simulated_spin_flight_as_the_real_jana05(shared_data, tmp_path):
    from benchmarks.sim_vs_real import flight_statistics, simulate

    real = flight_statistics(shared_data / "flights" / "usd" / "jana05")
    stats = {noise_model: simulate("jana05", {"controller": "firmware-pid", "noise_model": noise_model}, tmp_path)[0]
             for noise_model in (True, False)}
    bands = np.array(real["gyro_band_rms_dps"])[:, :2]  # roll and pitch at 5-20, 20-80, 120-250 Hz
    slow = np.array(real["slow_torque_rms_unm"])  # roll, pitch and yaw torque from the rotor speeds at 0.1-1 Hz
    ratio = np.array(stats[True]["gyro_band_rms_dps"])[:, :2] / bands
    assert np.all((ratio > 0.6) & (ratio < 1.6)), ratio
    assert np.all((np.array(stats[True]["slow_torque_rms_unm"]) / slow > 0.6)
                  & (np.array(stats[True]["slow_torque_rms_unm"]) / slow < 1.6)), stats[True]["slow_torque_rms_unm"]
    # the simulator before the noise model: the gyro too quiet at 5-80 Hz and too loud above 120 Hz, no slow torque
    before = np.array(stats[False]["gyro_band_rms_dps"])[:, :2] / bands
    assert np.all(before[:2] < 0.6) and np.all(before[2] > 2.0), before
    assert np.all(np.array(stats[False]["slow_torque_rms_unm"]) / slow < 0.3)
