"""The vehicle that flew: mass, frame, motor layout, rotor map, and what flights identified about it.

A :class:`VehicleDescription` is what the user states about a vehicle
(``models/vehicle-*.json``, ``quadid run --vehicle V.json``; ``--mass`` for the
common case of a known mass alone) and, once a run has identified it, what the
flights measured (thrust coefficient, motor lags and gains, inertias), so that
a run's ``vehicle/vehicle.json`` is itself a description for the next run.

Geometry. ``motor_order[i]`` is where the log's motor ``i + 1`` sits
(``"front-right"``, ``"back-right"``, ``"back-left"``, ``"front-left"`` in an X
frame; ``"front"``, ``"right"``, ``"back"``, ``"left"`` in a + frame) and
``spin[i]`` which way its propeller turns seen from above (``"ccw"`` or
``"cw"``). A propeller turning counter-clockwise pushes the body clockwise seen
from above, a positive yaw torque in FRD; so its yaw sign is ``+1``. The
Crazyflie 2.x default (M1 front-right, counter-clockwise, then clockwise round
the frame) reproduces :data:`ident.vehicle.quadrotor.YAW_SIGNS` and the
firmware mixer.

Absolute inertias scale with the mass (the thrust the accelerometer measures
is ``m`` times a specific force). A description without a mass says so, and
the run states that the nominal mass was used.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, fields, replace
from typing import Any

import numpy as np

from ident.modelio import load_model, register_model
from ident.errors import ModelFileError
from ident.rotor.map import RotorMap
from ident.rotor.motors import FOERSTER_TORQUE_COEFF
from ident.vehicle.quadrotor import QuadrotorParams

#: Rotor positions of each frame, in the Crazyflie's motor order.
POSITIONS: dict[str, tuple[str, str, str, str]] = {
    "X": ("front-right", "back-right", "back-left", "front-left"),
    "+": ("front", "right", "back", "left"),
}
#: Unit direction (x forward, y right) of each position.
_DIRECTIONS = {
    "front-right": (1.0, 1.0), "back-right": (-1.0, 1.0), "back-left": (-1.0, -1.0), "front-left": (1.0, -1.0),
    "front": (1.0, 0.0), "right": (0.0, 1.0), "back": (-1.0, 0.0), "left": (0.0, -1.0),
}
#: Diagonally opposite positions (their propellers turn the same way).
_OPPOSITE = {"front-right": "back-left", "back-right": "front-left", "front": "back", "right": "left"}
#: Crazyflie 2.x propeller directions (seen from above), motors M1..M4.
CRAZYFLIE_SPIN = ("ccw", "cw", "ccw", "cw")
#: Stock Crazyflie 2.x propeller diameter [m] (an assumption: about 45 mm).
CF2_ROTOR_DIAMETER = 0.045

_PER_MOTOR = ("motor_time_constants", "motor_dead_times", "motor_gains")


@register_model("vehicle", version=1)
@dataclass(frozen=True)
class VehicleDescription:
    """A vehicle as stated by its user and, optionally, as identified in flight.

    Attributes
    ----------
    name
        Short identifier.
    mass
        Take-off mass [kg], or ``None`` when not known.
    config
        ``"X"`` or ``"+"``.
    arm
        Centre of mass to rotor axis [m].
    motor_order
        Position of the log's motors 1..4 (see the module docstring).
    spin
        Propeller direction of motors 1..4 seen from above, ``"ccw"`` or ``"cw"``.
    rotor_diameter
        Propeller diameter [m] (for the ground-effect check).
    rotor_map
        Base rotor map (PWM, vbat -> thrust), or ``None`` (the run's: thrust
        stand or the firmware's published map).
    inertia
        Known ``(Jx, Jy, Jz)`` [kg m^2], or ``None``; used for axes the flights
        do not identify.
    yaw_torque_coeff
        Yaw reaction torque per thrust ``k_tau`` [N m / N].
    thrust_coefficient
        ``k_f`` in ``F_i = k_f omega_i^2`` [N/(rad/s)^2], or ``None``.
    motor_time_constants, motor_dead_times
        Per-motor PWM-to-thrust lag [s] and dead time [s], or ``None``.
    motor_gains
        Per-motor thrust gains over ``rotor_map``, or ``None``.
    sources
        Where each value comes from: field name -> text.
    notes
        Free text.
    """

    name: str
    mass: float | None = None
    config: str = "X"
    arm: float = 0.046
    motor_order: tuple[str, ...] = POSITIONS["X"]
    spin: tuple[str, ...] = CRAZYFLIE_SPIN
    rotor_diameter: float = CF2_ROTOR_DIAMETER
    rotor_map: RotorMap | None = None
    inertia: tuple[float, float, float] | None = None
    yaw_torque_coeff: float = FOERSTER_TORQUE_COEFF
    thrust_coefficient: float | None = None
    motor_time_constants: tuple[float, ...] | None = None
    motor_dead_times: tuple[float, ...] | None = None
    motor_gains: tuple[float, ...] | None = None
    sources: Mapping[str, str] = field(default_factory=dict)
    notes: str = ""

    def __post_init__(self) -> None:
        if self.config not in POSITIONS:
            raise ValueError(f"vehicle config must be 'X' or '+', got {self.config!r}")
        order = tuple(str(p) for p in self.motor_order)
        if sorted(order) != sorted(POSITIONS[self.config]):
            raise ValueError(f"motor_order must name each of {', '.join(POSITIONS[self.config])} once "
                             f"for a {self.config} frame, got {list(order)}")
        spin = tuple(str(s) for s in self.spin)
        if len(spin) != 4 or set(spin) - {"cw", "ccw"}:
            raise ValueError(f"spin must give 'cw' or 'ccw' for each of 4 motors, got {list(spin)}")
        by_position = dict(zip(order, spin))
        for a, b in _OPPOSITE.items():
            if a in by_position and by_position[a] != by_position[b]:
                raise ValueError(f"spin: opposite rotors {a} and {b} must turn the same way")
        if spin.count("cw") != 2:
            raise ValueError("spin: two propellers must turn each way")
        for name in ("arm", "rotor_diameter", "yaw_torque_coeff", "mass", "thrust_coefficient"):
            value = getattr(self, name)
            if value is not None and not (np.isfinite(value) and value > 0):
                raise ValueError(f"vehicle {name} must be a positive number, got {value!r}")
        if self.inertia is not None:
            J = tuple(float(v) for v in self.inertia)
            if len(J) != 3 or not all(np.isfinite(v) and v > 0 for v in J):
                raise ValueError(f"vehicle inertia must be three positive numbers, got {self.inertia!r}")
            object.__setattr__(self, "inertia", J)
        for name in _PER_MOTOR:
            value = getattr(self, name)
            if value is not None:
                value = tuple(float(v) for v in value)
                if len(value) != 4 or not all(np.isfinite(v) and v >= 0 for v in value):
                    raise ValueError(f"vehicle {name} must be four non-negative numbers, got {value!r}")
                object.__setattr__(self, name, value)
        object.__setattr__(self, "motor_order", order)
        object.__setattr__(self, "spin", spin)
        object.__setattr__(self, "sources", dict(self.sources))

    # -- geometry ---------------------------------------------------------------------

    def rotor_positions(self) -> np.ndarray:
        """Positions ``(x, y)`` [m] of the log's motors 1..4 in the FRD body frame, shape (4, 2)."""
        scale = self.arm / np.sqrt(2.0) if self.config == "X" else self.arm
        return np.array([_DIRECTIONS[p] for p in self.motor_order]) * scale

    def yaw_signs(self) -> np.ndarray:
        """Yaw-torque sign of motors 1..4 (``+1``: pushes the body clockwise seen from above)."""
        return np.array([1.0 if s == "ccw" else -1.0 for s in self.spin])

    def allocation(self) -> np.ndarray:
        """``M`` with ``(F, tau_phi, tau_theta, tau_psi) = M (F_1, .., F_4)`` for the log's motor order."""
        pos = self.rotor_positions()
        return np.vstack([np.ones(4), -pos[:, 1], pos[:, 0], self.yaw_signs() * self.yaw_torque_coeff])

    @property
    def crazyflie_layout(self) -> bool:
        """Whether motors and spins are the Crazyflie's (what :class:`QuadrotorParams` assumes)."""
        return self.motor_order == POSITIONS[self.config] and self.spin == CRAZYFLIE_SPIN

    # -- use ----------------------------------------------------------------------------

    def mass_or(self, nominal: QuadrotorParams) -> tuple[float, str]:
        """The mass to use [kg] and a sentence saying where it comes from."""
        if self.mass is not None:
            return self.mass, self.sources.get("mass", "given in the vehicle description")
        return nominal.m, (f"not given: the nominal model's {nominal.m * 1e3:.1f} g is used; absolute inertias "
                           "and thrusts scale with the mass")

    def with_mass(self, mass: float, source: str) -> VehicleDescription:
        """A copy with ``mass`` [kg] from ``source``."""
        return replace(self, mass=float(mass), sources={**self.sources, "mass": source})

    @classmethod
    def from_nominal(cls, nominal: QuadrotorParams) -> VehicleDescription:
        """The description implied by a nominal model alone (its frame; no mass stated)."""
        return cls(name=f"{nominal.name}-vehicle", config=nominal.config, arm=nominal.arm,
                   motor_order=POSITIONS[nominal.config], yaw_torque_coeff=nominal.yaw_torque_coeff,
                   sources={"frame": f"from the nominal model {nominal.name}"})

    # -- files --------------------------------------------------------------------------

    def to_dict(self) -> dict[str, Any]:
        """Plain-JSON representation."""
        out: dict[str, Any] = {}
        for f in fields(self):
            value = getattr(self, f.name)
            if f.name == "rotor_map":
                value = None if value is None else value.to_dict()
            elif isinstance(value, tuple):
                value = list(value)
            elif f.name == "sources":
                value = dict(value)
            out[f.name] = value
        return out

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> VehicleDescription:
        """Inverse of :meth:`to_dict`; unknown keys are refused."""
        known = {f.name for f in fields(cls)}
        unknown = set(data) - known
        if unknown:
            raise ValueError(f"unknown vehicle fields {sorted(unknown)}")
        kw = dict(data)
        if kw.get("rotor_map") is not None:
            kw["rotor_map"] = RotorMap.from_dict(kw["rotor_map"])
        for name in ("motor_order", "spin"):
            if name in kw:
                kw[name] = tuple(kw[name])
        return cls(**kw)


def load_vehicle(path: str) -> VehicleDescription:
    """Load a vehicle description file.

    Raises
    ------
    ModelFileError
        Missing, malformed, or another model type.
    """
    model = load_model(path)
    if not isinstance(model, VehicleDescription):
        raise ModelFileError(f"{path}: not a vehicle description (a {type(model).__name__} model file)")
    return model


def per_motor(values: Sequence[float] | None, default: float) -> np.ndarray:
    """Four per-motor values, or ``default`` for each when ``values`` is ``None``."""
    return np.full(4, float(default)) if values is None else np.asarray(values, dtype=float)
