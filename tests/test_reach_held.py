"""Held exogenous regressors (reach.held): the equilibrium coordinates, containment, and what holding proves."""

from __future__ import annotations

import json

import numpy as np
import pytest

from ident.pwa.model import PWAMode, PWAModel
from reach.automaton import pwa_automaton
from reach.controller import Actuator, pwa_loop
from reach.discrete import reach_steps
from reach.algorithms import ZonotopePWA
from reach.errors import ModelDomainError, SpecificationError
from reach.held import held_loop, to_original
from reach.sets import Box
from reach.solve import simulate_pwa_loop, verify_pwa
from reach.spaceex import export_spaceex
from test_reach_pwa import GAINS, J

D_BOX = 0.04                      # the disturbance state's bounds [rad/s per sample]
SLOW = {"d_p": 5e-4, "d_q": 5e-4, "d_r": 5e-4}


def disturbed_model(rate_lim: float = 1.5, residual: float = 1e-3, dt: float = 0.01) -> PWAModel:
    """Two slabs of p: damped Euler steps of ``J w' = tau`` plus an offset and a disturbance state ``d``
    (coefficient one), as the refined rate models are; ``|d| <= D_BOX``."""
    lo = np.r_[np.full(3, -rate_lim), -2e-3, -2e-3, -4e-3, np.full(3, -D_BOX)]
    modes = []
    for i, (a, b) in enumerate(((-rate_lim, 0.0), (0.0, rate_lim))):
        theta = np.zeros((10, 3))
        theta[:3, :3] = np.eye(3) * 0.98
        theta[3:6, :3] = np.diag((1.0 + 0.1 * i) * dt / J)
        theta[6:9, :3] = np.eye(3)
        theta[9] = [0.004, -0.003, 0.001]
        H = np.zeros((2, 9))
        H[0, 0], H[1, 0] = 1.0, -1.0
        modes.append(PWAMode(theta=theta, H=H, h=np.array([b, -a]), residual_max=np.full(3, residual),
                             residual_rms=np.full(3, residual / 3)))
    return PWAModel(("p", "q", "r", "tau_phi", "tau_theta", "tau_psi", "d_p", "d_q", "d_r"), ("p", "q", "r"), dt,
                    tuple(modes), lo, -lo)


ACT = Actuator(np.eye(3), np.zeros(3), 0.03, delay=0.004)


def test_the_equilibrium_of_every_held_disturbance_is_the_origin_of_the_deviations():
    loop = held_loop(pwa_loop(disturbed_model(), GAINS, actuator=ACT), [1e-3] * 3)
    rng = np.random.default_rng(0)
    for d in rng.uniform(-D_BOX, D_BOX, (20, 3)):
        z = np.zeros(len(loop.names))
        z[loop.exog_slice] = d
        mode = loop.modes[0]          # the equilibrium is the first mode's
        np.testing.assert_allclose(mode.F @ z + mode.g, z, atol=1e-12)
        # in the original coordinates: rates 0, the integrators commanding the torque that balances offset and d
        orig = to_original(loop, z)
        assert orig[:3] == pytest.approx(np.zeros(3), abs=1e-12)
        tau = -GAINS.K_I * orig[3:6]
        assert (1.0 * 0.01 / J) * tau + np.array([0.004, -0.003, 0.001]) + d == pytest.approx(np.zeros(3), abs=1e-12)


def test_the_reach_sets_contain_simulations_of_the_original_loop_with_slowly_moving_disturbances():
    model = disturbed_model()
    free = pwa_loop(model, GAINS, actuator=ACT)
    step = np.array([2e-3, 1e-3, 5e-4])
    held = held_loop(free, step)
    P, p = held.equilibrium
    n = len(held.names)
    X0 = Box(np.r_[-0.2, 0.1, -0.1, np.zeros(n - 3)], np.r_[0.0, 0.3, 0.1, np.zeros(n - 3)])
    lo, hi = X0.lo.copy(), X0.hi.copy()
    lo[held.exog_slice], hi[held.exog_slice] = -D_BOX, D_BOX
    X0 = Box(lo, hi)
    steps = 120
    _, rlo, rhi, _, _ = reach_steps(held, X0, 0, steps, ZonotopePWA())
    rng = np.random.default_rng(3)
    count = 400
    dz0 = X0.lo + rng.random((count, n)) * (X0.hi - X0.lo)
    Z = to_original(held, dz0)                      # the same states in the original loop's coordinates
    ex = free.exog_slice
    for k in range(steps):
        inside = np.linalg.solve(P, (Z - p).T).T
        assert np.all(inside >= rlo[k] - 1e-9) and np.all(inside <= rhi[k] + 1e-9), k
        kind = rng.integers(0, 2, (count, 3)) * 2.0 - 1.0 if k % 2 else rng.uniform(-1, 1, (count, 3))
        d = np.clip(Z[:, ex] + kind * step, -D_BOX, D_BOX)
        W = rng.uniform(-1e-3, 1e-3, (count, 3))
        Z = free.step(Z, W, d, lambda phi: model.mode_of(phi, extrapolate=True))


