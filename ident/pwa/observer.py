"""A slowly varying disturbance state of the rate model, estimated from the measured past.

On real flights the torque computed from the rotors is not the torque that
accelerates the body: the controller holds the vehicle against outside moments
(aerodynamics, a centre of mass off the rotors' centre, rotors that differ),
so the measured differential thrust carries a slowly varying part that
accelerates nothing. An open-loop model integrates it; on the jana flights the
physics model with rotor-speed torques is 5x worse than "the rates stay
constant" one step ahead for that reason alone.

The rate model therefore gets a disturbance ``d = (d_p, d_q, d_r)``, a rate
increment per step that enters each output with coefficient one::

    y_{k+1} = theta_i^T [phi_k; 1] + d_k,

and :func:`disturbance_regressors` estimates it at every row as the mean
one-step residual of the model (with ``d = 0``) over the ``window`` rows
before it in the same segment (0 at a segment's first row). A prediction from
row ``k`` holds ``d_k`` over its horizon (:class:`HeldDisturbance`): the
disturbance is a state that varies slowly, and nothing measured after ``k`` is
used. In the verification ``d`` is an exogenous regressor that may take any
value of its domain box at every step.
"""

from __future__ import annotations

from dataclasses import replace
from typing import Protocol

import numpy as np
from numpy.typing import ArrayLike

from ident.errors import IdentError
from ident.pwa.block_shape import shape_columns
from ident.pwa.model import PWAModel


class RateModel(Protocol):
    """A rate model as the observer uses it: named regressors, one-step ``predict``, batched ``simulate``
    (:class:`ident.pwa.model.PWAModel`, :class:`ident.pwa.baselines.PhysicsRates`)."""

    regressors: tuple[str, ...]
    outputs: tuple[str, ...]

    def predict(self, phi: ArrayLike) -> np.ndarray: ...

    def simulate(self, phi0: ArrayLike, rows: ArrayLike) -> np.ndarray: ...

#: Names of the disturbance regressors, one per rate output.
DISTURBANCE: tuple[str, ...] = ("d_p", "d_q", "d_r")
#: Default observer window [samples] (0.2 s at 100 Hz).
OBSERVER_WINDOW = 20

_RATES = ("p", "q", "r")


def has_disturbance(model: RateModel) -> bool:
    """Whether the model carries the disturbance regressors."""
    return all(d in model.regressors for d in DISTURBANCE)


def add_disturbance(model: PWAModel) -> PWAModel:
    """The model with the regressors ``d_p, d_q, d_r`` appended, each entering its rate with coefficient one.

    Regions do not depend on them (zero columns in every ``H``); their domain
    is ``[0, 0]`` until :func:`with_domain` widens it to the data.

    Raises
    ------
    IdentError
        If the outputs are not ``p, q, r`` or the model already has them.
    """
    if tuple(model.outputs) != _RATES:
        raise IdentError(f"a disturbance state needs the outputs p, q, r, not {model.outputs}")
    if any(d in model.regressors for d in DISTURBANCE):
        raise IdentError("the model already has disturbance regressors")
    n = len(model.regressors)
    modes = []
    for m in model.modes:
        theta = np.vstack([m.theta[:n], np.eye(3), m.theta[n:]])
        modes.append(replace(m, theta=theta, H=np.hstack([m.H, np.zeros((m.H.shape[0], 3))])))
    return replace(model, regressors=(*model.regressors, *DISTURBANCE), modes=tuple(modes),
                   domain_lo=np.r_[model.domain_lo, np.zeros(3)], domain_hi=np.r_[model.domain_hi, np.zeros(3)])


#: The disturbance's domain box is its range on the training rows widened by this fraction on each side.
DISTURBANCE_MARGIN = 0.5


def with_domain(model: PWAModel, X: ArrayLike, disturbance_margin: float = DISTURBANCE_MARGIN) -> PWAModel:
    """The model with its domain box widened to hold every row of ``X``, the disturbance's by a margin.

    The disturbance box is what the verification lets the outside moments
    be; the training flights' range is only what they happened to meet, so it
    is widened by ``disturbance_margin`` of its width on each side (no region
    depends on the disturbance, so only the box changes). Held-back flights
    test the assumption (the pipeline's conformance step reports how many of
    their samples it covers).
    """
    X = np.atleast_2d(np.asarray(X, dtype=float))
    lo = np.minimum(model.domain_lo, X.min(axis=0))
    hi = np.maximum(model.domain_hi, X.max(axis=0))
    cols = [model.regressors.index(d) for d in DISTURBANCE if d in model.regressors]
    width = hi[cols] - lo[cols]
    lo[cols] -= disturbance_margin * width
    hi[cols] += disturbance_margin * width
    return replace(model, domain_lo=lo, domain_hi=hi)


