"""Data quality of a flight log before any fit: what is airborne, what is broken, what to leave out.

Real logs carry faults that spoil an identification if used as if good
(checked on the real flights in ``../shared/data``): a rotor-speed channel
that reads zero a fifth to three quarters of the time while its motor runs
(``rpm.m1`` of jana24, jana27, jana30), a battery voltage stuck at one value
for the whole flight (their ``pm.vbatMV`` at 3700), a motor saturated at full
PWM (NanoBench B6, motor 4) or pinned at a cap below it (motor 3 of jana24,
jana27, jana30 at 53737 counts on 10, 3 and 5 % of the airborne rows), flight
within two rotor diameters of the ground (ground effect, B6 at 0.10-0.15 m),
and gaps in the time stamps (7 to 25 missing 500 Hz samples in most uSD
logs). :func:`check_quality` finds each of them on
an aligned frame (:meth:`ident.logs.flightlog.FlightLog.to_frame`) and the raw
time stamps of the streams it was built from, and returns

* the findings, each with its channel, its time ranges and what the fits do
  about it;
* the rows usable for fits: airborne (every PWM above
  :data:`MIN_PWM_FRACTION` of full scale, a dip of one motor below it for at
  most :data:`MAX_DIP_S` excepted, and, when the ground is known, the vehicle
  above it), out of ground effect, no motor saturated whose thrust comes
  from its command (a motor with a usable rotor-speed channel is measured,
  saturated or not; fits of the commands themselves, the speed models and
  the per-motor gains, leave every saturation out), no time gap, no
  rotor-speed dropout or spike;
* the channels not to be used at all (a stuck channel; a rotor-speed channel
  with dropouts, or spikes, on more than :data:`DROPOUT_BROKEN_FRACTION` of the airborne
  rows, whose other readings are then not trusted either: on jana24 its
  non-zero readings peak at 1167 rad/s while the other rotors turn at 2000).

The module lives in :mod:`ident.logs` because the checks are properties of
the log's channels alone (a rotor diameter is the only number of the vehicle
they need): every later step -- rotor maps, the vehicle, rate models -- can use
the same findings and masks.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import pandas as pd

#: Full-scale PWM count of the Crazyflie motor drivers.
PWM_MAX = 65535
#: A row is airborne when every PWM exceeds this fraction of full scale ...
MIN_PWM_FRACTION = 0.15
#: ... and, when the ground height is known, the vehicle is this far above it [m].
MIN_HEIGHT = 0.05
#: A motor below :data:`MIN_PWM_FRACTION` for at most this long between driven rows is a dip, not a landing [s]:
#: the firmware's D terms on the commander's 100 Hz set points drive single motors to 0 for a few 500 Hz ticks
#: in flight (196 dips of 2-26 ms in 10 s of a simulated firmware-flown multisine).
MAX_DIP_S = 0.05
#: Motors off this long at the start or end of a log: resting on the ground [s].
MIN_REST_S = 0.2
#: Ground effect below this many rotor diameters above the ground.
GROUND_EFFECT_DIAMETERS = 2.0
#: A channel that keeps one value this long while airborne is stuck [s].
STUCK_S = 3.0
#: A rotor-speed channel is broken when it reads zero, with its motor driven, on more than this fraction of rows.
DROPOUT_BROKEN_FRACTION = 0.005
#: A rotor speed below this is a dropout [rad/s].
DROPOUT_SPEED = 1.0
#: A rotor speed above this many times the median of the other three is a spike (a rotor cannot triple while
#: the others carry the vehicle; one eRPM reading of a nano-drone benchmark flight is 6 million).
SPIKE_FACTOR = 3.0
#: Rows this close to a dropout, saturation or time gap are left out too [s].
MARGIN_S = 0.02
#: Rows this close to a saturation are left out (the motor's lag remembers it) [s].
SATURATION_MARGIN_S = 0.2
#: The highest PWM of a flight is a cap (the firmware limits the command there: every motor of jana24, jana27
#: and jana30 peaks at 53737 counts, motor 3 on 3-10 % of the airborne rows) when the motors sit exactly at
#: it on at least this fraction of the airborne rows; a free command reaches its peak on a few rows only
#: (at most 0.21 % on the other real and sample logs).
CAP_MIN_FRACTION = 0.01
#: A time step longer than this many median steps (and than :data:`MIN_GAP_S`) is a gap.
GAP_FACTOR = 4.0
MIN_GAP_S = 0.005
#: Battery voltage under load below which a finding (informational) is listed [V].
LOW_BATTERY_V = 3.1
#: Channels checked for being stuck.
STUCK_CHANNELS = ("gyro_x", "gyro_y", "gyro_z", "acc_x", "acc_y", "acc_z", "vbat",
                  *(f"pwm_{i}" for i in range(1, 5)), *(f"omega_{i}" for i in range(1, 5)))

#: What the fits do instead of a stuck channel.
STUCK_ACTIONS = {
    "vbat": "channel not used: a constant voltage (its median) instead, whose level the thrust gains absorb",
    **{f"omega_{i}": f"channel not used: motor {i} through its PWM and the identified motor lag" for i in range(1, 5)},
}


@dataclass(frozen=True)
class Finding:
    """One thing wrong with a log.

    Attributes
    ----------
    kind
        ``not_airborne``, ``stuck_channel``, ``dropout``, ``spike``, ``saturated``,
        ``ground_effect``, ``time_gap`` or ``low_battery``.
    channel
        The canonical channel concerned, or ``None`` (the whole row).
    spans
        Time ranges ``(start, end)`` [s from the frame's first row].
    fraction
        Fraction of the airborne rows concerned (of all rows for ``not_airborne``).
    message
        One sentence with the numbers.
    action
        What the fits do about it.
    """

    kind: str
    channel: str | None
    spans: tuple[tuple[float, float], ...]
    fraction: float
    message: str
    action: str

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready fields."""
        return {"kind": self.kind, "channel": self.channel, "spans_s": [list(s) for s in self.spans],
                "fraction": self.fraction, "message": self.message, "action": self.action}


@dataclass(frozen=True)
class DataQuality:
    """Findings and masks of one aligned frame (see the module docstring).

    Attributes
    ----------
    findings
        Everything found, in the order checked.
    airborne
        Airborne rows, shape (n,).
    usable
        Rows usable for fits, shape (n,).
    command_usable
        Rows usable for fits of the motor commands (the speed models, the
        per-motor gains) and of the rate model: ``usable`` without a saturated
        motor, whose logged command is not what its speed follows (at its cap,
        jana24-30's motor 3 turns 5-37 rad/s slower than its speed model says)
        and whose stretches the rate model does not predict from; shape (n,).
    bad_channels
        Channels not to be used at all.
    rate_hz
        Sample rate of the frame.
    ground_height
        Height of the ground [m, up] the height checks used, or ``None`` (no height).
    """

    findings: tuple[Finding, ...]
    airborne: np.ndarray
    usable: np.ndarray
    command_usable: np.ndarray
    bad_channels: frozenset[str]
    rate_hz: float
    ground_height: float | None

    def good(self, channel: str) -> bool:
        """Whether ``channel`` may be used."""
        return channel not in self.bad_channels

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready summary."""
        n = len(self.usable)
        return {
            "rows": n, "rate_hz": self.rate_hz,
            "airborne_fraction": float(self.airborne.mean()) if n else 0.0,
            "usable_fraction": float(self.usable.mean()) if n else 0.0,
            "usable_s": float(self.usable.sum() / self.rate_hz),
            "bad_channels": sorted(self.bad_channels),
            "ground_height_m": self.ground_height,
            "findings": [f.to_dict() for f in self.findings],
        }


def spans(mask: np.ndarray, rate_hz: float) -> tuple[tuple[float, float], ...]:
    """Time ranges [s from row 0] of the runs of True in ``mask``."""
    m = np.asarray(mask, dtype=bool)
    if not m.any():
        return ()
    edges = np.flatnonzero(np.diff(np.r_[0, m.astype(np.int8), 0]))
    return tuple((float(a / rate_hz), float((b - 1) / rate_hz)) for a, b in zip(edges[::2], edges[1::2]))


def dilate(mask: np.ndarray, rows: int) -> np.ndarray:
    """``mask`` grown by ``rows`` rows on each side."""
    m = np.asarray(mask, dtype=bool)
    if rows <= 0 or not m.any():
        return m.copy()
    return np.convolve(m, np.ones(2 * rows + 1), mode="same") > 0


def _fmt_spans(s: Sequence[tuple[float, float]], limit: int = 4) -> str:
    text = ", ".join(f"{a:.2f}-{b:.2f} s" for a, b in s[:limit])
    return text + (f" and {len(s) - limit} more" if len(s) > limit else "")


def airborne_rows(frame: pd.DataFrame, *, min_pwm: float = MIN_PWM_FRACTION * PWM_MAX,
                  min_height: float = MIN_HEIGHT) -> tuple[np.ndarray, float | None]:
    """Rows with every motor driven and, when the ground is known, the vehicle above it.

    A run of rows with a motor below ``min_pwm`` that lasts at most
    :data:`MAX_DIP_S` and has driven rows on both sides is a dip in flight and
    counts as driven.

    The ground is the median height ``-pos_d`` of the rows with the motors
    not driven before take-off or after landing (runs of at least
    :data:`MIN_REST_S` at the start or the end of the log); a log without
    them (airborne throughout) or without a height is judged by the PWMs alone.

    Returns
    -------
    airborne, ground_height
        The mask and the ground height used [m, up], or ``None``.
    """
    pwm = frame[[f"pwm_{i}" for i in range(1, 5)]].to_numpy(dtype=float)
    driven = _without_dips(np.all(pwm > min_pwm, axis=1), int(MAX_DIP_S * _rate_of(frame) + 1e-9))
    if "pos_d" not in frame.columns or driven.all():
        return driven, None
    rest = np.zeros(len(driven), dtype=bool)
    edges = np.flatnonzero(np.diff(np.r_[0, (~driven).astype(np.int8), 0]))
    for a, b in zip(edges[::2], edges[1::2]):
        if (a == 0 or b == len(driven)) and b - a >= MIN_REST_S * _rate_of(frame):
            rest[a:b] = True
    if not rest.any():
        return driven, None
    height = -frame["pos_d"].to_numpy(dtype=float)
    ground = float(np.median(height[rest]))
    return driven & (height > ground + min_height), ground


def _without_dips(driven: np.ndarray, rows: int) -> np.ndarray:
    """``driven`` with its runs of False of at most ``rows`` rows between True rows set True."""
    out = driven.copy()
    edges = np.flatnonzero(np.diff(np.r_[0, (~driven).astype(np.int8), 0]))
    for a, b in zip(edges[::2], edges[1::2]):
        if 0 < a and b < len(out) and b - a <= rows:
            out[a:b] = True
    return out


def _rate_of(frame: pd.DataFrame) -> float:
    """Sample rate of an aligned frame [Hz] (from its int64-ns index)."""
    t = frame.index.to_numpy(dtype=np.int64)
    return 1e9 * (len(t) - 1) / max(int(t[-1] - t[0]), 1) if len(t) > 1 else 1.0


def _gap_rows(frame: pd.DataFrame, times_ns: Iterable[np.ndarray]) -> tuple[np.ndarray, list[str]]:
    """Frame rows inside a time-stamp gap of any stream, and one description per stream with gaps."""
    t = frame.index.to_numpy(dtype=np.int64)
    inside = np.zeros(len(t), dtype=bool)
    notes = []
    for stamps in times_ns:
        stamps = np.asarray(stamps, dtype=np.int64)
        if len(stamps) < 3:
            continue
        step = np.diff(stamps)
        limit = max(GAP_FACTOR * float(np.median(step)), MIN_GAP_S * 1e9)
        for k in np.flatnonzero(step > limit):
            inside |= (t > stamps[k]) & (t < stamps[k + 1])
        if (step > limit).any():
            notes.append(f"{int((step > limit).sum())} gap(s), longest {step.max() / 1e6:.1f} ms "
                         f"(median step {np.median(step) / 1e6:.2f} ms)")
    return inside, notes


def command_cap(pwm: np.ndarray) -> float:
    """The PWM from which a motor counts as saturated.

    Parameters
    ----------
    pwm
        The airborne rows' motor commands, ``(N, 4)`` [counts].

    Returns
    -------
    float
        Full scale (``PWM_MAX - 1``) unless the flight's highest command is a
        cap: the motors sit exactly at it on at least :data:`CAP_MIN_FRACTION`
        of the rows; then that command.
    """
    pwm = np.asarray(pwm, dtype=float)
    if pwm.size == 0:
        return float(PWM_MAX - 1)
    peak = float(pwm.max())
    pinned = np.mean(np.any(pwm == peak, axis=1))
    return min(float(PWM_MAX - 1), peak) if pinned >= CAP_MIN_FRACTION else float(PWM_MAX - 1)


def check_quality(
    frame: pd.DataFrame,
    *,
    rate_hz: float,
    times_ns: Iterable[np.ndarray] = (),
    rotor_diameter: float | None = None,
) -> DataQuality:
    """Check an aligned frame for the faults of the module docstring.

    Parameters
    ----------
    frame
        Canonical columns on one clock (index ``t_ns``): pwm_1..4 needed;
        omega_1..4, vbat, pos_d and the IMU channels checked when present.
    rate_hz
        Sample rate of ``frame``.
    times_ns
        The raw time stamps of the streams the frame was built from (gaps are
        invisible after resampling).
    rotor_diameter
        Rotor diameter [m], for the ground-effect check (skipped without it).

    Returns
    -------
    DataQuality
    """
    n = len(frame)
    airborne, ground = airborne_rows(frame)
    n_air = max(int(airborne.sum()), 1)
    findings: list[Finding] = []
    bad: set[str] = set()
    leave_out = np.zeros(n, dtype=bool)
    margin = int(round(MARGIN_S * rate_hz))

    if not airborne.all():
        findings.append(Finding("not_airborne", None, spans(~airborne, rate_hz), float(np.mean(~airborne)),
                                f"not airborne (a motor below {MIN_PWM_FRACTION:.0%} PWM"
                                + ("" if ground is None else f" or less than {MIN_HEIGHT} m above the ground")
                                + f") for {np.sum(~airborne) / rate_hz:.2f} s: {_fmt_spans(spans(~airborne, rate_hz))}",
                                "rows left out"))

    for channel in STUCK_CHANNELS:
        if channel not in frame.columns or airborne.sum() < 2:
            continue
        x = frame[channel].to_numpy(dtype=float)
        same = np.r_[False, np.diff(x) == 0] & airborne
        stuck = np.zeros(n, dtype=bool)
        for a, b in spans(same, rate_hz):
            if b - a >= STUCK_S:
                stuck[max(int(round(a * rate_hz)) - 1, 0):int(round(b * rate_hz)) + 1] = True
        if stuck.any():
            bad.add(channel)
            value = x[stuck][0]
            findings.append(Finding("stuck_channel", channel, spans(stuck, rate_hz), float(stuck.sum() / n_air),
                                    f"{channel} stuck at {value:.6g} for {stuck.sum() / rate_hz:.2f} s "
                                    f"({stuck.sum() / n_air:.0%} of the airborne time)",
                                    STUCK_ACTIONS.get(channel, "channel not used")))

    speeds = [f"omega_{i}" for i in range(1, 5)]
    W = frame[speeds].to_numpy(dtype=float) if all(c in frame.columns for c in speeds) else None
    for i, channel in enumerate(speeds):
        if channel not in frame.columns:
            continue
        x = frame[channel].to_numpy(dtype=float)
        implausible = {"dropout": airborne & (x < DROPOUT_SPEED)}
        if W is not None:
            others = np.median(np.delete(W, i, axis=1), axis=1)
            implausible["spike"] = airborne & (others > DROPOUT_SPEED) & ~(x <= SPIKE_FACTOR * others)
        for kind, rows in implausible.items():
            if channel in bad or not rows.any():
                continue
            fraction = float(rows.sum() / n_air)
            broken = fraction > DROPOUT_BROKEN_FRACTION
            if broken:
                bad.add(channel)
            else:
                leave_out |= dilate(rows, margin)
            what = (f"reads zero while motor {i + 1} is driven on {fraction:.1%} of the airborne rows "
                    f"({len(spans(rows, rate_hz))} dropouts)" if kind == "dropout" else
                    f"reads more than {SPIKE_FACTOR:g} x the other rotors' median on {rows.sum()} airborne row(s) "
                    f"(highest {np.nanmax(x[rows]):.4g} rad/s)")
            findings.append(Finding(kind, channel, spans(rows, rate_hz), fraction, f"{channel} {what}",
                                    f"channel not used: motor {i + 1} through its PWM and the identified motor lag"
                                    if broken else "rows left out"))

    pwm = np.column_stack([frame[f"pwm_{i}"].to_numpy(dtype=float) for i in range(1, 5)])
    limit = command_cap(pwm[airborne])
    where = "full PWM" if limit >= PWM_MAX - 1 else f"a cap of {limit:.0f} counts (the flight's highest command)"
    saturated = np.zeros(n, dtype=bool)
    for i in range(1, 5):
        sat = airborne & (pwm[:, i - 1] >= limit)
        if not sat.any():
            continue
        near = dilate(sat, int(round(SATURATION_MARGIN_S * rate_hz)))
        saturated |= near
        measured = f"omega_{i}" in frame.columns and f"omega_{i}" not in bad
        if measured:
            action = (f"rows kept for the torques (motor {i}'s thrust comes from its measured rotor speed), "
                      f"left out of the command fits (and {SATURATION_MARGIN_S} s after)")
        else:
            leave_out |= near
            action = f"rows left out (and {SATURATION_MARGIN_S} s after, the motor's lag)"
        findings.append(Finding("saturated", f"pwm_{i}", spans(sat, rate_hz), float(sat.sum() / n_air),
                                f"motor {i} saturated at {where} on {sat.sum() / n_air:.1%} of the airborne "
                                f"rows: {_fmt_spans(spans(sat, rate_hz))}", action))

    if rotor_diameter is not None and "pos_d" in frame.columns:
        floor = 0.0 if ground is None else ground
        limit = GROUND_EFFECT_DIAMETERS * rotor_diameter
        low = airborne & (-frame["pos_d"].to_numpy(dtype=float) - floor < limit)
        if low.any():
            leave_out |= low
            where = ("the ground seen before take-off or after landing" if ground is not None
                     else "the origin of the log's frame, taken as the floor")
            findings.append(Finding("ground_effect", "pos_d", spans(low, rate_hz), float(low.sum() / n_air),
                                    f"within {limit:.3f} m ({GROUND_EFFECT_DIAMETERS:g} rotor diameters) of the "
                                    f"ground ({where}) on {low.sum() / n_air:.1%} of the airborne rows",
                                    "rows left out"))

    gaps, notes = _gap_rows(frame, times_ns)
    if gaps.any() or notes:
        gap_spans = spans(gaps, rate_hz)
        leave_out |= dilate(gaps, margin)
        findings.append(Finding("time_gap", None, gap_spans, float((gaps & airborne).sum() / n_air),
                                "time stamps jump: " + "; ".join(notes), "rows left out"))

    if "vbat" in frame.columns and "vbat" not in bad:
        low_v = airborne & (frame["vbat"].to_numpy(dtype=float) < LOW_BATTERY_V)
        if low_v.any():
            findings.append(Finding("low_battery", "vbat", spans(low_v, rate_hz), float(low_v.sum() / n_air),
                                    f"battery below {LOW_BATTERY_V} V under load on {low_v.sum() / n_air:.1%} "
                                    f"of the airborne rows (lowest {frame['vbat'][airborne].min():.2f} V)",
                                    "informational (the rotor map takes the voltage)"))

    usable = airborne & ~leave_out
    return DataQuality(findings=tuple(findings), airborne=airborne, usable=usable, command_usable=usable & ~saturated,
                       bad_channels=frozenset(bad), rate_hz=float(rate_hz), ground_height=ground)
