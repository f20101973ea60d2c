"""Rate-dynamics regressors from flight logs, and the identified rate model."""

from __future__ import annotations

import numpy as np
import pytest

from ident.metrics import multistep_error
from ident.pwa.baselines import PhysicsRates
from ident.pwa.fit import identify_pwa
from ident.pwa.rates import (
    RATE_OUTPUTS,
    RATE_REGRESSORS,
    check_rotor_speeds,
    lagged_design,
    rate_data,
    rate_design,
    torque_from_rotor_speeds,
    wrench_from_pwm,
)
from ident.vehicle.quadrotor import allocation_matrix
from ident.logs.readers import read_log
from ident.vehicle.sim import CF21_NOMINAL, load_truth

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
    """tau from the PWMs (FRD mixer, rotor lag) matches J w' + w x J w of the true motion."""
    doc, truth = load_truth(sample_logs[0])
    J = np.array([doc["vehicle"]["params"][k] for k in ("Jx", "Jy", "Jz")])
    t = truth["t"].to_numpy()
    w = truth[["gyro_x", "gyro_y", "gyro_z"]].to_numpy(dtype=float)
    dw = np.gradient(w, t, axis=0)
    tau_body = dw * J + np.cross(w, w * J)
    pwm = truth[["pwm_1", "pwm_2", "pwm_3", "pwm_4"]].to_numpy(dtype=float)
    dt = float(np.median(np.diff(t)))
    est = wrench_from_pwm(pwm, truth["vbat"].to_numpy(dtype=float), time_constant=0.03, dt=dt)
    for axis in range(2):  # roll and pitch are well excited by the chirp
        r = np.corrcoef(tau_body[:, axis], est[:, 1 + axis])[0, 1]
        assert r > 0.8, (axis, r)


def test_identified_rate_model_beats_physics_model(sample_logs):
    train, val = rate_data([read_log(sample_logs[0])]), rate_data([read_log(sample_logs[1])])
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
    X, Y, seg = rate_design(rate_data([log]))
    assert X.shape[0] > 1500  # airborne rows only, at 100 Hz
    assert np.abs(X[:, :3]).max() < 5.0  # no ground contact / landing spikes
    fit = identify_pwa(X, Y, n_modes=1, regressors=RATE_REGRESSORS, outputs=RATE_OUTPUTS, dt=0.01)
    assert np.all(fit.train_fit_pct > 50)


def test_rotor_speed_torques_follow_the_mixer():
    """Speeding up M1 (front right) and M3 (back left) alone: no roll, no pitch, yaw clockwise (FRD +)."""
    omega = np.full((1, 4), 2000.0)
    base = torque_from_rotor_speeds(omega, CF21_NOMINAL, 2e-8)[0]
    assert base[0] == pytest.approx(4 * 2e-8 * 2000.0**2) and np.allclose(base[1:], 0.0, atol=1e-12)
    up = torque_from_rotor_speeds(np.array([[2100.0, 2000.0, 2100.0, 2000.0]]), CF21_NOMINAL, 2e-8)[0]
    dF = 2e-8 * (2100.0**2 - 2000.0**2)
    assert np.allclose(up, base + allocation_matrix(CF21_NOMINAL) @ np.array([dF, 0.0, dF, 0.0]))
    assert up[1] == pytest.approx(0.0, abs=1e-12) and up[2] == pytest.approx(0.0, abs=1e-12) and up[3] > 0


def test_rotor_speed_check_repairs_spikes_and_rejects_a_dead_channel():
    rng = np.random.default_rng(0)
    omega = 2000.0 + 20.0 * rng.standard_normal((1000, 4))
    omega[:50] = 0.0                      # on the ground: every rotor still, nothing wrong
    spiky = omega.copy()
    spiky[500, 3] = 6e6
    check = check_rotor_speeds(spiky)
    assert check.usable and check.omega[500, 3] == pytest.approx(np.mean(omega[[499, 501], 3]))
    assert "omega_4: 1 implausible" in check.message
    dead = omega.copy()
    dead[100:400, 0] = 0.0                # rpm.m1 reading zero while the vehicle flies (jana24/27/30)
    check = check_rotor_speeds(dead)
    assert not check.usable and check.bad_fraction[0] > 0.3 and np.all(check.bad_fraction[1:] == 0)
