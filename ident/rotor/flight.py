"""In-flight identification of the rotor map's scale, lag and torque coefficients.

From a flight log (PWM per motor, battery voltage, gyro, accelerometer) and a
base rotor map of known shape (fitted on a thrust stand, or published), with
the lagged base thrust ``B_i = lag(sqrt(F_base(pwm_i, vbat)))^2`` (the rotor speed
lags, :func:`ident.rotor.fit.rotor_thrust`):

Thrust (body-z specific force; the accelerometer reads ``acc_z = -sum F_i / m``)::

    -acc_z = sum_i gamma_i B_i,                gamma_i = g_i / m  [1/kg]

(no intercept: a free one absorbs part of gravity, 0.3-4.8 m/s^2 on the real
jana logs) identifies each motor's thrust gain ``g_i`` over the base map only up to the
mass ``m``. The lag (time constant ``T``, dead time ``d`` in whole samples, common to the
four motors) is chosen by least squares: for every dead time up to :data:`MAX_DEAD_TIME_S`,
``T`` on a coarse grid refined by a bounded scalar search (the ``alpha`` grid of the thrust
stand, 22 % apart, was too coarse). The relation is open loop (the controller does not
read the accelerometer's noise), so the fit is unbiased, but the collective thrust carries
little of a closed-loop flight's excitation: the interval of ``T`` is a Gauss-Newton one
with the sensitivities to ``T`` *and* ``d`` (the two trade off: on a firmware-flown chirp a
grid fit once chose 16 ms + 18 ms for 30 ms + 0), with Newey-West errors. Rate dynamics, ``J w' + w x J w = tau`` with the mixer geometry
(rotor positions ``(x_i, y_i)``, yaw signs ``s_i``) and ``F_i / m = gamma_i B_i``::

    p' = (m/Jx)       sum_i -y_i F_i/m + ((Jy - Jz)/Jx) q r + b_p
    q' = (m/Jy)       sum_i  x_i F_i/m + ((Jz - Jx)/Jy) p r + b_q
    r' = (k_tau m/Jz) sum_i  s_i F_i/m + ((Jx - Jy)/Jz) p q + b_r

identify ``m/Jx``, ``m/Jy``, ``k_tau m / Jz`` and the three inertia ratios; the
torque offset ``c_tau`` cancels in an X or + frame (the ``s_i`` sum to zero) and
is not identified. With a given mass the gains ``g_i`` follow, and with given
inertias also ``k_tau`` and the lever arms implied by ``m/Jx``, ``m/Jy``. The
rate equations are fitted in integral form (changes of the measured rates over
short windows against integrals of the regressors), which avoids
differentiating the gyro. Confidence intervals are 95 % Newey-West (HAC)
intervals, since residuals of a 500 Hz log are autocorrelated (those of the
gains add :data:`ACCELEROMETER_BIAS_G` of their value, the accelerometer bias
that the thrust equation cannot separate without an intercept); those of the
torque terms also include the error of the thrust gains they are built on
(propagated by refitting over gains drawn from their estimated distribution).
Both also include, as systematic error, what one lag for four motors that
differ does to them: each motor's lag moved by :data:`MOTOR_LAG_SPREAD` either
way, the largest changes of the refits added in quadrature over the motors
(the firmware's strong differential PWM makes this the largest error of the
per-motor gains: 3 % on a simulated firmware-flown multisine whose motors' lags
are 28-32 ms). They do not include the uncertainty of a given mass or inertia.

The rate part is a fit over all frequencies, which closed-loop flight biases
(low-frequency differential thrust that only balances outside moments; 6-56x
the nominal inertias on the real jana logs): quadid identifies inertias with
the band-limited estimator of :mod:`ident.vehicle.inertia` and keeps these
ratios as its baseline. The thrust part gives the gains and lag of the PWM
path when a log has no rotor speeds.

On a log sampled below the controller's rate (cfclient CSV and NanoBench logs at 100 Hz of a
500 Hz loop) the PWM samples alias the firmware's high-frequency PWM content, which the
motors average but the fit sees as noise in its regressors, and ``T`` comes out long (a
firmware-flown 30 ms vehicle: 45-61 ms at 100 Hz from the same flights that give 27-30 ms
at 500 Hz; ``python -m benchmarks.motor_lag``).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
import pandas as pd
from scipy.integrate import cumulative_trapezoid
from scipy.optimize import minimize_scalar

from ident.errors import FitError
from ident.logs.quality import airborne_rows
from ident.rotor.estimate import Estimate, hac_ols
from ident.rotor.map import G0, LagModel, ResidualBound, RotorMap
from ident.rotor.fit import alpha_of, rotor_thrust

#: Canonical columns a flight fit needs.
FLIGHT_COLUMNS = ("gyro_x", "gyro_y", "gyro_z", "acc_z", "pwm_1", "pwm_2", "pwm_3", "pwm_4", "vbat")
#: ``LagModel.source`` of the flight fit's lag: it acts on the rotor speed, ``sqrt`` of the thrust.
FLIGHT_LAG_SOURCE = "flight thrust (the rotor speed lags)"
#: Longest dead time searched [s].
MAX_DEAD_TIME_S = 0.02
#: Coarse grid of time constants [s] before the bounded refinement.
COARSE_TIME_CONSTANTS = tuple(float(t) for t in np.geomspace(0.005, 0.4, 24))
#: Draws of the thrust gains used to propagate their error into the torque estimates.
GAIN_DRAWS = 40
#: How far one motor's lag may be from the common one the fit assumes (relative): on the real jana logs the four
#: rotor-speed lags of one flight spread over 64-102 ms, the simulator draws them with a 10 % standard deviation.
MOTOR_LAG_SPREAD = 0.15
#: Accelerometer bias [g] left after the firmware's calibration (the simulator draws 0.005 g). Without an
#: intercept it goes into the thrust gains; their intervals add this fraction of the value as systematic error.
ACCELEROMETER_BIAS_G = 0.005


@dataclass(frozen=True)
class FlightRotorFit:
    """What a flight identifies about the rotors (see the module docstring).

    Attributes
    ----------
    gain_per_mass
        ``gamma_i = g_i / m`` per motor [1/kg].
    mean_gain_per_mass
        Mean of the ``gamma_i`` [1/kg] (better determined than each).
    lag
        Thrust lag fitted on the thrust equation (rows = log samples).
    time_constant
        The lag's first-order time constant [s] with a Gauss-Newton 95 %
        interval (Newey-West errors, its trade-off with the dead time included).
    dead_time
        The dead time [s] (``lag.delay_rows`` samples) with its Gauss-Newton
        standard deviation.
    rate_hz
        Sample rate of the frame fitted.
    m_over_J
        ``m/Jx``, ``m/Jy`` [1/m^2].
    ktau_m_over_Jz
        ``k_tau m / Jz`` [1/m^2].
    inertia_ratios
        ``(Jy-Jz)/Jx``, ``(Jz-Jx)/Jy``, ``(Jx-Jy)/Jz``.
    physical
        With a mass: ``gain_i``; with inertias too: ``k_tau`` [N m/N], ``lever_x``,
        ``lever_y`` [m] (the rotor offsets implied by ``m/Jx``, ``m/Jy``).
    residual_rms
        RMS residual of the thrust equation [m/s^2] and of the three rate
        equations [rad/s over a window].
    rows
        Samples used for the thrust equation.
    map
        The base map scaled per motor by ``g_i`` (with ``k_tau`` when
        identified, and as residual bound the thrust equation's residuals
        times the mass, which include accelerometer noise), or ``None``
        without a mass.
    """

    gain_per_mass: tuple[Estimate, ...]
    mean_gain_per_mass: Estimate
    lag: LagModel
    time_constant: Estimate
    dead_time: Estimate
    rate_hz: float
    m_over_J: tuple[Estimate, Estimate]
    ktau_m_over_Jz: Estimate
    inertia_ratios: tuple[Estimate, Estimate, Estimate]
    physical: dict[str, Estimate]
    residual_rms: dict[str, float]
    rows: int
    map: RotorMap | None

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready summary."""
        return {
            "identified": {
                "gain_per_mass": [e.to_dict() for e in self.gain_per_mass],
                "mean_gain_per_mass": self.mean_gain_per_mass.to_dict(),
                "m_over_Jx": self.m_over_J[0].to_dict(),
                "m_over_Jy": self.m_over_J[1].to_dict(),
                "ktau_m_over_Jz": self.ktau_m_over_Jz.to_dict(),
                "inertia_ratios": [e.to_dict() for e in self.inertia_ratios],
            },
            "physical": {k: v.to_dict() for k, v in self.physical.items()},
            "lag": {**self.lag.to_dict(), "rate_hz": self.rate_hz, "time_constant_s": self.time_constant.to_dict(),
                    "dead_time_s": self.dead_time.to_dict()},
            "residual_rms": self.residual_rms,
            "rows": self.rows,
            "not_identified": ["c_tau (cancels: the yaw signs sum to zero)"]
            + ([] if "gain_1" in self.physical else ["g_i and thrust in N (only g_i / m without a mass)"])
            + ([] if "k_tau" in self.physical else ["k_tau, Jx, Jy (only ratios to the inertias without J)"]),
        }


