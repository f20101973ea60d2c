"""The actuator (gain, offset, first-order rotor lag) in the sampled PWA loop (reach.controller.Actuator)."""

from __future__ import annotations

import numpy as np
import pytest

from ident.pwa.model import PWAMode, PWAModel
from ident.vehicle.quadrotor import allocation_matrix
from ident.vehicle.sim import CF21_NOMINAL
from reach.controller import Actuator, pwa_loop
from reach.errors import SpecificationError
from reach.solve import simulate_pwa_loop, verify_pwa
from test_reach_pwa import GAINS, SET2, rate_pwa

G = np.array([[0.9, 0.05, 0.0], [-0.03, 1.1, 0.02], [0.0, 0.04, 0.95]])
OFFSET = np.array([2e-5, -1.5e-5, 1e-5])
ACT = Actuator(G, OFFSET, 0.03)


@pytest.fixture(scope="module")
def lagged():
    return verify_pwa(rate_pwa(4), GAINS, SET2, "bounded", period=0.5, actuator=ACT)


def test_identity_actuator_reproduces_the_loop_without_one():
    model = rate_pwa(4)
    old = pwa_loop(model, GAINS)
    new = pwa_loop(model, GAINS, actuator=Actuator(np.eye(3), np.zeros(3), 0.0))
    assert new.names == old.names == ("p", "q", "r", "p_I", "q_I", "r_I", "vbat") and new.n_lag == 0
    # the feedback written out: tau = -K_f y - K_I x_I, no offset
    M = np.zeros((7, 7))
    M[:3, :3] = np.eye(3)
    M[3:6, :3] = np.diag(-GAINS.K_f)
    M[3:6, 3:6] = np.diag(-GAINS.K_I)
    M[6, 6] = 1.0
    np.testing.assert_array_equal(new.phi_map, M)
    np.testing.assert_array_equal(new.phi_offset, np.zeros(7))
    for a, b, mode in zip(new.modes, old.modes, model.modes):
        np.testing.assert_array_equal(a.F, b.F)
        np.testing.assert_array_equal(a.F[:3], mode.A @ M)
        np.testing.assert_array_equal(a.g[:3], mode.c)
        np.testing.assert_array_equal(a.h, mode.h)


def test_identity_actuator_reproduces_the_recorded_verdict():
    """The flowpipe of the 4-region model from the set (0.5..0.7, -0.8..-0.6, 0.7..0.9), recorded before actuators existed."""
    v = verify_pwa(rate_pwa(4), GAINS, SET2, "bounded", period=0.5, actuator=Actuator())
    assert v.verdict == "proved" and v.fixpoint_index == 3 and v.flowpipe.lo.shape == (151, 7)
    lo, hi = v.flowpipe.lo.min(axis=0)[:6], v.flowpipe.hi.max(axis=0)[:6]
    assert lo.tolist() == pytest.approx([-0.19640311667610796, -0.8, -0.25152806047646353, -0.0012204187134846438,
                                         -0.020995778243603238, -0.0014907570871537654], rel=1e-12)
    assert hi.tolist() == pytest.approx([0.7, 0.22396558857628576, 0.9, 0.0183809176570313, 0.0013539188706267627,
                                         0.02361063883017517], rel=1e-12)
    assert v.to_dict()["actuator"] == {"gain": np.eye(3).tolist(), "offset": [0.0, 0.0, 0.0], "time_constant": 0.0}


