"""Fit a :class:`~ident.rotor.map.RotorMap` from thrust-stand tables, family chosen by validation.

What is fitted
--------------
The stand reads the total force of ``n`` motors driven with the same PWM. After
removing the tare (:func:`ident.rotor.stand.estimate_tare`), each reading is
``n`` times the thrust of one motor. Two ways to keep transients out of a
static map:

``method="steady"``
    Fit ``F(PWM_i, vbat_i)`` to the readings of the rows where command, reading
    and rotor speeds have settled (:func:`ident.rotor.stand.steady_mask`), one
    sample per new load-cell reading.
``method="dynamic"``
    Fit the map through the dynamics of the measurement: the reading at row
    ``i`` is ``z[i - d]`` with ``z[k] = z[k-1] + alpha (F(u[k]) - z[k-1])``
    (a first-order lag plus ``d`` rows of dead time; see
    :class:`~ident.rotor.map.LagModel`). ``alpha`` and ``d`` are a property of the
    stand, found by least squares over a grid with the ``cubic_vmotor``
    features and shared by every family; for linear families the fit is then
    ordinary least squares on lag-filtered features. For ``two_stage_rpm`` the
    motor dynamics ``w' = a (w_ss - w) + b (w_ss^2 - w^2)`` (the firmware's
    system-id law, per row) are fitted on the logged speeds, and the
    reading's delay behind the speeds separately.
``method="auto"``
    ``steady`` when steady readings cover at least half of the PWM levels
    (and at least 8), else ``dynamic``: steady rows found only at some levels
    would make the map an extrapolation elsewhere.

How a family is chosen
----------------------
k-fold cross-validation by PWM level (:func:`ident.rotor.stand.level_folds`):
each fold holds out whole PWM levels, up and down the sweep. Per family the
score is the RMS error, on held-out levels, of the readings predicted by the
fitted model (through the fitted lag for ``dynamic``; on steady rows for
``steady``). Families whose map decreases with PWM or with voltage somewhere over the
data's range are not admissible. Reported beside the score is
``validation_rmse_g``, the error of the static map on every held-out row with
PWM > 0, which compares with published figures but, on a sweep that never
settles, mostly measures the sweep's lag.

With the dynamic method the held-out levels' *inputs* still enter the training
regressors through the lag filter (their readings never do).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.optimize import least_squares
from scipy.signal import lfilter

from ident.errors import FitError
from ident.rotor.map import G0, LagModel, ResidualBound, RotorMap, published_map
from ident.rotor.families import FAMILIES, PWM_MAX, evaluate, family
from ident.rotor.stand import StandTable, estimate_tare, level_folds, reading_updates, steady_mask

_N_TO_G = 1000.0 / G0
#: Grid of the lag's alpha per row and of the dead time in rows.
ALPHA_GRID = tuple(float(a) for a in np.geomspace(0.005, 1.0, 28))
MAX_DELAY_ROWS = 60
#: Minimum number of PWM levels with steady rows for ``method="auto"`` to use them.
MIN_STEADY_LEVELS = 8
#: ... and at least this fraction of all PWM levels (> 0).
STEADY_LEVEL_FRACTION = 0.5
#: Total tare-corrected reading [g] above which the rotors count as spinning.
START_READING_G = 0.5
#: PWM bands of a fitted map's support.
SUPPORT_BANDS = 16
#: Least-squares passes of a linear family through a lag (to account for its clamp at 0).
CLAMP_PASSES = 3


@dataclass(frozen=True)
class _Prepared:
    """One table, ready for fitting."""

    table: StandTable
    tare_g: float
    y: np.ndarray  # per-motor thrust [N] implied by each reading
    updates: np.ndarray  # first row of each reading
    held_last: np.ndarray  # last row of each reading
    steady: np.ndarray
    folds: np.ndarray


@dataclass(frozen=True)
class FamilyScore:
    """Cross-validation result of one family.

    Attributes
    ----------
    family
        Family name.
    admissible
        Whether every fold's map was increasing in PWM and non-decreasing in vbat.
    score_g
        RMS error [g, total] of the predicted readings on held-out levels
        (the selection criterion).
    validation_rmse_g, validation_max_g
        RMS and largest error [g, total] of the static map on every held-out
        row with PWM > 0.
    train_rmse_g
        RMS error [g, total] of the static map fitted on all levels, on every
        training row with PWM > 0.
    files_rmse_g
        RMS error [g, total] on the ``validate`` tables (``None`` without).
    note
        Why a family is not admissible or could not be fitted.
    """

    family: str
    admissible: bool
    score_g: float
    validation_rmse_g: float
    validation_max_g: float
    train_rmse_g: float
    files_rmse_g: float | None
    note: str = ""

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready fields."""
        return dict(self.__dict__)