def _geometry(config: str, arm: float) -> tuple[np.ndarray, np.ndarray]:
    """Rotor positions (x, y) in FRD [m] and yaw signs of the Crazyflie layouts."""
    if config == "X":
        d = arm / np.sqrt(2.0)
        pos = np.array([[d, d], [-d, d], [-d, -d], [d, -d]])
    elif config == "+":
        pos = np.array([[arm, 0.0], [0.0, arm], [-arm, 0.0], [0.0, -arm]])
    else:
        raise FitError(f"config must be 'X' or '+', got {config!r}")
    return pos, np.array([1.0, -1.0, 1.0, -1.0])


def _erode(mask: np.ndarray, rows: int) -> np.ndarray:
    """Mask rows ``rows`` samples from any False (the lag's memory and windows stay inside)."""
    if rows <= 0:
        return mask
    bad = np.convolve(~mask, np.ones(2 * rows + 1), mode="same") > 0
    return mask & ~bad


def _fit_lag(base_thrust: np.ndarray, y: np.ndarray, use: np.ndarray, rate_hz: float, max_delay: int
             ) -> tuple[float, int]:
    """Least-squares time constant [s] and dead time [rows] of the thrust equation (see the module docstring)."""

    def mse(T: float, delay: int) -> float:
        x = rotor_thrust(base_thrust, T, delay / rate_hz, rate_hz)[use]
        coef, *_ = np.linalg.lstsq(x, y[use], rcond=None)
        return float(np.mean((x @ coef - y[use]) ** 2))

    best = (np.inf, COARSE_TIME_CONSTANTS[0], 0)
    grid = COARSE_TIME_CONSTANTS
    for delay in range(max_delay + 1):
        coarse = [mse(T, delay) for T in grid]
        k = int(np.argmin(coarse))
        refined = minimize_scalar(lambda t: mse(t, delay), bounds=(grid[max(k - 1, 0)], grid[min(k + 1, len(grid) - 1)]),
                                  method="bounded", options={"xatol": 1e-5})
        if refined.fun < best[0]:
            best = (float(refined.fun), float(refined.x), delay)
    return best[1], best[2]