def test_lag_matches_a_fine_integration_of_the_held_command():
    loop = pwa_loop(rate_pwa(1), GAINS, actuator=ACT)
    assert loop.names[-3:] == ("tau_phi_s", "tau_theta_s", "tau_psi_s") and loop.n_lag == 3
    rng = np.random.default_rng(0)
    z = np.r_[rng.uniform(-1, 1, 3), rng.uniform(-0.02, 0.02, 3), 3.9, rng.uniform(-3e-4, 3e-4, 3)]
    c = G @ (-GAINS.K_I * z[3:6] - GAINS.K_f * z[:3]) + OFFSET
    # s' = (c - s) / T over one sample with c held: explicit Euler on 200,000 sub-steps, s_j = c + (s_0 - c)(1 - h/T)^j
    n = 200_000
    decay = (1 - loop.dt / n / ACT.time_constant) ** np.arange(n + 1)
    path = c + (z[7:] - c)[None] * decay[:, None]
    mean, s = path[:-1].mean(axis=0), path[-1]
    phi = loop.phi_map @ z + loop.phi_offset
    assert phi[3:6] == pytest.approx(mean, rel=1e-4, abs=1e-12)
    nxt = loop.modes[0].F @ z + loop.modes[0].g
    assert nxt[7:] == pytest.approx(s, rel=1e-4, abs=1e-12)
    a, beta = ACT.lag(loop.dt)
    assert a == pytest.approx(np.exp(-1 / 3)) and beta == pytest.approx(3 * (1 - np.exp(-1 / 3)))


def _assert_contains_simulations(v, act: Actuator, count: int, seed: int) -> None:
    """Every trajectory of the sampled loop from ``count`` points of ``v``'s initial set, under random and extreme
    disturbances, lies in ``v``'s flowpipe."""
    loop = pwa_loop(rate_pwa(4), GAINS, actuator=act)
    rng = np.random.default_rng(seed)
    X0 = v.initial
    Z0 = X0.lo + rng.random((count, X0.dim)) * (X0.hi - X0.lo)
    n = int(round(v.flowpipe.t_hi[-1] / loop.dt))
    t = np.arange(n + 1) * loop.dt
    for dist in ("random", "extreme"):
        Z = simulate_pwa_loop(loop, Z0, n, rng, dist)
        assert not np.isnan(Z).any()
        assert v.flowpipe.contains_samples(t, Z, tol=1e-12).all()


def _held_path(s0: np.ndarray, c: np.ndarray, T: float, dt: float, n: int) -> np.ndarray:
    """The lag ``s' = (c - s) / T`` with ``c`` held, on ``n + 1`` points over ``dt`` (explicit Euler, fine steps)."""
    if T == 0.0:
        return np.repeat(c[None], n + 1, axis=0)
    return c + (s0 - c)[None] * ((1 - dt / n / T) ** np.arange(n + 1))[:, None]


@pytest.mark.parametrize("T, delay", [(0.03, 0.006), (0.03, 0.01), (0.0, 0.004)])
def test_delay_matches_a_fine_integration_of_two_held_commands(T, delay):
    """The regressors are the lagged torque's mean over [t_k - d, t_{k+1} - d): the end of the previous sample
    (the previous command held) and the start of this one."""
    act = Actuator(G, OFFSET, T, delay=delay)
    loop = pwa_loop(rate_pwa(1), GAINS, actuator=act)
    lags = ("tau_phi_s", "tau_theta_s", "tau_psi_s") if T else ()
    assert loop.names[7:] == (*lags, "tau_phi_u", "tau_theta_u", "tau_psi_u") and loop.n_prev == 3
    rng = np.random.default_rng(1)
    y, xi = rng.uniform(-1, 1, 3), rng.uniform(-0.02, 0.02, 3)
    c_prev, s_prev = rng.uniform(-3e-4, 3e-4, 3), rng.uniform(-3e-4, 3e-4, 3)
    c = G @ (-GAINS.K_I * xi - GAINS.K_f * y) + OFFSET
    n = 200_000
    before = _held_path(s_prev, c_prev, T, loop.dt, n)          # [t_{k-1}, t_k] under the previous command
    after = _held_path(before[-1], c, T, loop.dt, n)             # [t_k, t_{k+1}] under this one
    path = np.concatenate([before[:-1], after[:-1]])             # 2n points, spacing dt / n
    k = int(round(delay / loop.dt * n))
    mean = path[n - k: 2 * n - k].mean(axis=0)
    z = np.r_[y, xi, 3.9, before[-1] if T else [], c_prev]
    phi = loop.phi_map @ z + loop.phi_offset
    assert phi[3:6] == pytest.approx(mean, rel=1e-4, abs=1e-12)
    nxt = loop.modes[0].F @ z + loop.modes[0].g
    assert nxt[-3:] == pytest.approx(c, rel=1e-12)               # the command becomes the previous one
    if T:
        assert nxt[7:10] == pytest.approx(after[-1], rel=1e-4, abs=1e-12)


