"""The honest baselines of every rate-prediction error: constant rates, linear ARX, physics.

Each is a model of the body rates ``(p, q, r)`` at the next step over the rate
model's regressors, with ``predict(phi)`` and batched open-loop
``simulate(phi0, rows)`` as :class:`ident.pwa.model.PWAModel` has them, so
:func:`ident.metrics.horizon_table` runs all of them on the same windows:

* :class:`ConstantRates`: "the rates stay constant", ``omega_{k+h} = omega_k``
  (the nano-drone benchmark's naive baseline; on closed-loop flights it is hard
  to beat: the controller keeps the rates small and mean-reverting, while an
  open-loop model integrates every torque it gets wrong);
* :class:`LatestSample`: the rates stay at the latest native gyro sample, for
  rows that carry the gyro block's shape (a 500 Hz gyro at 100 Hz: the
  constant predictor that knows what the block mean hides);
* :func:`fit_arx`: one affine map fitted by least squares on the same regressors
  (unconstrained, one-step), as a one-mode PWA model;
* :class:`PhysicsRates`: Euler's equations with the given vehicle,
  ``omega_{k+1} = omega_k + dt J^-1 (tau_k - omega_k x J omega_k)``, torques
  from the regressors (the vehicle's torque path); open loop, or with the
  disturbance state of :mod:`ident.pwa.observer` when its regressors
  ``d_p, d_q, d_r`` are among the model's (each adds to its rate per step, as
  in the fitted models), so that a table shows what that state buys the
  physics alone.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike

from ident.errors import FitError, IdentError
from ident.metrics import residual_bounds
from ident.pwa.block_shape import block_shape_names
from ident.pwa.model import PWAMode, PWAModel, simulation_inputs
from ident.pwa.observer import DISTURBANCE
from ident.vehicle.quadrotor import QuadrotorParams

_RATES = ("p", "q", "r")
_TORQUES = ("tau_phi", "tau_theta", "tau_psi")


def _columns(regressors: Sequence[str], names: Sequence[str]) -> list[int]:
    missing = [n for n in names if n not in regressors]
    if missing:
        raise IdentError(f"the regressors {list(regressors)} lack {', '.join(missing)}")
    return [list(regressors).index(n) for n in names]


class ConstantRates:
    """The constant predictor: every future rate equals the one measured at the window's start.

    Parameters
    ----------
    regressors
        Names of the regressor entries (must include ``p, q, r``).
    """

    outputs: tuple[str, ...] = _RATES

    def __init__(self, regressors: Sequence[str]) -> None:
        self.regressors = tuple(regressors)
        self._rates = _columns(self.regressors, _RATES)

    def predict(self, phi: ArrayLike) -> np.ndarray:
        """The rates of each regressor row."""
        return np.atleast_2d(np.asarray(phi, dtype=float))[:, self._rates]

    def simulate(self, phi0: ArrayLike, rows: ArrayLike) -> np.ndarray:
        """``(B, T, 3)``: the initial rates (``predict`` of the start) repeated over the ``T`` predicted steps."""
        P0, R, single = simulation_inputs(phi0, rows, len(self.regressors))
        Y = np.repeat(self.predict(P0)[:, None], R.shape[1] + 1, axis=1)
        return Y[0] if single else Y


class LatestSample(ConstantRates):
    """The constant predictor at the latest native gyro sample: every future rate equals it.

    Of rows with the block shape regressors (:mod:`ident.pwa.block_shape`):
    the latest sample is the block mean plus ``p_b0`` (``q_b0``, ``r_b0``),
    the rate at the block's end (the mean is centred half a block earlier),
    with the vibration the mean averages out.
    """

    def __init__(self, regressors: Sequence[str]) -> None:
        super().__init__(regressors)
        self._latest = _columns(self.regressors, block_shape_names(1))

    def predict(self, phi: ArrayLike) -> np.ndarray:
        """The latest sample of each regressor row."""
        P = np.atleast_2d(np.asarray(phi, dtype=float))
        return P[:, self._rates] + P[:, self._latest]


def fit_arx(X: ArrayLike, Y: ArrayLike, regressors: Sequence[str], outputs: Sequence[str] = _RATES,
            dt: float = 0.01) -> PWAModel:
    """Linear ARX: one affine map ``y = theta^T [phi; 1]`` by least squares, as a one-mode PWA model.

    The domain box is the data's range; the residual bounds are the training residuals'.

    Raises
    ------
    FitError
        If there are fewer rows than parameters.
    """
    X = np.asarray(X, dtype=float)
    Y = np.asarray(Y, dtype=float)
    if X.shape[0] <= X.shape[1] + 1:
        raise FitError(f"{X.shape[0]} rows are too few for an ARX model of {X.shape[1]} regressors")
    Xa = np.hstack([X, np.ones((X.shape[0], 1))])
    theta = np.linalg.lstsq(Xa, Y, rcond=None)[0]
    rmax, rrms = residual_bounds(Y, Xa @ theta)
    lo, hi = X.min(axis=0), X.max(axis=0)
    n = X.shape[1]
    mode = PWAMode(theta=theta, H=np.vstack([np.eye(n), -np.eye(n)]), h=np.r_[hi, -lo], residual_max=rmax,
                   residual_rms=rrms, n_train=X.shape[0])
    return PWAModel(tuple(regressors), tuple(outputs), dt, (mode,), lo, hi)


class PhysicsRates:
    """Euler's rotational equations of a vehicle, discretised explicitly at ``dt``.

    ``omega_{k+1} = omega_k + dt J^-1 (tau_k - omega_k x (J omega_k)) + d_k`` with
    ``J = diag(Jx, Jy, Jz)``, the torques ``tau_phi, tau_theta, tau_psi`` and,
    when the regressors have them, the disturbance ``d = (d_p, d_q, d_r)``
    (else 0) read from the regressor rows; every other regressor is ignored.

    Parameters
    ----------
    params
        The vehicle (its inertias).
    regressors
        Names of the regressor entries (must include the rates and the torques).
    dt
        Sample time [s].
    """

    outputs: tuple[str, ...] = _RATES

    def __init__(self, params: QuadrotorParams, regressors: Sequence[str], dt: float = 0.01) -> None:
        self.regressors = tuple(regressors)
        self.J = params.J
        self.dt = float(dt)
        self._rates = _columns(self.regressors, _RATES)
        self._torques = _columns(self.regressors, _TORQUES)
        self._disturbance = _columns(self.regressors, DISTURBANCE) if set(DISTURBANCE) <= set(regressors) else None

    def _step(self, w: np.ndarray, P: np.ndarray) -> np.ndarray:
        out = w + self.dt * (P[:, self._torques] - np.cross(w, w * self.J)) / self.J
        return out if self._disturbance is None else out + P[:, self._disturbance]

    def predict(self, phi: ArrayLike) -> np.ndarray:
        """One step from each regressor row."""
        P = np.atleast_2d(np.asarray(phi, dtype=float))
        return self._step(P[:, self._rates], P)

    def simulate(self, phi0: ArrayLike, rows: ArrayLike) -> np.ndarray:
        """``(B, T, 3)`` open loop from ``phi0``'s rates with the torques (and disturbance) of ``phi0`` and ``rows``."""
        P0, R, single = simulation_inputs(phi0, rows, len(self.regressors))
        inputs = np.concatenate([P0[:, None], R], axis=1)
        w = P0[:, self._rates]
        Y = np.empty((P0.shape[0], inputs.shape[1], 3))
        for t in range(inputs.shape[1]):
            w = self._step(w, inputs[:, t])
            Y[:, t] = w
        return Y[0] if single else Y