def _lag_intervals(base_thrust: np.ndarray, T: float, delay: int, gains: np.ndarray, residual: np.ndarray,
                   use: np.ndarray, rate_hz: float) -> tuple[Estimate, float]:
    """The time constant with its Gauss-Newton interval and the dead time's standard deviation [s].

    The residual is regressed on the model's sensitivities to the gains, ``T`` and the dead
    time (one-sample differences), Newey-West errors: the interval of ``T`` includes its trade-off
    with the dead time.
    """
    h = 1e-3 * T

    def thrust(t: float, d: int) -> np.ndarray:
        return rotor_thrust(base_thrust, t, d / rate_hz, rate_hz) @ gains

    d_T = (thrust(T + h, delay) - thrust(T - h, delay)) / (2 * h)
    lo = max(delay - 1, 0)
    d_d = (thrust(T, delay + 1) - thrust(T, lo)) * rate_hz / (delay + 1 - lo)
    _, cov, _ = hac_ols(np.column_stack([rotor_thrust(base_thrust, T, delay / rate_hz, rate_hz), d_T, d_d])[use],
                        residual)
    return Estimate(float(T), float(np.sqrt(max(cov[4, 4], 0.0))), "s"), float(np.sqrt(max(cov[5, 5], 0.0)))


def scaled_map(base: RotorMap, gains: Sequence[float]) -> RotorMap:
    """A per-motor map giving ``gains[i]`` times the base map's thrust for motor ``i``."""
    g = np.asarray(gains, dtype=float)
    coef = np.repeat(base.coef, base.n_motors, axis=0) if base.shared else base.coef.copy()
    if base.family in ("quadratic_pwm", "cubic_pwm", "cubic_vmotor"):
        coef = coef * g[:, None]
    elif base.family == "two_stage_rpm":
        coef[:, 3:] *= g[:, None]
    elif base.family == "dcmotor":
        coef[:, 0] /= g
        coef[:, 1] /= np.sqrt(g)
    else:
        raise FitError(f"cannot scale a {base.family} map")
    return replace(base, coef=coef, residual=None, source=f"{base.source}; scaled in flight")


