"""Rotor model of the flight simulator: PWM and battery voltage to thrust, torque and speed.

Per motor ``i`` (the simulator's ground truth, and the firmware's nominal map
when all variations are zero)::

    v_i     = vbat * pwm_i / 65535                        (motor voltage)
    F_ss,i  = s_i * max(0, c0 + c1 v_i + c2 v_i^2 + c3 v_i^3)   [N]
    F_i'    = (F_ss,i - F_i) / T_i                        (first-order lag, after a dead time d_i)
    tau_i   = k_i F_i                                     [N m] (reaction torque)
    rpm_i   = sqrt(F_i / a_i)                             [rev/min]

The cubic is the current Crazyflie firmware's map for the Crazyflie 2.1 with
its legacy propellers (c0..c3 = -0.014831, 0.047245, -0.018474, 0.0059609),
in Newtons. Checked against the Bitcraze 2021 thrust stand
(``../shared/data/thrust-stand/bitcraze2021-cf21-stock-prop.csv``): at
PWM 20000..59500 with the stand's sagging vbat the cubic gives 0.023..0.102 N
per motor where the stand measured 0.019..0.106 N. (It gives 0.21 N at full
PWM with an unloaded 3.7 V; under full load vbat sags to about 3.0 V, where
it gives 0.11-0.12 N, as the stand shows.) It is preferred over Förster's
quadratic in PWM because it models the voltage dependence that the battery
sag makes visible in every flight.

``k`` (0.005964552 N m/N) is Förster's (ETH 2015, Crazyflie 2.0) yaw-torque
slope; his offset 1.563383e-5 N m is dropped so that a stopped rotor gives no
torque. ``a`` = 2.2184e-10 N/rpm^2 is a least-squares fit of the stand's
thrust per motor on the mean rpm squared (PWM > 5000; residual 3.6 mN).
The motor time constant ``T`` = 0.03 s and no dead time are the default
assumption; the rotor speeds of the real flights (:mod:`ident.rotor.speed`)
show T = 63-102 ms with 2-20 ms of dead time on the brushed jana Crazyflie,
36-62 ms with 4-6 ms on the brushless eckart one. (With the paper's rate gains
the simulated loop is unstable beyond about 70 ms: :func:`ident.vehicle.sim.simulate_flight`
takes other ``rate_gains`` for slower motors.)
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

#: Full-scale PWM count of the Crazyflie motor drivers.
PWM_MAX = 65535
#: Firmware cubic thrust map of the Crazyflie 2.1, legacy propellers: F [N] of v_motor [V].
CF21_THRUST_CUBIC: tuple[float, float, float, float] = (-0.014831, 0.047245, -0.018474, 0.0059609)
#: Förster's yaw torque per thrust [N m / N] (Crazyflie 2.0).
FOERSTER_TORQUE_COEFF = 0.005964552
#: Thrust per rpm^2 fitted to the Bitcraze 2021 stand [N / rpm^2].
CF21_RPM_COEFF = 2.2184e-10


@dataclass(frozen=True)
class MotorParams:
    """One rotor: thrust map, efficiency scale, reaction torque, lag and speed.

    Attributes
    ----------
    thrust_coeffs
        ``(c0, c1, c2, c3)`` of the thrust cubic in the motor voltage [N, N/V, ...].
    thrust_scale
        Efficiency factor ``s`` of this rotor (1 for the nominal one).
    torque_coeff
        Reaction torque per thrust ``k`` [N m / N].
    time_constant
        First-order lag ``T`` of the rotor speed [s] (``sqrt`` of the thrust follows
        ``sqrt`` of the steady thrust).
    rpm_coeff
        ``a`` in ``F = a rpm^2`` [N / rpm^2].
    dead_time
        Delay of the PWM command before the lag acts on it [s].
    """

    thrust_coeffs: tuple[float, float, float, float] = CF21_THRUST_CUBIC
    thrust_scale: float = 1.0
    torque_coeff: float = FOERSTER_TORQUE_COEFF
    time_constant: float = 0.03
    rpm_coeff: float = CF21_RPM_COEFF
    dead_time: float = 0.0

    def steady_thrust(self, pwm: ArrayLike, vbat: ArrayLike) -> np.ndarray:
        """Thrust [N] after the transient, for PWM counts at battery voltage ``vbat`` [V]."""
        v = np.asarray(vbat, dtype=float) * np.clip(np.asarray(pwm, dtype=float), 0, PWM_MAX) / PWM_MAX
        c0, c1, c2, c3 = self.thrust_coeffs
        return self.thrust_scale * np.maximum(c0 + v * (c1 + v * (c2 + v * c3)), 0.0)

    def pwm_for_thrust(self, thrust: ArrayLike, vbat: ArrayLike) -> np.ndarray:
        """Inverse of :meth:`steady_thrust`: PWM (float, clipped to 0..65535) for a thrust [N].

        The cubic is strictly increasing (its derivative has no real root),
        so Newton's method from ``v = 3`` converges; thrusts at or below zero
        give PWM 0, thrusts above the maximum at ``vbat`` give 65535.
        """
        F = np.asarray(thrust, dtype=float) / self.thrust_scale
        c0, c1, c2, c3 = self.thrust_coeffs
        v = np.full(np.shape(F), 3.0)
        for _ in range(8):
            f = c0 + v * (c1 + v * (c2 + v * c3)) - F
            v = v - f / (c1 + v * (2.0 * c2 + 3.0 * c3 * v))
        pwm = np.where(F > 0, v / np.asarray(vbat, dtype=float) * PWM_MAX, 0.0)
        return np.clip(pwm, 0.0, PWM_MAX)

    def rpm(self, thrust: ArrayLike) -> np.ndarray:
        """Rotor speed [rev/min] at a (non-negative) thrust [N]."""
        return np.sqrt(np.maximum(np.asarray(thrust, dtype=float), 0.0) / self.rpm_coeff)

    def to_dict(self) -> dict[str, Any]:
        """Plain-JSON representation."""
        out = asdict(self)
        out["thrust_coeffs"] = list(self.thrust_coeffs)
        return out

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> "MotorParams":
        """Inverse of :meth:`to_dict`."""
        kw = dict(data)
        kw["thrust_coeffs"] = tuple(float(c) for c in kw["thrust_coeffs"])
        return cls(**kw)


def varied_motors(
    rng: np.random.Generator,
    nominal: MotorParams = MotorParams(),
    thrust_std: float = 0.03,
    torque_std: float = 0.05,
    lag_std: float = 0.1,
    rpm_std: float = 0.02,
) -> tuple[MotorParams, ...]:
    """Four motors drawn around ``nominal`` (relative Gaussian spreads, seeded by ``rng``).

    Parameters
    ----------
    rng
        Random generator (the simulator's seed).
    nominal
        The nominal rotor.
    thrust_std, torque_std, lag_std, rpm_std
        Relative standard deviations of ``thrust_scale``, ``torque_coeff``,
        ``time_constant`` and ``rpm_coeff``.
    """
    out = []
    for _ in range(4):
        out.append(
            MotorParams(
                thrust_coeffs=nominal.thrust_coeffs,
                thrust_scale=float(nominal.thrust_scale * (1.0 + thrust_std * rng.standard_normal())),
                torque_coeff=float(nominal.torque_coeff * (1.0 + torque_std * rng.standard_normal())),
                time_constant=float(nominal.time_constant * (1.0 + lag_std * rng.standard_normal())),
                rpm_coeff=float(nominal.rpm_coeff * (1.0 + rpm_std * rng.standard_normal())),
                dead_time=nominal.dead_time,
            )
        )
    return tuple(out)
