"""The Crazyflie firmware's cascaded PID controller (``controller_pid``), as the flight simulator flies it.

What runs on the vehicle (bitcraze/crazyflie-firmware; the stored versions
cited by commit):

* ``src/modules/src/controller/controller_pid.c`` @ 9956e68e, ``controllerPid``:
  at ``POSITION_RATE`` (100 Hz; ``stabilizer_types.h``, ``RATE_DO_EXECUTE``
  on the 1 kHz main loop) ``positionController`` sets ``actuatorThrust`` and the
  roll and pitch of ``attitudeDesired``; at ``ATTITUDE_RATE`` (500 Hz) the yaw of
  ``attitudeDesired`` is the set point's (``modeAbs``; ``modeVelocity``
  integrates the yaw rate set point), roll and pitch are the set point's when
  ``mode.x``/``mode.y`` are disabled, ``attitudeControllerCorrectAttitudePID``
  gives ``rateDesired`` (overwritten by the set point's rates in
  ``modeVelocity``), then the rate PIDs (:mod:`ident.vehicle.firmware_pid`,
  the one implementation of them) on ``(gyro.x, -gyro.y, gyro.z)``, and
  ``control->thrust = actuatorThrust``.
* ``src/modules/src/controller/attitude_pid_controller.c`` @ 47f59998: the
  attitude PIDs on the estimated Euler angles [deg] (roll, the legacy
  nose-up pitch, counter-clockwise yaw) at ``updateDt = 1/ATTITUDE_RATE``,
  the yaw error wrapped into +-180 deg (``isYawAngle``; the older
  ``src/modules/src/attitude_pid_controller.c`` @ 05c103f4 wraps it with
  ``pidSetError``); no attitude filter (``ATTITUDE_LPF_ENABLE false``).
* ``src/modules/src/controller/position_controller_pid.c`` @ 2e721790: the
  position set point and state turned into the body-yaw frame; per axis
  ``runPid`` (output limits ``xVelMax * velMaxOverhead`` = 1.1 m/s, z
  ``max(zVelMax, 0.5) * 1.1``) whose output *replaces* the velocity set point
  (no velocity feed-forward while a position is held); ``velocityController``:
  ``pitch = -PID(vx)``, ``roll = -PID(vy)`` (output limits ``20 * 1.10``
  deg, then constrained to +-20 deg), ``thrust = 1000 PID(vz) + thrustBase``
  (output limit ``UINT16_MAX / 2 / 1000``), at least ``thrustMin``, at most
  65535. The integration limits are ``DEFAULT_PID_INTEGRATION_LIMIT`` (5000).
  The position and velocity PIDs have their 20 Hz filters on
  (``PID_*_FILT_ENABLE``, ``platform_defaults.h`` @ b3254c53): the current
  pid.c filters only their D terms, which are 0 (kd = 0); the older one's
  filter of the whole output (a 20 Hz low-pass at 100 Hz, about 8 ms of lag)
  is not modelled.
* ``src/platform/interface/platform_defaults_cf2.h`` @ 0555cb12: attitude
  roll and pitch kp 6, ki 3, kd 0, integration limit 20; yaw kp 6, ki 1,
  kd 0.35, limit 360; velocity x, y kp 25, ki 1; z kp 25, ki 15;
  ``PID_VEL_ROLL_MAX``/``PITCH_MAX`` 20 deg; ``PID_VEL_THRUST_BASE`` 36000,
  ``PID_VEL_THRUST_MIN`` 20000; position x, y kp 2, ki 0; z kp 2, ki 0.5;
  ``PID_POS_VEL_*_MAX`` 1 m/s.
* ``pidUpdate`` differentiates on the measurement in the current
  ``src/utils/src/pid.c`` @ 653b93f4 and on the error in the older
  ``src/modules/src/pid.c`` @ f29fa905 (which also low-passes the whole output
  of a filtered PID). The jana flights show the older one: on jana05 (yawing
  at about 135 deg/s) every 10 ms, when the commander's yaw set point steps by
  about 1.35 deg, the yaw differential of the PWM jumps by about 18000 counts,
  which is ``kd 0.35 * 1.35 deg * 500 Hz`` = 236 deg/s of yaw rate demand
  times the rate loop's 78 counts per deg/s (measured on jana11, where the
  high-passed yaw differential of the PWM follows the yaw PID's D term with
  correlation -0.99: ``control->yaw = -yawOutput``).
  :data:`DEFAULT_DERIVATIVE` is therefore ``"error"``.

Simplifications (stated): one controller call per 500 Hz tick, the position
stage on every fifth (the firmware's 1 kHz main loop calls it at ticks
divisible by 10, i.e. every fifth rate tick too); float64 where the
firmware computes in float32; the simulator's rate excitation
(:attr:`ident.vehicle.control.Setpoint.rates` in the position and attitude
modes) is added to ``rateDesired`` after the attitude PIDs, a test-signal
injection the stock firmware does not have; a flight starts trimmed, as after
a take-off: the vertical-speed and rate integrals at the trimmed hover's
commands (see :class:`FirmwarePidController`), the others 0, each
``prevMeasured``/``prevError`` at the first measurement.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ident.vehicle.control import Setpoint
from ident.vehicle.firmware_pid import (
    DEG,
    DERIVATIVES,
    MIXER,
    UINT16_MAX,
    FirmwareRateGains,
    PidState,
    PidTerms,
    mix,
    pid_update,
    rate_pid_update,
    wrap180,
)

#: Body FRD -> FLU components (the firmware's body frame).
_FLU = np.array([1.0, -1.0, -1.0])
#: ``POSITION_RATE`` [Hz].
POSITION_HZ = 100.0
#: How the PIDs differentiate by default (see the module docstring).
DEFAULT_DERIVATIVE = "error"
#: ``DEFAULT_PID_INTEGRATION_LIMIT`` (``pid.h``).
DEFAULT_INTEGRATION_LIMIT = 5000.0


@dataclass(frozen=True)
class PidAxes:
    """Gains of three firmware PIDs side by side (one per axis), in the firmware's units.

    Attributes
    ----------
    kp, ki, kd, kff
        Per axis.
    i_limit
        Integration limits (0: none).
    output_limit
        Output limits (0: none).
    """

    kp: tuple[float, float, float]
    ki: tuple[float, float, float]
    kd: tuple[float, float, float] = (0.0, 0.0, 0.0)
    kff: tuple[float, float, float] = (0.0, 0.0, 0.0)
    i_limit: tuple[float, float, float] = (DEFAULT_INTEGRATION_LIMIT,) * 3
    output_limit: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def terms(self, rate_hz: float) -> PidTerms:
        """The gains as :class:`ident.vehicle.firmware_pid.PidTerms` at ``rate_hz`` (no filter)."""
        arr = lambda v: np.asarray(v, dtype=float)  # noqa: E731
        return PidTerms(arr(self.kp), arr(self.ki), arr(self.kd), arr(self.kff), arr(self.i_limit),
                        arr(self.output_limit), 1.0 / rate_hz)


#: ``pidRoll``, ``pidPitch``, ``pidYaw`` (``platform_defaults_cf2.h``).
ATTITUDE_DEFAULTS = PidAxes(kp=(6.0, 6.0, 6.0), ki=(3.0, 3.0, 1.0), kd=(0.0, 0.0, 0.35),
                            i_limit=(20.0, 20.0, 360.0))
#: ``pidX``, ``pidY``, ``pidZ``: output limits ``xVelMax * 1.1``, ``max(zVelMax, 0.5) * 1.1`` [m/s].
POSITION_DEFAULTS = PidAxes(kp=(2.0, 2.0, 2.0), ki=(0.0, 0.0, 0.5), output_limit=(1.1, 1.1, 1.1))
#: ``pidVX``, ``pidVY``, ``pidVZ``: output limits ``20 * 1.10`` deg and ``UINT16_MAX / 2 / 1000``.
VELOCITY_DEFAULTS = PidAxes(kp=(25.0, 25.0, 25.0), ki=(1.0, 1.0, 15.0), output_limit=(22.0, 22.0, UINT16_MAX / 2000.0))


@dataclass(frozen=True)
class FirmwarePidGains:
    """Gains of the whole ``controller_pid`` cascade (defaults: ``platform_defaults_cf2.h``).

    Attributes
    ----------
    rate
        The rate PIDs (:class:`ident.vehicle.firmware_pid.FirmwareRateGains`).
    attitude, position, velocity
        The attitude (roll, pitch, yaw), position (x, y, z) and velocity PIDs.
    tilt_limit
        ``PID_VEL_ROLL_MAX``/``PID_VEL_PITCH_MAX`` [deg].
    thrust_base, thrust_min, thrust_scale
        ``thrustBase``, ``thrustMin`` [counts] and ``thrustScale``.
    position_hz
        ``POSITION_RATE`` [Hz].
    derivative
        How the PIDs differentiate (:data:`ident.vehicle.firmware_pid.DERIVATIVES`).
    """

    rate: FirmwareRateGains = field(default_factory=FirmwareRateGains)
    attitude: PidAxes = ATTITUDE_DEFAULTS
    position: PidAxes = POSITION_DEFAULTS
    velocity: PidAxes = VELOCITY_DEFAULTS
    tilt_limit: float = 20.0
    thrust_base: float = 36000.0
    thrust_min: float = 20000.0
    thrust_scale: float = 1000.0
    position_hz: float = POSITION_HZ
    derivative: str = DEFAULT_DERIVATIVE

    def __post_init__(self) -> None:
        if self.derivative not in DERIVATIVES:
            raise ValueError(f"derivative must be one of {DERIVATIVES}, got {self.derivative!r}")
        ratio = self.rate.rate_hz / self.position_hz
        if abs(ratio - round(ratio)) > 1e-9 or round(ratio) < 1:
            raise ValueError(f"the position rate {self.position_hz} Hz must divide the rate loop's {self.rate.rate_hz}")

    def to_dict(self) -> dict:
        """Plain-JSON representation."""
        axes = lambda a: {k: (list(v) if isinstance(v, tuple) else v) for k, v in a.__dict__.items()}  # noqa: E731
        return {"rate": self.rate.to_dict(), "attitude": axes(self.attitude), "position": axes(self.position),
                "velocity": axes(self.velocity), "tilt_limit_deg": self.tilt_limit, "thrust_base": self.thrust_base,
                "thrust_min": self.thrust_min, "thrust_scale": self.thrust_scale, "position_hz": self.position_hz,
                "derivative": self.derivative}


@dataclass(frozen=True)
class FirmwareCommand:
    """What one tick of :class:`FirmwarePidController` produced.

    Attributes
    ----------
    motors
        The four int32 motor commands of ``powerDistributionLegacy`` (before the battery compensation).
    thrust
        ``control->thrust`` [counts per motor].
    rate_desired
        ``rateDesired`` (roll, pitch, yaw) [deg/s], firmware axes.
    outputs
        The rate PIDs' int16 outputs (roll, pitch, yaw).
    """

    motors: np.ndarray
    thrust: float
    rate_desired: np.ndarray
    outputs: np.ndarray


class FirmwarePidController:
    """``controllerPid`` for one vehicle, called once per rate-loop tick (see the module docstring).

    :meth:`update` takes what :meth:`ident.vehicle.control.NestedController.update`
    takes (body FRD rates, ZYX Euler angles, ``(p_n, p_e, h)``, ``(v_n, v_e, h')``,
    SI) and hands the firmware its units and frames: gyro (FLU) [deg/s],
    attitude (roll, legacy nose-up pitch, counter-clockwise yaw) [deg], world
    x north / y west / z up position [m] and velocity [m/s].

    Parameters
    ----------
    gains
        The cascade's gains.
    trim
        The four motor commands [counts] of the trimmed hover the integrators
        are warm-started at: the collective in the vertical-speed PID's
        integral, the differential ones in the rate PIDs' (within their limits).
    """

    def __init__(self, gains: FirmwarePidGains, trim: np.ndarray) -> None:
        self.gains = gains
        self.rate_hz = gains.rate.rate_hz
        self._every = int(round(self.rate_hz / gains.position_hz))
        self._att_terms = gains.attitude.terms(self.rate_hz)
        self._pos_terms = gains.position.terms(gains.position_hz)
        self._vel_terms = gains.velocity.terms(gains.position_hz)
        self.rate_state = PidState.zeros(1, 3)
        self.attitude_state = PidState.zeros(1, 3)
        self.position_state = PidState.zeros(1, 3)
        self.velocity_state = PidState.zeros(1, 3)
        # trim = thrust + MIXER (roll/2, pitch/2, -yawOutput): solve for the collective and the rate outputs
        thrust, r, p, yaw = np.linalg.solve(np.column_stack([np.ones(4), MIXER]), np.asarray(trim, dtype=float))
        ki, lim = gains.rate.array("ki"), gains.rate.array("i_limit")
        outputs = np.array([2.0 * r, 2.0 * p, -yaw])
        integ = np.divide(outputs, ki, out=np.zeros(3), where=ki > 0)
        self.rate_state.integ[0] = np.where(lim > 0, np.clip(integ, -lim, lim), integ)
        self.velocity_state.integ[0, 2] = (thrust - gains.thrust_base) / gains.thrust_scale / gains.velocity.ki[2]
        hover_thrust = float(thrust)
        self._wrap = np.array([[False, False, True]])
        self._tick = 0
        self._started = False
        self.attitude_desired = np.zeros(3)
        self.thrust = hover_thrust

    @staticmethod
    def _warm(state: PidState, measured: np.ndarray, desired: np.ndarray, wrap: np.ndarray | None = None) -> None:
        """Start ``state`` as if it had seen ``measured`` before (no derivative kick on the first tick)."""
        state.prev_measured = measured
        state.prev_error = wrap180(desired - measured, wrap)

    def _position(self, sp: Setpoint, yaw_deg: float, position: np.ndarray, velocity: np.ndarray) -> None:
        """``positionController`` + ``velocityController`` (100 Hz)."""
        g = self.gains
        c, s = np.cos(np.radians(yaw_deg)), np.sin(np.radians(yaw_deg))
        body = lambda v: np.array([v[0] * c + v[1] * s, -v[0] * s + v[1] * c, v[2]])  # noqa: E731
        target = np.array([sp.position[0], -sp.position[1], sp.position[2]])
        pos_b, tgt_b, vel_b = body(position), body(target), body(velocity)
        if not self._started:
            self._warm(self.position_state, pos_b[None], tgt_b[None])
        vel_sp, _ = pid_update(self._pos_terms, self.position_state, pos_b[None], tgt_b[None],
                               derivative=g.derivative)
        if not self._started:
            self._warm(self.velocity_state, vel_b[None], vel_sp)
        out, _ = pid_update(self._vel_terms, self.velocity_state, vel_b[None], vel_sp, derivative=g.derivative)
        pitch, roll, thrust_raw = -out[0, 0], -out[0, 1], out[0, 2]
        if sp.mode == "position":
            self.attitude_desired[0] = np.clip(roll, -g.tilt_limit, g.tilt_limit)
            self.attitude_desired[1] = np.clip(pitch, -g.tilt_limit, g.tilt_limit)
        self.thrust = float(np.clip(max(thrust_raw * g.thrust_scale + g.thrust_base, g.thrust_min), 0.0, UINT16_MAX))

    def rate_stage(self, gyro: np.ndarray, rate_desired: np.ndarray, thrust: float) -> tuple[np.ndarray, np.ndarray]:
        """The rate PIDs and the mixer: the motor commands and the int16 outputs of one tick.

        ``gyro`` are the body FRD rates [rad/s], ``rate_desired`` is
        ``rateDesired`` (firmware axes, deg/s), ``thrust`` the collective [counts].
        """
        g = self.gains
        gyro_flu = DEG * np.asarray(gyro, dtype=float) * _FLU
        measured = np.array([[gyro_flu[0], -gyro_flu[1], gyro_flu[2]]])
        if not self._started:
            self._warm(self.rate_state, measured, np.asarray(rate_desired, dtype=float)[None])
            self._started = True
        outputs, _, _ = rate_pid_update(g.rate, self.rate_state, measured, np.asarray(rate_desired, dtype=float)[None],
                                        derivative=g.derivative)
        return mix(outputs, np.array([thrust]))[0], outputs[0]

    def update(self, sp: Setpoint, gyro: np.ndarray, euler: np.ndarray, position: np.ndarray,
               velocity: np.ndarray) -> FirmwareCommand:
        """One tick of ``controllerPid`` for the set point ``sp`` (all in FRD/NED, SI; see the class docstring)."""
        g = self.gains
        att = DEG * np.asarray(euler, dtype=float) * [1.0, 1.0, -1.0]
        pos = np.asarray(position, dtype=float) * [1.0, -1.0, 1.0]
        vel = np.asarray(velocity, dtype=float) * [1.0, -1.0, 1.0]
        if sp.mode not in ("position", "attitude", "rate"):
            raise ValueError(f"unknown setpoint mode {sp.mode!r}")
        # set point in the firmware's frames: yaw counter-clockwise, rates (p, q, -r)
        ff = np.array([sp.rates[0], sp.rates[1], -sp.rates[2]]) * DEG
        if sp.mode == "rate":
            self.attitude_desired[2] = self.attitude_desired[2] + ff[2] / self.rate_hz
        else:
            self.attitude_desired[2] = -np.degrees(sp.angles[2])
        self.attitude_desired[2] = (self.attitude_desired[2] + 180.0) % 360.0 - 180.0
        if self._tick % self._every == 0:
            self._position(sp, float(att[2]), pos, vel)
        if sp.mode == "attitude":
            self.attitude_desired[:2] = np.degrees(sp.angles[:2])
        if not self._started:
            self._warm(self.attitude_state, att[None], self.attitude_desired[None], self._wrap)
        rate_des, _ = pid_update(self._att_terms, self.attitude_state, att[None], self.attitude_desired[None],
                                 derivative=g.derivative, wrap=self._wrap)
        rate_des = rate_des[0]
        if sp.mode == "rate":
            rate_des[:2] = ff[:2]
        else:
            rate_des = rate_des + ff
        motors, outputs = self.rate_stage(gyro, rate_des, self.thrust)
        self._tick += 1
        return FirmwareCommand(motors=motors, thrust=self.thrust, rate_desired=rate_des, outputs=outputs)
