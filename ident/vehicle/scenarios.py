"""Flight scenarios of the simulator: what the nested controller is asked to do over time.

Every scenario starts hovering at ``HOVER_HEIGHT`` above the origin and holds
its height throughout. ``"hover"`` holds the position; ``"rate-steps"`` adds
rate doublets (+A then -A, 0.3 s each) on roll, pitch and yaw in turn, as
feed-forward to the position-holding loops; ``"attitude-steps"`` flies angle
doublets (+-10 deg, 1 s each) in attitude mode; ``"chirp"`` adds
linear frequency sweeps to the rate references of all three axes at once
(roll sweeping up, pitch down, yaw up with a different band, so the three
inputs stay weakly correlated; yaw at :data:`CHIRP_YAW_SHARE` of the amplitude); ``"multisine"`` adds sums of sines with seeded
random phases on disjoint frequency sets per axis; ``"figure8"`` follows a
lemniscate ``p_n = A sin(w t)``, ``p_e = A/2 sin(2 w t)`` with velocity and
acceleration feed-forward; ``"figure8-multisine"`` adds small rate multisines
to it (the in-band excitation that real flights have and an ideal figure
eight lacks); ``"circle"`` flies a circle of radius ``A`` through the start,
``p_n = A (cos(w t) - 1)``, ``p_e = A sin(w t)``, with the same feed-forward
and ramps (the real jana11 flight: 0.28 m in about 3 s); ``"yaw-spin"``
holds the position while the yaw set point turns at a constant rate (-135 deg/s by default, as the real jana05 flight),
ramped in and out over 1 s. Excitations start after ``SETTLE_S`` of hover
and fade in and out over 0.5 s.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from ident.vehicle.control import Setpoint

#: Height of the initial hover [m].
HOVER_HEIGHT = 1.0
#: Hover time before any excitation [s].
SETTLE_S = 2.0
#: Names accepted by :func:`make_scenario`, with their default durations [s].
SCENARIOS: dict[str, float] = {
    "hover": 10.0,
    "rate-steps": 10.0,
    "attitude-steps": 10.0,
    "chirp": 30.0,
    "multisine": 20.0,
    "figure8": 20.0,
    "figure8-multisine": 20.0,
    "circle": 20.0,
    "yaw-spin": 20.0,
}
#: The scenarios that follow a path in the horizontal plane, with a ``period``.
PATH_SCENARIOS = ("figure8", "figure8-multisine", "circle")
#: Yaw rate of ``"yaw-spin"`` [rad/s] (the real jana05 flight turns at about -135 deg/s, FRD).
YAW_SPIN_RATE = float(np.radians(-135.0))
#: Yaw amplitude of ``"chirp"`` relative to roll and pitch. The firmware's yaw rate loop (kp 120 against 250 on
#: roll and pitch) follows about half of its reference: a firmware-flown chirp of 1.8 rad/s then turns at up to
#: 2.1 rad/s, and its yaw torques cover those the paper's rate law asks for at the initial rates ``quadid run``
#: verifies from (0.8 +- 0.1 rad/s).
CHIRP_YAW_SHARE = 1.25
#: Rate excitation amplitude of ``"figure8-multisine"`` [rad/s] (as ``"multisine"``'s, one tenth of its default).
FIGURE8_EXCITATION = 0.15


@dataclass(frozen=True)
class Scenario:
    """A named reference trajectory.

    Attributes
    ----------
    name
        One of :data:`SCENARIOS`.
    duration
        Flight time [s].
    setpoint
        ``t -> Setpoint``.
    description
        One line saying what is excited, written into the ground truth.
    """

    name: str
    duration: float
    setpoint: Callable[[float], Setpoint]
    description: str


def _window(t: float, start: float, end: float, ramp: float = 0.5) -> float:
    """Smooth 0 -> 1 -> 0 window (raised-cosine ramps of ``ramp`` seconds)."""
    if t <= start or t >= end:
        return 0.0
    a = min((t - start) / ramp, (end - t) / ramp, 1.0)
    return 0.5 - 0.5 * np.cos(np.pi * a)


def _chirp(t: float, t0: float, t1: float, f0: float, f1: float) -> float:
    tau = t - t0
    k = (f1 - f0) / (t1 - t0)
    return float(np.sin(2.0 * np.pi * (f0 * tau + 0.5 * k * tau * tau)))


def _ramped_integral(t: float, start: float, end: float, ramp: float) -> float:
    """Integral up to ``t`` of the trapezoid 0 -> 1 (linear ramps of ``ramp`` s) -> 0 over ``[start, end]``."""
    total = end - start - ramp
    if t <= start:
        return 0.0
    if t >= end:
        return total
    if t < start + ramp:
        return (t - start) ** 2 / (2.0 * ramp)
    if t > end - ramp:
        return total - (end - t) ** 2 / (2.0 * ramp)
    return ramp / 2.0 + (t - start - ramp)


def make_scenario(
    name: str,
    duration: float | None = None,
    seed: int = 0,
    amplitude: float | None = None,
    period: float | None = None,
) -> Scenario:
    """Build a scenario.

    Parameters
    ----------
    name
        One of :data:`SCENARIOS`.
    duration
        Flight time [s] (default: the scenario's, see :data:`SCENARIOS`).
    seed
        Seed of the random phases (``"multisine"``).
    amplitude
        Excitation size: rate amplitude on roll/pitch [rad/s] for
        ``"rate-steps"``, ``"multisine"`` (yaw gets half) and ``"chirp"`` (yaw
        gets :data:`CHIRP_YAW_SHARE` of it),
        angle [rad] for ``"attitude-steps"``, lemniscate size [m] for
        ``"figure8"``, radius [m] for ``"circle"``, yaw rate [rad/s] for ``"yaw-spin"``.
    period
        Period of the lemniscate or the circle [s] (``"figure8"``, ``"figure8-multisine"``, ``"circle"``;
        default 8).

    Raises
    ------
    ValueError
        For an unknown name, a non-positive duration or period, or a period
        given to a scenario without one.
    """
    if name not in SCENARIOS:
        raise ValueError(f"unknown scenario {name!r}; known: {', '.join(SCENARIOS)}")
    T = float(SCENARIOS[name] if duration is None else duration)
    if not T > 0:
        raise ValueError(f"scenario duration must be positive, got {duration}")
    if period is not None and (name not in PATH_SCENARIOS or not period > 0):
        raise ValueError(f"a period > 0 is for the scenarios {', '.join(PATH_SCENARIOS)}, got {period} for {name!r}")
    home = (0.0, 0.0, HOVER_HEIGHT)
    end = T - 0.5

    if name == "yaw-spin":
        rate = YAW_SPIN_RATE if amplitude is None else float(amplitude)
        stop = max(end, SETTLE_S + 2.0)

        def yaw_spin(t: float) -> Setpoint:
            psi = rate * _ramped_integral(t, SETTLE_S, stop, 1.0)
            return Setpoint("position", angles=(0.0, 0.0, float(psi)), position=home)

        return Scenario(name, T, yaw_spin, f"yaw set point turning at {np.degrees(rate):.0f} deg/s, position hold")

    if name == "hover":
        sp = Setpoint("position", position=home)
        return Scenario(name, T, lambda t: sp, "position hold at 1 m")

    if name == "rate-steps":
        A = 1.0 if amplitude is None else float(amplitude)
        amps = (A, A, 0.5 * A)

        def rate_steps(t: float) -> Setpoint:
            rates = [0.0, 0.0, 0.0]
            k, phase = divmod(t - SETTLE_S, 2.0)
            if t > SETTLE_S and t < end:
                axis = int(k) % 3
                if phase < 0.3:
                    rates[axis] = amps[axis]
                elif phase < 0.6:
                    rates[axis] = -amps[axis]
            return Setpoint("position", rates=tuple(rates), position=home)

        return Scenario(name, T, rate_steps, f"rate doublets {A} rad/s (yaw {A / 2}) per axis in turn, position hold")

    if name == "attitude-steps":
        A = np.radians(10.0) if amplitude is None else float(amplitude)

        def attitude_steps(t: float) -> Setpoint:
            angles = [0.0, 0.0, 0.0]
            k, phase = divmod(t - SETTLE_S, 3.0)
            if t > SETTLE_S and t < end:
                axis = int(k) % 3
                if phase < 1.0:
                    angles[axis] = A
                elif phase < 2.0:
                    angles[axis] = -A
            return Setpoint("attitude", angles=tuple(angles), position=home)

        return Scenario(name, T, attitude_steps, f"angle doublets +-{np.degrees(A):.1f} deg per axis in turn, height hold")

    if name == "chirp":
        A = 1.5 if amplitude is None else float(amplitude)
        t0 = SETTLE_S

        def chirp(t: float) -> Setpoint:
            w = _window(t, t0, end)
            if w == 0.0:
                return Setpoint("position", position=home)
            rates = (
                A * w * _chirp(t, t0, end, 0.5, 8.0),
                A * w * _chirp(t, t0, end, 8.0, 0.5),
                CHIRP_YAW_SHARE * A * w * _chirp(t, t0, end, 0.3, 4.0),
            )
            return Setpoint("position", rates=rates, position=home)

        return Scenario(
            name, T, chirp,
            f"rate chirps {A} rad/s: roll 0.5->8 Hz, pitch 8->0.5 Hz, yaw {CHIRP_YAW_SHARE * A:g} rad/s 0.3->4 Hz, "
            "position hold",
        )

    if name == "multisine":
        A = 1.5 if amplitude is None else float(amplitude)
        rates_of = _multisine(A, seed)

        def multisine(t: float) -> Setpoint:
            w = _window(t, SETTLE_S, end)
            if w == 0.0:
                return Setpoint("position", position=home)
            return Setpoint("position", rates=rates_of(t, w), position=home)

        return Scenario(name, T, multisine, f"rate multisines rms {A / np.sqrt(2):.2f} rad/s on disjoint 0.25 Hz grids up to 8 Hz, position hold")

    # the path scenarios: figure8, figure8-multisine and circle
    A = 1.0 if amplitude is None else float(amplitude)
    P = 8.0 if period is None else float(period)
    w_path = 2.0 * np.pi / P
    excite = _multisine(FIGURE8_EXCITATION, seed) if name == "figure8-multisine" else None

    def path(t: float) -> np.ndarray:
        s = _window(t, SETTLE_S, end, ramp=2.0)
        tau = max(t - SETTLE_S, 0.0)
        if name == "circle":
            return s * A * np.array([np.cos(w_path * tau) - 1.0, np.sin(w_path * tau)])
        return s * np.array([A * np.sin(w_path * tau), 0.5 * A * np.sin(2 * w_path * tau)])

    def follow(t: float) -> Setpoint:
        h = 1e-3  # feed-forward by central differences, so the fade-in ramps are included
        p0, pm, pp = path(t), path(t - h), path(t + h)
        vel, acc = (pp - pm) / (2 * h), (pp - 2 * p0 + pm) / (h * h)
        w = 0.0 if excite is None else _window(t, SETTLE_S, end)
        return Setpoint(
            "position",
            position=(p0[0], p0[1], HOVER_HEIGHT),
            velocity=(vel[0], vel[1], 0.0),
            acceleration=(acc[0], acc[1], 0.0),
            **({"rates": excite(t, w)} if w else {}),
        )

    text = f"circle of radius {A} m" if name == "circle" else f"figure eight {A} m x {A / 2} m"
    text += f", period {P:g} s, at 1 m"
    if excite is not None:
        text += f", with rate multisines rms {FIGURE8_EXCITATION / np.sqrt(2):.2f} rad/s up to 8 Hz"
    return Scenario(name, T, follow, text)


def _multisine(amplitude: float, seed: int) -> Callable[[float, float], tuple[float, float, float]]:
    """Sums of sines with seeded random phases on disjoint 0.25 Hz grids (0.5..8 Hz) per axis; yaw at half.

    The returned ``rates(t, w)`` are the three rate references at time ``t``
    faded by the window value ``w``.
    """
    rng = np.random.default_rng(seed)
    base = 0.25
    freqs = [base * np.arange(2 + k, 33, 3) for k in range(3)]  # disjoint sets, 0.5..8 Hz
    phases = [rng.uniform(0, 2 * np.pi, f.size) for f in freqs]
    scale = [amplitude / np.sqrt(f.size / 2.0) for f in freqs]

    def rates(t: float, w: float) -> tuple[float, float, float]:
        return tuple(  # type: ignore[return-value]
            (0.5 if k == 2 else 1.0) * scale[k] * w * float(np.sum(np.sin(2 * np.pi * freqs[k] * t + phases[k])))
            for k in range(3)
        )

    return rates
