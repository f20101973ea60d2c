"""The rotor-speed path: each motor's PWM-to-speed dynamics, the thrust coefficient, per-motor gains.

When a log has rotor speeds (``rpm.m1..4`` of the Crazyflie RPM deck, eRPM of
brushless drivers; canonical ``omega_1..4`` in rad/s) three things follow that
the accelerometer alone cannot give:

Motor dynamics (:func:`fit_speed_model`). The speed of motor ``i`` follows
its command through a first-order lag with a dead time::

    omega_i(t) = a_i + b_i lag_T(s_i)(t - d),   s_i = sqrt(F_base(pwm_i, vbat))

where ``s_i`` (:func:`speed_drive`) is the steady speed up to a scale: the
square root of the base rotor map's thrust (thrust goes with speed squared),
which carries the map's nonlinearity in PWM and its battery-voltage
dependence. It is fitted as an output error (the lagged drive simulated over
the whole log, ``a_i`` and ``b_i`` by least squares, ``T`` and ``d`` by a grid
refined with a bounded scalar search). The relation is open loop -- the
controller never sees the rotor speeds -- so the fit is unbiased; on the
simulator's flights it returns the true lags, where a model affine in PWM is
25 % short on the motors the controller drives hardest. The 95 % interval of
``T`` is a Gauss-Newton one with Newey-West errors. On the brushed jana logs
``T`` is 63-102 ms (one motor of jana30: 142 ms) with 2-6 ms dead time (8-20 ms
on jana24-30); on the brushless eckart logs 36-62 ms with 4-6 ms.

Thrust coefficient (:func:`fit_thrust_coefficient`). With the vehicle's mass
``m`` the accelerometer gives the total thrust, ``-m acc_z = k_f sum_i
omega_i^2``, fitted without an intercept (a free intercept absorbs part of
gravity: 0.3-4.8 m/s^2 on the real logs; the interval adds the accelerometer
bias it cannot separate, :data:`ident.rotor.flight.ACCELEROMETER_BIAS_G`). On
the jana logs ``k_f`` is 1.91-2.00e-8 N/(rad/s)^2 with the 34.7 g of their
README; the Bitcraze 2021 thrust stand with the same propellers gives 2.09e-8
(:func:`stand_thrust_coefficient`).

Per-motor thrust gains over a base rotor map (:func:`speed_gains`):
``g_i = k_f omega_i^2 / F_base(pwm_i, vbat)`` (the base thrust through the
motor's own speed lag, :func:`ident.rotor.fit.rotor_thrust`), the gains the PWM path needs. The accelerometer alone does
not separate the four (they move together); the rotor speeds do.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
from scipy.optimize import minimize_scalar

from ident.errors import FitError
from ident.rotor.estimate import Estimate, hac_ols
from ident.rotor.fit import lag, lag_seconds, rotor_thrust
from ident.rotor.flight import ACCELEROMETER_BIAS_G
from ident.rotor.map import G0, RotorMap
from ident.rotor.stand import StandTable, estimate_tare, steady_mask

#: Search range of the motor time constant [s].
TIME_CONSTANT_RANGE = (0.003, 0.5)
#: Longest dead time searched [s].
MAX_DEAD_TIME = 0.02
#: Coarse grid of time constants before the bounded refinement.
COARSE_TIME_CONSTANTS = tuple(float(t) for t in np.geomspace(0.005, 0.4, 24))
#: Rows at the start of a log left out of the fits (the lag filter starts at rest on the first value).
WARMUP_S = 0.5
#: A lag whose 95 % half-width exceeds this fraction of its value is not determined ...
MAX_LAG_HALF_WIDTH = 0.5
#: ... nor one more than this factor off the median of the other motors of the log.
LAG_CONSISTENCY = 2.0


def speed_drive(base: RotorMap, pwm: np.ndarray, vbat: np.ndarray, motor: int) -> np.ndarray:
    """``sqrt(F_base(pwm, vbat))`` [sqrt(N)] of motor ``motor`` (1-based): its steady speed up to a scale."""
    return np.sqrt(np.maximum(base.thrust(np.asarray(pwm, dtype=float), np.asarray(vbat, dtype=float),
                                          motor=motor - 1), 0.0))


@dataclass(frozen=True)
class SpeedModel:
    """Command to rotor speed of one motor: ``omega = offset + slope * lag_T(drive)(t - dead_time)``.

    ``drive`` is :func:`speed_drive` of the motor's PWM and the battery voltage.

    Attributes
    ----------
    motor
        Motor number, 1-based.
    time_constant
        First-order lag ``T`` [s], with its 95 % interval.
    dead_time
        Dead time [s] (a whole number of samples).
    offset, slope
        Static map ``omega_ss = offset + slope drive`` [rad/s, rad/s per sqrt(N)].
    rms
        RMS of the speed residual [rad/s].
    rows
        Samples fitted.
    source
        Where the model comes from (``"rotor speed"``, or the motors it was
        borrowed from when the motor's own channel is broken).
    undetermined
        Why the lag is not determined by this log (see :func:`check_lags`), or
        ``None``.
    """

    motor: int
    time_constant: Estimate
    dead_time: float
    offset: float
    slope: float
    rms: float
    rows: int
    source: str
    undetermined: str | None = None

    @property
    def measured(self) -> bool:
        """Whether the model was fitted on the motor's own rotor speed."""
        return self.source == "rotor speed"

    def predict(self, drive: np.ndarray, rate_hz: float) -> np.ndarray:
        """Rotor speed [rad/s] for a drive sequence (:func:`speed_drive`) sampled at ``rate_hz``."""
        return self.offset + self.slope * lag_seconds(np.asarray(drive, dtype=float), self.time_constant.value,
                                                      self.dead_time, rate_hz)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready fields."""
        return {"motor": self.motor, "time_constant_s": self.time_constant.to_dict(), "dead_time_s": self.dead_time,
                "offset_rad_s": self.offset, "slope_rad_s_per_sqrt_n": self.slope,
                "rms_rad_s": None if not np.isfinite(self.rms) else self.rms, "rows": self.rows,
                "source": self.source, "undetermined": self.undetermined}


def _static_fit(x: np.ndarray, w: np.ndarray, use: np.ndarray) -> tuple[float, np.ndarray]:
    X = np.column_stack([np.ones(int(use.sum())), x[use]])
    coef, *_ = np.linalg.lstsq(X, w[use], rcond=None)
    return float(np.mean((w[use] - X @ coef) ** 2)), coef


def fit_speed_model(drive: np.ndarray, omega: np.ndarray, use: np.ndarray, *, rate_hz: float,
                    motor: int) -> SpeedModel:
    """Fit one motor's command-to-speed dynamics (see the module docstring).

    Parameters
    ----------
    drive
        The motor's :func:`speed_drive` [sqrt(N)], shape (n,).
    omega
        Its measured speed [rad/s], shape (n,).
    use
        Rows to fit (airborne, channel good), shape (n,).
    rate_hz
        Sample rate.
    motor
        Motor number (1-based), for the result.

    Raises
    ------
    FitError
        Fewer than two seconds of usable rows.
    """
    u = np.asarray(drive, dtype=float)
    w = np.asarray(omega, dtype=float)
    use = np.asarray(use, dtype=bool).copy()
    use[: int(WARMUP_S * rate_hz)] = False
    if use.sum() < 2 * rate_hz:
        raise FitError(f"motor {motor}: only {use.sum() / rate_hz:.1f} s of usable rotor-speed rows")
    delays = range(int(round(MAX_DEAD_TIME * rate_hz)) + 1)

    def sse(T: float) -> tuple[float, int]:
        lagged = lag_seconds(u, T, 0.0, rate_hz)
        return min((_static_fit(lag(lagged, 1.0, d), w, use)[0], d) for d in delays)

    coarse = [(sse(T)[0], T) for T in COARSE_TIME_CONSTANTS]
    k = int(np.argmin([c[0] for c in coarse]))
    lo = COARSE_TIME_CONSTANTS[max(k - 1, 0)] if k > 0 else TIME_CONSTANT_RANGE[0]
    hi = COARSE_TIME_CONSTANTS[min(k + 1, len(COARSE_TIME_CONSTANTS) - 1)] if k < len(coarse) - 1 \
        else TIME_CONSTANT_RANGE[1]
    T = float(minimize_scalar(lambda t: sse(t)[0], bounds=(lo, hi), method="bounded",
                              options={"xatol": 1e-4}).x)
    _, d = sse(T)
    x = lag(lag_seconds(u, T, 0.0, rate_hz), 1.0, d)
    mse, coef = _static_fit(x, w, use)
    # Gauss-Newton interval of T: regress the residual on the model's sensitivities (Newey-West errors).
    h = 1e-3 * T
    dx = (lag(lag_seconds(u, T + h, 0.0, rate_hz), 1.0, d) - lag(lag_seconds(u, T - h, 0.0, rate_hz), 1.0, d)) / (2 * h)
    J = np.column_stack([np.ones(len(u)), x, coef[1] * dx])[use]
    resid = w[use] - coef[0] - coef[1] * x[use]
    _, cov, _ = hac_ols(J, resid)
    std_T = float(np.sqrt(max(cov[2, 2], 0.0)))
    return SpeedModel(motor=motor, time_constant=Estimate(T, std_T, "s"), dead_time=d / rate_hz,
                      offset=float(coef[0]), slope=float(coef[1]), rms=float(np.sqrt(mse)), rows=int(use.sum()),
                      source="rotor speed")


def check_lags(models: Sequence[SpeedModel]) -> tuple[SpeedModel, ...]:
    """Mark the lags a log does not determine.

    A motor's lag is not determined when its 95 % interval is wider than
    :data:`MAX_LAG_HALF_WIDTH` of its value, or else when it is more than
    :data:`LAG_CONSISTENCY` times off the median of the log's other motors that
    pass that test (the motors of one vehicle are alike). On jana05, whose PWM
    oscillates by +-20000 counts at about 125 Hz with little slow variation,
    two motors give 0.30 and 0.45 s with the residual still falling: a lag the
    log does not fix.
    """
    def too_wide(T: Estimate) -> bool:
        return not np.isfinite(T.half_width) or T.half_width > MAX_LAG_HALF_WIDTH * T.value

    tight = [m for m in models if not too_wide(m.time_constant)]
    out = []
    for m in models:
        T = m.time_constant
        others = [o.time_constant.value for o in tight if o.motor != m.motor]
        reason = None
        if too_wide(T):
            reason = f"lag {T.value * 1e3:.0f} ms with a 95 % interval of +-{100 * T.half_width / T.value:.0f} %"
        elif others and not 1 / LAG_CONSISTENCY <= T.value / float(np.median(others)) <= LAG_CONSISTENCY:
            reason = (f"lag {T.value * 1e3:.0f} ms is {T.value / float(np.median(others)):.1f} x the median of the "
                      f"other motors ({float(np.median(others)) * 1e3:.0f} ms)")
        out.append(replace(m, undetermined=reason) if reason else m)
    return tuple(out)


def borrowed_model(models: Sequence[SpeedModel], motor: int) -> SpeedModel:
    """A model for a motor whose own speed channel is broken: the median of the other motors' models.

    The motors of one vehicle agree within a few per cent (on the jana logs the
    speed slopes within +-4 %); the median keeps one odd motor (jana30's motor 3,
    141 ms against 69 and 81 ms) from setting the borrowed lag. The borrowed
    model's error is the motor's own deviation from the others, which the
    identification cannot see: its interval is the spread of the others.
    """
    models = [m for m in models if m.undetermined is None] or list(models)
    if not models:
        raise FitError(f"motor {motor}: no motor with a usable rotor-speed channel to borrow a model from")
    median = lambda f: float(np.median([f(m) for m in models]))  # noqa: E731
    T = Estimate(median(lambda m: m.time_constant.value), float(np.std([m.time_constant.value for m in models])), "s")
    return SpeedModel(motor=motor, time_constant=T, dead_time=median(lambda m: m.dead_time),
                      offset=median(lambda m: m.offset), slope=median(lambda m: m.slope), rms=float("nan"), rows=0,
                      source="borrowed: median of motors " + ", ".join(str(m.motor) for m in models)
                             + " (own rotor-speed channel not usable)")


def fit_thrust_coefficient(omega: np.ndarray, acc_z: np.ndarray, mass: float, use: np.ndarray) -> Estimate:
    """``k_f`` [N/(rad/s)^2] in ``-m acc_z = k_f sum_i omega_i^2``, without an intercept.

    Parameters
    ----------
    omega
        Rotor speeds [rad/s], shape (n, 4) (measured, or modelled for broken channels).
    acc_z
        Body-z specific force [m/s^2] (``-g`` at rest), shape (n,).
    mass
        Vehicle mass [kg].
    use
        Rows to fit.
    """
    use = np.asarray(use, dtype=bool)
    if use.sum() < 100:
        raise FitError(f"only {int(use.sum())} usable rows for the thrust coefficient")
    x = np.sum(np.asarray(omega, dtype=float) ** 2, axis=1)[use][:, None]
    coef, cov, _ = hac_ols(x, -mass * np.asarray(acc_z, dtype=float)[use])
    return Estimate(float(coef[0]), float(np.sqrt(max(cov[0, 0], 0.0))), "N/(rad/s)^2",
                    ACCELEROMETER_BIAS_G * abs(float(coef[0])))


def speed_gains(omega: np.ndarray, pwm: np.ndarray, vbat: np.ndarray | float, base: RotorMap,
                models: Sequence[SpeedModel], k_f: float, use: np.ndarray, rate_hz: float) -> tuple[Estimate, ...]:
    """Per-motor thrust gains over ``base`` from the rotor speeds (see the module docstring).

    Parameters
    ----------
    omega, pwm
        Measured speeds [rad/s] and PWMs, shape (n, 4).
    vbat
        Battery voltage [V], shape (n,) or one value (a stuck channel's).
    base
        The rotor map the gains scale.
    models
        Each motor's speed model (its lag is applied to the base thrust).
    k_f
        Thrust coefficient [N/(rad/s)^2].
    use
        Rows to fit.
    rate_hz
        Sample rate.
    """
    use = np.asarray(use, dtype=bool)
    v = np.broadcast_to(np.asarray(vbat, dtype=float), (len(use),))
    out = []
    for m in models:
        i = m.motor - 1
        F_base = rotor_thrust(base.thrust(pwm[:, i], v, motor=i), m.time_constant.value, m.dead_time, rate_hz)
        coef, cov, _ = hac_ols(F_base[use][:, None], k_f * omega[use, i] ** 2)
        out.append(Estimate(float(coef[0]), float(np.sqrt(max(cov[0, 0], 0.0))), "1"))
    return tuple(out)


def stand_thrust_coefficient(table: StandTable) -> Estimate:
    """``k_f`` [N/(rad/s)^2] of a thrust-stand table with rotor speeds: total force on ``sum omega_i^2``.

    Fitted on the stand's steady rows when it has at least 20, else on every
    row with the rotors turning (the load cell's lag then adds scatter, not bias,
    over a sweep up and down).
    """
    if table.omega is None:
        raise FitError(f"{table.path}: the thrust-stand table has no rotor speeds")
    force = (table.force_g - estimate_tare(table)) * G0 / 1000.0
    w2 = np.sum(table.omega**2, axis=1)
    use = steady_mask(table) & (w2 > 0)
    if use.sum() < 20:
        use = np.all(table.omega > 0, axis=1)
    coef, cov, _ = hac_ols(w2[use][:, None], force[use])
    return Estimate(float(coef[0]), float(np.sqrt(max(cov[0, 0], 0.0))), "N/(rad/s)^2")