def test_no_delay_is_the_loop_without_one_and_a_delay_beyond_a_sample_is_refused():
    model = rate_pwa(4)
    old, new = pwa_loop(model, GAINS, actuator=ACT), pwa_loop(model, GAINS, actuator=Actuator(G, OFFSET, 0.03, delay=0.0))
    assert new.names == old.names and new.n_prev == 0
    for a, b in zip(new.modes, old.modes):
        np.testing.assert_allclose(a.F, b.F, rtol=1e-12, atol=1e-18)
    np.testing.assert_allclose(new.phi_map, old.phi_map, rtol=1e-12, atol=1e-18)
    assert "delay" not in ACT.to_dict() and Actuator.from_dict({"delay": 0.005}).delay == 0.005
    with pytest.raises(SpecificationError, match="longer than the loop's sample time"):
        pwa_loop(model, GAINS, actuator=Actuator(G, OFFSET, 0.03, delay=0.011))
    with pytest.raises(SpecificationError, match="delay must be >= 0"):
        Actuator(delay=-1e-3)


def test_flowpipe_with_a_delay_contains_disturbed_trajectories():
    # (with the 30 ms lag of the other tests a delay of 3 ms or more already takes this 20 rad/s design out of the
    # model's domain: 9 ms puts the loop's spectral radius at 0.995-1.002, against 0.961-0.963 without a delay)
    act = Actuator(G, OFFSET, 0.01, delay=0.005)
    v = verify_pwa(rate_pwa(4), GAINS, SET2, "bounded", period=0.5, actuator=act)
    assert v.verdict == "proved", v.reason
    assert v.to_dict()["actuator"]["delay"] == 0.005
    assert set(v.to_dict()["initial_set"]) >= {"tau_phi_u", "tau_theta_u", "tau_psi_u"}
    _assert_contains_simulations(v, act, 3000, 8)


def test_flowpipe_with_actuator_contains_disturbed_trajectories(lagged):
    v = lagged
    assert v.verdict == "proved", v.reason
    d = v.to_dict()
    assert d["actuator"]["time_constant"] == 0.03 and d["actuator"]["gain"] == G.tolist()
    assert d["actuator"]["offset"] == OFFSET.tolist()
    assert d["exogenous_bounds"] == {"vbat": [3.5, 4.2]}
    assert set(d["initial_set"]) >= {"tau_phi_s", "tau_theta_s", "tau_psi_s"}
    _assert_contains_simulations(v, ACT, 4000, 7)


def test_initial_lagged_torque_defaults_to_the_initial_command_and_can_be_given(lagged):
    X0 = lagged.initial
    loop = pwa_loop(rate_pwa(4), GAINS, actuator=ACT)
    cmd = loop.command_map @ X0.center + loop.command_offset
    rad = np.abs(loop.command_map) @ X0.radius
    np.testing.assert_allclose(X0.lo[-3:], cmd - rad, rtol=1e-12)
    np.testing.assert_allclose(X0.hi[-3:], cmd + rad, rtol=1e-12)
    v = verify_pwa(rate_pwa(2), GAINS, SET2 + ",tau_phi_s=-1e-4:1e-4", "bounded", period=0.5, horizon=0.5,
                   actuator=ACT)
    assert v.details["initial_set"]["tau_phi_s"] == [-1e-4, 1e-4]
    assert v.details["initial_set"]["tau_theta_s"] != [0.0, 0.0]
    with pytest.raises(SpecificationError, match="unknown variable"):
        verify_pwa(rate_pwa(2), GAINS, "tau_phi_s=0:1", period=0.5, horizon=0.5)  # no lag, no such state


