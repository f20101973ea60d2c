"""Flight simulator of a Crazyflie that writes real log formats, with ground truth beside.

What is simulated
-----------------
* Rigid body: the quaternion model of :func:`ident.vehicle.quadrotor.quaternion_dynamics`
  (correct coupling signs), integrated with classical RK4 at
  ``controller_hz * substeps`` (1 kHz by default), the quaternion renormalised
  after every step.
* Rotors: four :class:`ident.rotor.motors.MotorParams`, each with its own efficiency,
  torque coefficient, lag and rpm constant (:func:`ident.rotor.motors.varied_motors`);
  steady thrust from PWM and the *present* battery voltage, the rotor *speed*
  following its steady value through a first-order lag (a rotor's inertia is
  its state: ``sqrt(F_i)``, proportional to the speed, lags ``sqrt(F_ss)``;
  what :mod:`ident.rotor.speed` fits), PWM held (zero-order) over a controller
  period and saturated to 0..65535.
* Outside moments and ground effect (:class:`Disturbances`, off by default):
  a velocity-proportional aerodynamic moment, a constant moment offset, the
  rotors' ground effect; each motor's dead time (``MotorParams.dead_time``)
  delays its commands by whole controller periods.
* Battery: :class:`ident.rotor.battery.BatteryParams`, voltage sagging with the
  rotor current and draining with the charge drawn.
* Controller (the "firmware"), one of :data:`CONTROLLERS`:

  - ``"firmware-pid"`` (default; what real Crazyflies fly): the Crazyflie firmware's cascaded PID
    (:class:`ident.vehicle.firmware_cascade.FirmwarePidController`: position
    and velocity PIDs at 100 Hz, attitude and rate PIDs at 500 Hz, the legacy
    mixer, X frames only), its motor commands through the firmware's battery
    compensation and cap (:func:`ident.vehicle.firmware_pid.motor_pwm`) at the
    measured vbat; a flight starts trimmed (its integrators at the hover's commands).
  - ``"paper"``: :class:`ident.vehicle.control.NestedController` at
    ``controller_hz`` (500 Hz as the Crazyflie's rate loop; the paper's 100 Hz
    is available with ``controller_hz=100``), with the rate gains of
    :func:`ident.vehicle.control.design_rate` and the outer loops of
    :func:`ident.vehicle.control.design_outer` computed from the *nominal* vehicle
    (``models/crazyflie21-nominal.json`` values, nominal rotor map). Its
    torques and thrust go to motor thrusts through the nominal mixer geometry
    (:func:`ident.vehicle.quadrotor.allocation_matrix`; if a motor would exceed its
    maximum all are lowered together, as the firmware's thrust capping does),
    then to PWM through the nominal rotor map's inverse at the measured vbat.

  It reads the noisy, biased gyro; attitude, position and velocity come from
  an estimator: true values plus errors, white and fresh every tick for the
  paper's controller, smooth (Gauss-Markov) and refreshed every other tick for
  the firmware's, whose set points change at the commander's 100 Hz
  (:class:`FlightTiming`).
* Sensors, logged at every controller tick (500 Hz ``fixedFrequency``) in
  firmware units and frames (body FLU, world x north / y west / z up):
  ``gyro.*`` deg/s, ``acc.*`` g (specific force), ``stabilizer.roll/pitch/yaw``
  deg (pitch nose-up positive as the legacy firmware logs it, yaw
  counter-clockwise), ``stateEstimate.x/y/z`` m and ``.vx/vy/vz`` m/s,
  ``motor.m1..m4`` PWM counts, ``rpm.m1..m4`` rev/min, ``pm.vbat`` V.

Everything random (motor variation when the vehicle is drawn, sensor biases and
noise, multisine phases) comes from one ``numpy.random.Generator`` seeded with
``seed``: the same arguments give bit-identical files.

Ground truth format
-------------------
:func:`write_flight` writes, beside the log ``NAME.EXT``, ``NAME.truth.json``
and ``NAME.truth.parquet``.

``NAME.truth.json`` (``"format": "quadid-sim-truth"``, ``"version": 1``):

* ``scenario``, ``description``, ``seed``, ``duration_s``, ``controller_hz``,
  ``physics_hz``, ``log_file``, ``log_format``, ``log_rate_hz``,
  ``log_time_offset_us`` (firmware tick of ``t = 0``), ``truth_table``;
* ``vehicle``: ``params`` (the true :class:`ident.vehicle.quadrotor.QuadrotorParams`,
  ``to_dict``), ``motors`` (four true :class:`ident.rotor.motors.MotorParams`:
  ``thrust_coeffs`` c0..c3 of ``F = s (c0 + c1 v + c2 v^2 + c3 v^3)``,
  ``v = vbat pwm / 65535``, ``thrust_scale`` s, ``torque_coeff``,
  ``time_constant``, ``rpm_coeff``), ``battery`` (:class:`BatteryParams`),
  ``initial_soc``;
* ``mixer``: ``config``, ``rotor_positions_frd`` [m], ``yaw_signs_frd``, the
  true ``allocation_matrix`` (``(F, tau_phi, tau_theta, tau_psi) = M F_i``,
  FRD) and the firmware mixer text;
* ``sensors``: noise standard deviations and the biases drawn, both in
  firmware units and frames (``gyro_bias_dps`` is FLU, as logged);
* ``controller``: ``name`` (``"paper"`` or ``"firmware-pid"``), ``law``,
  ``rate_hz``, ``timing`` (:class:`FlightTiming`) and, for ``"paper"``, the
  nominal parameters and motor it uses, rate gains ``K_I``, ``K_f``, poles
  ``[re, im]``, outer gains; for ``"firmware-pid"``, ``gains``
  (:meth:`ident.vehicle.firmware_cascade.FirmwarePidGains.to_dict`) and
  ``motor_model`` (the firmware's map and limits its compensation uses);
* ``columns``: unit and meaning of every column of the table.

``NAME.truth.parquet`` has one row per logged instant (the controller tick; the
state *before* that tick's PWM is applied), noise-free, in SI units and the
canonical frames (FRD body, NED): ``t`` [s], ``pos_n, pos_e, pos_d``,
``vel_n, vel_e, vel_d``, ``u, v, w`` (body velocity), ``roll, pitch, yaw``,
``quat_w, quat_x, quat_y, quat_z``, ``gyro_x, gyro_y, gyro_z`` (true p, q, r),
``acc_x, acc_y, acc_z`` (true specific force), ``thrust_1..4`` [N],
``omega_1..4`` [rad/s], ``pwm_1..4`` (the commands issued at this tick, applied after each motor's
dead time),
``F``, ``tau_phi, tau_theta, tau_psi`` (the true wrench: rotors and outside moments),
``vbat`` [V], ``current`` [A], ``soc``, ``ref_p, ref_q, ref_r`` (the rate
loop's references; the firmware's ``rateDesired`` in FRD) and ``cmd_F,
cmd_tau_phi, cmd_tau_theta, cmd_tau_psi`` (what the controller asked for; for
the firmware, its four motor commands as thrusts through the nominal mixer).
"""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from scipy.signal import lfilter

