"""Synthetic PWARX examples with known truth (for tests and ``benchmarks/pwa.py``).

* :func:`three_mode` — the classic example of Ferrari-Trecate et al. (2003):
  ``phi_k = [y_{k-1}, u_{k-1}]``, ``y_k = theta_i^T [phi_k; 1] + e_k`` with
  ``theta_1 = [-0.4, 1, 1.5]`` where ``[4, -1, 10] [phi; 1] < 0``,
  ``theta_2 = [0.5, -1, -0.5]`` where that is ``>= 0`` and ``[5, 1, -6] [phi; 1] <= 0``,
  ``theta_3 = [-0.3, 0.5, -1.7]`` where ``[5, 1, -6] [phi; 1] > 0``;
  ``u`` uniform in ``[-4, 4]``, ``e`` Gaussian.
* :func:`shared_parameters` — ``y = u + 0.2`` for ``u <= -1`` and ``u >= 2``,
  ``y = -u + 2`` between: one affine map on two separate regions (not convex),
  ``u`` uniform in ``[-4, 4]``, noise variance 0.01 by default.
* :func:`slab_rate_model` — a rate-dynamics PWA model with known regions, for
  the verification of sampled PWA closed loops.
* :func:`closed_loop_rate_flights`, :func:`fast_gyro_rate_flights` — rate data
  of closed-loop flights with a slow outside torque, at the model's rate or
  logged by a faster, vibrating gyro (for the refinement and the block shape).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ident.pwa.model import PWAMode, PWAModel

#: True parameters of :func:`three_mode`, one row per mode: (a, b, c) of ``y = a y_{k-1} + b u_{k-1} + c``.
THREE_MODE_THETA = np.array([[-0.4, 1.0, 1.5], [0.5, -1.0, -0.5], [-0.3, 0.5, -1.7]])
#: True parameters of :func:`shared_parameters` per region (left, middle, right): (slope, constant).
SHARED_THETA = np.array([[1.0, 0.2], [-1.0, 2.0], [1.0, 0.2]])


@dataclass(frozen=True)
class Example:
    """Data of a synthetic example and its truth.

    Attributes
    ----------
    X, Y
        ``(N, n)`` regressors and ``(N, 1)`` noisy outputs.
    region
        ``(N,)`` true region of each sample.
    theta
        ``(R, n + 1)`` true parameters of each region.
    y_true
        ``(N,)`` noise-free outputs ``theta_region^T [phi; 1]``.
    """

    X: np.ndarray
    Y: np.ndarray
    region: np.ndarray
    theta: np.ndarray
    y_true: np.ndarray


def three_mode_region(X: np.ndarray) -> np.ndarray:
    """True region (0, 1, 2) of regressors ``[y_{k-1}, u_{k-1}]`` in :func:`three_mode`."""
    a = 4.0 * X[:, 0] - X[:, 1] + 10.0
    b = 5.0 * X[:, 0] + X[:, 1] - 6.0
    return np.where(a < 0, 0, np.where(b <= 0, 1, 2))


def three_mode(n: int, sigma: float, seed: int) -> Example:
    """Simulate ``n`` steps of the 3-mode PWARX system (see the module docstring)."""
    rng = np.random.default_rng(seed)
    u = rng.uniform(-4.0, 4.0, n)
    e = sigma * rng.standard_normal(n)
    X = np.empty((n, 2))
    y_prev = 0.0
    th = THREE_MODE_THETA
    for k in range(n):
        yp, uk = y_prev, u[k]
        if 4.0 * yp - uk + 10.0 < 0:
            i = 0
        elif 5.0 * yp + uk - 6.0 <= 0:
            i = 1
        else:
            i = 2
        X[k, 0], X[k, 1] = yp, uk
        y_prev = th[i, 0] * yp + th[i, 1] * uk + th[i, 2] + e[k]
    region = three_mode_region(X)
    y_true = np.einsum("nj,nj->n", np.c_[X, np.ones(n)], th[region])
    return Example(X=X, Y=(y_true + e)[:, None], region=region, theta=th, y_true=y_true)


def shared_parameters(n: int, seed: int, noise_var: float = 0.01) -> Example:
    """Samples of the 1-D shared-parameter example (see the module docstring)."""
    rng = np.random.default_rng(seed)
    u = rng.uniform(-4.0, 4.0, n)
    region = np.where(u <= -1.0, 0, np.where(u >= 2.0, 2, 1))
    y_true = SHARED_THETA[region, 0] * u + SHARED_THETA[region, 1]
    Y = y_true + np.sqrt(noise_var) * rng.standard_normal(n)
    return Example(X=u[:, None], Y=Y[:, None], region=region, theta=SHARED_THETA, y_true=y_true)


def match_modes(theta_hat: np.ndarray, theta_true: np.ndarray) -> np.ndarray:
    """For each identified parameter vector, the index of the nearest true one."""
    d = np.linalg.norm(theta_hat[:, None, :] - theta_true[None, :, :], axis=2)
    return np.argmin(d, axis=1)


def parameter_error(theta_hat: np.ndarray, theta_true: np.ndarray) -> float:
    """``max_i ||theta_i_hat - theta_i|| / ||theta_i||`` over the true modes, each
    compared with its nearest identified parameter vector."""
    d = np.linalg.norm(theta_true[:, None, :] - theta_hat[None, :, :], axis=2)
    return float(np.max(np.min(d, axis=1) / np.linalg.norm(theta_true, axis=1)))


def slab_rate_model(n_regions: int, J: np.ndarray, dt: float = 0.01, residual: float = 1e-3) -> PWAModel:
    """A rate-dynamics PWA model with known regions, for verification tests and benchmarks.

    Euler steps of ``J w' = tau`` (regressors p, q, r, the three torques and
    vbat; outputs the next p, q, r) whose input gain varies across
    ``n_regions`` slabs of p, with a small vbat term and a constant; every
    mode's residual bound is ``residual``.
    """
    lo = np.array([-1.5, -1.5, -1.5, -2e-3, -2e-3, -4e-3, 3.5])
    hi = np.array([1.5, 1.5, 1.5, 2e-3, 2e-3, 4e-3, 4.2])
    edges = np.linspace(lo[0], hi[0], n_regions + 1)
    inertia = np.asarray(J, dtype=float).reshape(3)
    modes = []
    for i in range(n_regions):
        theta = np.zeros((8, 3))
        theta[:3, :3] = np.eye(3)
        theta[3:6, :3] = np.diag((1.0 + 0.1 * np.sin(1.7 * i)) * dt / inertia)
        theta[6, :] = 1e-4
        theta[7, :] = -3.85e-4
        H = np.zeros((2, 7))
        H[0, 0], H[1, 0] = 1.0, -1.0
        modes.append(PWAMode(theta=theta, H=H, h=np.array([edges[i + 1], -edges[i]]),
                             residual_max=np.full(3, residual), residual_rms=np.full(3, residual / 3)))
    return PWAModel(regressors=("p", "q", "r", "tau_phi", "tau_theta", "tau_psi", "vbat"), outputs=("p", "q", "r"),
                    dt=dt, modes=tuple(modes), domain_lo=lo, domain_hi=hi)


def gain_slab_model(n_modes: int = 3, bound: float = 2e-3, rate_lim: float = 4.0,
                    J: np.ndarray = (1.66e-5, 1.66e-5, 2.93e-5), dt: float = 0.01) -> PWAModel:
    """Rate dynamics with a mode-dependent torque gain (+-15 %), small coupling and offsets, in slabs of p.

    Regressors p, q, r and the three torques; outputs the next p, q, r; every
    mode's residual bound is ``bound``; the domain is ``|rates| <= rate_lim``,
    ``|torques| <= 6e-3``. For conformance tests and benchmarks.
    """
    inertia = np.asarray(J, dtype=float).reshape(3)
    lo = np.array([-rate_lim, -rate_lim, -rate_lim, -6e-3, -6e-3, -6e-3])
    edges = np.r_[-rate_lim, np.linspace(-0.4, 0.4, n_modes - 1), rate_lim] if n_modes > 1 else [-rate_lim, rate_lim]
    modes = []
    for i in range(n_modes):
        theta = np.zeros((7, 3))
        theta[:3, :3] = np.eye(3) * (1 - 0.01 * i)
        theta[0, 1] = 0.002 * (i - 1)
        theta[3:6, :3] = np.diag((1 + 0.15 * (i - 1)) * dt / inertia)
        theta[6] = [1e-3 * (i - 1), -5e-4, 2e-4]
        H = np.zeros((2, 6))
        H[0, 0], H[1, 0] = 1.0, -1.0
        modes.append(PWAMode(theta=theta, H=H, h=np.array([edges[i + 1], -edges[i]]),
                             residual_max=np.full(3, bound), residual_rms=np.full(3, bound / 2)))
    return PWAModel(("p", "q", "r", "tau_phi", "tau_theta", "tau_psi"), ("p", "q", "r"), dt, tuple(modes), lo, -lo)


def excited_flights(model: PWAModel, noise: float, n: int = 2000, n_seg: int = 4, seed: int = 0,
                    J: np.ndarray = (1.66e-5, 1.66e-5, 2.93e-5)) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Closed-loop-like flights of a rate model: rate feedback plus multisine torques, uniform noise.

    Returns
    -------
    X, Y, segment
        Regressors (rates, torques), next-step rates with noise uniform in
        ``[-noise, noise]``, and the flight index of each row (``n_seg`` flights).
    """
    inertia = np.asarray(J, dtype=float).reshape(3)
    rng = np.random.default_rng(seed)
    X, Y, S = [], [], []
    per = n // n_seg
    t = np.arange(per) * model.dt
    for s in range(n_seg):
        y = rng.uniform(-0.5, 0.5, 3)
        f, ph = rng.uniform(0.3, 3, (3, 3)), rng.uniform(0, 6, (3, 3))
        exc = np.sin(2 * np.pi * f[None] * t[:, None, None] + ph[None]).sum(axis=2) * inertia * 30
        for k in range(per):
            phi = np.r_[y, -85.0 * inertia * y + exc[k]]
            y = model.predict(phi[None])[0] + rng.uniform(-noise, noise, 3)
            X.append(phi)
            Y.append(y)
            S.append(s)
    return np.array(X), np.array(Y), np.array(S)