@dataclass(frozen=True)
class RotorFit:
    """Result of :func:`fit_rotor_stand`.

    Attributes
    ----------
    map
        The fitted map of the chosen family (fitted on all training levels).
    method
        ``"steady"`` or ``"dynamic"``.
    scores
        Cross-validation of every candidate family.
    published
        RMS error [g, total] of the published maps on the training rows with
        PWM > 0: ``{name: {"raw": ..., "tare_corrected": ...}}``; ``raw``
        compares the raw reading, as published figures do.
    tare_g
        Tare of each training table [g].
    folds
        Number of cross-validation folds.
    """

    map: RotorMap
    method: str
    scores: tuple[FamilyScore, ...]
    published: dict[str, dict[str, float]]
    tare_g: tuple[float, ...]
    folds: int

    def score(self, name: str) -> FamilyScore:
        """The cross-validation result of family ``name``."""
        for s in self.scores:
            if s.family == name:
                return s
        raise KeyError(name)


# -- measurement dynamics -------------------------------------------------------------


def lag(values: np.ndarray, alpha: float, delay: int) -> np.ndarray:
    """First-order lag (``alpha`` per row, started at rest on the first value) then ``delay`` rows."""
    x = np.asarray(values, dtype=float)
    if alpha < 1.0:
        x = lfilter([alpha], [1.0, alpha - 1.0], x - x[0], axis=0) + x[0]
    if delay:
        x = np.concatenate([np.repeat(x[:1], delay, axis=0), x[:-delay]], axis=0)
    return x


def alpha_of(time_constant: float, rate_hz: float) -> float:
    """Fraction of a step covered per sample of a first-order lag with ``time_constant`` [s]."""
    return float(-np.expm1(-1.0 / (rate_hz * max(time_constant, 1e-9))))


def lag_seconds(values: np.ndarray, time_constant: float, dead_time: float, rate_hz: float) -> np.ndarray:
    """``values`` (rows = samples) through a first-order lag and a dead time given in seconds."""
    return lag(values, alpha_of(time_constant, rate_hz), int(round(dead_time * rate_hz)))


def rotor_thrust(steady_thrust: np.ndarray, time_constant: float, dead_time: float, rate_hz: float) -> np.ndarray:
    """Thrusts [N] of rotors whose speed follows the steady one through a first-order lag and a dead time.

    A rotor's speed is its state (thrust goes with speed squared), so the lag acts on
    ``sqrt(F_ss)``: ``F = lag(sqrt(F_ss))**2``, as :func:`ident.rotor.speed.fit_speed_model`
    fits it on measured speeds and as the simulator flies. Rows are samples at ``rate_hz``.
    """
    return lag_seconds(np.sqrt(np.maximum(np.asarray(steady_thrust, dtype=float), 0.0)), time_constant, dead_time,
                       rate_hz) ** 2


def _shifted(mask: np.ndarray, delay: int, fill: Any) -> np.ndarray:
    """``out[i] = mask[i - delay]`` (``fill`` for the first rows)."""
    if not delay:
        return mask.copy()
    return np.concatenate([np.full(delay, fill, dtype=mask.dtype), mask[:-delay]])


def _targets(prep: _Prepared, method: str, delay: int, train_folds: Sequence[int]) -> np.ndarray:
    """Rows whose reading is a training sample of a training level.

    Dynamic: the first row of each reading (its inputs ``delay`` rows before
    in a training level). Steady: the last row of each reading, if steady.
    """
    if method == "steady":
        return prep.held_last & prep.steady & np.isin(prep.folds, list(train_folds))
    fold_in = _shifted(prep.folds, delay, -1)
    return prep.updates & np.isin(fold_in, list(train_folds))