def test_holding_a_slow_disturbance_proves_what_a_free_one_cannot():
    model = disturbed_model(rate_lim=0.15)
    x0 = "p=0.0:0.02,q=-0.02:0.0,r=0.0:0.01"
    with pytest.raises(ModelDomainError):          # a disturbance that jumps each sample drives p out of it
        verify_pwa(model, GAINS, x0, "bounded", period=0.5)
    held = verify_pwa(model, GAINS, x0, "bounded", period=0.5, exog_step=SLOW)
    assert held.verdict == "proved", held.reason
    doc = held.to_dict()
    assert doc["exogenous_held"]["step"] == SLOW and "deviations" in doc["exogenous_held"]["coordinates"]
    # a step as wide as the bounds is a free regressor again: held with it proves nothing either
    with pytest.raises(ModelDomainError):
        verify_pwa(model, GAINS, x0, "bounded", period=0.5, exog_step={k: 2 * D_BOX for k in SLOW})


def test_bad_holds_are_refused(tmp_path):
    loop = pwa_loop(disturbed_model(), GAINS)
    for step in ([1e-3, 1e-3], [1e-3, -1e-3, 0.0], [np.inf, 0.0, 0.0]):
        with pytest.raises(SpecificationError):
            held_loop(loop, step)
    with pytest.raises(SpecificationError, match="held already"):
        held_loop(held_loop(loop, [0.0] * 3), [0.0] * 3)
    with pytest.raises(SpecificationError, match="deviations"):
        verify_pwa(disturbed_model(), GAINS, None, "target:p_I=-1:1", exog_step=SLOW)
    with pytest.raises(SpecificationError, match="unknown regressor"):
        verify_pwa(disturbed_model(), GAINS, None, "bounded", exog_step={"vbat": 0.1})
    held = held_loop(loop, [0.0] * 3)
    with pytest.raises(SpecificationError, match="no SpaceEx form"):
        export_spaceex(pwa_automaton(held), Box(np.zeros(9), np.zeros(9)), "bounded", tmp_path / "held.xml")
    with pytest.raises(SpecificationError, match="not inputs"):
        held_loop(loop, [0.0] * 3).step(np.zeros((1, 9)), np.zeros((1, 3)), np.zeros((1, 3)), lambda phi: 0)


def test_the_command_line_holds_what_exog_step_names(tmp_path, capsys, repo_root):
    from ident.modelio import save_model
    from quadid.cli import main

    path = tmp_path / "pwa.json"
    save_model(disturbed_model(rate_lim=0.15), path)
    base = ["verify", str(path), "--controller", str(repo_root / "models" / "crazyflie1-paper.json"),
            "--x0", "p=0.0:0.02,q=-0.02:0.0,r=0.0:0.01", "--period", "0.5"]
    assert main(base) == 1                         # the free disturbance drives p out of the domain: an error
    assert "outside the model's domain" in capsys.readouterr().err
    assert main(base + ["--exog-step", "d_p=5e-4,d_q=5e-4,d_r=5e-4", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["verdict"] == "proved" and doc["exogenous_held"]["step"] == SLOW
    for bad in ("d_p=-1", "d_p", "d_p=inf", "=0.1", "d_p=0.1,d_p=0.2"):
        assert main(base + ["--exog-step", bad]) == 1
        err = capsys.readouterr().err.strip()
        assert "--exog-step" in err and "\n" not in err


def test_a_witness_is_reported_in_the_original_coordinates():
    model = disturbed_model()
    v = verify_pwa(model, GAINS, "p=0.0:0.02,q=-0.02:0.0,r=0.0:0.01", "target:p=-0.001:0.001", period=0.5,
                   exog_step=SLOW)
    assert v.verdict == "violated" and v.witness is not None
    start = v.witness["initial_state"]
    d = np.array([start["d_p"], start["d_q"], start["d_r"]])
    x_I = np.array([start["p_I"], start["q_I"], start["r_I"]])
    # the integrators start where they balance the offset and the held disturbance (not at the deviation 0)
    balance = (1.0 * 0.01 / J) * (-GAINS.K_I * x_I) + np.array([0.004, -0.003, 0.001]) + d
    assert balance == pytest.approx(np.zeros(3), abs=1e-9) and np.any(np.abs(x_I) > 1e-6)


def test_simulations_of_the_held_loop_are_trajectories_of_the_original_loop():
    """The witness search's trajectories: mapped back, each step is the original loop's with an admissible step
    of d (at most its bound, d within its bounds), also where a step would have left the bounds."""
    model = disturbed_model(residual=0.0)
    free = pwa_loop(model, GAINS, actuator=ACT)
    step = np.array([4e-3, 4e-3, 4e-3])
    held = held_loop(free, step)
    rng = np.random.default_rng(7)
    n = len(held.names)
    Z0 = np.zeros((50, n))
    Z0[:, :3] = rng.uniform(-0.1, 0.1, (50, 3))
    Z0[:, held.exog_slice] = rng.choice([-1.0, 1.0], (50, 3)) * (D_BOX - 1e-3)     # next to the bounds
    ex = free.exog_slice
    clipped = 0
    for dist in ("extreme", "random"):
        path = simulate_pwa_loop(held, Z0, 40, rng, dist)
        assert not np.isnan(path).any()
        orig = np.stack([to_original(held, z) for z in path])
        for k in range(40):
            d0, d1 = orig[k][:, ex], orig[k + 1][:, ex]
            assert np.all(np.abs(d1 - d0) <= step + 1e-12) and np.all(np.abs(d1) <= D_BOX + 1e-12)
            clipped += int(np.sum(np.isclose(np.abs(d1), D_BOX) & ~np.isclose(np.abs(d1 - d0), step)))
            nxt = free.step(orig[k], np.zeros((50, 3)), d1, lambda phi: model.mode_of(phi, extrapolate=True))
            np.testing.assert_allclose(orig[k + 1], nxt, atol=1e-10)
    assert clipped > 0                                  # some steps were cut at a bound