from ident.rotor.battery import BatteryParams
from ident.vehicle.control import NestedController, RateGains, Setpoint, design_outer, design_rate
from ident.vehicle.firmware_cascade import FirmwarePidController, FirmwarePidGains
from ident.vehicle.firmware_pid import Lpf2pDelays, MotorModel, lpf2p_apply, lpf2p_coefficients, motor_pwm
from ident.errors import IdentError
from ident.modelio import read_json
from ident.rotor.motors import PWM_MAX, MotorParams, varied_motors
from ident.vehicle.quadrotor import (
    G0,
    YAW_SIGNS,
    QuadrotorParams,
    allocation_matrix,
    quaternion_dynamics,
    quaternion_to_euler,
    quaternion_to_rotation,
    rotor_positions,
)
from ident.vehicle.scenarios import HOVER_HEIGHT, Scenario, make_scenario

_RAD2DEG = 180.0 / np.pi
_RPM2RADS = 2.0 * np.pi / 60.0

#: Published Crazyflie 2.1 rigid-body constants (as ``models/crazyflie21-nominal.json``).
CF21_NOMINAL = QuadrotorParams(
    name="crazyflie21-nominal", m=0.029, g=G0, Jx=16.57e-6, Jy=16.66e-6, Jz=29.26e-6, arm=0.046, config="X",
    sources={"J": "Foerster 2015", "m": "Bitcraze CF2.1 specification", "arm": "Crazyflie firmware"},
)

#: The firmware mixers, for the ground truth file.
FIRMWARE_MIXERS = {
    "X": "m1 = T - r + p + yaw, m2 = T - r - p - yaw, m3 = T + r - p + yaw, m4 = T + r + p - yaw "
    "(r = roll/2, p = pitch/2; control->yaw is the negated FLU yaw output)",
    "+": "m1 = T + pitch + yaw, m2 = T - roll - yaw, m3 = T - pitch + yaw, m4 = T + roll - yaw",
}

#: Log variable sets: ``"full"`` (default), ``"ident"`` (smaller; what identification needs) and ``"ident-rpm"``
#: (with the rotor speeds ``rpm.m1..m4`` [rev/min, uint16] of the Crazyflie RPM deck, as the real jana logs).
LOG_VARIABLES: dict[str, tuple[str, ...]] = {
    "full": (
        "gyro.x(f)", "gyro.y(f)", "gyro.z(f)", "acc.x(f)", "acc.y(f)", "acc.z(f)",
        "stabilizer.roll(f)", "stabilizer.pitch(f)", "stabilizer.yaw(f)",
        "stateEstimate.x(f)", "stateEstimate.y(f)", "stateEstimate.z(f)",
        "stateEstimate.vx(f)", "stateEstimate.vy(f)", "stateEstimate.vz(f)",
        "motor.m1(H)", "motor.m2(H)", "motor.m3(H)", "motor.m4(H)",
        "rpm.m1(H)", "rpm.m2(H)", "rpm.m3(H)", "rpm.m4(H)", "pm.vbat(f)",
    ),
    "ident": (
        "gyro.x(f)", "gyro.y(f)", "gyro.z(f)", "acc.x(f)", "acc.y(f)", "acc.z(f)",
        "stabilizer.roll(f)", "stabilizer.pitch(f)", "stabilizer.yaw(f)",
        "motor.m1(H)", "motor.m2(H)", "motor.m3(H)", "motor.m4(H)", "pm.vbat(f)",
    ),
    "ident-rpm": (
        "gyro.x(f)", "gyro.y(f)", "gyro.z(f)", "acc.x(f)", "acc.y(f)", "acc.z(f)",
        "stabilizer.roll(f)", "stabilizer.pitch(f)", "stabilizer.yaw(f)",
        "motor.m1(H)", "motor.m2(H)", "motor.m3(H)", "motor.m4(H)",
        "rpm.m1(H)", "rpm.m2(H)", "rpm.m3(H)", "rpm.m4(H)", "pm.vbat(f)",
    ),
}


@dataclass(frozen=True)
class SensorNoise:
    """Sensor noise and bias levels, in firmware units.

    Stationary noise on the firmware fixture ``log05`` is 0.12-0.17 deg/s
    (gyro) and 0.0012 g (acc); the flight defaults are larger for propeller
    vibration. Biases are drawn once per flight, Gaussian with the given
    standard deviations.

    Attributes
    ----------
    gyro_std_dps, gyro_bias_std_dps
        Gyro white noise and bias [deg/s].
    acc_std_g, acc_bias_std_g
        Accelerometer white noise and bias [g].
    vbat_std
        Battery-voltage measurement noise [V].
    attitude_std_deg
        Estimator noise on roll, pitch, yaw [deg].
    position_std, velocity_std
        Estimator noise on position [m] and velocity [m/s].
    rpm_std
        Rotor-speed measurement noise [rev/min].
    gyro_vibration_dps
        Per-axis white noise on the gyro (p, q, r) [deg/s] on top of
        ``gyro_std_dps``, before the low-pass: the frame's vibration from the
        rotors, which the airframe passes more to roll and pitch than to yaw.
    gyro_lpf_hz
        Cut-off of the firmware's second-order gyro low-pass [Hz] (``lpf2p``,
        ``GYRO_LPF_CUTOFF_FREQ`` = 80 Hz in the Crazyflie 2.1's
        ``sensors_bmi088_bmp3xx.c``, run there at the sensor's 1 kHz, here at
        the controller rate), or ``None``: the controller and the log see the
        raw gyro. The real jana logs' gyro above 120 Hz is 0.09-0.14 deg/s rms
        per axis; the unfiltered 0.5 deg/s white noise puts 0.36 there.
    """

    gyro_std_dps: float = 0.5
    gyro_bias_std_dps: float = 0.3
    acc_std_g: float = 0.02
    acc_bias_std_g: float = 0.005
    vbat_std: float = 0.005
    attitude_std_deg: float = 0.05
    position_std: float = 0.002
    velocity_std: float = 0.005
    rpm_std: float = 50.0
    gyro_vibration_dps: tuple[float, float, float] = (0.0, 0.0, 0.0)
    gyro_lpf_hz: float | None = None


@dataclass(frozen=True)
class MomentNoise:
    """A random outside moment: a first-order Gauss-Markov process on each body axis.

    Attributes
    ----------
    rms
        Stationary standard deviation per axis (roll, pitch, yaw) [N m].
    correlation_s
        Correlation time [s].
    """

    rms: tuple[float, float, float]
    correlation_s: float

    def __post_init__(self) -> None:
        if not (self.correlation_s > 0 and len(self.rms) == 3 and all(r >= 0 for r in self.rms)):
            raise ValueError(f"a moment noise needs three rms values >= 0 and a correlation time > 0, got {self}")