def test_motor_gains_give_the_mixer_actuator():
    params = CF21_NOMINAL
    same = Actuator.from_motor_gains(np.ones(4), params)
    np.testing.assert_allclose(same.gain, np.eye(3), atol=1e-12)
    np.testing.assert_allclose(same.offset, 0.0, atol=1e-15)
    k = np.array([1.1, 1.0, 1.0, 1.0])
    act = Actuator.from_motor_gains(k, params, time_constant=0.03)
    M = allocation_matrix(params)
    F = params.m * params.g
    # hover thrust is shared equally by the X mixer: motor 1 gives 10 % more of F/4
    np.testing.assert_allclose(act.offset, M[1:, 0] * 0.1 * F / 4, rtol=1e-10)
    assert act.time_constant == 0.03
    back = Actuator.from_dict(act.to_dict())
    np.testing.assert_array_equal(back.gain, act.gain)
    np.testing.assert_array_equal(back.offset, act.offset)


def test_malformed_actuators_are_errors():
    with pytest.raises(SpecificationError):
        Actuator(np.eye(2))
    with pytest.raises(SpecificationError):
        Actuator(offset=[0, 0])
    with pytest.raises(SpecificationError):
        Actuator(time_constant=-0.01)
    theta = np.zeros((3, 1))
    theta[0, 0], theta[1, 0] = 1.0, DT_GAIN
    model = PWAModel(("p", "tau_phi"), ("p",), 0.01,
                     (PWAMode(theta=theta, H=np.zeros((1, 2)), h=np.zeros(1), residual_max=[1e-3],
                              residual_rms=[1e-3]),),
                     [-1, -1e-3], [1, 1e-3])
    pwa_loop(model, GAINS)  # tau_phi depends on p only
    coupled = np.eye(3)
    coupled[0, 1] = 0.1
    with pytest.raises(SpecificationError, match="needs output 'q'"):
        pwa_loop(model, GAINS, actuator=Actuator(coupled))


DT_GAIN = 0.01 / 9.036e-6


def true_loop(model, act: Actuator, Z0: np.ndarray, n: int, rng, extreme: bool) -> np.ndarray:
    """Trajectories of the loop with the uncertain gain and offset themselves (new ones each step), not their enclosure.

    ``Z0`` columns: p, q, r, p_I, q_I, r_I, vbat, then the lagged torques when ``act`` has a lag.
    """
    a, beta = act.lag(model.dt)
    Z = Z0.copy()
    out = [Z.copy()]
    for _ in range(n):
        y, xi, s = Z[:, :3], Z[:, 3:6], Z[:, 7:]
        u = -GAINS.K_I * xi - GAINS.K_f * y
        r = rng.integers(0, 2, (len(Z), 3, 3)) * 2.0 - 1 if extreme else rng.uniform(-1, 1, (len(Z), 3, 3))
        r_off = rng.integers(0, 2, (len(Z), 3)) * 2.0 - 1 if extreme else rng.uniform(-1, 1, (len(Z), 3))
        c = np.einsum("nij,nj->ni", act.gain + act.gain_radius * r, u) + act.offset + act.offset_radius * r_off
        m = beta * s + (1 - beta) * c if act.time_constant else c
        phi = np.column_stack([y, m, Z[:, 6]])
        idx = model.mode_of(phi)
        assert np.all(idx >= 0)
        bound = np.stack([model.modes[i].residual_bound for i in idx])
        w = bound * (rng.integers(0, 2, bound.shape) * 2.0 - 1 if extreme else rng.uniform(-1, 1, bound.shape))
        nxt = np.column_stack([model.predict(phi) + w, xi + model.dt * y, rng.uniform(3.5, 4.2, len(Z))])
        if act.time_constant:
            nxt = np.column_stack([nxt, a * s + (1 - a) * c])
        Z = nxt
        out.append(Z.copy())
    return np.stack(out)