def _reference_and_disturbance(rng: np.random.Generator, t: np.ndarray,
                                disturbance: float) -> tuple[np.ndarray, np.ndarray]:
    """``(len(t), 3)`` a multisine rate reference (0.3-4 Hz) and a slow outside torque (0.05-0.3 Hz) at ``t``."""
    f_ref, ph_ref = rng.uniform(0.3, 4.0, (4, 3)), rng.uniform(0, 2 * np.pi, (4, 3))
    ref = 0.4 * np.sin(2 * np.pi * f_ref[None] * t[:, None, None] + ph_ref[None]).sum(axis=1)
    f_d, ph_d = rng.uniform(0.05, 0.3, (3, 3)), rng.uniform(0, 2 * np.pi, (3, 3))
    dist = disturbance / 2 * np.sin(2 * np.pi * f_d[None] * t[:, None, None] + ph_d[None]).sum(axis=1)
    return ref, dist


def closed_loop_rate_flights(n: int = 3000, n_seg: int = 3, seed: int = 0, dt: float = 0.01,
                             J: np.ndarray = (1.66e-5, 1.66e-5, 2.93e-5), disturbance: float = 3e-4,
                             time_constant: float = 0.03, gyro_noise: float = 0.01,
                             torque_noise: float = 1e-5) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Rate data of closed-loop flights with an unmodelled, slowly varying outside torque.

    The body obeys ``J w' = tau + d`` (exact steps of ``dt``, no gyroscopic
    coupling); a PI rate controller (bandwidth about 20 rad/s) tracks a
    multisine reference through a first-order actuator lag ``time_constant``;
    ``d`` is a sum of slow sinusoids (0.05-0.3 Hz) of amplitude about
    ``disturbance`` [N m] per axis, which the controller's integral cancels:
    the measured torque then carries ``-d`` at low frequency, as on real
    flights. The gyro and the torque are measured with Gaussian noise.

    Returns
    -------
    X, Y, segment
        Regressors ``(p, q, r, tau_phi, tau_theta, tau_psi)`` (measured rates
        and applied torques), next-step measured rates, and the flight index.
    """
    inertia = np.asarray(J, dtype=float).reshape(3)
    rng = np.random.default_rng(seed)
    a = np.exp(-dt / time_constant)
    kp, ki = 20.0 * inertia, 100.0 * inertia
    per = n // n_seg
    t = np.arange(per + 1) * dt
    X, Y, S = [], [], []
    for s in range(n_seg):
        ref, dist = _reference_and_disturbance(rng, t, disturbance)
        w = np.zeros(3)
        tau = np.zeros(3)
        integral = np.zeros(3)
        rows_w, rows_tau = [], []
        for k in range(per + 1):
            w_meas = w + gyro_noise * rng.standard_normal(3)
            err = ref[k] - w_meas
            integral += err * dt
            command = kp * err + ki * integral
            tau_next = a * tau + (1.0 - a) * command
            applied = 0.5 * (tau + tau_next)
            rows_w.append(w_meas)
            rows_tau.append(applied + torque_noise * rng.standard_normal(3))
            w = w + dt * (applied + dist[k]) / inertia
            tau = tau_next
        W, T = np.array(rows_w), np.array(rows_tau)
        X.append(np.hstack([W[:-1], T[:-1]]))
        Y.append(W[1:])
        S.append(np.full(per, s))
    return np.vstack(X), np.vstack(Y), np.concatenate(S)


def fast_gyro_rate_flights(n: int = 3000, n_seg: int = 3, seed: int = 0, dt: float = 0.01, sub: int = 5,
                           J: np.ndarray = (1.66e-5, 1.66e-5, 2.93e-5), vibration: float = 0.05,
                           vibration_hz: tuple[float, float] = (55.0, 75.0), disturbance: float = 3e-4,
                           time_constant: float = 0.03, gyro_noise: float = 0.005,
                           torque_noise: float = 1e-5) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Closed-loop rate flights logged by a gyro ``sub`` times faster than the model, with frame vibration.

    As :func:`closed_loop_rate_flights` (PI rate loop, first-order actuator
    lag, a slow outside torque), but stepped and controlled at ``dt / sub``,
    and the gyro measures the rates plus a vibration of the frame: per axis a
    sinusoid of ``vibration`` [rad/s] whose frequency wanders slowly within
    ``vibration_hz`` (the 50-80 Hz of a real Crazyflie's gyro), plus white
    noise. Rows are on the model's clock as :func:`ident.pwa.rates.rate_frame`
    puts a fast log: the rates are the mean of the ``sub`` gyro samples up to
    each instant, the block shape (:mod:`ident.pwa.block_shape`) their latest
    ``min(sub - 1, 4)`` deviations from it, the torques the mean over the
    interval moved half a block later.

    Returns
    -------
    X, Y, segment
        Regressors ``(p, q, r, tau_phi, tau_theta, tau_psi, p_b0, ..., r_b{m-1})``,
        next-step rates (block means) and the flight index.
    """
    from ident.pwa.block_shape import BLOCK_SHAPE_SAMPLES, block_shape

    inertia = np.asarray(J, dtype=float).reshape(3)
    rng = np.random.default_rng(seed)
    h = dt / sub
    a = np.exp(-h / time_constant)
    kp, ki = 20.0 * inertia, 100.0 * inertia
    count = min(sub - 1, BLOCK_SHAPE_SAMPLES)
    per = n // n_seg
    steps = (per + 2) * sub
    t = np.arange(steps) * h
    X, Y, S = [], [], []
    for s in range(n_seg):
        ref, dist = _reference_and_disturbance(rng, t, disturbance)
        lo, hi = vibration_hz
        wander = np.sin(2 * np.pi * rng.uniform(0.1, 0.5, 3)[None] * t[:, None] + rng.uniform(0, 2 * np.pi, 3)[None])
        phase = np.cumsum(2 * np.pi * (lo + (hi - lo) * (0.5 + 0.5 * wander)) * h, axis=0)
        vib = vibration * np.sin(phase + rng.uniform(0, 2 * np.pi, 3)[None])
        w, tau, integral = np.zeros(3), np.zeros(3), np.zeros(3)
        gyro, applied = np.empty((steps, 3)), np.empty((steps, 3))
        for i in range(steps):
            gyro[i] = w + vib[i] + gyro_noise * rng.standard_normal(3)
            err = ref[i] - gyro[i]
            integral += err * h
            tau_next = a * tau + (1.0 - a) * (kp * err + ki * integral)
            applied[i] = 0.5 * (tau + tau_next)
            w = w + h * (applied[i] + dist[i]) / inertia
            tau = tau_next
        ends = np.arange(1, per + 2) * sub  # block k ends at native sample ends[k]
        blocks = np.stack([gyro[e - sub + 1:e + 1] for e in ends])  # (rows, sub, 3)
        rates = blocks.mean(axis=1)
        shape = block_shape(blocks, count)
        half = (sub - 1) // 2
        torques = np.stack([applied[e - half:e - half + sub].mean(axis=0) for e in ends])
        torques += torque_noise * rng.standard_normal(torques.shape)
        X.append(np.hstack([rates[:-1], torques[:-1], shape[:-1]]))
        Y.append(rates[1:])
        S.append(np.full(per, s))
    return np.vstack(X), np.vstack(Y), np.concatenate(S)