@dataclass(frozen=True)
class Disturbances:
    """What real flights add to the ideal rigid body: outside moments and ground effect (all off by default).

    Real closed-loop flights carry slow outside moments that the controller
    answers with differential thrust that accelerates nothing; without them a
    simulator cannot reproduce the closed-loop bias of an all-frequency
    inertia fit (:mod:`ident.vehicle.inertia`).

    Attributes
    ----------
    aero_moment_coeff
        Velocity-proportional aerodynamic moment (rotor flapping in forward
        flight; for yaw, the body's side force acting off the centre of mass)
        [N m per m/s]: ``(k_phi, k_theta, k_psi)`` gives ``tau_phi = -k_phi v``,
        ``tau_theta = k_theta u``, ``tau_psi = -k_psi v`` with the body
        velocities ``u, v``; one number ``k`` is ``(k, k, 0)``. On a figure
        eight at about 0.5 m/s, ``k = 3e-4`` gives moments of about 1.5e-4 N m
        rms.
    moment_offset
        Constant moment (centre of mass off the rotors' centre) [N m], body FRD.
    rotor_radius
        Radius of the rotors for the ground effect [m]; 0 turns it off. Each
        rotor's thrust is multiplied by Cheeseman and Bennett's
        ``1 / (1 - (R / 4h)^2)`` at height ``h`` above the ground (``h = 0`` is
        the floor; capped at 1.5), which matters below about two rotor diameters.
    moment_noise
        Random outside moments (turbulence, recirculation, the rotors' own
        unsteadiness), summed: each a :class:`MomentNoise`, drawn once per
        controller tick and held over it, from a generator of its own (a flight
        without them draws the same sensor noise as before).
    """

    aero_moment_coeff: float | tuple[float, float, float] = 0.0
    moment_offset: tuple[float, float, float] = (0.0, 0.0, 0.0)
    rotor_radius: float = 0.0
    moment_noise: tuple[MomentNoise, ...] = ()

    def __post_init__(self) -> None:
        k = self.aero_moment_coeff
        coeffs = (float(k), float(k), 0.0) if np.isscalar(k) else tuple(float(c) for c in k)
        if len(coeffs) != 3:
            raise ValueError(f"aero_moment_coeff: one number or three (roll, pitch, yaw), not {k!r}")
        object.__setattr__(self, "aero_moment_coeff", coeffs)

    @property
    def active(self) -> bool:
        """Whether any disturbance is on."""
        return bool(any(self.aero_moment_coeff) or any(self.moment_offset) or self.rotor_radius or self.moment_noise)

    def ground_factor(self, height: float) -> float:
        """Thrust multiplier of the ground effect at ``height`` [m] above the floor."""
        if not self.rotor_radius:
            return 1.0
        ratio = self.rotor_radius / (4.0 * max(height, 1e-3))
        return 1.5 if ratio**2 >= 1.0 / 3.0 else 1.0 / (1.0 - ratio**2)

    def moment(self, uvw: np.ndarray) -> np.ndarray:
        """Outside moment [N m] at body velocities ``uvw`` [m/s]: ``(3,)``, or ``(N, 3)`` for ``(N, 3)`` rows."""
        k_phi, k_theta, k_psi = self.aero_moment_coeff
        offset = np.asarray(self.moment_offset, dtype=float)
        u, v = uvw[..., 0], uvw[..., 1]
        return np.stack([-k_phi * v, k_theta * u, -k_psi * v], axis=-1) + offset

    def to_dict(self) -> dict[str, Any]:
        """Plain-JSON representation."""
        return {"aero_moment_coeff": list(self.aero_moment_coeff), "moment_offset": list(self.moment_offset),
                "rotor_radius": self.rotor_radius,
                "moment_noise": [{"rms": list(m.rms), "correlation_s": m.correlation_s} for m in self.moment_noise]}


#: The controllers :func:`simulate_flight` flies.
CONTROLLERS = ("paper", "firmware-pid")


@dataclass(frozen=True)
class FlightTiming:
    """When the controller sees a new state estimate and a new set point.

    Attributes
    ----------
    estimate_every
        Controller ticks between refreshes of the attitude, position and
        velocity estimates (held in between). On the jana logs the logged
        ``stateEstimate`` changes on 51-52 % of the 500 Hz ticks: every other one.
    estimate_correlation_s
        Correlation time of the estimation errors [s]: 0 draws them white at
        every tick (levels :class:`SensorNoise`'s ``attitude_std_deg``,
        ``position_std``, ``velocity_std``); otherwise they are a first-order
        Gauss-Markov process with those stationary levels, as a Kalman filter's
        errors are. On the jana logs the attitude estimate's changes differ
        from the gyro's integral by 0.005-0.03 deg rms per refresh, where
        white errors of 0.05 deg would give 0.07 deg; 0.1 s with 0.05 deg gives
        0.014 deg.
    setpoint_hz
        Rate of the commander's set points [Hz] (held in between), or ``None``
        (a new one every tick). The firmware's high-level commander runs at
        ``RATE_HL_COMMANDER`` = 100 Hz (``stabilizer_types.h``).
    """

    estimate_every: int = 1
    estimate_correlation_s: float = 0.0
    setpoint_hz: float | None = None

    def __post_init__(self) -> None:
        if (self.estimate_every < 1 or not self.estimate_correlation_s >= 0
                or self.setpoint_hz is not None and not self.setpoint_hz > 0):
            raise ValueError(f"estimate_every must be >= 1, estimate_correlation_s >= 0 and setpoint_hz > 0, got {self}")


#: The paper controller's timing: a fresh estimate and set point every tick.
PAPER_TIMING = FlightTiming()
#: The firmware's: smooth estimates refreshed every other tick (as the jana logs show), set points at 100 Hz.
FIRMWARE_TIMING = FlightTiming(estimate_every=2, estimate_correlation_s=0.1, setpoint_hz=100.0)


@dataclass(frozen=True)
class Vehicle:
    """The true vehicle the simulator flies.

    Attributes
    ----------
    params
        Rigid body and frame.
    motors
        The four rotors M1..M4.
    battery
        Battery model.
    noise
        Sensor levels.
    initial_soc
        State of charge at ``t = 0``.
    disturbances
        Outside moments and ground effect (none by default).
    """

    params: QuadrotorParams
    motors: tuple[MotorParams, MotorParams, MotorParams, MotorParams]
    battery: BatteryParams = BatteryParams()
    noise: SensorNoise = SensorNoise()
    initial_soc: float = 0.9
    disturbances: Disturbances = Disturbances()

    def allocation(self) -> np.ndarray:
        """True allocation matrix, with each motor's own torque coefficient."""
        M = allocation_matrix(self.params)
        M[3] = YAW_SIGNS * np.array([m.torque_coeff for m in self.motors])
        return M

    def to_dict(self) -> dict[str, Any]:
        """Plain-JSON representation."""
        return {
            "params": self.params.to_dict(),
            "motors": [m.to_dict() for m in self.motors],
            "battery": self.battery.to_dict(),
            "noise": asdict(self.noise),
            "initial_soc": self.initial_soc,
            "disturbances": self.disturbances.to_dict(),
        }


#: The rotors of the brushed jana Crazyflie (``../shared/data/flights/usd/jana*``): rotor speed follows PWM
#: with a first-order lag of about 70-85 ms and 4 ms of dead time (:mod:`ident.rotor.speed` on those logs).
JANA_MOTOR = MotorParams(time_constant=0.075, dead_time=0.004)
#: The jana vehicle's stated take-off mass [kg] (34.7 g with the RPM and uSD decks).
JANA_MASS = 0.0347
JANA_DISTURBANCES = Disturbances(
    aero_moment_coeff=(4.1e-4, 6.3e-4, 3.0e-5),
    moment_noise=(MomentNoise((45e-6, 20e-6, 13.5e-6), 0.5), MomentNoise((14e-6, 10e-6, 0.0), 0.005)))