def _at_rest_zero(phi: np.ndarray, pwm: np.ndarray) -> np.ndarray:
    """Features with the rows of PWM 0 set to zero (no thrust at rest, whatever the intercept)."""
    return np.where((pwm > 0)[:, None], phi, 0.0)


def _spinning(preps: Sequence[_Prepared], rows: Sequence[np.ndarray], delay: int) -> list[np.ndarray]:
    """Of the target rows, those whose input PWM is at least the lowest PWM read above START_READING_G."""
    pwm_in = [_shifted(p.table.pwm, delay, 0.0) for p in preps]
    on = [pw[r & (p.y * p.table.n_motors * _N_TO_G > START_READING_G)] for p, pw, r in zip(preps, pwm_in, rows)]
    on_all = np.concatenate(on)
    if not on_all.size:
        raise FitError(f"no training reading above {START_READING_G} g: the rotors never spun")
    start = float(on_all.min())
    return [r & (pw >= start) for pw, r in zip(pwm_in, rows)]


def _fit_lag(preps: Sequence[_Prepared], train_folds: Sequence[int]) -> tuple[float, int]:
    """Grid search of (alpha, delay) minimising the cubic_vmotor fit's residual."""
    feats = FAMILIES["cubic_vmotor"].features
    phis = [_at_rest_zero(feats(p.table.pwm, p.table.vbat), p.table.pwm) for p in preps]
    rows_by_delay = {
        d: _spinning(preps, [_targets(p, "dynamic", d, train_folds) for p in preps], d)
        for d in range(MAX_DELAY_ROWS + 1)
    }
    best = (np.inf, 1.0, 0)
    for alpha in ALPHA_GRID:
        filtered = [lag(phi, alpha, 0) for phi in phis]
        for delay, rows in rows_by_delay.items():
            x = np.concatenate([lag(z, 1.0, delay)[r] for z, r in zip(filtered, rows)])
            y = np.concatenate([p.y[r] for p, r in zip(preps, rows)])
            if len(y) < 8:
                continue
            coef, *_ = np.linalg.lstsq(x, y, rcond=None)
            sse = float(np.sum((x @ coef - y) ** 2)) / len(y)
            if sse < best[0]:
                best = (sse, alpha, delay)
    if not np.isfinite(best[0]):
        raise FitError("too few readings to fit the stand's lag")
    return best[1], best[2]


# -- fitting one family ---------------------------------------------------------------


