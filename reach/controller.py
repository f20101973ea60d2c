"""Closed rate loops built from models: the nominal plant and an identified PWA model.

Continuous loop (nominal model, da Cunha 2015 eqs. 9, 13-16, correct signs).
State ``x = (p, q, r, p_I, q_I, r_I)``, controller ``tau = -K_I x_I - K_f w``,
``x_I' = w`` (reference zero)::

    p' = a1 B1 + tau_phi/Jx,   a1 = (Jy - Jz)/Jx,   B1 = q r
    q' = a2 B2 + tau_theta/Jy, a2 = (Jz - Jx)/Jy,   B2 = p r
    r' = a3 B3 + tau_psi/Jz,   a3 = (Jx - Jy)/Jz,   B3 = p q

i.e. ``x' = A x + E B`` with the couplings ``B`` as inputs, which a relaxation
(:mod:`reach.relax`) bounds.

Sampled loop (identified PWA model, :class:`ident.pwa.model.PWAModel`). State
``z = (outputs, their integral states, exogenous regressors[, lagged torques])``;
per step ``dt`` the controller is sampled and held (zero-order hold),
``u_k = -K_I x_I,k - K_f y_k``, the integral advanced by forward Euler
``x_I,k+1 = x_I,k + dt y_k``, the command passed through the
:class:`Actuator` (gain, offset, first-order lag, exact for the held command)
to the torque regressors, and in region ``i``::

    y_{k+1} = A_i phi_k + c_i + w_k,   |w_k| <= residual_bound_i (training, validation, conformance max),

with ``phi_k`` an affine function of ``z_k``. Exogenous regressors (e.g.
``vbat``) are time-varying inputs bounded by an interval (by default the
model's domain box).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from ident.vehicle.control import RateGains

from .errors import SpecificationError

RATE_STATES: tuple[str, ...] = ("p", "q", "r", "p_I", "q_I", "r_I")
_TAU_AXIS = {"tau_phi": 0, "tau_theta": 1, "tau_psi": 2}
_TAU_NAMES = ("tau_phi", "tau_theta", "tau_psi")
_RATE_AXIS = {"p": 0, "q": 1, "r": 2}


@dataclass(frozen=True)
class RateLoop:
    """The continuous rate loop ``x' = A x + E B`` (couplings ``B`` as inputs).

    Attributes
    ----------
    J
        Inertias (Jx, Jy, Jz) [kg m^2] (NaN for a loop read from a file that gives only its matrices).
    gains
        The rate controller's gains (``None`` for such a loop).
    A, E
        ``(6, 6)`` and ``(6, 3)`` matrices of the loop with ``B`` as input.
    coupling
        ``(a1, a2, a3)``, the coefficients of ``B1, B2, B3`` in ``p', q', r'``.
    """

    J: np.ndarray
    gains: RateGains | None
    A: np.ndarray
    E: np.ndarray
    coupling: np.ndarray
    names: tuple[str, ...] = RATE_STATES

    def rhs(self, X: np.ndarray, B: np.ndarray | None = None) -> np.ndarray:
        """Vectorised right-hand side for states ``X`` (shape (..., 6)).

        With ``B=None`` the true nonlinear couplings ``q r, p r, p q`` are used;
        otherwise the given coupling values (shape (..., 3)).
        """
        if B is None:
            B = np.stack([X[..., 1] * X[..., 2], X[..., 0] * X[..., 2], X[..., 0] * X[..., 1]], axis=-1)
        return X @ self.A.T + B @ self.E.T


def rate_loop(J: ArrayLike, gains: RateGains) -> RateLoop:
    """Build the continuous rate loop of inertias ``J`` closed by ``gains``."""
    Jx, Jy, Jz = np.asarray(J, dtype=float).reshape(3)
    inertia = np.array([Jx, Jy, Jz])
    K_I = np.asarray(gains.K_I, dtype=float).reshape(3)
    K_f = np.asarray(gains.K_f, dtype=float).reshape(3)
    A = np.zeros((6, 6))
    A[:3, :3] = np.diag(-K_f / inertia)
    A[:3, 3:] = np.diag(-K_I / inertia)
    A[3:, :3] = np.eye(3)
    coupling = np.array([(Jy - Jz) / Jx, (Jz - Jx) / Jy, (Jx - Jy) / Jz])
    E = np.zeros((6, 3))
    E[:3, :3] = np.diag(coupling)
    for arr in (A, E, coupling, inertia):
        arr.setflags(write=False)
    return RateLoop(J=inertia, gains=gains, A=A, E=E, coupling=coupling)


@dataclass(frozen=True, eq=False)
class Actuator:
    """How the rate controller's torque command ``u_k`` becomes the torque the PWA model's regressors see.

    The applied command is ``c_k = G u_k + o`` with ``u_k = -K_I x_I,k - K_f y_k``
    held over each sample (zero-order hold). With a first-order rotor lag of
    time constant ``T > 0`` the torque ``s`` follows ``s' = (c - s) / T``; over
    one sample ``dt``, exactly, with ``a = exp(-dt/T)`` and
    ``beta = (T/dt)(1 - a)``::

        s_{k+1} = a s_k + (1 - a) c_k          (the lagged torque at t_k)
        m_k     = beta s_k + (1 - beta) c_k    (its mean over [t_k, t_{k+1}))

    and the model's torque regressors are the interval means ``m_k`` (as
    :func:`ident.pwa.rates.rate_frame` builds them from a lagged rotor
    map). With ``T = 0``, ``m_k = c_k``.

    A delay ``0 < d <= dt`` of the rates behind the torques (the identified
    gyro delay and the rates' block mean, :func:`ident.pwa.rates.rate_frame`)
    makes the regressors the mean over ``[t_k - d, t_{k+1} - d)``: part of
    it lies in the sample before, driven by the previous command ``c_{k-1}``
    (a state ``tau_*_u`` per torque axis). With ``f = d / dt``, exactly::

        m_k = w_u c_k + w_s s_k + w_p c_{k-1}
        w_p = f - A,  w_s = A + B,  w_u = 1 - f - B,
        A = (T/dt)(exp(d/T) - 1),  B = (T/dt)(1 - exp(-(dt - d)/T))

    (the lag's response run back over ``[t_k - d, t_k)`` from ``s_k`` under
    ``c_{k-1}``, and forward over ``[t_k, t_{k+1} - d)`` under ``c_k``; with
    ``T = 0``: ``m_k = (1 - f) c_k + f c_{k-1}``).

    Gain uncertainty (e.g. the battery voltage changing the rotors' gain): the
    applied gain may be any ``G + D`` with ``|D| <= gain_radius`` elementwise,
    changing from step to step. The loop then gets one torque error ``e_a``
    per uncertain torque axis (states ``tau_*_e``) with
    ``c_k = G u_k + o + e_k``; the reachability step sets ``e_k`` to the box
    ``|e| <= gain_radius @ max |u|`` over the current reach set (which
    encloses ``D u_k`` for every admissible ``D``), see
    :func:`reach.discrete.successor_modes`. Pointwise simulations
    (:func:`reach.solve.simulate_pwa_loop`) use ``D = 0``.

    Attributes
    ----------
    gain
        ``G`` (3, 3): commanded -> applied torque, axes ``(phi, theta, psi)``.
    offset
        ``o`` (3,) [N m]: a constant applied torque error.
    time_constant
        ``T`` [s] of the first-order rotor lag; 0 means none.
    gain_radius
        ``(3, 3)`` elementwise bound (>= 0) of the gain's uncertainty; zero: the gain is known.
    offset_radius
        ``(3,)`` bound (>= 0) of the offset's uncertainty [N m], also time-varying: the
        error states then satisfy ``|e| <= gain_radius @ max |u| + offset_radius``.
    command_span
        Largest per-motor thrust command off hover [N] for which ``gain`` and
        its radius were established, or ``None`` (no limit). The reachability
        step does not use it; a verdict that relies on it must check it
        (``quadid.pipeline.vehicle.within_command_span``).
    delay
        ``d`` [s] of the rates behind the torques, at most one sample of the
        loop it closes; 0 means none.
    """

    gain: np.ndarray = field(default_factory=lambda: np.eye(3))
    offset: np.ndarray = field(default_factory=lambda: np.zeros(3))
    time_constant: float = 0.0
    gain_radius: np.ndarray = field(default_factory=lambda: np.zeros((3, 3)))
    offset_radius: np.ndarray = field(default_factory=lambda: np.zeros(3))
    command_span: float | None = None
    delay: float = 0.0

    def __post_init__(self) -> None:
        G = np.array(self.gain, dtype=float)
        o = np.array(self.offset, dtype=float)
        T = float(self.time_constant)
        if G.shape != (3, 3) or not np.all(np.isfinite(G)):
            raise SpecificationError(f"actuator gain must be a finite 3x3 matrix, got shape {G.shape}")
        if o.shape != (3,) or not np.all(np.isfinite(o)):
            raise SpecificationError(f"actuator offset must be 3 finite numbers, got shape {o.shape}")
        if not (np.isfinite(T) and T >= 0):
            raise SpecificationError(f"actuator time_constant must be >= 0 s, got {T}")
        d = float(self.delay)
        if not (np.isfinite(d) and d >= 0):
            raise SpecificationError(f"actuator delay must be >= 0 s, got {d}")
        R = np.array(self.gain_radius, dtype=float)
        if R.shape != (3, 3) or not np.all(np.isfinite(R)) or np.any(R < 0):
            raise SpecificationError("actuator gain_radius must be a finite 3x3 matrix >= 0")
        r = np.array(self.offset_radius, dtype=float)
        if r.shape != (3,) or not np.all(np.isfinite(r)) or np.any(r < 0):
            raise SpecificationError("actuator offset_radius must be 3 finite numbers >= 0")
        for arr in (G, o, R, r):
            arr.setflags(write=False)
        object.__setattr__(self, "gain", G)
        object.__setattr__(self, "offset", o)
        object.__setattr__(self, "time_constant", T)
        object.__setattr__(self, "delay", d)
        object.__setattr__(self, "gain_radius", R)
        object.__setattr__(self, "offset_radius", r)

    @classmethod
    def from_gain_interval(cls, lo: float, hi: float, offset: ArrayLike = (0.0, 0.0, 0.0),
                           time_constant: float = 0.0) -> "Actuator":
        """A scalar gain ``k I`` with ``k`` anywhere in ``[lo, hi]`` (time-varying), e.g. over a battery-voltage range."""
        if not 0 < lo <= hi:
            raise SpecificationError(f"gain interval [{lo}, {hi}] must satisfy 0 < lo <= hi")
        return cls(gain=(lo + hi) / 2 * np.eye(3), offset=offset, time_constant=time_constant,
                   gain_radius=(hi - lo) / 2 * np.eye(3))

    def lag(self, dt: float) -> tuple[float, float]:
        """``(a, beta)`` of the sampled lag at sample time ``dt`` (``(0, 0)`` without a lag)."""
        if self.time_constant == 0.0:
            return 0.0, 0.0
        x = dt / self.time_constant
        one_minus_a = -np.expm1(-x)
        return float(1.0 - one_minus_a), float(one_minus_a / x)

    def delayed_weights(self, dt: float) -> tuple[float, float, float]:
        """``(w_u, w_s, w_p)`` of the delayed interval mean at sample time ``dt`` (see the class docstring).

        Raises
        ------
        SpecificationError
            If the delay is longer than ``dt``.
        """
        d, T = self.delay, self.time_constant
        if d > dt * (1.0 + 1e-12):
            raise SpecificationError(f"actuator delay {d:g} s is longer than the loop's sample time {dt:g} s")
        f = min(d / dt, 1.0)
        if T == 0.0:
            return 1.0 - f, 0.0, f
        A = float(np.expm1(d / T)) * T / dt
        B = float(-np.expm1(-(dt - min(d, dt)) / T)) * T / dt
        return 1.0 - f - B, A + B, f - A

    def to_dict(self) -> dict[str, Any]:
        """``{"gain", "offset", "time_constant"}``, plus ``"delay"`` when there is one and ``"gain_radius"`` when the
        gain is uncertain."""
        out: dict[str, Any] = {"gain": self.gain.tolist(), "offset": self.offset.tolist(),
                               "time_constant": self.time_constant}
        if self.delay > 0:
            out["delay"] = self.delay
        if np.any(self.gain_radius > 0):
            out["gain_radius"] = self.gain_radius.tolist()
        if np.any(self.offset_radius > 0):
            out["offset_radius"] = self.offset_radius.tolist()
        if self.command_span is not None:
            out["command_span"] = self.command_span
        return out

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> "Actuator":
        """Inverse of :meth:`to_dict` (missing keys take the defaults)."""
        return cls(gain=data.get("gain", np.eye(3)), offset=data.get("offset", np.zeros(3)),
                   time_constant=float(data.get("time_constant", 0.0)), delay=float(data.get("delay", 0.0)),
                   gain_radius=data.get("gain_radius", np.zeros((3, 3))),
                   offset_radius=data.get("offset_radius", np.zeros(3)),
                   command_span=data.get("command_span"))

    @classmethod
    def from_motor_gains(cls, motor_gains: ArrayLike, params, thrust: float | None = None,
                         time_constant: float = 0.0) -> "Actuator":
        """The actuator of motors whose thrusts are ``k_i`` times what the mixer commands.

        With the allocation ``M`` of :func:`ident.vehicle.quadrotor.allocation_matrix`
        (``(F, tau) = M f``), the mixer commands ``f = M^-1 (F, u)`` and the
        motors give ``k_i f_i``, so ``(F, tau)_applied = W (F, u)`` with
        ``W = M diag(k) M^-1``: ``G = W[1:, 1:]`` and ``o = W[1:, 0] F``, the
        torque error of the collective thrust ``F`` (default hover, ``m g``).

        Parameters
        ----------
        motor_gains
            ``(4,)`` true / nominal thrust ratio of motors M1..M4.
        params
            A :class:`ident.vehicle.quadrotor.QuadrotorParams` (geometry, mass).
        thrust
            Collective thrust [N] (default ``params.m * params.g``).
        time_constant
            Rotor lag [s].
        """
        from ident.vehicle.quadrotor import allocation_matrix

        k = np.asarray(motor_gains, dtype=float).reshape(4)
        M = allocation_matrix(params)
        W = M @ np.diag(k) @ np.linalg.inv(M)
        F = params.m * params.g if thrust is None else float(thrust)
        return cls(gain=W[1:, 1:], offset=W[1:, 0] * F, time_constant=time_constant)


@dataclass(frozen=True)
class PWALoopMode:
    """One region of the sampled PWA loop: ``z+ = F z + g + [w; v]`` on ``{z : H z <= h}``.

    ``noise_lo/noise_hi`` bound the additive term: the mode's residual on the
    output rows, the exogenous interval on the exogenous rows, zero elsewhere.
    """

    F: np.ndarray
    g: np.ndarray
    H: np.ndarray
    h: np.ndarray
    noise_lo: np.ndarray
    noise_hi: np.ndarray


@dataclass(frozen=True)
class PWALoop:
    """The sampled closed loop of an identified PWA model with the rate controller.

    Attributes
    ----------
    names
        State names: the outputs, their integral states (``p_I``, ...), the
        exogenous regressors, the torque errors of an uncertain gain
        (``tau_phi_e``, ...), (with a rotor lag) the lagged torques
        (``tau_phi_s``, ...), then (with a delay) the previous applied
        commands (``tau_phi_u``, ...).
    dt
        Sample time [s].
    modes
        One :class:`PWALoopMode` per model mode.
    phi_map, phi_offset
        ``phi = phi_map @ z + phi_offset`` (the regressors as a function of the state).
    domain_lo, domain_hi
        The model's domain box in regressor space; outside it no mode is defined.
    exog_lo, exog_hi
        Bounds of the exogenous regressors.
    regressors
        Regressor names (rows of ``phi_map``).
    n_out
        Number of outputs.
    command_map, command_offset
        The applied command ``c = command_map @ z + command_offset`` (3 axes).
    actuator
        The :class:`Actuator` the loop was built with.
    n_lag
        Number of lagged-torque states (0 without a lag).
    n_err
        Number of torque-error states ``tau_*_e`` of an uncertain gain (0 when known).
    n_prev
        Number of previous-command states ``tau_*_u`` (0 without a delay).
    raw_command_map, err_gain, err_offset
        With an uncertain gain or offset: the controller's command
        ``u = raw_command_map @ z (+ raw_command_offset)`` and the rows of ``gain_radius`` and
        ``offset_radius`` of the error states, so that
        ``|e| <= err_gain @ max |u| + err_offset`` (:meth:`error_bound`); else ``None``.
    raw_command_offset
        The offset of ``u`` in the coordinates of a held loop (``None``: zero).
    noise_generators
        ``(n, m)`` generators of an additive term shared by every mode (the
        steps of held exogenous regressors, :mod:`reach.held`); ``None``: none.
    exog_step
        ``None``: the exogenous regressors are free, new within their bounds at
        every sample; else their largest change per sample (:func:`reach.held.held_loop`).
    equilibrium
        For a held loop ``(P, p)``: a state ``z`` of the original loop is ``P z' + p``.
    """

    names: tuple[str, ...]
    dt: float
    modes: tuple[PWALoopMode, ...]
    phi_map: np.ndarray
    phi_offset: np.ndarray
    domain_lo: np.ndarray
    domain_hi: np.ndarray
    exog_lo: np.ndarray
    exog_hi: np.ndarray
    regressors: tuple[str, ...]
    n_out: int
    command_map: np.ndarray | None = None
    command_offset: np.ndarray | None = None
    actuator: Actuator = field(default_factory=Actuator)
    n_lag: int = 0
    n_err: int = 0
    n_prev: int = 0
    raw_command_map: np.ndarray | None = None
    err_gain: np.ndarray | None = None
    err_offset: np.ndarray | None = None
    raw_command_offset: np.ndarray | None = None
    noise_generators: np.ndarray | None = None
    exog_step: np.ndarray | None = None
    equilibrium: tuple[np.ndarray, np.ndarray] | None = None

    def error_bound(self, umax: np.ndarray) -> np.ndarray:
        """Bound of the torque-error states given the bound ``umax`` (3,) of ``|u|`` over a set."""
        return self.err_gain @ umax + self.err_offset

    @property
    def exog_slice(self) -> slice:
        """Where the exogenous regressors sit in the state."""
        return slice(2 * self.n_out, 2 * self.n_out + self.exog_lo.size)

    @property
    def err_slice(self) -> slice:
        """Where the torque-error states of an uncertain gain sit in the state (empty when known)."""
        start = 2 * self.n_out + self.exog_lo.size
        return slice(start, start + self.n_err)

    @property
    def lag_slice(self) -> slice:
        """Where the lagged-torque states sit in the state (empty without a lag)."""
        start = 2 * self.n_out + self.exog_lo.size + self.n_err
        return slice(start, start + self.n_lag)

    @property
    def prev_slice(self) -> slice:
        """Where the previous-command states of a delay sit in the state (empty without a delay)."""
        start = self.lag_slice.stop
        return slice(start, start + self.n_prev)

    @property
    def lag_axes(self) -> list[int]:
        """The torque axis (0, 1, 2 for phi, theta, psi) of each lagged-torque state."""
        return [_TAU_NAMES.index(n[: -len("_s")]) for n in self.names[self.lag_slice]]

    @property
    def prev_axes(self) -> list[int]:
        """The torque axis of each previous-command state (a delay)."""
        return [_TAU_NAMES.index(n[: -len("_u")]) for n in self.names[self.prev_slice]]

    @property
    def err_axes(self) -> list[int]:
        """The torque axis of each torque-error state (an uncertain gain)."""
        return [_TAU_NAMES.index(n[: -len("_e")]) for n in self.names[self.err_slice]]

    def step(self, Z: np.ndarray, W: np.ndarray, V: np.ndarray, mode_of) -> np.ndarray:
        """One step for states ``Z`` (rows), residuals ``W`` (rows, per output) and exogenous ``V``.

        ``mode_of(phi) -> indices`` picks each row's mode (e.g. ``PWAModel.mode_of``).

        Raises
        ------
        SpecificationError
            For a held loop (:mod:`reach.held`), whose exogenous states are not inputs.
        """
        if self.exog_step is not None:
            raise SpecificationError("a held loop's exogenous regressors are states, not inputs of a step")
        phi = Z @ self.phi_map.T + self.phi_offset
        idx = mode_of(phi)
        out = np.empty_like(Z)
        for i, mode in enumerate(self.modes):
            sel = idx == i
            if np.any(sel):
                out[sel] = Z[sel] @ mode.F.T + mode.g
        n_out = self.n_out
        out[:, :n_out] += W
        out[:, self.exog_slice] = V
        return out


def pwa_loop(model, gains: RateGains, exog_lo: ArrayLike | None = None, exog_hi: ArrayLike | None = None,
             actuator: Actuator | None = None) -> PWALoop:
    """Close an identified :class:`ident.pwa.model.PWAModel` with the sampled rate controller.

    Parameters
    ----------
    model
        The PWA model (regressors: rate outputs ``p, q, r``, torques ``tau_*``,
        exogenous others; outputs among ``p, q, r``).
    gains
        Rate controller gains (from :func:`ident.vehicle.control.design_rate`).
    exog_lo, exog_hi
        Bounds of the exogenous regressors, in their order in ``model.regressors``
        (default: the model's domain box).
    actuator
        How commands become the torque regressors (default: identity, no lag);
        with a lag the state gets one lagged torque per torque regressor, with
        a delay one previous command per torque regressor.

    Raises
    ------
    SpecificationError
        If a regressor is lagged, an output is not a body rate, a torque
        depends (through the actuator gain) on an axis that has no output, or
        the actuator's delay is longer than the model's sample time.
    """
    act = actuator or Actuator()
    outputs = tuple(model.outputs)
    for o in outputs:
        if o not in _RATE_AXIS:
            raise SpecificationError(f"PWA output {o!r} is not a body rate (p, q, r)")
    n_out = len(outputs)
    exog = [r for r in model.regressors if r not in outputs and r not in _TAU_AXIS]
    for r in exog:
        if "[-" in r:
            raise SpecificationError(f"PWA regressor {r!r} is lagged; lagged regressors are not supported in verification")
    torques = [r for r in model.regressors if r in _TAU_AXIS]
    torque_axes = sorted(_TAU_AXIS[r] for r in torques)
    lag_axes = torque_axes if act.time_constant > 0 else []
    prev_axes = torque_axes if act.delay > 0 else []
    err_axes = [a for a in torque_axes if np.any(act.gain_radius[a] > 0) or act.offset_radius[a] > 0]
    names = (outputs + tuple(f"{o}_I" for o in outputs) + tuple(exog)
             + tuple(f"{_TAU_NAMES[a]}_e" for a in err_axes) + tuple(f"{_TAU_NAMES[a]}_s" for a in lag_axes)
             + tuple(f"{_TAU_NAMES[a]}_u" for a in prev_axes))
    n = len(names)
    n_ex = len(exog)
    err_row = {a: 2 * n_out + n_ex + i for i, a in enumerate(err_axes)}
    lag_row = {a: 2 * n_out + n_ex + len(err_axes) + i for i, a in enumerate(lag_axes)}
    prev_row = {a: 2 * n_out + n_ex + len(err_axes) + len(lag_axes) + i for i, a in enumerate(prev_axes)}
    K_I = np.asarray(gains.K_I, dtype=float)
    K_f = np.asarray(gains.K_f, dtype=float)
    U = np.zeros((3, n))
    for axis, rate in enumerate(("p", "q", "r")):
        if rate in outputs:
            j = outputs.index(rate)
            U[axis, j] = -K_f[axis]
            U[axis, n_out + j] = -K_I[axis]
    for reg in torques:
        for b, rate in enumerate(("p", "q", "r")):
            a = _TAU_AXIS[reg]
            if (act.gain[a, b] != 0.0 or act.gain_radius[a, b] > 0) and rate not in outputs:
                raise SpecificationError(f"regressor {reg!r} needs output {rate!r} for its feedback")
    C = act.gain @ U
    for a, row in err_row.items():
        C[a, row] = 1.0
    c0 = act.offset
    a_lag, _ = act.lag(model.dt)
    w_u, w_s, w_p = act.delayed_weights(model.dt)
    n_reg = len(model.regressors)
    M = np.zeros((n_reg, n))
    offset = np.zeros(n_reg)
    for i, reg in enumerate(model.regressors):
        if reg in outputs:
            M[i, outputs.index(reg)] = 1.0
        elif reg in _TAU_AXIS:
            axis = _TAU_AXIS[reg]
            M[i] = w_u * C[axis]
            offset[i] = w_u * c0[axis]
            if lag_axes:
                M[i, lag_row[axis]] += w_s
            if prev_axes:
                M[i, prev_row[axis]] += w_p
        else:
            M[i, 2 * n_out + exog.index(reg)] = 1.0
    dlo, dhi = np.asarray(model.domain_lo, float), np.asarray(model.domain_hi, float)
    ex_idx = [model.regressors.index(r) for r in exog]
    elo = dlo[ex_idx] if exog_lo is None else np.asarray(exog_lo, float).reshape(n_ex)
    ehi = dhi[ex_idx] if exog_hi is None else np.asarray(exog_hi, float).reshape(n_ex)
    if np.any(elo > ehi):
        raise SpecificationError("exogenous bounds: lo > hi")
    modes = []
    for mode in model.modes:
        F = np.zeros((n, n))
        g = np.zeros(n)
        F[:n_out] = mode.A @ M
        g[:n_out] = mode.c + mode.A @ offset
        F[n_out:2 * n_out, n_out:2 * n_out] = np.eye(n_out)
        F[n_out:2 * n_out, :n_out] = model.dt * np.eye(n_out)
        for axis, row in lag_row.items():
            F[row] = (1.0 - a_lag) * C[axis]
            F[row, row] += a_lag
            g[row] = (1.0 - a_lag) * c0[axis]
        for axis, row in prev_row.items():
            F[row] = C[axis]
            g[row] = c0[axis]
        noise_lo = np.zeros(n)
        noise_hi = np.zeros(n)
        noise_lo[:n_out] = -mode.residual_bound
        noise_hi[:n_out] = mode.residual_bound
        noise_lo[2 * n_out:2 * n_out + n_ex] = elo
        noise_hi[2 * n_out:2 * n_out + n_ex] = ehi
        H = mode.H @ M
        h = mode.h - mode.H @ offset
        modes.append(PWALoopMode(F=F, g=g, H=H, h=h, noise_lo=noise_lo, noise_hi=noise_hi))
    raw = U if err_axes else None
    err_gain = act.gain_radius[err_axes] if err_axes else None
    err_offset = act.offset_radius[err_axes] if err_axes else None
    for arr in (C, c0, U) + (() if err_gain is None else (err_gain, err_offset)):
        arr.setflags(write=False)
    return PWALoop(
        names=names,
        dt=float(model.dt),
        modes=tuple(modes),
        phi_map=M,
        phi_offset=offset,
        domain_lo=dlo,
        domain_hi=dhi,
        exog_lo=elo,
        exog_hi=ehi,
        regressors=tuple(model.regressors),
        n_out=n_out,
        command_map=C,
        command_offset=c0,
        actuator=act,
        n_lag=len(lag_axes),
        n_err=len(err_axes),
        n_prev=len(prev_axes),
        raw_command_map=raw,
        err_gain=err_gain,
        err_offset=err_offset,
    )
