"""Closed rate loops built from models: the nominal plant and an identified PWA model.

Continuous loop (nominal model, da Cunha 2015 eqs. 9, 13-16, correct signs).
State ``x = (p, q, r, p_I, q_I, r_I)``, controller ``tau = -K_I x_I - K_f w``,
``x_I' = w`` (reference zero)::

    p' = a1 B1 + tau_phi/Jx,   a1 = (Jy - Jz)/Jx,   B1 = q r
    q' = a2 B2 + tau_theta/Jy, a2 = (Jz - Jx)/Jy,   B2 = p r
    r' = a3 B3 + tau_psi/Jz,   a3 = (Jx - Jy)/Jz,   B3 = p q

i.e. ``x' = A x + E B`` with the couplings ``B`` as inputs, which a relaxation
(:mod:`reach.relax`) bounds.

Sampled loop (identified PWA model, :class:`ident.pwa.PWAModel`). State
``z = (outputs, their integral states, exogenous regressors)``; per step ``dt``
the controller is sampled and held (zero-order hold), ``tau_k = -K_I x_I,k -
K_f y_k``, the integral advanced by forward Euler ``x_I,k+1 = x_I,k + dt y_k``,
and in region ``i``::

    y_{k+1} = A_i phi_k + c_i + w_k,   |w_k| <= residual_bound_i (the larger of the training and validation max),

with ``phi_k`` a linear function of ``z_k``. Exogenous regressors (e.g.
``vbat``) are time-varying inputs bounded by an interval (by default the
model's domain box).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from ident.control import RateGains

from .errors import SpecificationError

RATE_STATES: tuple[str, ...] = ("p", "q", "r", "p_I", "q_I", "r_I")
_TAU_AXIS = {"tau_phi": 0, "tau_theta": 1, "tau_psi": 2}
_RATE_AXIS = {"p": 0, "q": 1, "r": 2}


@dataclass(frozen=True)
class RateLoop:
    """The continuous rate loop ``x' = A x + E B`` (couplings ``B`` as inputs).

    Attributes
    ----------
    J
        Inertias (Jx, Jy, Jz) [kg m^2].
    gains
        The rate controller's gains.
    A, E
        ``(6, 6)`` and ``(6, 3)`` matrices of the loop with ``B`` as input.
    coupling
        ``(a1, a2, a3)``, the coefficients of ``B1, B2, B3`` in ``p', q', r'``.
    """

    J: np.ndarray
    gains: RateGains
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
        State names: the outputs, their integral states (``p_I``, ...), the exogenous regressors.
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

    def step(self, Z: np.ndarray, W: np.ndarray, V: np.ndarray, mode_of) -> np.ndarray:
        """One step for states ``Z`` (rows), residuals ``W`` (rows, per output) and exogenous ``V``.

        ``mode_of(phi) -> indices`` picks each row's mode (e.g. ``PWAModel.mode_of``).
        """
        phi = Z @ self.phi_map.T + self.phi_offset
        idx = mode_of(phi)
        out = np.empty_like(Z)
        for i, mode in enumerate(self.modes):
            sel = idx == i
            if np.any(sel):
                out[sel] = Z[sel] @ mode.F.T + mode.g
        n_out = self.n_out
        out[:, :n_out] += W
        out[:, 2 * n_out:] = V
        return out


def pwa_loop(model, gains: RateGains, exog_lo: ArrayLike | None = None, exog_hi: ArrayLike | None = None) -> PWALoop:
    """Close an identified :class:`ident.pwa.PWAModel` with the sampled rate controller.

    Parameters
    ----------
    model
        The PWA model (regressors: rate outputs ``p, q, r``, torques ``tau_*``,
        exogenous others; outputs among ``p, q, r``).
    gains
        Rate controller gains (from :func:`ident.control.design_rate`).
    exog_lo, exog_hi
        Bounds of the exogenous regressors, in their order in ``model.regressors``
        (default: the model's domain box).

    Raises
    ------
    SpecificationError
        If a regressor is lagged, an output is not a body rate, or a torque's
        axis has no output.
    """
    outputs = tuple(model.outputs)
    for o in outputs:
        if o not in _RATE_AXIS:
            raise SpecificationError(f"PWA output {o!r} is not a body rate (p, q, r)")
    n_out = len(outputs)
    exog = [r for r in model.regressors if r not in outputs and r not in _TAU_AXIS]
    for r in exog:
        if "[-" in r:
            raise SpecificationError(f"PWA regressor {r!r} is lagged; lagged regressors are not supported in verification")
    names = outputs + tuple(f"{o}_I" for o in outputs) + tuple(exog)
    n = len(names)
    n_reg = len(model.regressors)
    K_I = np.asarray(gains.K_I, dtype=float)
    K_f = np.asarray(gains.K_f, dtype=float)
    M = np.zeros((n_reg, n))
    for i, reg in enumerate(model.regressors):
        if reg in outputs:
            M[i, outputs.index(reg)] = 1.0
        elif reg in _TAU_AXIS:
            axis = _TAU_AXIS[reg]
            name = ("p", "q", "r")[axis]
            if name not in outputs:
                raise SpecificationError(f"regressor {reg!r} needs output {name!r} for its feedback")
            j = outputs.index(name)
            M[i, j] = -K_f[axis]
            M[i, n_out + j] = -K_I[axis]
        else:
            M[i, 2 * n_out + exog.index(reg)] = 1.0
    offset = np.zeros(n_reg)
    dlo, dhi = np.asarray(model.domain_lo, float), np.asarray(model.domain_hi, float)
    ex_idx = [model.regressors.index(r) for r in exog]
    elo = dlo[ex_idx] if exog_lo is None else np.asarray(exog_lo, float).reshape(len(exog))
    ehi = dhi[ex_idx] if exog_hi is None else np.asarray(exog_hi, float).reshape(len(exog))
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
        noise_lo = np.zeros(n)
        noise_hi = np.zeros(n)
        noise_lo[:n_out] = -mode.residual_bound
        noise_hi[:n_out] = mode.residual_bound
        noise_lo[2 * n_out:] = elo
        noise_hi[2 * n_out:] = ehi
        H = mode.H @ M
        h = mode.h - mode.H @ offset
        modes.append(PWALoopMode(F=F, g=g, H=H, h=h, noise_lo=noise_lo, noise_hi=noise_hi))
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
    )