def _dcmotor_start(pwm: np.ndarray, vbat: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Linear least squares of ``v = a F + b sqrt(F) + c`` on readings with F > 0."""
    keep = y > 1e-3
    if keep.sum() < 3:
        raise FitError("dcmotor: fewer than 3 readings with positive thrust")
    f = y[keep]
    design = np.column_stack([f, np.sqrt(f), np.ones_like(f)])
    coef, *_ = np.linalg.lstsq(design, vbat[keep] * pwm[keep] / PWM_MAX, rcond=None)
    return np.maximum(coef, [1e-6, 1e-3, 0.0])


def _fit_family(
    name: str, preps: Sequence[_Prepared], method: str, alpha: float, delay: int, train_folds: Sequence[int]
) -> tuple[np.ndarray, LagModel | None]:
    """Coefficients (n_maps, k) of family ``name`` on the training levels."""
    fam = family(name)
    if fam.needs_rpm:
        return _fit_two_stage(preps, method, train_folds)
    a_use, d_use = (alpha, delay) if method == "dynamic" else (1.0, 0)
    rows = [_targets(p, method, d_use, train_folds) for p in preps]
    if sum(int(r.sum()) for r in rows) < len(fam.coef_names) + 2:
        raise FitError(f"{name}: too few training readings ({sum(int(r.sum()) for r in rows)})")
    lag_model = LagModel(alpha, delay, "reading") if method == "dynamic" else None
    if fam.linear:
        rows = _spinning(preps, rows, d_use)
        y = np.concatenate([p.y[r] for p, r in zip(preps, rows)])
        phis = [_at_rest_zero(fam.features(p.table.pwm, p.table.vbat), p.table.pwm) for p in preps]
        coef = np.zeros(phis[0].shape[1])
        # The map is clamped at 0; through a lag the clamped rows still enter, so refit
        # with the features of rows the previous fit clamps set to zero.
        for _ in range(CLAMP_PASSES if a_use < 1.0 else 1):
            feats = [np.where((phi @ coef < 0)[:, None], 0.0, phi) for phi in phis]
            x = np.concatenate([lag(f, a_use, d_use)[r] for f, r in zip(feats, rows)])
            coef, *_ = np.linalg.lstsq(x, y, rcond=None)
        return coef[None, :], lag_model
    # dcmotor: non-linear least squares through the lag.
    src = [_shifted(np.arange(p.table.rows), d_use, 0) for p in preps]
    start = _dcmotor_start(
        np.concatenate([p.table.pwm[s][r] for p, s, r in zip(preps, src, rows)]),
        np.concatenate([p.table.vbat[s][r] for p, s, r in zip(preps, src, rows)]),
        np.concatenate([p.y[r] for p, r in zip(preps, rows)]),
    )

    def residual(theta: np.ndarray) -> np.ndarray:
        parts = []
        for p, r in zip(preps, rows):
            pred = lag(evaluate(name, theta, p.table.pwm, p.table.vbat), a_use, d_use)
            parts.append(pred[r] - p.y[r])
        return np.concatenate(parts)

    result = least_squares(residual, start, bounds=([0.0, 0.0, 0.0], [np.inf, np.inf, np.inf]), x_scale="jac")
    return result.x[None, :], lag_model


def _fit_two_stage(
    preps: Sequence[_Prepared], method: str, train_folds: Sequence[int]
) -> tuple[np.ndarray, LagModel | None]:
    """Two-stage map: steady speed from motor voltage, thrust from speed."""
    if any(p.table.omega is None for p in preps):
        raise FitError("two_stage_rpm needs rotor speeds in every table")
    n_motors = preps[0].table.n_motors
    speed = np.zeros((n_motors, 3))
    alphas: list[float] = []
    betas: list[float] = []
    for m in range(n_motors):
        if method == "steady":
            xs, ys = [], []
            for p in preps:
                rows = p.steady & np.isin(p.folds, list(train_folds)) & (p.table.omega[:, m] > 0)
                v = p.table.vbat[rows] * p.table.pwm[rows] / PWM_MAX
                xs.append(np.column_stack([np.ones_like(v), v, v * v]))
                ys.append(p.table.omega[rows, m])
            speed[m], *_ = np.linalg.lstsq(np.concatenate(xs), np.concatenate(ys), rcond=None)
            continue
        # w[k+1] = w[k] + a (S - w[k]) + b (S^2 - w[k]^2), S = s0 + s1 v[k] + s2 v[k]^2 (the
        # firmware's system-id law, per row), on spinning training rows: ARX (b = 0) to start,
        # then non-linear least squares with a, b >= 0.
        ws, ws_next, vs = [], [], []
        for p in preps:
            w = p.table.omega[:, m]
            v = p.table.vbat * p.table.pwm / PWM_MAX
            rows = np.flatnonzero(
                (w[:-1] > 0) & (w[1:] > 0) & (p.table.pwm[:-1] > 0) & np.isin(p.folds[:-1], list(train_folds))
            )
            ws.append(w[rows])
            ws_next.append(w[rows + 1])
            vs.append(v[rows])
        w, w_next, v = np.concatenate(ws), np.concatenate(ws_next), np.concatenate(vs)
        arx = np.column_stack([w, np.ones_like(w), v, v * v])
        theta, *_ = np.linalg.lstsq(arx, w_next, rcond=None)
        a0 = 1.0 - theta[0]
        if not 0.0 < a0 <= 1.0:
            raise FitError(f"two_stage_rpm: motor {m + 1} speed dynamics not stable (alpha = {a0:.3g} per row)")

        def step_error(x: np.ndarray) -> np.ndarray:
            target = x[2] + x[3] * v + x[4] * v * v
            return w + x[0] * (target - w) + x[1] * (target**2 - w**2) - w_next

        start = np.r_[a0, 0.0, theta[1:] / a0]
        fitted = least_squares(step_error, start, bounds=([0.0, 0.0, -np.inf, -np.inf, -np.inf],
                                                          [1.0, np.inf, np.inf, np.inf, np.inf]), x_scale="jac")
        alphas.append(fitted.x[0])
        betas.append(fitted.x[1])
        speed[m] = fitted.x[2:]
    # Thrust from measured speeds, at the reading's delay behind them (none for steady rows).
    best = (np.inf, 0, np.zeros(2))
    for delay in range(MAX_DELAY_ROWS + 1 if method == "dynamic" else 1):
        xs, ys = [], []
        for p in preps:
            rows = _targets(p, method, delay, train_folds)
            w = lag(p.table.omega, 1.0, delay)
            xs.append(np.column_stack([w.mean(axis=1), (w**2).mean(axis=1)])[rows])
            ys.append(p.y[rows])
        x, y = np.concatenate(xs), np.concatenate(ys)
        coef, *_ = np.linalg.lstsq(x, y, rcond=None)
        sse = float(np.mean((x @ coef - y) ** 2))
        if sse < best[0]:
            best = (sse, delay, coef)
    _, delay, rotor = best
    coef = np.column_stack([speed, np.tile(rotor, (n_motors, 1))])
    lag_model = None if method == "steady" else LagModel(
        float(np.mean(alphas)), int(delay), "rpm", beta_per_row=float(np.mean(betas))
    )
    return coef, lag_model


# -- predictions and checks -----------------------------------------------------------


def _static_total_g(rmap: RotorMap, table: StandTable) -> np.ndarray:
    """Static total thrust [g] at each row of a table."""
    return rmap.total_thrust_g(table.pwm, table.vbat)


def _model_reading_g(rmap: RotorMap, table: StandTable) -> np.ndarray:
    """Predicted (tare-corrected) reading [g] at each row, through the map's lag."""
    if rmap.lag is None:
        return _static_total_g(rmap, table)
    if rmap.family == "two_stage_rpm":
        v = table.vbat * table.pwm / PWM_MAX
        s = rmap.coef
        target = np.maximum(s[:, 0] + s[:, 1] * v[:, None] + s[:, 2] * v[:, None] ** 2, 0.0)
        a, b = rmap.lag.alpha_per_row, rmap.lag.beta_per_row
        omega = np.zeros_like(target)
        for k in range(1, len(target)):
            w, t = omega[k - 1], target[k - 1]
            omega[k] = np.maximum(w + a * (t - w) + b * (t * t - w * w), 0.0)
        thrust = s[:, 3] * omega + s[:, 4] * omega**2
        return lag(thrust.sum(axis=1) * _N_TO_G, 1.0, rmap.lag.delay_rows)
    return lag(_static_total_g(rmap, table), rmap.lag.alpha_per_row, rmap.lag.delay_rows)


def _admissible(rmap: RotorMap) -> str:
    """Empty string when the map does not decrease with PWM or vbat on its range (and is not flat)."""
    pwm = np.linspace(*rmap.pwm_range, 65)
    vbat = np.linspace(*rmap.vbat_range, 5)
    grid = rmap.total_thrust_g(pwm[:, None], vbat[None, :])
    if np.any(np.diff(grid, axis=0) < -1e-9) or np.all(np.diff(grid, axis=0) <= 0):
        return "thrust decreasing in PWM on the data's range"
    if np.any(np.diff(grid, axis=1) < -1e-9):
        return "thrust decreasing in battery voltage on the data's range"
    return ""


def _prepare(table: StandTable, levels: Sequence[float], folds: int, settle_rows: int) -> _Prepared:
    tare = estimate_tare(table)
    return _Prepared(
        table=table,
        tare_g=tare,
        y=(table.force_g - tare) / _N_TO_G / table.n_motors,
        updates=reading_updates(table.force_g),
        held_last=reading_updates(table.force_g, last=True),
        steady=steady_mask(table, settle_rows=settle_rows),
        folds=level_folds(table.pwm, levels, folds),
    )


def _rms(x: np.ndarray) -> float:
    return float(np.sqrt(np.mean(x**2))) if x.size else float("nan")


def support_bands(pwm: np.ndarray, vbat: np.ndarray, bands: int = SUPPORT_BANDS) -> np.ndarray:
    """Voltages seen in equal-width bands of PWM: rows ``(pwm_lo, pwm_hi, vbat_lo, vbat_hi)``."""
    edges = np.linspace(pwm.min(), pwm.max(), bands + 1)
    rows = []
    for lo, hi in zip(edges[:-1], edges[1:]):
        inside = (pwm >= lo) & (pwm <= hi)
        if inside.any():
            rows.append((lo, hi, float(vbat[inside].min()), float(vbat[inside].max())))
    return np.array(rows)


def _ranges(preps: Sequence[_Prepared]) -> tuple[tuple[float, float], tuple[float, float]]:
    pwm = np.concatenate([p.table.pwm[p.table.pwm > 0] for p in preps])
    vbat = np.concatenate([p.table.vbat[p.table.pwm > 0] for p in preps])
    return (float(pwm.min()), float(pwm.max())), (float(vbat.min()), float(vbat.max()))


def fit_rotor_stand(
    tables: Sequence[StandTable],
    *,
    family: str = "auto",
    method: str = "auto",
    folds: int = 5,
    validate: Sequence[StandTable] = (),
    settle_rows: int = 10,
    candidates: Sequence[str] | None = None,
) -> RotorFit:
    """Fit a rotor map to thrust-stand tables, choosing the family by validation.

    Parameters
    ----------
    tables
        Training tables (all with the same ``n_motors``).
    family
        A family name of :data:`ident.rotor.families.FAMILIES`, or ``"auto"``
        for the admissible family with the lowest cross-validation score.
    method
        ``"steady"``, ``"dynamic"`` or ``"auto"`` (see the module docstring).
    folds
        Number of cross-validation folds by PWM level (>= 2).
    validate
        Separate validation tables; their static errors are reported and, when
        given, make the map's ``residual.validation`` ``"files"``. A table
        without rows at rest takes the training tables' mean tare.
    settle_rows
        Window of :func:`ident.rotor.stand.steady_mask`.
    candidates
        Families tried by ``"auto"`` (default: all, ``two_stage_rpm`` only when
        every table logs rotor speeds).

    Returns
    -------
    RotorFit
        The map with its residual bound, and the per-family table.

    Raises
    ------
    FitError
        No tables, mixed motor counts, too few PWM levels or readings, or a
        requested family that cannot be fitted.
    """
    if not tables:
        raise FitError("no thrust-stand tables to fit")
    if folds < 2:
        raise FitError(f"folds must be >= 2, got {folds}")
    n_motors = tables[0].n_motors
    if any(t.n_motors != n_motors for t in (*tables, *validate)):
        raise FitError("all tables must weigh the same number of motors")
    if method not in ("auto", "steady", "dynamic"):
        raise FitError(f"method must be auto, steady or dynamic, got {method!r}")
    levels = sorted({float(v) for t in tables for v in np.unique(t.pwm[t.pwm > 0])})
    if len(levels) < 2 * folds:
        raise FitError(f"{len(levels)} PWM levels > 0: too few for {folds}-fold validation by level")
    preps = [_prepare(t, levels, folds, settle_rows) for t in tables]
    tare_default = float(np.mean([p.tare_g for p in preps]))
    steady_levels = {float(v) for p in preps for v in p.table.pwm[p.steady & p.held_last]}
    if method == "auto":
        enough = len(steady_levels) >= max(MIN_STEADY_LEVELS, STEADY_LEVEL_FRACTION * len(levels))
        method = "steady" if enough else "dynamic"
    elif method == "steady" and len(steady_levels) < 3:
        raise FitError(f"only {len(steady_levels)} PWM levels have steady rows; use method='dynamic'")
    has_rpm = all(t.rpm is not None for t in tables)
    if family != "auto":
        if family not in FAMILIES:
            raise FitError(f"unknown rotor-map family {family!r}; known: {', '.join(FAMILIES)}")
        names = [family]
    else:
        names = list(candidates or [f for f in FAMILIES if has_rpm or not FAMILIES[f].needs_rpm])
    pwm_range, vbat_range = _ranges(preps)
    all_folds = list(range(folds))
    lag_by_fold: dict[int, tuple[float, int]] = {}

    def stand_lag(key: int) -> tuple[float, int]:
        """(alpha, delay) of fold ``key`` (-1: all folds), fitted once when first needed."""
        if method == "steady":
            return 1.0, 0
        if key not in lag_by_fold:
            lag_by_fold[key] = _fit_lag(preps, [f for f in all_folds if f != key])
        return lag_by_fold[key]

    def make_map(name: str, train_folds: Sequence[int], key: int) -> RotorMap:
        alpha, delay = (1.0, 0) if FAMILIES[name].needs_rpm else stand_lag(key)
        coef, lag_model = _fit_family(name, preps, method, alpha, delay, train_folds)
        return RotorMap(family=name, coef=coef, n_motors=n_motors, pwm_range=pwm_range,
                        vbat_range=vbat_range, lag=lag_model)

    scores, maps = [], {}
    for name in names:
        try:
            held_static, held_model, notes = [], [], []
            for k in all_folds:
                rmap = make_map(name, [f for f in all_folds if f != k], k)
                notes.append(_admissible(rmap))
                d = rmap.lag.delay_rows if rmap.lag else 0
                for p in preps:
                    measured = p.table.force_g - p.tare_g
                    rows = (p.folds == k) & (p.table.pwm > 0)
                    held_static.append((measured - _static_total_g(rmap, p.table))[rows])
                    if method == "steady":
                        pred_rows = (p.folds == k) & p.held_last & p.steady
                    else:
                        pred_rows = (_shifted(p.folds, d, -1) == k) & p.updates
                    held_model.append((measured - _model_reading_g(rmap, p.table))[pred_rows])
            final = make_map(name, all_folds, -1)
            notes.append(_admissible(final))
        except FitError as exc:
            scores.append(FamilyScore(name, False, np.nan, np.nan, np.nan, np.nan, None, str(exc)))
            continue
        static = np.concatenate(held_static)
        train = np.concatenate(
            [((p.table.force_g - p.tare_g) - _static_total_g(final, p.table))[p.table.pwm > 0] for p in preps]
        )
        files = None
        if validate:
            files = _rms(np.concatenate([_static_errors(final, t, tare_default) for t in validate]))
        note = next((n for n in notes if n), "")
        scores.append(
            FamilyScore(
                family=name,
                admissible=not note,
                score_g=_rms(np.concatenate(held_model)),
                validation_rmse_g=_rms(static),
                validation_max_g=float(np.max(np.abs(static))),
                train_rmse_g=_rms(train),
                files_rmse_g=files,
                note=note,
            )
        )
        maps[name] = (final, static, train)
    ok = [s for s in scores if s.admissible] if family == "auto" else [s for s in scores if s.family in maps]
    if not ok:
        raise FitError("no admissible rotor-map family: " + "; ".join(f"{s.family}: {s.note}" for s in scores))
    best = min(ok, key=lambda s: s.score_g)
    final, static, train = maps[best.family]
    if validate:
        val = np.concatenate([_static_errors(final, t, tare_default) for t in validate])
        how = "files"
    else:
        val, how = static, f"level-kfold-{folds}"
    worst = max(float(np.max(np.abs(val))), float(np.max(np.abs(train))))
    residual = ResidualBound(
        train_rms_g=_rms(train),
        train_max_g=float(np.max(np.abs(train))),
        validation_rms_g=_rms(val),
        validation_max_g=float(np.max(np.abs(val))),
        validation=how,
        per_motor_bound_n=worst / _N_TO_G / n_motors,
    )
    source = "thrust stand: " + ", ".join(t.path for t in tables)
    driven = [p.table.pwm > 0 for p in preps]
    support = support_bands(
        np.concatenate([p.table.pwm[d] for p, d in zip(preps, driven)]),
        np.concatenate([p.table.vbat[d] for p, d in zip(preps, driven)]),
    )
    final = RotorMap(
        family=final.family, coef=final.coef, n_motors=n_motors, pwm_range=pwm_range, vbat_range=vbat_range,
        residual=residual, lag=final.lag, source=source, support=support,
    )
    return RotorFit(
        map=final,
        method=method,
        scores=tuple(scores),
        published=published_errors(tables),
        tare_g=tuple(p.tare_g for p in preps),
        folds=folds,
    )


def _static_errors(rmap: RotorMap, table: StandTable, tare_default: float) -> np.ndarray:
    """Tare-corrected reading minus static total thrust [g], rows with PWM > 0.

    A table without rows at rest takes ``tare_default`` (the training tables' mean tare).
    """
    rows = table.pwm > 0
    return ((table.force_g - estimate_tare(table, tare_default)) - _static_total_g(rmap, table))[rows]


def published_errors(tables: Sequence[StandTable]) -> dict[str, dict[str, float]]:
    """RMS error [g, total] of each published map on rows with PWM > 0, raw and tare-corrected."""
    out = {}
    for name in ("forster2015", "firmware_cf21_legacy"):
        rows_raw, rows_tare = [], []
        for t in tables:
            rmap = published_map(name, n_motors=t.n_motors)
            rows = t.pwm > 0
            pred = _static_total_g(rmap, t)[rows]
            rows_raw.append(t.force_g[rows] - pred)
            rows_tare.append(t.force_g[rows] - estimate_tare(t) - pred)
        out[name] = {"raw": _rms(np.concatenate(rows_raw)), "tare_corrected": _rms(np.concatenate(rows_tare))}
    return out


def plot_rotor_fit(fit: RotorFit, tables: Sequence[StandTable], path: str) -> None:
    """Save a figure of data, fitted map and residuals against PWM and voltage.

    Panels: tare-corrected readings and the static map at the lowest, middle
    and highest voltage against PWM (with the published maps); static residuals
    against PWM and against vbat; and the readings of the first table row by
    row with the static map and the model's prediction through its lag.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rmap = fit.map
    fig, axes = plt.subplots(2, 2, figsize=(12, 8.5))
    ax_fit, ax_series, ax_res_pwm, ax_res_v = axes.ravel()
    for tare, table in zip(fit.tare_g, tables):
        rows = table.pwm > 0
        measured = table.force_g - tare
        static = _static_total_g(rmap, table)
        points = ax_fit.scatter(table.pwm[rows], measured[rows], c=table.vbat[rows], s=4, cmap="viridis")
        ax_res_pwm.scatter(table.pwm[rows], (measured - static)[rows], c=table.vbat[rows], s=4, cmap="viridis")
        ax_res_v.scatter(table.vbat[rows], (measured - static)[rows], c=table.pwm[rows], s=4, cmap="plasma")
    fig.colorbar(points, ax=ax_fit, label="vbat [V]")
    pwm = np.linspace(0.0, rmap.pwm_range[1], 200)
    lo, hi = rmap.vbat_range
    for v, style in ((lo, ":"), (0.5 * (lo + hi), "-"), (hi, "--")):
        ax_fit.plot(pwm, rmap.total_thrust_g(pwm, v), "k" + style, label=f"{rmap.family} at {v:.2f} V")
    for name, color in (("forster2015", "tab:red"), ("firmware_cf21_legacy", "tab:orange")):
        pub = published_map(name, n_motors=rmap.n_motors)
        ax_fit.plot(pwm, pub.total_thrust_g(pwm, 0.5 * (lo + hi)), color=color, lw=1, label=f"{name} at {0.5 * (lo + hi):.2f} V")
    ax_fit.set(xlabel="PWM [count]", ylabel="total thrust [g]", title=f"data and fit ({fit.method} method)")
    ax_fit.legend(fontsize=7)
    first = tables[0]
    ax_series.plot(first.force_g - fit.tare_g[0], "k.", ms=2, label="reading - tare")
    ax_series.plot(_static_total_g(rmap, first), "b-", lw=0.8, label="static map")
    if rmap.lag is not None:
        ax_series.plot(_model_reading_g(rmap, first), "r-", lw=0.8, label="map through fitted lag")
    ax_series.set(xlabel="row", ylabel="total thrust [g]", title="readings row by row")
    ax_series.legend(fontsize=7)
    for ax, label in ((ax_res_pwm, "PWM [count]"), (ax_res_v, "vbat [V]")):
        ax.axhline(0.0, color="k", lw=0.5)
        ax.set(xlabel=label, ylabel="reading - static map [g]")
    ax_res_pwm.set_title("residuals against PWM (colour: vbat)")
    ax_res_v.set_title("residuals against voltage (colour: PWM)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
