"""Physically valid, multi-step-refined rate modes on simulated closed-loop flights with an outside torque."""

from __future__ import annotations

import numpy as np
import pytest

from ident.errors import FitError
from ident.pwa.examples import closed_loop_rate_flights
from ident.pwa.fit import identify_pwa
from ident.pwa.model import PWAMode, PWAModel
from ident.pwa.observer import observed_rows
from ident.pwa.rates import RATE_OUTPUTS, RATE_REGRESSORS
from ident.pwa.refine import PhysicalBounds, mode_physics, refine_modes, torque_reliability
from ident.vehicle.sim import CF21_NOMINAL
from quadid.pipeline import rates

J = (1.66e-5, 1.66e-5, 2.93e-5)


def _design(seed: int, n: int, flights: int) -> rates.RateDesign:
    X, Y, S = closed_loop_rate_flights(n, flights, seed, J=J)
    return rates.RateDesign(X, Y, S, np.full(len(X), 3.7), ("simulated",))


@pytest.fixture(scope="module")
def closed_loop():
    train, held = _design(0, 2000, 2), _design(1, 1000, 1)
    clustering = identify_pwa(train.X, train.Y, n_modes=2, regressors=RATE_REGRESSORS, outputs=RATE_OUTPUTS, dt=0.01)
    fit = rates.fit_rates(train, held, J, options=rates.RateOptions(max_modes=2, max_nfev=20))
    return train, held, clustering, fit


def test_free_fit_is_unphysical_but_every_chosen_mode_is_stable_and_right_signed(closed_loop):
    _, _, clustering, fit = closed_loop
    # the closed loop makes the one-step least-squares modes unstable: the thing to fix
    assert max(m["spectral_radius"] for m in mode_physics(clustering.model, J)) > 1.0
    for mode in mode_physics(fit.model, J):
        assert mode["stable"] and mode["spectral_radius"] < 1.0, mode
        assert mode["torque_sign_ok"], mode
        assert all(0.5 - 1e-9 <= r <= 2.0 + 1e-9 for r in mode["J_ratio"]), mode


def test_refined_model_beats_constant_arx_and_physics_on_a_held_back_closed_loop_flight(closed_loop):
    train, held, _, fit = closed_loop
    X_held = fit.refined.X_val if fit.refined.X_val is not None else held.X
    errors = rates.prediction_errors(fit, train, held, X_held, CF21_NOMINAL)
    ratio = {name: np.array(e["ratio_to_constant"]) for name, e in errors["models"].items()}
    assert np.allclose(ratio["constant"], 1.0)
    assert np.all(ratio["quadid"] < 1.0), ratio["quadid"]
    # the open-loop baselines integrate the outside torque: far worse at 50 steps
    assert ratio["arx"][2] > 2.0 and ratio["physics"][2] > 2.0
    assert np.all(ratio["quadid"][1:] < ratio["arx"][1:])
    assert all(t["met"] for t in errors["targets"].values())


def test_bounds_are_checked():
    with pytest.raises(FitError):
        PhysicalBounds((1e-5, 1e-5, -1e-5))
    with pytest.raises(FitError):
        PhysicalBounds(J, j_ratio=(1.5, 2.0))
    with pytest.raises(FitError):
        PhysicalBounds(J, damping=(0.0, 1.0))


def test_mode_physics_reads_radius_and_implied_inertia():
    dt = 0.01
    theta = np.zeros((7, 3))
    theta[:3, :3] = np.diag([0.99, 1.02, 0.95])
    theta[3:6, :3] = np.diag([dt / 2e-5, -dt / 1e-5, dt / 3e-5])
    lo, hi = -np.ones(6), np.ones(6)
    mode = PWAMode(theta=theta, H=np.vstack([np.eye(6), -np.eye(6)]), h=np.r_[hi, -lo],
                   residual_max=np.zeros(3), residual_rms=np.zeros(3))
    model = PWAModel(RATE_REGRESSORS, RATE_OUTPUTS, dt, (mode,), lo, hi)
    (info,) = mode_physics(model, (1e-5, 1e-5, 1e-5))
    assert info["spectral_radius"] == pytest.approx(1.02)
    assert not info["stable"] and not info["torque_sign_ok"]
    assert np.allclose(info["implied_J"], [2e-5, -1e-5, 3e-5])
    assert np.allclose(info["J_ratio"], [2.0, -1.0, 3.0])


@pytest.mark.parametrize("noise", [0.0, 4e-4])
def test_torque_reliability_is_the_share_of_the_torque_variance_that_is_not_measurement_noise(noise):
    X, _, S = closed_loop_rate_flights(3000, 3, 0, J=J, torque_noise=noise)
    reliability = torque_reliability(X[:, 3:6], X[:, :3], S)
    residual = []
    for s in np.unique(S):
        rows = S == s
        x = np.c_[X[rows, :3], np.ones(int(rows.sum()))]
        residual.append(X[rows, 3:6] - x @ np.linalg.lstsq(x, X[rows, 3:6], rcond=None)[0])
    truth = 1.0 - noise**2 / np.vstack(residual).var(axis=0)
    assert np.allclose(reliability, truth, atol=0.02), (reliability, truth)
    assert np.all(reliability > 0.99) if noise == 0.0 else np.all(reliability < 0.6)


