"""The body velocity predicted along a rate model's rollout (:mod:`ident.pwa.translation`)."""

from __future__ import annotations

import numpy as np
import pytest

from ident.errors import FitError, IdentError
from ident.pwa.model import PWAMode, PWAModel
from ident.pwa.rates import BODY_VELOCITY, RATE_OUTPUTS, RATE_REGRESSORS
from ident.pwa.translation import PredictedVelocity, Translation, fit_translation

DT, MASS = 0.01, 0.0347
TRUE = Translation(0.97, (0.3, 0.45, 0.2), MASS)


def _rate_model(velocity_gain: float, names: tuple[str, ...] = (*RATE_REGRESSORS, *BODY_VELOCITY)) -> PWAModel:
    """``p, q, r`` next = 0.98 of now + a torque gain + ``velocity_gain`` (-v, u, 0): rates that feel the velocity."""
    theta = np.zeros((len(names) + 1, 3))
    for i in range(3):
        theta[i, i] = 0.98
        theta[3 + i, i] = 300.0 * DT
    if "u" in names:
        theta[names.index("v"), 0] = -velocity_gain
        theta[names.index("u"), 1] = velocity_gain
    lo, hi = np.full(len(names), -1e6), np.full(len(names), 1e6)
    mode = PWAMode(theta=theta, H=np.vstack([np.eye(len(names)), -np.eye(len(names))]), h=np.r_[hi, -lo],
                   residual_max=np.zeros(3), residual_rms=np.zeros(3))
    return PWAModel(names, RATE_OUTPUTS, DT, (mode,), lo, hi)


def _flight(model: PWAModel, steps: int = 400, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Rows ``(p, q, r, torques, u, v, w)`` and ``(F, quaternion)`` of a coupled rollout of ``model`` and ``TRUE``."""
    rng = np.random.default_rng(seed)
    torques = 1e-5 * np.cumsum(rng.normal(0.0, 1.0, (steps, 3)), axis=0) * 0.2
    thrust = MASS * 9.80665 * (1.0 + 0.1 * np.sin(np.arange(steps) * 0.05)) / TRUE.thrust_scale
    w, v, q = np.zeros(3), np.array([0.3, -0.2, 0.05]), np.array([1.0, 0.0, 0.0, 0.0])
    rows, extra = [], []
    for k in range(steps):
        rows.append(np.r_[w, torques[k], v])
        extra.append(np.r_[thrust[k], q])
        v_next = v + DT * TRUE.acceleration(w[None], v[None], q[None], thrust[k:k + 1])[0]
        w_next = model.predict(rows[-1][None])[0]
        e0, e = q[0], q[1:]
        q = q + DT * 0.5 * np.r_[-e @ w, e0 * w + np.cross(e, w)]
        w, v, q = w_next, v_next, q / np.linalg.norm(q)
    return np.array(rows), np.array(extra)


def test_the_translational_equations_are_recovered_by_least_squares():
    X, E = _flight(_rate_model(0.0), seed=1)
    fit = fit_translation(X[:, :3], X[:, 6:9], E[:, 1:], E[:, 0], np.zeros(len(X)), MASS, DT)
    assert fit.thrust_scale == pytest.approx(TRUE.thrust_scale, rel=1e-6)
    np.testing.assert_allclose(fit.drag, TRUE.drag, rtol=1e-6)
    with pytest.raises(FitError, match="too few"):
        fit_translation(X[:5, :3], X[:5, 6:9], E[:5, 1:], E[:5, 0], np.zeros(5), MASS, DT)


def test_the_coupled_rollout_is_the_flight_and_reads_no_velocity_after_the_start():
    model = _rate_model(2e-3)
    X, E = _flight(model, seed=2)
    predictor = PredictedVelocity(model, TRUE, DT)
    full = np.hstack([X, E])
    starts = np.array([0, 100, 250])
    horizon = 50
    rows = np.stack([full[s + 1:s + horizon] for s in starts])
    predicted = predictor.simulate(full[starts], rows)
    truth = np.stack([X[s + 1:s + horizon + 1, :3] for s in starts])
    np.testing.assert_allclose(predicted, truth, atol=1e-9)      # the rollout is the flight's own dynamics
    garbage = rows.copy()
    garbage[:, :, 6:9] = 50.0                                     # a velocity logged along the window is not read
    np.testing.assert_allclose(predictor.simulate(full[starts], garbage), predicted, atol=1e-12)
    held = rows[:, :, :9].copy()
    held[:, :, 6:9] = full[starts, None, 6:9]
    assert np.max(np.abs(model.simulate(full[starts, :9], held) - truth)) > 1e-4   # the velocity's change matters
    with pytest.raises(IdentError, match="body velocity"):
        PredictedVelocity(_rate_model(0.0, RATE_REGRESSORS), TRUE, DT)
