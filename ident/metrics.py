"""Accuracy measures of identified models: FIT %, residual bounds, multi-step errors.

``FIT = 100 (1 - ||y - y_hat|| / ||y - mean(y)||)`` per output (100: perfect; 0:
no better than the mean; negative: worse). Multi-step prediction runs a model
open loop from many starting points of measured data, feeding back its own
predictions, and measures the error ``h`` steps ahead.

Two error measures per horizon: the RMS per output, and the mean Euclidean
norm of the error vector over the windows (the nano-drone system-identification
benchmark's angular-velocity error, ``mean_k ||omega_{k+h} - omega_hat_{k+h}||``,
idsia-robotics/nanodrone-sysid-benchmark ``utils/metrics_utils.py``). Every
table of :func:`horizon_table` gives both as ratios to a baseline model (the
constant predictor) on the same windows.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np
from numpy.typing import ArrayLike

from ident.errors import IdentError


class Simulator(Protocol):
    """A model that can run open loop (:class:`ident.pwa.model.PWAModel` is one)."""

    def simulate(self, phi0: ArrayLike, rows: ArrayLike) -> np.ndarray: ...


def _pair(y: ArrayLike, y_hat: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    Y = np.asarray(y, dtype=float)
    Yh = np.asarray(y_hat, dtype=float)
    if Y.ndim == 1:
        Y = Y[:, None]
    if Yh.ndim == 1:
        Yh = Yh[:, None]
    if Y.shape != Yh.shape:
        raise IdentError(f"measured {Y.shape} and predicted {Yh.shape} outputs differ in shape")
    return Y, Yh


def fit_percent(y: ArrayLike, y_hat: ArrayLike) -> np.ndarray:
    """Normalised-RMS FIT % per output column.

    Parameters
    ----------
    y, y_hat
        ``(N,)`` or ``(N, m)`` measured and predicted outputs.

    Returns
    -------
    numpy.ndarray
        ``(m,)``: ``100 * (1 - ||y - y_hat|| / ||y - mean(y)||)``; ``-inf`` for a
        constant ``y`` predicted with any error, 100 for an exact prediction.
    """
    Y, Yh = _pair(y, y_hat)
    num = np.linalg.norm(Y - Yh, axis=0)
    den = np.linalg.norm(Y - Y.mean(axis=0), axis=0)
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = np.where(num == 0, 0.0, num / den)
    return 100.0 * (1.0 - ratio)


def residual_bounds(y: ArrayLike, y_hat: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    """Largest absolute and RMS residual per output: ``(max |e|, sqrt(mean e^2))``.

    Empty inputs give zeros.
    """
    Y, Yh = _pair(y, y_hat)
    if Y.shape[0] == 0:
        return np.zeros(Y.shape[1]), np.zeros(Y.shape[1])
    e = Y - Yh
    return np.max(np.abs(e), axis=0), np.sqrt(np.mean(e**2, axis=0))


@dataclass(frozen=True)
class MultiStepError:
    """Open-loop prediction errors from many starting points.

    Attributes
    ----------
    rms
        ``(horizon, m)`` RMS error of the prediction ``h + 1`` steps ahead.
    horizon_rms
        ``(m,)`` RMS error at the last step (the ``horizon``-step error).
    mean_rms
        ``(m,)`` RMS error over all steps of all windows.
    n_windows
        Number of starting points used.
    mean_norm
        ``(horizon,)`` mean over the windows of the Euclidean norm of the error
        vector ``h + 1`` steps ahead.
    """

    rms: np.ndarray
    horizon_rms: np.ndarray
    mean_rms: np.ndarray
    n_windows: int
    mean_norm: np.ndarray


def window_starts(n: int, horizon: int, segments: ArrayLike | None = None, stride: int = 1) -> np.ndarray:
    """Starting rows of windows of ``horizon`` rows that stay inside one segment."""
    if segments is None:
        seg = np.zeros(n, dtype=np.int64)
    else:
        seg = np.asarray(segments)
        if seg.shape != (n,):
            raise IdentError(f"segments has shape {seg.shape}, expected ({n},)")
    if n < horizon:
        return np.zeros(0, dtype=np.int64)
    starts = np.arange(0, n - horizon + 1, stride)
    return starts[seg[starts] == seg[starts + horizon - 1]]


def multistep_error(
    model: Simulator,
    phi: ArrayLike,
    y: ArrayLike,
    horizon: int,
    *,
    segments: ArrayLike | None = None,
    stride: int = 1,
    max_windows: int = 20_000,
) -> MultiStepError:
    """Open-loop ``horizon``-step prediction error of ``model`` on measured data.

    Parameters
    ----------
    model
        Anything with ``simulate(phi0, rows)`` (batched, as :class:`ident.pwa.model.PWAModel`).
    phi
        ``(N, n)`` measured regressors, row ``k`` at step ``k``.
    y
        ``(N, m)`` measured outputs, row ``k`` at step ``k + 1``.
    horizon
        Number of steps predicted from each start (50 = 0.5 s at 100 Hz).
    segments
        ``(N,)`` id of the contiguous record each row belongs to (windows never
        cross a change of id, e.g. between two flights).
    stride
        Spacing of the starting rows.
    max_windows
        At most this many windows (evenly thinned) are simulated.

    Returns
    -------
    MultiStepError
    """
    P = np.asarray(phi, dtype=float)
    Y = np.asarray(y, dtype=float)
    if Y.ndim == 1:
        Y = Y[:, None]
    if P.shape[0] != Y.shape[0]:
        raise IdentError(f"{P.shape[0]} regressor rows but {Y.shape[0]} output rows")
    if horizon < 1:
        raise IdentError("horizon must be at least 1 step")
    starts = window_starts(P.shape[0], horizon, segments, stride)
    if starts.size == 0:
        raise IdentError(f"no window of {horizon} steps fits in the data")
    if starts.size > max_windows:
        starts = starts[np.linspace(0, starts.size - 1, max_windows).astype(np.int64)]
    offsets = np.arange(horizon)
    idx = starts[:, None] + offsets[None, :]  # (B, horizon)
    pred = model.simulate(P[starts], P[idx[:, 1:]])
    err = pred - Y[idx]
    rms = np.sqrt(np.mean(err**2, axis=0))
    return MultiStepError(
        rms=rms,
        horizon_rms=rms[-1],
        mean_rms=np.sqrt(np.mean(err**2, axis=(0, 1))),
        n_windows=int(starts.size),
        mean_norm=np.mean(np.linalg.norm(err, axis=2), axis=0),
    )


#: Prediction horizons of every comparison [steps] (0.01, 0.1, 0.5 s at 100 Hz).
HORIZONS: tuple[int, ...] = (1, 10, 50)


def horizon_table(
    models: Mapping[str, Simulator],
    phi: ArrayLike,
    y: ArrayLike,
    *,
    baseline: str,
    horizons: Sequence[int] = HORIZONS,
    segments: ArrayLike | None = None,
    stride: int = 1,
    max_windows: int = 20_000,
) -> dict[str, dict[str, Any]]:
    """Open-loop errors of several models at a few horizons, and their ratios to a baseline.

    Every model is run on the same windows (of ``max(horizons)`` steps, see
    :func:`multistep_error`), so the ratios compare like with like.

    Parameters
    ----------
    models
        Name -> model (anything with ``simulate``); ``baseline`` is one of the names.
    phi, y, segments, stride, max_windows
        As for :func:`multistep_error`.
    baseline
        The model every error is divided by (the constant predictor).
    horizons
        Steps ahead at which errors are reported.

    Returns
    -------
    dict
        Per model: ``omega_error`` (mean error norm at each horizon),
        ``ratio_to_constant`` (its ratio to the baseline's), ``rms`` (per
        horizon, per output), ``rms_ratio_to_constant`` (per horizon, per
        output) and ``windows``.
    """
    if baseline not in models:
        raise IdentError(f"baseline {baseline!r} is not among the models {sorted(models)}")
    H = max(horizons)
    steps = [h - 1 for h in horizons]
    errors = {name: multistep_error(m, phi, y, H, segments=segments, stride=stride, max_windows=max_windows)
              for name, m in models.items()}
    ref = errors[baseline]
    with np.errstate(divide="ignore", invalid="ignore"):
        return {
            name: {
                "omega_error": e.mean_norm[steps].tolist(),
                "ratio_to_constant": (e.mean_norm[steps] / ref.mean_norm[steps]).tolist(),
                "rms": e.rms[steps].tolist(),
                "rms_ratio_to_constant": (e.rms[steps] / ref.rms[steps]).tolist(),
                "windows": e.n_windows,
            }
            for name, e in errors.items()
        }