@pytest.mark.parametrize("horizon", [10, 50])
def test_a_stretch_whose_gyro_repeats_one_sample_does_not_steer_the_refinement(horizon):
    X, Y, S = closed_loop_rate_flights(2000, 2, 0, J=J)
    # 60 rows of one repeated sample: the constant predictor has no error there at any step
    frozen = np.tile(np.r_[0.3, -0.2, 0.1, 1e-4, -1e-4, 0.0], (60, 1))
    Xf, Yf, Sf = np.vstack([X, frozen]), np.vstack([Y, frozen[:, :3]]), np.r_[S, np.full(60, S.max() + 1)]
    model = identify_pwa(X, Y, n_modes=1, regressors=RATE_REGRESSORS, outputs=RATE_OUTPUTS, dt=0.01).model
    bounds = PhysicalBounds(J)
    plain, with_frozen = (refine_modes(model, x, y, s, bounds=bounds, horizon=horizon, observer_window=None,
                                       max_nfev=20).model for x, y, s in ((X, Y, S), (Xf, Yf, Sf)))
    for fit in (plain, with_frozen):
        (info,) = mode_physics(fit, J)
        assert info["stable"] and info["torque_sign_ok"], info
        assert all(0.5 - 1e-9 <= r <= 2.0 + 1e-9 for r in info["J_ratio"]), info
    gains = [np.array(mode_physics(fit, J)[0]["torque_gain"]) for fit in (plain, with_frozen)]
    assert np.allclose(gains[1], gains[0], rtol=0.1), gains


def test_residual_bounds_leave_out_the_rows_where_the_observer_has_no_estimate(closed_loop):
    train, held, clustering, _ = closed_loop
    refined = refine_modes(clustering.model, train.X, train.Y, train.segment, bounds=PhysicalBounds(J),
                           observer_window=10, max_nfev=10, validation=(held.X, held.Y, held.segment))
    model = refined.model
    for X, Y, seg, bound in ((refined.X, train.Y, train.segment, "residual_max"),
                             (refined.X_val, held.Y, held.segment, "validation_residual_max")):
        residual = np.abs(Y - model.predict(X))
        seen = observed_rows(seg)
        assert np.count_nonzero(~seen) == np.unique(seg).size
        largest = np.max([getattr(m, bound) for m in model.modes], axis=0)
        assert np.allclose(largest, residual[seen].max(axis=0))
    # at a segment's first row d = 0 is no estimate of the outside torque: its residual is what was left out
    first = ~observed_rows(train.segment)
    assert np.any(np.abs(train.Y - model.predict(refined.X))[first].max(axis=0) > model.modes[0].residual_max)
    # the conformance replay leaves the same rows out, and none for a model without the disturbance state
    X, Y, seg, left_out = rates.conformance_rows(model, held, 10)
    assert left_out == np.unique(held.segment).size and len(X) == len(Y) == len(seg) == len(held.X) - left_out
    np.testing.assert_allclose(X, refined.X_val[observed_rows(held.segment)])
    assert rates.conformance_rows(clustering.model, held, None)[3] == 0


def test_prediction_errors_give_every_held_back_flight_alone(closed_loop):
    train, _, _, fit = closed_loop

    def flight(seed: int, name: str, disturbance: float) -> rates.RateDesign:
        X, Y, S = closed_loop_rate_flights(1000, 1, seed, J=J, disturbance=disturbance)
        return rates.RateDesign(X, Y, S + 10 * seed, np.full(len(X), 3.7), (name,))

    # twice the outside torque on a short flight, and one too short for a window of 50 rows
    calm, gusty = flight(1, "calm", 3e-4), flight(3, "gusty", 6e-4).rows(np.arange(1000) < 200)
    short = flight(4, "short", 3e-4).rows(np.arange(1000) < 40)
    held = rates.RateDesign.stack([calm, gusty, short])
    assert held.flights.tolist() == [0] * 1000 + [1] * 200 + [2] * 40

    def errors(d: rates.RateDesign) -> dict:
        return rates.prediction_errors(fit, train, d, rates.model_regressors(fit.model, d, fit.selection["observer_window"]),
                                       CF21_NOMINAL)

    together = errors(held)
    assert list(together["per_flight"]) == ["calm", "gusty"]
    for name, alone in (("calm", calm), ("gusty", gusty)):
        mine = together["per_flight"][name]
        assert np.allclose(mine["ratio_to_constant"], errors(alone)["models"]["quadid"]["ratio_to_constant"])
    # the model loses to the constant predictor on the gusty flight (here 1.46 / 1.06 / 1.08 at 1 / 10 / 50
    # steps), which all the flights together hide (0.94 / 0.69 / 0.95)
    ratios = {n: e["ratio_to_constant"] for n, e in together["per_flight"].items()}
    assert ratios["gusty"][1] > 1.0 and ratios["calm"][1] < 0.8 and together["targets"]["10"]["ratio"] < 0.8, ratios
    assert together["per_flight"]["gusty"]["met"][1] is False and together["per_flight"]["calm"]["met"][1] is True
    assert together["targets"]["10"]["met"] and not together["targets"]["10"]["met_on_every_flight"]