"""Outside moments of the jana flights.

* The velocity-proportional moment is the one the real figure eights' rotor
  speeds answer: at 0.1-1 Hz their roll torque follows the side velocity
  with 409, 441, 376 uN m per m/s on jana00, 02, 11 (96-99 % of its variance),
  the pitch torque the forward velocity with 653, 630, 603 and the yaw torque
  the side velocity with 32, 30, 8 (``velocity_moment`` of
  ``benchmarks.sim_vs_real``, which finds 409, 644, 31 on the simulated figure
  eight). It gives the simulated figure eight roll and pitch torques of 334 and
  544 uN m rms at 0.1-1 Hz (real jana02 359 and 508; the isotropic 7e-4 fitted
  before to the differential PWM gave 552 and 603) but less differential PWM
  than the real flight (1330 vs 1760 counts rms; it was 1610).
* The random moments are fitted to the real jana05, a hover that yaws at
  -135 deg/s, where no velocity moment acts (``benchmarks.sim_vs_real``). The
  slow one (0.5 s) gives the roll, pitch and yaw torque from the rotor speeds
  33, 15 and 17 uN m rms at 0.1-1 Hz (real 34, 15 and 17; without it, 2.7, 3.3
  and 2.4): a moment the controller answers and that accelerates nothing. The fast one (5 ms,
  turbulence and the rotors' unsteadiness) gives the gyro its 5-20 Hz band of
  2.4 and 1.8 deg/s rms on roll and pitch (real 2.1 and 1.6; without it, 0.9
  and 0.8).
* With them (and :data:`JANA_SENSORS`) the held-back spin flight of
  ``benchmarks.sim_vs_real --rates`` has the real jana05's constant-predictor
  errors (0.031, 0.128, 0.210 rad/s at 1, 10, 50 steps against the real 0.032,
  0.115, 0.217; without them 0.014, 0.067, 0.160), and quadid's model trained
  on simulated figure eights does on it what it does on the real one (0.66,
  0.67, 1.08 x constant against 0.67, 0.67, 1.09; without them 1.10, 1.45, 2.63;
  without the slow yaw moment, and with the former velocity moment, 0.66, 0.62, 1.02).
"""
#: Sensors of the jana flights: the frame's vibration on the gyro (roll and pitch more than yaw) and the
#: firmware's 80 Hz gyro low-pass, fitted to the real jana05's gyro above 20 Hz (20-80 and 120-250 Hz: 0.84 and
#: 0.17 deg/s rms on roll against the real 0.97 and 0.14; the default sensors give 0.25 and 0.36). The low-pass
#: also puts the gyro 6.4 ms behind the torques in the inertia fits of simulated flights, the real flights' 3-8 ms
#: (0.3 ms without it).
JANA_SENSORS = SensorNoise(gyro_vibration_dps=(1.7, 1.0, 0.6), gyro_lpf_hz=80.0)


def crazyflie21(
    seed: int = 0,
    mass: float = 0.029,
    config: str = "X",
    variation: bool = True,
    initial_soc: float = 0.9,
    motor: MotorParams = MotorParams(),
) -> Vehicle:
    """A Crazyflie 2.1 with per-motor variation drawn from ``seed``.

    Parameters
    ----------
    seed
        Seed of the motor variation (a "serial number": the same seed gives the same vehicle).
    mass
        Take-off mass [kg] (0.029 bare, up to about 0.035 with decks).
    config
        ``"X"`` (the Crazyflie 2.x) or ``"+"`` (the Crazyflie 1 layout, same rotors).
    variation
        Draw the motors around the nominal one (``False``: four nominal motors).
    initial_soc
        Initial battery state of charge.
    motor
        The nominal rotor the four are drawn around (e.g. :data:`JANA_MOTOR`).
    """
    params = replace(CF21_NOMINAL, name=f"crazyflie21-sim-{seed}", m=float(mass), config=config, sources={})
    motors = varied_motors(np.random.default_rng([seed, 7]), motor) if variation else (motor,) * 4
    return Vehicle(params=params, motors=motors, initial_soc=initial_soc)  # type: ignore[arg-type]


@dataclass(frozen=True)
class FlightResult:
    """A simulated flight.

    Attributes
    ----------
    scenario
        The scenario flown.
    seed
        The seed of the flight.
    vehicle
        The true vehicle.
    truth
        Noise-free states at the logged instants (columns: see the module docstring).
    log
        Firmware variables at the logged instants, firmware units and frames,
        keyed by name (``"gyro.x"``), plus ``"timestamp_us"``.
    sensors
        Noise levels and drawn biases (for the truth file).
    controller
        Controller description (for the truth file).
    controller_hz, physics_hz
        Rates of the controller (= logging) and of the integrator [Hz].
    log_time_offset_us
        Firmware tick [us] of ``t = 0``.
    """

    scenario: Scenario
    seed: int
    vehicle: Vehicle
    truth: pd.DataFrame
    log: Mapping[str, np.ndarray]
    sensors: Mapping[str, Any]
    controller: Mapping[str, Any]
    controller_hz: float
    physics_hz: float
    log_time_offset_us: int


def _rk4(f, y: np.ndarray, h: float) -> np.ndarray:
    k1 = f(y)
    k2 = f(y + 0.5 * h * k1)
    k3 = f(y + 0.5 * h * k2)
    k4 = f(y + h * k3)
    return y + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)


class _Plant:
    """Rigid body + rotors + battery; state ``(13 quaternion-model states, sqrt(F_1)..sqrt(F_4), soc)``.

    ``sqrt(F_i)`` [sqrt(N)] is rotor ``i``'s speed up to its constant (``F = a rpm^2``).
    """

    def __init__(self, vehicle: Vehicle) -> None:
        self.v = vehicle
        self.M = vehicle.allocation()
        self.coeffs = np.array([m.thrust_coeffs for m in vehicle.motors])
        self.scale = np.array([m.thrust_scale for m in vehicle.motors])
        self.lag = np.array([m.time_constant for m in vehicle.motors])
        self.pwm = np.zeros(4)
        self.random_moment = np.zeros(3)

    def steady(self, vbat: float) -> np.ndarray:
        v = vbat * self.pwm / PWM_MAX
        c = self.coeffs
        return self.scale * np.maximum(c[:, 0] + v * (c[:, 1] + v * (c[:, 2] + v * c[:, 3])), 0.0)

    @staticmethod
    def thrusts(y: np.ndarray) -> np.ndarray:
        """Rotor thrusts ``F_1..F_4`` [N] of a state."""
        return y[13:17] ** 2

    def electrics(self, y: np.ndarray) -> tuple[float, float]:
        b = self.v.battery
        current = float(b.current(self.thrusts(y)))
        return float(b.voltage(y[17], current)), current

    def wrench(self, y: np.ndarray) -> np.ndarray:
        """``(F, tau_phi, tau_theta, tau_psi)`` on the body: rotors (in ground effect) and outside moments."""
        d = self.v.disturbances
        if not d.active:
            return self.M @ self.thrusts(y)
        w = self.M @ (self.thrusts(y) * d.ground_factor(float(y[2])))
        w[1:] += d.moment(y[3:6]) + self.random_moment
        return w

    def __call__(self, y: np.ndarray) -> np.ndarray:
        vbat, current = self.electrics(y)
        out = np.empty(18)
        out[:13] = quaternion_dynamics(y[:13], self.wrench(y), self.v.params)
        out[13:17] = (np.sqrt(self.steady(vbat)) - y[13:17]) / self.lag
        out[17] = self.v.battery.soc_rate(current)
        return out


