"""Baselines of the rate predictions, the disturbance observer and the horizon table."""

from __future__ import annotations

import numpy as np
import pytest

from ident.errors import IdentError
from ident.metrics import horizon_table, multistep_error
from ident.pwa.baselines import ConstantRates, PhysicsRates, fit_arx
from ident.pwa.observer import DISTURBANCE, HeldDisturbance, add_disturbance, disturbance_regressors, \
    windowed_past_mean, with_domain
from ident.pwa.rates import RATE_REGRESSORS
from ident.vehicle.sim import CF21_NOMINAL


def _linear_rates(n: int = 600, seed: int = 0):
    """w_{k+1} = 0.98 w + 300 tau + (0.01, 0, -0.01) with random torques, noise-free."""
    rng = np.random.default_rng(seed)
    tau = 1e-4 * rng.standard_normal((n, 3))
    w = np.zeros((n + 1, 3))
    for k in range(n):
        w[k + 1] = 0.98 * w[k] + 300.0 * tau[k] + np.array([0.01, 0.0, -0.01])
    return np.hstack([w[:-1], tau]), w[1:]


def test_constant_predictor_repeats_the_initial_rates():
    X, Y = _linear_rates(60)
    const = ConstantRates(RATE_REGRESSORS)
    sim = const.simulate(X[:2], np.repeat(X[None, 2:5], 2, axis=0))
    assert sim.shape == (2, 4, 3) and np.all(sim == X[:2, None, :3])
    with pytest.raises(IdentError):
        ConstantRates(("p", "q"))


def test_arx_recovers_a_linear_system_and_physics_follows_euler():
    X, Y = _linear_rates()
    arx = fit_arx(X, Y, RATE_REGRESSORS)
    theta = arx.modes[0].theta
    assert np.allclose(np.diag(theta[:3]), 0.98, atol=1e-8) and np.allclose(np.diag(theta[3:6]), 300.0, rtol=1e-6)
    assert np.allclose(theta[-1], [0.01, 0.0, -0.01], atol=1e-9)
    # physics: one explicit Euler step of J w' = tau - w x J w, with the coupling's sign of eq. (9)
    phys = PhysicsRates(CF21_NOMINAL, RATE_REGRESSORS, dt=0.01)
    phi = np.array([[1.0, 2.0, 3.0, 1e-5, -2e-5, 0.0]])
    Jx, Jy, Jz = CF21_NOMINAL.J
    q_dot = ((Jz - Jx) / Jy) * 1.0 * 3.0 - 2e-5 / Jy
    assert phys.predict(phi)[0, 1] == pytest.approx(2.0 + 0.01 * q_dot)
    assert np.allclose(phys.simulate(phi[0], np.zeros((0, 6)))[0], phys.predict(phi)[0])


def test_horizon_table_gives_ratios_to_the_constant_predictor_on_the_same_windows():
    X, Y = _linear_rates()
    models = {"constant": ConstantRates(RATE_REGRESSORS), "arx": fit_arx(X, Y, RATE_REGRESSORS)}
    table = horizon_table(models, X, Y, baseline="constant", horizons=(1, 10, 50))
    assert table["constant"]["ratio_to_constant"] == [1.0, 1.0, 1.0]
    assert np.all(np.array(table["arx"]["ratio_to_constant"]) < 1e-6)  # exact model
    ms = multistep_error(models["constant"], X, Y, 50)
    assert table["constant"]["omega_error"][1] == pytest.approx(ms.mean_norm[9])
    with pytest.raises(IdentError):
        horizon_table(models, X, Y, baseline="nope")


def test_windowed_past_mean_stays_in_its_segment():
    v = np.arange(8.0)[:, None]
    seg = np.array([0, 0, 0, 0, 1, 1, 1, 1])
    m = windowed_past_mean(v, seg, 2)[:, 0]
    assert m.tolist() == [0.0, 0.0, 0.5, 1.5, 0.0, 4.0, 4.5, 5.5]


def test_disturbance_state_is_estimated_from_the_past_and_held_over_a_prediction():
    X, Y = _linear_rates()
    base = fit_arx(X, Y - np.array([0.0, 0.02, 0.0]), RATE_REGRESSORS)  # misses a constant disturbance on q
    model = add_disturbance(base)
    assert model.regressors[-3:] == DISTURBANCE
    seg = np.zeros(len(X), dtype=int)
    Xd = disturbance_regressors(model, X, Y, seg, window=10)
    assert np.allclose(Xd[10:, -3:], [0.0, 0.02, 0.0], atol=1e-9)   # the missing torque, found
    model = with_domain(model, Xd)
    assert np.allclose(model.predict(Xd[20:]), Y[20:], atol=1e-9)
    held = HeldDisturbance(model)
    rows = Xd[21:30].copy()
    rows[:, -3:] = 99.0   # anything measured after the start must not be used
    assert np.allclose(held.simulate(Xd[20], rows), Y[20:30], atol=1e-9)
    assert not np.allclose(model.simulate(Xd[20], rows), Y[20:30])
    with pytest.raises(IdentError):
        HeldDisturbance(base)
