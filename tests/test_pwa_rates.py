"""Rate-dynamics regressors from flight logs, and the identified rate model."""

from __future__ import annotations

import numpy as np
import pytest

from ident.metrics import multistep_error
from ident.pwa.baselines import PhysicsRates
from ident.pwa.fit import identify_pwa
from ident.pwa.rates import RATE_OUTPUTS, RATE_REGRESSORS, lagged_design, nominal_vehicle, rate_data, rate_design, \
    rate_frame
from ident.logs.readers import read_log
from ident.vehicle.sim import CF21_NOMINAL, load_truth

#: The sample logs' vehicle as the PWM path sees it (their rotors: 28-32 ms); the samples also log rotor
#: speeds, which need an identified thrust coefficient, so the tests below ask for the PWM torques.
SIM_VEHICLE = nominal_vehicle(CF21_NOMINAL, 0.03)

import pandas as pd


@pytest.fixture(scope="module")
def sample_logs(repo_root):
    chirp, multi = repo_root / "logs" / "cf21-chirp.usd", repo_root / "logs" / "cf21-multisine.usd"
    if not chirp.exists() or not multi.exists():
        pytest.skip("sample logs not generated (python logs/make_samples.py)")
    return chirp, multi


def test_lagged_design_rows_and_segments():
    frame = pd.DataFrame({"y": np.arange(6.0), "u": 10 + np.arange(6.0)})
    X, Y, seg = lagged_design(frame, ["y", "y[-1]", "u"], ["y"], np.array([0, 0, 0, 1, 1, 1]))
    # rows 1 (segment 0) and 4 (segment 1): lag and next step stay in one segment
    assert X.tolist() == [[1.0, 0.0, 11.0], [4.0, 3.0, 14.0]]
    assert Y[:, 0].tolist() == [2.0, 5.0] and seg.tolist() == [0, 1]


def test_torque_signs_match_rigid_body(sample_logs):
    """The torque path's torques (FRD mixer, rotor lag) match J w' + w x J w of the true motion, sample for sample."""
    doc, truth = load_truth(sample_logs[0])
    J = np.array([doc["vehicle"]["params"][k] for k in ("Jx", "Jy", "Jz")])
    log = read_log(sample_logs[0])
    frame = rate_frame(log, SIM_VEHICLE, torque_source="pwm")
    t = truth["t"].to_numpy()
    w = truth[["gyro_x", "gyro_y", "gyro_z"]].to_numpy(dtype=float)
    # the frame's rates are the means over the 5 gyro samples (500 Hz) ending at each instant: the slope of
    # the true rates' block means over each 10 ms interval, against the interval's mean torque
    h = 1.0 / log.find("gyro_x").rate_hz
    at = lambda tt: np.mean([np.column_stack([np.interp(tt - i * h, t, w[:, a]) for a in range(3)])  # noqa: E731
                             for i in range(round(0.01 / h))], axis=0)
    t0 = frame["t"].to_numpy()[:-1] + t[0]
    w0, w1 = at(t0), at(t0 + 0.01)
    tau_body = (w1 - w0) / 0.01 * J + np.cross(w0, w0 * J)
    # the torques moved by the block's half-width match best: 4 ms (two samples) less or more match worse
    shifted = [rate_frame(log, SIM_VEHICLE, torque_source="pwm", torque_delay=d) for d in (-2 * h, 2 * h)]
    for axis, name in enumerate(("tau_phi", "tau_theta")):  # roll and pitch are well excited by the chirp
        r = np.corrcoef(tau_body[:, axis], frame[name].to_numpy()[:-1])[0, 1]
        assert r > 0.8, (axis, r)
        for other in shifted:
            assert np.corrcoef(tau_body[:, axis], other[name].to_numpy()[:-1])[0, 1] < r, (axis, r)


def test_torque_delay_moves_the_torques_by_whole_steps(sample_logs):
    """A delay of one model step gives each interval the torque of the one before (rates unchanged)."""
    log = read_log(sample_logs[0])
    now, later = (rate_frame(log, SIM_VEHICLE, torque_source="pwm"),
                  rate_frame(log, SIM_VEHICLE, torque_source="pwm", torque_delay=0.01))
    assert np.allclose(later["tau_phi"].to_numpy()[1:], now["tau_phi"].to_numpy()[:-1])
    assert np.array_equal(later["p"], now["p"])


def test_identified_rate_model_beats_physics_model(sample_logs):
    train, val = (rate_data([read_log(p)], SIM_VEHICLE, torque_source="pwm") for p in sample_logs)
    X, Y, _ = rate_design(train)
    Xv, Yv, segv = rate_design(val)
    assert X.shape[1] == len(RATE_REGRESSORS) and Y.shape[1] == len(RATE_OUTPUTS)
    fit = identify_pwa(X, Y, n_modes=2, regressors=RATE_REGRESSORS, outputs=RATE_OUTPUTS, dt=0.01,
                       X_val=Xv, Y_val=Yv)
    hover = PhysicsRates(CF21_NOMINAL, RATE_REGRESSORS)
    one = lambda m: np.sqrt(np.mean((Yv - m.predict(Xv)) ** 2, axis=0))  # noqa: E731
    assert np.all(one(fit.model)[:2] < one(hover)[:2])
    ms_pwa = multistep_error(fit.model, Xv, Yv, 50, segments=segv).horizon_rms
    ms_hover = multistep_error(hover, Xv, Yv, 50, segments=segv).horizon_rms
    assert np.all(ms_pwa < ms_hover)
    for mode in fit.model.modes:
        assert np.all(mode.residual_bound >= mode.residual_max)


def test_nanobench_rates(shared_data):
    log = read_log(shared_data / "flights" / "nanobench" / "B3_figure8_slow_rep1.csv")
    X, Y, seg = rate_design(rate_data([log], SIM_VEHICLE))
    assert X.shape[0] > 1500  # airborne rows only, at 100 Hz
    assert np.abs(X[:, :3]).max() < 5.0  # no ground contact / landing spikes
    fit = identify_pwa(X, Y, n_modes=1, regressors=RATE_REGRESSORS, outputs=RATE_OUTPUTS, dt=0.01)
    assert np.all(fit.train_fit_pct > 50)