def random_moments(noise: Sequence[MomentNoise], n: int, rate_hz: float, rng: np.random.Generator) -> np.ndarray:
    """``(n, 3)`` the sum of the :class:`MomentNoise` processes at ``n`` ticks of ``rate_hz`` [N m], body FRD.

    Each process starts in its stationary distribution and follows
    ``m[k+1] = a m[k] + sqrt(1 - a^2) rms e[k]``, ``a = exp(-1 / (rate_hz correlation_s))``.
    """
    out = np.zeros((n, 3))
    if n == 0:
        return out
    for proc in noise:
        a = float(np.exp(-1.0 / (rate_hz * proc.correlation_s)))
        b = np.sqrt(1.0 - a * a)
        e = rng.standard_normal((n, 3)) * np.asarray(proc.rms, dtype=float)
        # zi makes the first value e[0] itself: the process starts stationary
        out += lfilter([b], [1.0, -a], e, axis=0, zi=((1.0 - b) * e[0])[None, :])[0]
    return out


def simulate_flight(
    scenario: str | Scenario,
    vehicle: Vehicle | None = None,
    *,
    seed: int = 0,
    duration: float | None = None,
    controller_hz: float = 500.0,
    substeps: int = 2,
    nominal: QuadrotorParams = CF21_NOMINAL,
    nominal_motor: MotorParams = MotorParams(),
    rate_gains: RateGains | None = None,
    controller: str = "firmware-pid",
    firmware_gains: FirmwarePidGains | None = None,
    timing: FlightTiming | None = None,
    initial_rates: tuple[float, float, float] = (0.0, 0.0, 0.0),
) -> FlightResult:
    """Fly a scenario with one of :data:`CONTROLLERS` and record sensors and truth.

    Parameters
    ----------
    scenario
        A :class:`Scenario` or a name of :data:`ident.vehicle.scenarios.SCENARIOS`.
    vehicle
        The true vehicle (default ``crazyflie21(seed)``).
    seed
        Seed of sensor biases and noise (and of the scenario's random phases
        and the default vehicle).
    duration
        Flight time [s] (default: the scenario's).
    controller_hz
        Rate of the controller and of logging [Hz].
    substeps
        RK4 steps per controller period.
    nominal, nominal_motor
        What the controller believes the vehicle and each rotor to be.
    rate_gains
        The rate loop's gains (default :func:`ident.vehicle.control.design_rate`
        on the nominal inertias, which ignores the motor lag; with the brushed
        motors' 80 ms a lag-aware design,
        :func:`ident.vehicle.control.design_rate_lagged`, keeps the loop damped).
        ``controller="paper"`` only.
    controller
        ``"firmware-pid"`` (default): the firmware's cascaded PID
        (:class:`ident.vehicle.firmware_cascade.FirmwarePidController`, its motor
        commands through the firmware's battery compensation and cap,
        :func:`ident.vehicle.firmware_pid.motor_pwm`, at the measured vbat; its rate
        loop runs at 500 Hz, X frames only); ``"paper"``:
        :class:`ident.vehicle.control.NestedController` (torque commands through
        the nominal mixer and rotor map; any ``controller_hz``, either frame).
    firmware_gains
        The cascade's gains (default the CF2 defaults); ``"firmware-pid"`` only.
    timing
        When the controller sees new estimates and set points (default
        :data:`PAPER_TIMING` or :data:`FIRMWARE_TIMING`).
    initial_rates
        Body rates ``(p, q, r)`` at ``t = 0`` [rad/s] (a disturbed start;
        default at rest).

    Returns
    -------
    FlightResult

    Raises
    ------
    IdentError
        If the vehicle crashes (height below -0.5 m) or leaves a 100 m box.
    """
    sc = scenario if isinstance(scenario, Scenario) else make_scenario(scenario, duration, seed=seed)
    if isinstance(scenario, Scenario) and duration is not None:
        sc = replace(sc, duration=float(duration))
    veh = vehicle if vehicle is not None else crazyflie21(seed)
    rng = np.random.default_rng([seed, 11])
    noise = veh.noise
    gyro_bias = np.radians(noise.gyro_bias_std_dps) * rng.standard_normal(3)  # FRD rad/s
    acc_bias = noise.acc_bias_std_g * G0 * rng.standard_normal(3)  # FRD m/s^2

    if controller not in CONTROLLERS:
        raise ValueError(f"unknown controller {controller!r}; known: {', '.join(CONTROLLERS)}")
    if controller == "paper" and firmware_gains is not None or controller != "paper" and rate_gains is not None:
        raise ValueError("rate_gains go with the paper controller, firmware_gains with firmware-pid")
    if controller == "firmware-pid" and veh.params.config != "X":
        raise ValueError(f"the firmware's legacy mixer is the X frame's; a {veh.params.config!r} vehicle flies "
                         "with controller='paper'")
    M_nom = allocation_matrix(replace(nominal, config=veh.params.config))
    plant = _Plant(veh)

    dt = 1.0 / controller_hz
    h = dt / substeps
    n = int(round(sc.duration * controller_hz))
    y = np.zeros(18)
    y[2] = HOVER_HEIGHT
    y[6] = 1.0
    y[17] = veh.initial_soc
    # start in trimmed hover: rotor thrusts that balance weight and torques
    hover = np.linalg.lstsq(plant.M, np.array([veh.params.m * veh.params.g, 0, 0, 0]), rcond=None)[0]
    y[13:17] = np.sqrt(np.maximum(hover, 0.0))
    y[10:13] = initial_rates
    if controller == "paper":
        fly: _PaperFirmware | _PidFirmware = _PaperFirmware(
            design_rate(nominal.J) if rate_gains is None else rate_gains, nominal, nominal_motor, M_nom)
    else:
        fly = _PidFirmware(firmware_gains or FirmwarePidGains(), M_nom, veh, hover, plant.electrics(y)[0])
        if abs(fly.gains.rate.rate_hz - controller_hz) > 1e-9:
            raise ValueError(f"the firmware's rate loop runs at {fly.gains.rate.rate_hz} Hz, not {controller_hz}")
    timing = timing or (PAPER_TIMING if controller == "paper" else FIRMWARE_TIMING)
    decay = float(np.exp(-1.0 / (controller_hz * timing.estimate_correlation_s))) if timing.estimate_correlation_s else 0.0
    gyro_lpf = None if noise.gyro_lpf_hz is None else lpf2p_coefficients(controller_hz, noise.gyro_lpf_hz)
    gyro_delays = Lpf2pDelays(np.zeros(3), np.zeros(3))
    vibration = np.random.default_rng([seed, 17])
    moments = random_moments(veh.disturbances.moment_noise, n, controller_hz, np.random.default_rng([seed, 13]))

    rec = np.empty((n, len(TRUTH_COLUMNS)))
    logged = np.empty((n, 25))
    # commands wait out each motor's dead time (whole controller periods) before the lag acts on them
    dead_ticks = np.array([int(round(m.dead_time * controller_hz)) for m in veh.motors])
    pending = np.zeros((int(dead_ticks.max()) + 1, 4))
    for k in range(n):
        t = k * dt
        plant.random_moment = moments[k]
        vbat_true, current = plant.electrics(y)
        quat = y[6:10]
        R = quaternion_to_rotation(quat)
        euler = quaternion_to_euler(quat)
        vel_ned = R @ y[3:6]
        omega = y[10:13]
        F = plant.thrusts(y)
        wrench = plant.wrench(y)
        # sensors (FRD, SI)
        gyro = omega + gyro_bias + np.radians(noise.gyro_std_dps) * rng.standard_normal(3)
        if any(noise.gyro_vibration_dps):
            gyro = gyro + np.radians(noise.gyro_vibration_dps) * vibration.standard_normal(3)
        if gyro_lpf is not None:
            gyro = lpf2p_apply(gyro_lpf, gyro_delays, gyro)
        f_true = np.array([0.0, 0.0, -wrench[0] / veh.params.m])
        acc = f_true + acc_bias + noise.acc_std_g * G0 * rng.standard_normal(3)
        draws = np.concatenate([np.radians(noise.attitude_std_deg) * rng.standard_normal(3),
                                noise.position_std * rng.standard_normal(3), noise.velocity_std * rng.standard_normal(3)])
        est_err = draws if k == 0 or not timing.estimate_correlation_s else est_err * decay + np.sqrt(1.0 - decay**2) * draws
        if k % timing.estimate_every == 0:
            eul_est = euler + est_err[:3]
            pos_est = np.array([y[0], y[1], y[2]]) + est_err[3:6]
            vel_est = np.array([vel_ned[0], vel_ned[1], -vel_ned[2]]) + est_err[6:]
        vbat_meas = vbat_true + noise.vbat_std * rng.standard_normal()
        rpm_true = np.array([m.rpm(Fi) for m, Fi in zip(veh.motors, F)])
        rpm_meas = np.clip(rpm_true + noise.rpm_std * rng.standard_normal(4), 0, 65535)
        # firmware
        sp = sc.setpoint(t if timing.setpoint_hz is None else np.floor(t * timing.setpoint_hz + 1e-9) / timing.setpoint_hz)
        pwm, cmd_F, cmd_tau, omega_ref = fly.step(sp, gyro, eul_est, pos_est, vel_est, vbat_meas, dt)
        if dead_ticks.any():
            pending = np.roll(pending, 1, axis=0)
            pending[0] = pwm
            plant.pwm = pending[dead_ticks, np.arange(4)]
        else:
            plant.pwm = pwm
        rec[k] = np.concatenate(
            [
                [t], [y[0], y[1], -y[2]], vel_ned, y[3:6], euler, quat, omega, f_true,
                F, rpm_true * _RPM2RADS, pwm, wrench, [vbat_true, current, y[17]], omega_ref,
                [cmd_F], cmd_tau,
            ]
        )
        logged[k] = np.concatenate(
            [
                _RAD2DEG * gyro * [1, -1, -1], acc / G0 * [1, -1, -1],
                _RAD2DEG * eul_est * [1, 1, -1],
                pos_est * [1, -1, 1], vel_est * [1, -1, 1],
                pwm, np.rint(rpm_meas), [vbat_meas], [t],
            ]
        )
        for _ in range(substeps):
            y = _rk4(plant, y, h)
            y[6:10] /= np.linalg.norm(y[6:10])
        if not (y[2] > -0.5 and np.all(np.abs(y[:3]) < 100.0)) or not np.all(np.isfinite(y)):
            raise IdentError(
                f"simulated flight {sc.name!r} (seed {seed}) lost control at t = {t:.3f} s "
                f"(position n={y[0]:.2f} e={y[1]:.2f} h={y[2]:.2f} m)"
            )

    truth = pd.DataFrame(rec, columns=list(TRUTH_COLUMNS))
    offset_us = 5_000_000
    ticks = offset_us + np.rint(logged[:, 24] * 1e6).astype(np.int64)
    names = [v[:-3] for v in LOG_VARIABLES["full"]]
    log = {"timestamp_us": ticks}
    for i, name in enumerate(names):
        log[name] = logged[:, i]
    sensors = {
        **asdict(noise),
        "gyro_bias_dps_flu": (_RAD2DEG * gyro_bias * [1, -1, -1]).tolist(),
        "acc_bias_g_flu": (acc_bias / G0 * [1, -1, -1]).tolist(),
        "gyro_bias_rads_frd": gyro_bias.tolist(),
        "acc_bias_ms2_frd": acc_bias.tolist(),
    }
    return FlightResult(
        scenario=sc, seed=seed, vehicle=veh, truth=truth, log=log, sensors=sensors,
        controller={**fly.document(controller_hz), "timing": asdict(timing)},
        controller_hz=float(controller_hz), physics_hz=float(controller_hz * substeps), log_time_offset_us=offset_us,
    )