def test_uncertain_gain_encloses_the_true_switching_loop():
    model = rate_pwa(4)
    act = Actuator.from_gain_interval(0.97, 1.03, OFFSET, time_constant=0.03)
    v = verify_pwa(model, GAINS, SET2, "bounded", period=0.5, actuator=act)
    assert v.verdict == "proved", v.reason
    names = v.flowpipe.names
    assert names[7:] == ("tau_phi_e", "tau_theta_e", "tau_psi_e", "tau_phi_s", "tau_theta_s", "tau_psi_s")
    d = v.to_dict()
    assert np.allclose(d["actuator"]["gain_radius"], 0.03 * np.eye(3))
    assert "tau_phi_e" not in d["exogenous_bounds"]
    # the torque errors the flowpipe carries are gain_radius times the largest command there
    e = v.flowpipe.lo[1:, 7:10], v.flowpipe.hi[1:, 7:10]
    np.testing.assert_allclose(e[0], -e[1])
    assert np.all(e[1] > 0) and e[1].max() < 0.03 * 1.2 * np.abs(v.flowpipe.hi[:, :3]).max() * GAINS.K_f.max() * 2
    keep = [i for i, n in enumerate(names) if not n.endswith("_e")]
    X0 = v.initial
    rng = np.random.default_rng(11)
    Z0 = (X0.lo + rng.random((3000, X0.dim)) * (X0.hi - X0.lo))[:, keep]
    n = int(round(v.flowpipe.t_hi[-1] / model.dt))
    t = np.arange(n + 1) * model.dt
    fp = v.flowpipe
    rows = np.searchsorted(fp.t_hi, t - 1e-12).clip(0, fp.t_hi.size - 1)
    for extreme in (False, True):
        Z = true_loop(model, act, Z0, n, rng, extreme)
        lo, hi = fp.lo[rows][:, None, keep], fp.hi[rows][:, None, keep]
        assert np.all((Z >= lo - 1e-12) & (Z <= hi + 1e-12))
    # a wider gain interval gives wider bounds
    narrow = verify_pwa(model, GAINS, SET2, "bounded", period=0.5,
                        actuator=Actuator(act.gain, OFFSET, 0.03))
    assert v.bounds["p"][0] < narrow.bounds["p"][0] and v.bounds["q"][1] > narrow.bounds["q"][1]


def test_uncertain_offset_encloses_the_true_switching_loop():
    """An offset known only to within offset_radius, changing every step: every trajectory stays inside."""
    model = rate_pwa(4)
    base = Actuator.from_gain_interval(0.98, 1.02, OFFSET, time_constant=0.03)
    act = Actuator(base.gain, base.offset, base.time_constant, base.gain_radius, offset_radius=[3e-6, 3e-6, 2e-6])
    v = verify_pwa(model, GAINS, SET2, "bounded", period=0.5, actuator=act)
    assert v.verdict == "proved", v.reason
    assert np.allclose(v.to_dict()["actuator"]["offset_radius"], [3e-6, 3e-6, 2e-6])
    names = v.flowpipe.names
    keep = [i for i, n in enumerate(names) if not n.endswith("_e")]
    rng = np.random.default_rng(5)
    X0 = v.initial
    Z0 = (X0.lo + rng.random((3000, X0.dim)) * (X0.hi - X0.lo))[:, keep]
    n = int(round(v.flowpipe.t_hi[-1] / model.dt))
    fp = v.flowpipe
    rows = np.searchsorted(fp.t_hi, np.arange(n + 1) * model.dt - 1e-12).clip(0, fp.t_hi.size - 1)
    for extreme in (False, True):
        Z = true_loop(model, act, Z0, n, rng, extreme)
        assert np.all((Z >= fp.lo[rows][:, None, keep] - 1e-12) & (Z <= fp.hi[rows][:, None, keep] + 1e-12))
    known = verify_pwa(model, GAINS, SET2, "bounded", period=0.5, actuator=base)
    width = {name: d.bounds_last_period["p"][1] - d.bounds_last_period["p"][0] for name, d in
             (("uncertain", v), ("known", known))}
    assert width["uncertain"] > width["known"]
