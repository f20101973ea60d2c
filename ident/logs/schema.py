"""Canonical signal names, SI units and frames, and the maps from file variables.

Canonical frames are the reference paper's: body axes FRD (x forward, y right,
z down) and the inertial frame NED. The Crazyflie firmware logs in its own body
frame FLU (x forward, y left, z up) and an ENU-like world frame (z up), in
firmware units (deg/s, g, deg, mV). Going from FLU to FRD is the rotation by
180 degrees about x, so x components keep their sign and y, z components flip.

Canonical signals
-----------------
==========================  ======  ================================================
name                        unit    meaning
==========================  ======  ================================================
gyro_x, gyro_y, gyro_z      rad/s   body rates p, q, r (FRD)
acc_x, acc_y, acc_z         m/s^2   specific force, body FRD (at rest acc_z = -g0)
roll, pitch, yaw            rad     ZYX Euler angles of FRD body w.r.t. NED
quat_w, quat_x, quat_y,     1       attitude quaternion, FRD body to NED
quat_z
pos_n, pos_e, pos_d         m       position, NED
vel_n, vel_e, vel_d         m/s     velocity, NED
pwm_1 .. pwm_4              count   motor PWM commands, 0..65535, kept as counts
omega_1 .. omega_4          rad/s   rotor speeds
vbat                        V       battery voltage (sagging under load)
==========================  ======  ================================================

The Crazyflie firmware logs pitch with the legacy inverted sign (nose-up
positive), which is already the FRD convention, so only yaw flips. Variables
without a canonical meaning keep their file name as their canonical name, with
unit ``""`` (unknown) and no conversion.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

#: Standard gravity [m/s^2], used to convert accelerations logged in g.
G0 = 9.80665
_DEG = math.pi / 180.0
_RPM = 2.0 * math.pi / 60.0

#: Unit of every canonical signal.
CANONICAL_UNITS: dict[str, str] = {
    **{f"gyro_{a}": "rad/s" for a in "xyz"},
    **{f"acc_{a}": "m/s^2" for a in "xyz"},
    **{name: "rad" for name in ("roll", "pitch", "yaw")},
    **{f"quat_{a}": "1" for a in "wxyz"},
    **{f"pos_{a}": "m" for a in "ned"},
    **{f"vel_{a}": "m/s" for a in "ned"},
    **{f"pwm_{i}": "count" for i in range(1, 5)},
    **{f"omega_{i}": "rad/s" for i in range(1, 5)},
    "vbat": "V",
}


@dataclass(frozen=True)
class SignalSpec:
    """How one file variable becomes a canonical signal: ``si = scale * raw``.

    Attributes
    ----------
    name
        Canonical name (a key of :data:`CANONICAL_UNITS`).
    scale
        Factor from the file's unit and frame to SI in the canonical frame
        (a sign flip for FLU -> FRD components).
    """

    name: str
    scale: float = 1.0

    @property
    def unit(self) -> str:
        """The canonical SI unit."""
        return CANONICAL_UNITS[self.name]


def _crazyflie_map() -> dict[str, SignalSpec]:
    flu = {"x": 1.0, "y": -1.0, "z": -1.0}
    table: dict[str, SignalSpec] = {}
    for axis, sign in flu.items():
        table[f"gyro.{axis}"] = SignalSpec(f"gyro_{axis}", sign * _DEG)
        table[f"acc.{axis}"] = SignalSpec(f"acc_{axis}", sign * G0)
    ned = {"x": ("n", 1.0), "y": ("e", -1.0), "z": ("d", -1.0)}
    for axis, (ned_axis, sign) in ned.items():
        for group in ("stateEstimate", "kalman", "locSrv"):
            table[f"{group}.{axis}"] = SignalSpec(f"pos_{ned_axis}", sign)
        table[f"stateEstimate.v{axis}"] = SignalSpec(f"vel_{ned_axis}", sign)
    for group in ("stabilizer", "stateEstimate"):
        table[f"{group}.roll"] = SignalSpec("roll", _DEG)
        table[f"{group}.pitch"] = SignalSpec("pitch", _DEG)
        table[f"{group}.yaw"] = SignalSpec("yaw", -_DEG)
    quat = {"qw": ("w", 1.0), "qx": ("x", 1.0), "qy": ("y", -1.0), "qz": ("z", -1.0)}
    for group in ("stateEstimate", "locSrv"):
        for var, (axis, sign) in quat.items():
            table[f"{group}.{var}"] = SignalSpec(f"quat_{axis}", sign)
    for i in range(1, 5):
        table[f"motor.m{i}"] = SignalSpec(f"pwm_{i}")
        table[f"pwm.m{i}_pwm"] = SignalSpec(f"pwm_{i}")
        table[f"rpm.m{i}"] = SignalSpec(f"omega_{i}", _RPM)
    table["pm.vbat"] = SignalSpec("vbat")
    table["pm.vbatMV"] = SignalSpec("vbat", 1e-3)
    return table


#: Crazyflie firmware log variables (uSD and cfclient logs) -> canonical signals.
CRAZYFLIE_SIGNALS: Mapping[str, SignalSpec] = _crazyflie_map()


def _nanobench_map() -> dict[str, SignalSpec]:
    flu = {"x": 1.0, "y": -1.0, "z": -1.0}
    table: dict[str, SignalSpec] = {}
    for axis, sign in flu.items():
        table[f"imu_gyro_{axis}"] = SignalSpec(f"gyro_{axis}", sign)
        table[f"imu_acc_{axis}"] = SignalSpec(f"acc_{axis}", sign * G0)
    for i in range(1, 5):
        table[f"motor_motor_m{i}"] = SignalSpec(f"pwm_{i}")
    table["pwr_pm_vbat"] = SignalSpec("vbat")
    return table


#: The NanoBench tabular layout (Crazyflie 2.1 flights at 100 Hz; gyro in rad/s
#: and acc in g, both in the firmware's FLU body frame).
NANOBENCH_SIGNALS: Mapping[str, SignalSpec] = _nanobench_map()

#: Pole pairs the nano-drone benchmark assumes when it turns eRPM into rotor speed
#: (``omega = erpm * 2 pi / (60 * 6)``, idsia-robotics/nanodrone-sysid-benchmark
#: ``dataset/dataset.py``); kept so that its published thrust constant applies.
NANODRONE_POLE_PAIRS = 6


def _nanodrone_map() -> dict[str, SignalSpec]:
    flu = {"x": 1.0, "y": -1.0, "z": -1.0}
    table: dict[str, SignalSpec] = {}
    for axis, sign in flu.items():
        table[f"w{axis}"] = SignalSpec(f"gyro_{axis}", sign)
    ned = {"x": ("n", 1.0), "y": ("e", -1.0), "z": ("d", -1.0)}
    for axis, (ned_axis, sign) in ned.items():
        table[axis] = SignalSpec(f"pos_{ned_axis}", sign)
        table[f"v{axis}"] = SignalSpec(f"vel_{ned_axis}", sign)
    for axis, sign in {"w": 1.0, "x": 1.0, "y": -1.0, "z": -1.0}.items():
        table[f"q{axis}"] = SignalSpec(f"quat_{axis}", sign)
    for i in range(1, 5):
        table[f"m{i}_erpm"] = SignalSpec(f"omega_{i}", _RPM / NANODRONE_POLE_PAIRS)
        # the motor command as a fraction of full scale, kept in PWM counts as every log's
        table[f"m{i}_thrust"] = SignalSpec(f"pwm_{i}", 65535.0)
    table["Vbat"] = SignalSpec("vbat")
    return table


#: The nano-drone system-identification benchmark's processed Parquet layout (Crazyflie 2.1
#: Brushless at 100 Hz: body rates ``wx, wy, wz`` in rad/s and pose in the FLU body / z-up
#: world frames, quaternion ``qx..qw``, rotor speeds as eRPM ``m1_erpm..m4_erpm``, motor commands
#: ``m1_thrust..m4_thrust`` (0-1 of full scale) as PWM counts).
NANODRONE_SIGNALS: Mapping[str, SignalSpec] = _nanodrone_map()


def parse_mapping_entry(entry: str) -> tuple[str, SignalSpec]:
    """Parse a user mapping entry ``canonical=column[*scale]``.

    Parameters
    ----------
    entry
        E.g. ``"gyro_x=gx"`` or ``"gyro_x=gx*0.0174533"`` (scale from the
        column's unit and frame to the canonical SI one).

    Returns
    -------
    (column, SignalSpec)
    """
    if "=" not in entry:
        raise ValueError(f"mapping entry {entry!r} is not of the form canonical=column[*scale]")
    canonical, _, column = (s.strip() for s in entry.partition("="))
    scale = 1.0
    if "*" in column:
        column, _, factor = (s.strip() for s in column.partition("*"))
        scale = float(factor)
        if not (math.isfinite(scale) and scale != 0.0):
            raise ValueError(f"mapping entry {entry!r}: the scale must be a finite non-zero number")
    if canonical not in CANONICAL_UNITS:
        raise ValueError(f"mapping entry {entry!r}: {canonical!r} is not a canonical signal name")
    if not column:
        raise ValueError(f"mapping entry {entry!r} names no column")
    return column, SignalSpec(canonical, scale)
