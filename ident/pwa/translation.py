"""The body velocity along a rate model's rollout, predicted from the window's start and its thrust.

A rate model with body-velocity regressors (the velocity moment: rotor drag
and flapping) needs the velocity at every step of a rollout. Read from the
log, it is a measured state of the future, which a prediction from a
window's start must not use. :class:`PredictedVelocity` predicts it instead,
from the velocity and attitude at the start and the thrust along the window
(an input, as the torques are), by the body-frame translational equations of
:class:`Translation` (FRD body, NED world)::

    v' = -omega x v + R^T g - (0, 0, s F / m) - k_d v

with the rates ``omega`` the rate model's own predictions and the attitude
``R`` integrated from them. Rates and velocity are coupled; the rollout is
solved by fixed-point iteration of the wrapped predictor's ``simulate``
(each iteration's velocity from the previous one's rates): the coupling is
causal (the velocity at step ``t`` depends on rates before ``t``), so after
``n`` iterations at least the first ``n`` steps are exact, and the iteration
stops when the velocity no longer changes (:data:`VELOCITY_TOL`).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np
from numpy.typing import ArrayLike

from ident.errors import FitError, IdentError
from ident.pwa.model import simulation_inputs
from ident.pwa.rates import BODY_VELOCITY, RATE_OUTPUTS
from ident.vehicle.quadrotor import quaternion_to_rotation

#: Columns a :class:`PredictedVelocity` reads besides the wrapped model's regressors: the thrust [N] and the
#: attitude quaternion (w, x, y, z, body FRD -> NED) of each row.
TRANSLATION_COLUMNS: tuple[str, ...] = ("F", "quat_w", "quat_x", "quat_y", "quat_z")
#: The fixed-point iteration stops when no predicted velocity moves by more than this [m/s].
VELOCITY_TOL = 1e-9


class _Simulator(Protocol):
    regressors: Sequence[str]
    outputs: Sequence[str]

    def simulate(self, phi0: ArrayLike, rows: ArrayLike) -> np.ndarray: ...


@dataclass(frozen=True)
class Translation:
    """Body-frame translational equations ``v' = -omega x v + R^T g - (0, 0, s F / m) - k_d v``.

    Attributes
    ----------
    thrust_scale
        ``s``: the measured thrust's scale (1 when the torque path's thrust is the true one).
    drag
        ``k_d`` per body axis [1/s].
    mass
        Vehicle mass [kg].
    g
        Gravity [m/s^2].
    """

    thrust_scale: float
    drag: tuple[float, float, float]
    mass: float
    g: float = 9.80665

    def acceleration(self, w: np.ndarray, v: np.ndarray, quat: np.ndarray, thrust: np.ndarray) -> np.ndarray:
        """``(B, 3)`` body-frame acceleration [m/s^2] at rates ``w``, velocity ``v``, attitude ``quat``, thrust."""
        gravity = np.einsum("nij,i->nj", quaternion_to_rotation(quat), np.array([0.0, 0.0, self.g]))
        a = -np.cross(w, v) + gravity - np.asarray(self.drag) * v
        a[:, 2] -= self.thrust_scale * thrust / self.mass
        return a

    def step(self, w: np.ndarray, v: np.ndarray, quat: np.ndarray, thrust: np.ndarray,
             dt: float) -> tuple[np.ndarray, np.ndarray]:
        """One explicit step of ``dt``: the next ``(B, 3)`` velocity and ``(B, 4)`` unit attitude quaternion."""
        v = v + dt * self.acceleration(w, v, quat, thrust)
        e0, e = quat[:, :1], quat[:, 1:]
        quat = quat + dt * 0.5 * np.hstack([-np.sum(e * w, axis=1, keepdims=True), e0 * w + np.cross(e, w)])
        return v, quat / np.linalg.norm(quat, axis=1, keepdims=True)

    def to_dict(self) -> dict[str, Any]:
        """Plain-JSON representation."""
        return {"thrust_scale": self.thrust_scale, "drag_per_s": list(self.drag), "mass": self.mass, "g": self.g}


def fit_translation(w: ArrayLike, v: ArrayLike, quat: ArrayLike, thrust: ArrayLike, segment: ArrayLike,
                    mass: float, dt: float) -> Translation:
    """Thrust scale and linear drag per axis by least squares on the measured body-frame velocity changes.

    Parameters
    ----------
    w, v
        ``(N, 3)`` body rates [rad/s] and body velocity [m/s] of consecutive rows.
    quat
        ``(N, 4)`` attitude quaternions (w, x, y, z), body FRD -> NED.
    thrust
        ``(N,)`` thrust [N].
    segment
        ``(N,)`` ids of contiguous stretches: no velocity change is taken across two.
    mass
        Vehicle mass [kg].
    dt
        Row period [s].

    Returns
    -------
    Translation

    Raises
    ------
    FitError
        With fewer than 10 consecutive pairs of rows.
    """
    w, v, q, F, seg = (np.asarray(a, dtype=float) for a in (w, v, quat, thrust, segment))
    keep = seg[1:] == seg[:-1]
    if keep.sum() < 10:
        raise FitError("too few consecutive rows for the translational equations")
    probe = Translation(0.0, (0.0, 0.0, 0.0), mass)
    rest = ((v[1:] - v[:-1]) / dt - probe.acceleration(w[:-1], v[:-1], q[:-1], F[:-1]))[keep]
    v0, F0 = v[:-1][keep], F[:-1][keep]
    drag = [-float(np.linalg.lstsq(v0[:, [i]], rest[:, i], rcond=None)[0][0]) for i in range(2)]
    scale, drag_z = np.linalg.lstsq(np.c_[-F0 / mass, -v0[:, 2]], rest[:, 2], rcond=None)[0]
    return Translation(float(scale), (drag[0], drag[1], float(drag_z)), mass)


class PredictedVelocity:
    """A rate predictor whose body-velocity entries come from the rollout itself, not from the rows given.

    Its regressors are the wrapped predictor's plus :data:`TRANSLATION_COLUMNS`;
    of the rows after the start it reads the exogenous entries but the body
    velocity (torques, thrust, the wrapped predictor's own), and of the start
    the rates, body velocity and attitude.

    Parameters
    ----------
    inner
        A rate predictor with ``regressors`` (among them ``u, v, w`` and ``p, q, r``), ``outputs`` ``p, q, r``
        and ``simulate``.
    translation
        The translational equations.
    dt
        Step [s].
    """

    def __init__(self, inner: _Simulator, translation: Translation, dt: float) -> None:
        names = list(inner.regressors)
        if not set(BODY_VELOCITY) <= set(names) or tuple(inner.outputs) != RATE_OUTPUTS:
            raise IdentError("a predicted velocity needs a rate model with the body velocity among its regressors")
        self.inner = inner
        self.translation = translation
        self.dt = float(dt)
        self.regressors = (*names, *TRANSLATION_COLUMNS)
        self.outputs = tuple(inner.outputs)
        self._n = len(names)
        self._rates = [names.index(o) for o in RATE_OUTPUTS]
        self._velocity = [names.index(c) for c in BODY_VELOCITY]

    def simulate(self, phi0: ArrayLike, rows: ArrayLike) -> np.ndarray:
        """Open-loop simulation (see :meth:`ident.pwa.model.PWAModel.simulate`) with the velocity predicted."""
        P0, R, single = simulation_inputs(phi0, rows, len(self.regressors))
        inner0, inner_rows = P0[:, : self._n], R[:, :, : self._n].copy()
        thrust = np.concatenate([P0[:, None, self._n], R[:, :, self._n]], axis=1)      # (B, T)
        quat0 = P0[:, self._n + 1:]
        v0 = inner0[:, self._velocity]
        inner_rows[:, :, self._velocity] = v0[:, None]
        Y = self.inner.simulate(inner0, inner_rows)
        for _ in range(inner_rows.shape[1] + 1):
            velocity = self._velocities(inner0[:, self._rates], v0, quat0, thrust, Y)
            if np.max(np.abs(velocity - inner_rows[:, :, self._velocity]), initial=0.0) <= VELOCITY_TOL:
                break
            inner_rows[:, :, self._velocity] = velocity
            Y = self.inner.simulate(inner0, inner_rows)
        return Y[0] if single else Y

    def _velocities(self, w0: np.ndarray, v0: np.ndarray, quat0: np.ndarray, thrust: np.ndarray,
                    Y: np.ndarray) -> np.ndarray:
        """``(B, T - 1, 3)`` body velocity at steps 1 .. T-1, integrated with the rates ``Y`` (steps 1 .. T)."""
        w, v, q = w0, v0.copy(), quat0 / np.linalg.norm(quat0, axis=1, keepdims=True)
        out = np.empty((Y.shape[0], Y.shape[1] - 1, 3))
        for t in range(Y.shape[1] - 1):
            v, q = self.translation.step(w, v, q, thrust[:, t], self.dt)
            w = Y[:, t]
            out[:, t] = v
        return out