#: Columns of the truth table, with unit and meaning.
TRUTH_COLUMNS: dict[str, str] = {
    "t": "s, time since the start of the simulation",
    **{f"pos_{a}": "m, position NED" for a in "ned"},
    **{f"vel_{a}": "m/s, velocity NED" for a in "ned"},
    **{a: "m/s, velocity in the body frame FRD" for a in "uvw"},
    "roll": "rad, ZYX Euler angle", "pitch": "rad, ZYX Euler angle", "yaw": "rad, ZYX Euler angle",
    **{f"quat_{a}": "1, attitude quaternion FRD body -> NED" for a in "wxyz"},
    **{f"gyro_{a}": "rad/s, true body rate (p, q, r) FRD" for a in "xyz"},
    **{f"acc_{a}": "m/s^2, true specific force FRD" for a in "xyz"},
    **{f"thrust_{i}": "N, true thrust of rotor i" for i in range(1, 5)},
    **{f"omega_{i}": "rad/s, true rotor speed" for i in range(1, 5)},
    **{f"pwm_{i}": "count, PWM command issued at this tick (applied after the motor's dead time)" for i in range(1, 5)},
    "F": "N, total thrust (along -z body)",
    "tau_phi": "N m, true roll torque (rotors and outside moments)", "tau_theta": "N m, true pitch torque",
    "tau_psi": "N m, true yaw torque",
    "vbat": "V, true battery terminal voltage",
    "current": "A, battery current",
    "soc": "1, battery state of charge",
    "ref_p": "rad/s, rate-loop reference", "ref_q": "rad/s, rate-loop reference", "ref_r": "rad/s, rate-loop reference",
    "cmd_F": "N, thrust the controller asked for",
    "cmd_tau_phi": "N m, torque the controller asked for",
    "cmd_tau_theta": "N m, torque the controller asked for",
    "cmd_tau_psi": "N m, torque the controller asked for",
}