def fit_rotor_flight(
    frame: pd.DataFrame,
    base: RotorMap,
    *,
    rate_hz: float,
    mass: float | None = None,
    inertia: Sequence[float] | None = None,
    arm: float = 0.046,
    config: str = "X",
    mask: np.ndarray | None = None,
    window: int = 10,
) -> FlightRotorFit:
    """Identify rotor thrust gains, lag and torque coefficients from a flight.

    Parameters
    ----------
    frame
        Aligned canonical columns (``FlightLog.to_frame(rate_hz)``): gyro_x/y/z
        [rad/s], acc_z [m/s^2], pwm_1..4, vbat [V] (and pos_d, optional).
    base
        The rotor map whose shape is trusted (gains scale it per motor).
    rate_hz
        Sample rate of ``frame``.
    mass
        Vehicle mass [kg], to turn ``g_i / m`` into ``g_i``.
    inertia
        ``(Jx, Jy, Jz)`` [kg m^2], to turn the torque gains into ``k_tau`` and levers.
    arm, config
        Mixer geometry: arm length [m] and ``"X"`` or ``"+"``.
    mask
        Rows to use (default :func:`ident.logs.quality.airborne_rows`).
    window
        Samples per window of the integral form of the rate equations.

    Raises
    ------
    FitError
        Missing columns or too few airborne rows.
    """
    missing = [c for c in FLIGHT_COLUMNS if c not in frame.columns]
    if missing:
        raise FitError(f"flight frame lacks columns {missing}")
    if rate_hz <= 0:
        raise FitError(f"rate_hz must be positive, got {rate_hz}")
    dt = 1.0 / rate_hz
    pwm = frame[[f"pwm_{i}" for i in range(1, 5)]].to_numpy(dtype=float)
    vbat = frame["vbat"].to_numpy(dtype=float)
    base_thrust = base.thrust(pwm, np.repeat(vbat[:, None], 4, axis=1))
    use = airborne_rows(frame)[0] if mask is None else np.asarray(mask, dtype=bool)
    max_delay = int(MAX_DEAD_TIME_S * rate_hz + 1e-9)
    use = _erode(use, int(np.ceil(0.1 * rate_hz)) + max_delay)
    if use.sum() < 50 * window:
        raise FitError(f"only {int(use.sum())} airborne samples: too few for an in-flight rotor fit")
    y = -frame["acc_z"].to_numpy(dtype=float)

    T, delay = _fit_lag(base_thrust, y, use, rate_hz, max_delay)
    alpha = alpha_of(T, rate_hz)
    B = rotor_thrust(base_thrust, T, delay / rate_hz, rate_hz)
    coef, cov, e_thrust = hac_ols(B[use], y[use])
    time_constant, dead_time_std = _lag_intervals(base_thrust, T, delay, coef, e_thrust, use, rate_hz)

    pos, signs = _geometry(config, arm)
    p, q, r = (frame[c].to_numpy(dtype=float) for c in ("gyro_x", "gyro_y", "gyro_z"))
    starts = np.flatnonzero(use)[::window]
    starts = starts[(starts + window < len(y)) & use[np.minimum(starts + window, len(y) - 1)]]
    axes = (("p", p, -pos[:, 1], q * r), ("q", q, pos[:, 0], p * r), ("r", r, signs, p * q))

    def rate_fits(B: np.ndarray, gains: np.ndarray) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
        per_mass = B * gains  # F_i / m
        out = []
        for _, rate, lever, coupling in axes:
            regs = cumulative_trapezoid(
                np.column_stack([per_mass @ lever, coupling, np.ones(len(y))]), dx=dt, axis=0, initial=0
            )
            out.append(hac_ols(regs[starts + window] - regs[starts], rate[starts + window] - rate[starts]))
        return out

    fits = rate_fits(B, coef[:4])
    # The torque regressors carry the thrust gains' estimation error: add the spread of
    # the rate fits over gains drawn from their estimated distribution.
    draws = np.random.default_rng(0).multivariate_normal(coef[:4], cov[:4, :4], size=GAIN_DRAWS)
    spread = np.std([[f[0][:2] for f in rate_fits(B, g)] for g in draws], axis=0)  # (3 axes, 2 coef)
    # One lag for four motors that differ: each motor's lag moved by MOTOR_LAG_SPREAD, the changes in quadrature.
    rate_values = np.array([f[0][:2] for f in fits])
    gain_shift, rate_shift = np.zeros(4), np.zeros((3, 2))
    for i in range(4):
        worst_gain, worst_rate = np.zeros(4), np.zeros((3, 2))
        for factor in (1.0 - MOTOR_LAG_SPREAD, 1.0 + MOTOR_LAG_SPREAD):
            moved = B.copy()
            moved[:, i] = rotor_thrust(base_thrust[:, i], T * factor, delay / rate_hz, rate_hz)
            gains_moved, *_ = np.linalg.lstsq(moved[use], y[use], rcond=None)
            worst_gain = np.maximum(worst_gain, np.abs(gains_moved - coef))
            worst_rate = np.maximum(worst_rate, np.abs(np.array([f[0][:2] for f in rate_fits(moved, gains_moved)])
                                                       - rate_values))
        gain_shift += worst_gain**2
        rate_shift += worst_rate**2
    gain_shift, rate_shift = np.sqrt(gain_shift), np.sqrt(rate_shift)
    results, rms = [], {"thrust_m_s2": float(np.sqrt(np.mean(e_thrust**2)))}
    for (name, *_), (c, cov_r, e), extra in zip(axes, fits, spread):
        std_r = np.sqrt(np.maximum(np.diag(cov_r)[:2], 0.0) + extra**2)
        results.append((c, std_r))
        rms[f"{name}_rad_s"] = float(np.sqrt(np.mean(e**2)))
    (cp, sp), (cq, sq), (cr, sr) = results
    (dp, dq, dr) = rate_shift
    m_over_j = (Estimate(cp[0], sp[0], "1/m^2", dp[0]), Estimate(cq[0], sq[0], "1/m^2", dq[0]))
    ktau = Estimate(cr[0], sr[0], "1/m^2", dr[0])
    ratios = (Estimate(cp[1], sp[1], "1", dp[1]), Estimate(cq[1], sq[1], "1", dq[1]), Estimate(cr[1], sr[1], "1", dr[1]))

    std = np.sqrt(np.maximum(np.diag(cov), 0.0))
    gamma = tuple(Estimate(float(coef[i]), float(std[i]), "1/kg",
                           ACCELEROMETER_BIAS_G * abs(float(coef[i])) + float(gain_shift[i])) for i in range(4))
    w = np.full(4, 0.25)
    mean_gamma = Estimate(float(w @ coef), float(np.sqrt(max(w @ cov @ w, 0.0))), "1/kg",
                          ACCELEROMETER_BIAS_G * abs(float(w @ coef)))

    physical: dict[str, Estimate] = {}
    rmap = None
    if mass is not None:
        for i, g in enumerate(gamma):
            physical[f"gain_{i + 1}"] = g.scaled(mass, "1")
        physical["mean_gain"] = mean_gamma.scaled(mass, "1")
        # Thrust-equation residuals as total thrust errors [g]: the bound of this map on its flight.
        total_g = np.abs(e_thrust) * mass * 1000.0 / G0
        residual = ResidualBound(
            train_rms_g=float(np.sqrt(np.mean(total_g**2))),
            train_max_g=float(total_g.max()),
            validation_rms_g=None,
            validation_max_g=None,
            validation="none",
            per_motor_bound_n=float(total_g.max()) * G0 / 1000.0 / 4,
        )
        rmap = replace(scaled_map(base, [g.value * mass for g in gamma]), residual=residual,
                       lag=LagModel(float(alpha), int(delay), FLIGHT_LAG_SOURCE))
        if inertia is not None:
            jx, jy, jz = (float(v) for v in inertia)
            physical["k_tau"] = ktau.scaled(jz / mass, "N m/N")
            # m/Jx = lever_x m / (Jx lever_x): a lever other than the mixer's shows as a scale.
            lever = arm / np.sqrt(2.0) if config == "X" else arm
            physical["lever_x"] = m_over_j[0].scaled(lever * jx / mass, "m")
            physical["lever_y"] = m_over_j[1].scaled(lever * jy / mass, "m")
            rmap = rmap.with_torque(
                physical["k_tau"].value, 0.0, "identified in flight (k_tau; c_tau not identifiable, set to 0)"
            )
    return FlightRotorFit(
        gain_per_mass=gamma,
        mean_gain_per_mass=mean_gamma,
        lag=LagModel(float(alpha), int(delay), FLIGHT_LAG_SOURCE),
        time_constant=time_constant,
        dead_time=Estimate(delay * dt, dead_time_std, "s"),
        rate_hz=float(rate_hz),
        m_over_J=m_over_j,
        ktau_m_over_Jz=ktau,
        inertia_ratios=ratios,
        physical=physical,
        residual_rms=rms,
        rows=int(use.sum()),
        map=rmap,
    )