def windowed_past_mean(values: ArrayLike, segment: ArrayLike, window: int) -> np.ndarray:
    """Row ``k``: the mean of ``values`` over the ``window`` rows before ``k`` of its segment (0 at its first row).

    ``segment`` ids must be constant over contiguous rows.
    """
    V = np.asarray(values, dtype=float)
    seg = np.asarray(segment)
    if window < 1:
        raise IdentError(f"the observer window must be at least 1 row, got {window}")
    n = V.shape[0]
    first = np.flatnonzero(np.r_[True, seg[1:] != seg[:-1]])
    start_of = first[np.searchsorted(first, np.arange(n), side="right") - 1]
    lo = np.maximum(np.arange(n) - window, start_of)
    C = np.vstack([np.zeros((1,) + V.shape[1:]), np.cumsum(V, axis=0)])
    count = (np.arange(n) - lo).astype(float)
    with np.errstate(invalid="ignore", divide="ignore"):
        mean = (C[np.arange(n)] - C[lo]) / count[:, None]
    mean[count == 0] = 0.0
    return mean


def observed_rows(segment: ArrayLike) -> np.ndarray:
    """``(N,)`` whether the observer has an estimate at each row: every row but a segment's first.

    At a segment's first row no past row exists and :func:`disturbance_regressors`
    gives ``d = 0``, which is no estimate of the disturbance: on the jana flights the
    pitch residual there reaches 0.20 rad/s where every other row stays within 0.06
    (held back) and 0.15 (training). Residual bounds and conformance, which
    describe the model with its disturbance state, leave those rows out (and say so);
    prediction errors keep them (a prediction from there has no past to use).
    """
    seg = np.asarray(segment).reshape(-1)
    return np.r_[False, seg[1:] == seg[:-1]] if seg.size else np.zeros(0, dtype=bool)


def disturbance_regressors(model: RateModel, X: ArrayLike, Y: ArrayLike, segment: ArrayLike,
                           window: int = OBSERVER_WINDOW) -> np.ndarray:
    """The regressor matrix of ``model`` (with its disturbance columns) from the other regressors.

    The residual averaged is the model's with ``d = 0`` and without the gyro
    block's shape (:mod:`ident.pwa.block_shape`): the disturbance is that of
    the steps after a rollout's first, which have no block shape (with it, on
    the jana flights, the roll and pitch estimates move by about 0.007 rad/s
    per sample RMS and the 10-step error grows by up to 0.07 of the constant
    predictor's).

    Parameters
    ----------
    model
        A model with the disturbance regressors last (:func:`add_disturbance`, or a
        :class:`ident.pwa.baselines.PhysicsRates` with them).
    X
        ``(N, n - 3)`` the other regressors, in the model's order.
    Y
        ``(N, 3)`` next-step rates.
    segment
        ``(N,)`` contiguous-record ids (the estimate never crosses a change).
    window
        Rows averaged.

    Returns
    -------
    numpy.ndarray
        ``(N, n)``: ``X`` with ``d_p, d_q, d_r`` appended.
    """
    if tuple(model.regressors[-3:]) != DISTURBANCE:
        raise IdentError("the model's last regressors are not the disturbance d_p, d_q, d_r")
    X = np.asarray(X, dtype=float)
    if X.shape[1] != len(model.regressors) - 3:
        raise IdentError(f"{X.shape[1]} regressor columns, the model has {len(model.regressors) - 3} besides d")
    zero = np.hstack([X, np.zeros((X.shape[0], 3))])
    zero[:, shape_columns(model.regressors)] = 0.0
    residual = np.asarray(Y, dtype=float) - model.predict(zero)
    return np.hstack([X, windowed_past_mean(residual, segment, window)])


class HeldDisturbance:
    """A model with a disturbance state, simulated with the disturbance held at its initial estimate.

    ``simulate(phi0, rows)`` replaces the disturbance entries of ``rows`` by
    those of ``phi0``: a prediction from row ``k`` uses nothing measured
    after ``k`` (the other exogenous entries are read from ``rows``: the
    torques, measured inputs as for any model, and the body velocity, which
    :class:`ident.pwa.translation.PredictedVelocity` fills with its prediction).
    ``predict`` is the model's.
    """

    def __init__(self, model: RateModel) -> None:
        if not has_disturbance(model):
            raise IdentError("the model has no disturbance regressors")
        self.model = model
        self.regressors = model.regressors
        self.outputs = model.outputs
        self._cols = [model.regressors.index(d) for d in DISTURBANCE]

    def predict(self, phi: ArrayLike) -> np.ndarray:
        """One-step prediction (the model's)."""
        return self.model.predict(phi)

    def simulate(self, phi0: ArrayLike, rows: ArrayLike) -> np.ndarray:
        """Open-loop simulation with the disturbance of ``phi0`` held over every step."""
        P0 = np.atleast_2d(np.asarray(phi0, dtype=float))
        R = np.array(rows, dtype=float)
        squeeze = R.ndim == 2
        if squeeze:
            R = R[None]
        R[:, :, self._cols] = P0[:, None, self._cols]
        Y = self.model.simulate(P0, R)
        return Y[0] if squeeze and np.ndim(phi0) == 1 else Y