class _PaperFirmware:
    """The paper's nested controller: torques through the nominal mixer and the nominal rotor map's inverse."""

    def __init__(self, rate: RateGains, nominal: QuadrotorParams, motor: MotorParams, M_nom: np.ndarray) -> None:
        self.rate, self.outer = rate, design_outer(rate.poles)
        self.ctrl = NestedController(rate, self.outer, mass=nominal.m, g=nominal.g)
        self.nominal, self.motor, self.M_inv = nominal, motor, np.linalg.inv(M_nom)

    def step(self, sp: Setpoint, gyro: np.ndarray, eul: np.ndarray, pos: np.ndarray, vel: np.ndarray, vbat: float,
             dt: float) -> tuple[np.ndarray, float, np.ndarray, np.ndarray]:
        """PWM, the thrust and torques asked for, and the rate reference of one tick."""
        cmd_F, cmd_tau = self.ctrl.update(sp, gyro, eul, pos, vel, dt)
        f_cmd = self.M_inv @ np.concatenate([[cmd_F], cmd_tau])
        f_max = float(self.motor.steady_thrust(PWM_MAX, vbat))
        if f_cmd.max() > f_max:
            f_cmd = f_cmd - (f_cmd.max() - f_max)
        f_cmd = np.clip(f_cmd, 0.0, None)
        return np.rint(self.motor.pwm_for_thrust(f_cmd, vbat)), cmd_F, cmd_tau, self.ctrl.last_omega_ref

    def document(self, hz: float) -> dict[str, Any]:
        """The ``controller`` entry of the ground truth."""
        return {
            "name": "paper",
            "law": "ident.vehicle.control.NestedController (rate loop of da Cunha 2015 eqs. 15-16 inside attitude, "
            "vertical-speed, height and position loops)",
            "rate_hz": hz,
            "nominal_params": self.nominal.to_dict(),
            "nominal_motor": self.motor.to_dict(),
            "rate_gains": {
                "K_I": self.rate.K_I.tolist(),
                "K_f": self.rate.K_f.tolist(),
                "poles": [[p.real, p.imag] for p in self.rate.poles],
            },
            "outer_gains": {k: (v.tolist() if isinstance(v, np.ndarray) else v) for k, v in asdict(self.outer).items()},
        }


class _PidFirmware:
    """The firmware's cascaded PID, its motor commands through the battery compensation and the cap."""

    def __init__(self, gains: FirmwarePidGains, M_nom: np.ndarray, vehicle: Vehicle, thrusts: np.ndarray,
                 vbat: float) -> None:
        self.gains, self.motors, self.M_nom = gains, MotorModel(), M_nom
        # the commands whose compensated PWMs make the vehicle's rotors give the trimmed thrusts
        pwm = np.array([m.pwm_for_thrust(f, vbat) for m, f in zip(vehicle.motors, thrusts)])
        trim = self.motors.firmware_map.thrust(pwm, vbat) / self.motors.per_count
        self.ctrl = FirmwarePidController(gains, trim)

    def step(self, sp: Setpoint, gyro: np.ndarray, eul: np.ndarray, pos: np.ndarray, vel: np.ndarray, vbat: float,
             dt: float) -> tuple[np.ndarray, float, np.ndarray, np.ndarray]:
        """PWM, the thrust and torques asked for (the motor commands as thrusts), and ``rateDesired`` (FRD, rad/s)."""
        cmd = self.ctrl.update(sp, gyro, eul, pos, vel)
        pwm, _, _ = motor_pwm(self.motors, cmd.motors[None], np.array([[vbat]]))
        wrench = self.M_nom @ (cmd.motors * self.motors.per_count)
        return pwm[0], float(wrench[0]), wrench[1:], cmd.rate_desired * [1.0, 1.0, -1.0] / _RAD2DEG

    def document(self, hz: float) -> dict[str, Any]:
        """The ``controller`` entry of the ground truth."""
        return {
            "name": "firmware-pid",
            "law": "Crazyflie firmware controller_pid: position/velocity PIDs (100 Hz) -> attitude PIDs -> rate PIDs "
            "(500 Hz), legacy mixer, battery compensation, powerDistributionCap (ident.vehicle.firmware_cascade)",
            "rate_hz": hz,
            "gains": self.gains.to_dict(),
            "motor_model": self.motors.to_dict(),
        }


# --------------------------------------------------------------------------- writing


def truth_paths(log_path: str | Path) -> tuple[Path, Path]:
    """Paths of the ground-truth JSON and Parquet beside a log (``NAME.truth.json/.parquet``)."""
    p = Path(log_path)
    stem = p.name[: -len(p.suffix)] if p.suffix else p.name
    return p.with_name(stem + ".truth.json"), p.with_name(stem + ".truth.parquet")


def truth_document(result: FlightResult, log_path: str | Path, log_format: str, log_rate_hz: float) -> dict[str, Any]:
    """The ground-truth JSON document of a flight (see the module docstring)."""
    veh = result.vehicle
    M = veh.allocation()
    _, table = truth_paths(log_path)
    return {
        "format": "quadid-sim-truth",
        "version": 1,
        "scenario": result.scenario.name,
        "description": result.scenario.description,
        "seed": result.seed,
        "duration_s": result.scenario.duration,
        "controller_hz": result.controller_hz,
        "physics_hz": result.physics_hz,
        "log_file": Path(log_path).name,
        "log_format": log_format,
        "log_rate_hz": log_rate_hz,
        "log_time_offset_us": result.log_time_offset_us,
        "truth_table": table.name,
        "frames": {
            "truth": "SI, body FRD, inertial NED (h = -pos_d)",
            "log": "firmware: body FLU, world x north / y west / z up; gyro deg/s, acc g, angles deg "
            "(pitch nose-up positive, yaw counter-clockwise), vbat V, motor PWM counts, rpm rev/min",
        },
        "vehicle": veh.to_dict(),
        "mixer": {
            "config": veh.params.config,
            "rotor_positions_frd": rotor_positions(veh.params).tolist(),
            "yaw_signs_frd": YAW_SIGNS.tolist(),
            "allocation_matrix": M.tolist(),
            "allocation": "(F, tau_phi, tau_theta, tau_psi) = allocation_matrix @ (F_1, F_2, F_3, F_4)",
            "firmware_mixer": FIRMWARE_MIXERS[veh.params.config],
        },
        "rotor_model": "F_ss = thrust_scale * max(0, c0 + c1 v + c2 v^2 + c3 v^3), v = vbat * pwm_i / 65535, from the "
        "command of dead_time earlier; the speed lags: s_i' = (sqrt(F_ss) - s_i) / time_constant, F_i = s_i^2; "
        "tau_i = torque_coeff * F_i; rpm_i = sqrt(F_i / rpm_coeff); in ground effect the body feels F_i times the "
        "Cheeseman-Bennett factor",
        "battery_model": "vbat = OCV(soc) - R I; I = idle_current + current_coeff * sum F_i^1.5; "
        "soc' = -I / (3600 capacity_ah)",
        "sensors": dict(result.sensors),
        "controller": dict(result.controller),
        "columns": TRUTH_COLUMNS,
    }


def write_flight(
    result: FlightResult,
    path: str | Path,
    fmt: str = "usd",
    *,
    variables: str = "full",
    csv_rate_hz: float = 100.0,
    truth_every: int = 1,
    truth_float32: bool = False,
) -> list[Path]:
    """Write a flight as a real log with its ground truth beside.

    Parameters
    ----------
    result
        The flight.
    path
        The log file to write.
    fmt
        ``"usd"`` (uSD-card binary, version 2, one ``fixedFrequency`` event at
        the controller rate) or ``"csv"`` (cfclient CSV, decimated to
        ``csv_rate_hz`` as the radio link logs).
    variables
        A key of :data:`LOG_VARIABLES`.
    csv_rate_hz
        Row rate of the CSV [Hz] (a divisor of the controller rate).
    truth_every
        Keep every n-th row of the truth table (1: all).
    truth_float32
        Store the truth table's columns (except ``t``) as float32, to make
        small sample files.

    Returns
    -------
    list of Path
        The log, the truth JSON and the truth Parquet.
    """
    from ident.logs.writers.cfclient_csv import write_cfclient_csv
    from ident.logs.writers.usd import UsdEvent, write_usd

    if variables not in LOG_VARIABLES:
        raise ValueError(f"unknown variable set {variables!r}; known: {', '.join(LOG_VARIABLES)}")
    decls = LOG_VARIABLES[variables]
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    ticks = np.asarray(result.log["timestamp_us"])
    if fmt == "usd":
        values = np.column_stack([result.log[d[:-3]] for d in decls])
        write_usd(out, [UsdEvent("fixedFrequency", 0xFFFF, tuple(decls), ticks, values)], version=2)
        rate = result.controller_hz
    elif fmt == "csv":
        step = int(round(result.controller_hz / csv_rate_hz))
        if step < 1 or abs(result.controller_hz / step - csv_rate_hz) > 1e-9:
            raise ValueError(f"csv_rate_hz {csv_rate_hz} must divide the controller rate {result.controller_hz}")
        cols = {}
        for d in decls:
            arr = np.asarray(result.log[d[:-3]])[::step]
            cols[d[:-3]] = arr.astype(np.int64) if d[-2] in "BbHhIi" else arr.astype(np.float32).astype(np.float64)
        write_cfclient_csv(out, ticks[::step] // 1000, cols)
        rate = result.controller_hz / step
    else:
        raise ValueError(f"unknown log format {fmt!r}; use 'usd' or 'csv'")
    json_path, table_path = truth_paths(out)
    doc = truth_document(result, out, fmt, rate)
    doc["truth_every"] = truth_every
    doc["truth_dtype"] = "float32" if truth_float32 else "float64"
    json_path.write_text(json.dumps(doc, indent=1, allow_nan=False) + "\n")
    table = result.truth.iloc[::truth_every].reset_index(drop=True)
    if truth_float32:
        table = table.astype({c: np.float32 for c in table.columns if c != "t"})
    table.to_parquet(table_path, compression="zstd", index=False)
    return [out, json_path, table_path]


def load_truth(log_path: str | Path) -> tuple[dict[str, Any], pd.DataFrame]:
    """Read the ground truth written beside a log by :func:`write_flight`."""
    json_path, table_path = truth_paths(log_path)
    return read_json(json_path), pd.read_parquet(table_path)


# --------------------------------------------------------------------------- thrust stand


def simulate_thrust_stand(
    motors: Sequence[MotorParams] | None = None,
    battery: BatteryParams = BatteryParams(),
    *,
    seed: int = 0,
    pwm_levels: Sequence[int] | None = None,
    initial_socs: Sequence[float] = (0.95, 0.6, 0.3),
    hold_s: float = 1.0,
    sample_hz: float = 20.0,
    dt: float = 1e-3,
    weight_std_g: float = 0.05,
    rpm_std: float = 50.0,
    vbat_std: float = 0.003,
) -> pd.DataFrame:
    """Simulate a thrust-stand sweep of four motors fed the same PWM, like the Bitcraze stand.

    For each initial state of charge (a fresh battery each time) the PWM steps
    up through ``pwm_levels`` and back down, holding each level ``hold_s``;
    the motors follow with their first-order lags, the battery sags with the
    current and drains. Rows are sampled every ``1/sample_hz`` s, transients
    included.

    Parameters
    ----------
    motors
        The four rotors (default ``varied_motors`` of ``seed``, as
        :func:`crazyflie21` draws them).
    battery
        Battery model.
    seed
        Seed of the default motors and of the measurement noise.
    pwm_levels
        Ascending PWM levels (default 0, 2500, ..., 65000).
    initial_socs
        One sweep per initial state of charge.
    hold_s, sample_hz, dt
        Hold time per level [s], sampling rate [Hz], integration step [s].
    weight_std_g, rpm_std, vbat_std
        Measurement noise of the load cell [g], rpm [rev/min] and vbat [V].

    Returns
    -------
    pandas.DataFrame
        Columns ``weight[g]`` (total of the 4 motors), ``pwm``, ``vbat[V]``,
        ``rpm1``..``rpm4``, ``i[A]``, ``time[s]``, ``sweep``.
    """
    mot = tuple(motors) if motors is not None else varied_motors(np.random.default_rng([seed, 7]))
    if len(mot) != 4:
        raise ValueError(f"a thrust stand sweep needs 4 motors, got {len(mot)}")
    rng = np.random.default_rng([seed, 13])
    levels = list(range(0, 65001, 2500)) if pwm_levels is None else [int(p) for p in pwm_levels]
    profile = levels + levels[-2::-1]
    steps_per_level = int(round(hold_s / dt))
    sample_every = max(int(round(1.0 / (sample_hz * dt))), 1)
    lag = np.array([m.time_constant for m in mot])
    rows = []
    t = 0.0
    for sweep, soc0 in enumerate(initial_socs):
        soc, F = float(soc0), np.zeros(4)
        for pwm in profile:
            for j in range(steps_per_level):
                current = float(battery.current(F))
                vbat = float(battery.voltage(soc, current))
                F_ss = np.array([m.steady_thrust(pwm, vbat) for m in mot]).reshape(4)
                F = (np.sqrt(F_ss) + (np.sqrt(F) - np.sqrt(F_ss)) * np.exp(-dt / lag)) ** 2  # the speed lags
                soc += dt * float(battery.soc_rate(current))
                t += dt
                if j % sample_every == sample_every - 1:
                    rpm = np.array([m.rpm(Fi) for m, Fi in zip(mot, F)]).reshape(4)
                    rows.append(
                        [
                            F.sum() / G0 * 1000.0 + weight_std_g * rng.standard_normal(),
                            pwm,
                            vbat + vbat_std * rng.standard_normal(),
                            *np.rint(np.clip(rpm + rpm_std * rng.standard_normal(4), 0, None) * (rpm > 500.0)),
                            current,
                            t,
                            sweep,
                        ]
                    )
    df = pd.DataFrame(rows, columns=["weight[g]", "pwm", "vbat[V]", "rpm1", "rpm2", "rpm3", "rpm4", "i[A]", "time[s]", "sweep"])
    return df.astype({"pwm": int, "rpm1": int, "rpm2": int, "rpm3": int, "rpm4": int, "sweep": int})
