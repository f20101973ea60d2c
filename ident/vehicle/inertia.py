"""Closed-loop-aware inertia estimation: band-limited regression of angular acceleration on torque.

In closed-loop flight most of the low-frequency differential thrust only
balances slow outside moments (aerodynamic moments in forward flight, ground
effect, a centre-of-mass offset) and accelerates nothing, so a least-squares
fit of ``J w' = tau`` over all frequencies pulls the torque-to-acceleration
slope toward zero and ``J`` blows up (10-100x on the real jana logs); above
about 10 Hz fed-back sensor noise and the rotor-speed measurement bias it the
other way. Both sides are therefore filtered alike, zero phase, to a band
where the measured torque explains the measured acceleration
(:func:`estimate_inertia`), per axis::

    BP(p')  = BP(tau_phi)(t - d) / Jx + c_x BP(q r)      (and q, r alike)

* Candidate bands are one octave wide, their lower edges a quarter octave
  apart (:data:`BAND_LOWS`); the band with the highest mean magnitude-squared
  coherence between torque and angular acceleration (Welch, 2 s segments) is
  chosen.
* The delay ``d`` of the measured acceleration behind the torque (gyro
  filtering, logging; negative when the torque's measurement lags) is
  estimated per band by maximising the fit's R^2 over a grid, refined to a
  fraction of a sample (cubic interpolation).
* The band-passed rows are fitted by least squares with Newey-West errors;
  ``J = 1/slope``. The 95 % interval adds to the statistical half-width the
  band's effect (the largest change of ``J`` when the band moves a quarter
  octave down or up), the error of the torques' scale (thrust coefficient
  or thrust gains, which ``J`` is proportional to) and, when the torques rest
  on an uncertain model (the PWM path's motor lag: in the band the torque's
  amplitude goes with ``1 / T``, so ``J`` with ``T``), the largest change of ``J``
  in the chosen band over the torques at the ends of that model's interval.
* An axis is identified only when the chosen band's coherence reaches
  :data:`MIN_COHERENCE`, the fit explains at least :data:`MIN_R2` of the
  in-band acceleration with a delay inside the searched range, and the
  interval's half-width is at most :data:`MAX_RELATIVE_HALF_WIDTH` of the
  value; otherwise it is reported as not identified, with the reason (typically the yaw axis: its torque is the small
  difference of the rotors' drag torques, and most flights barely excite it).

The rows are the usable ones (:mod:`ident.logs.quality`) in contiguous
segments of at least :data:`MIN_SEGMENT_S`, each filtered separately and
trimmed by :data:`EDGE_S` at both ends. The angular acceleration is the
five-point central difference of the band-passed rate (its gain error is
below 1 % up to 12 Hz at 100 Hz sampling).

For comparison :func:`estimate_inertia` also gives the all-frequency fit of the
same torques (``all_frequency``), the estimator that the closed loop biases.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy import signal
from scipy.interpolate import CubicSpline

from ident.errors import FitError
from ident.rotor.estimate import Estimate, hac_ols

#: Lower edges of the candidate bands [Hz] (each band one octave wide; upper edges 2 .. 11.3 Hz).
BAND_LOWS: tuple[float, ...] = tuple(float(f) for f in 2.0 ** (np.arange(0, 11) / 4.0))
#: Butterworth order of the band-pass (per edge).
FILTER_ORDER = 4
#: Minimum length of a contiguous segment of usable rows [s].
MIN_SEGMENT_S = 2.0
#: Trimmed from each end of a filtered segment [s].
EDGE_S = 0.25
#: Delays of the acceleration behind the torque searched [s] (negative: the torque's measurement lags).
DELAY_RANGE = (-0.01, 0.02)
#: Coarse delay grid step [s].
DELAY_STEP = 0.002
#: Welch segment length of the coherence [s].
COHERENCE_SEGMENT_S = 2.0
#: An axis is identified only with at least this coherence in its band ...
MIN_COHERENCE = 0.8
#: ... a fit that explains at least this fraction of the in-band acceleration ...
MIN_R2 = 0.7
#: ... and a 95 % half-width at most this fraction of its value.
MAX_RELATIVE_HALF_WIDTH = 0.3
AXES = ("x", "y", "z")


@dataclass(frozen=True)
class BandFit:
    """The fit of one axis in one band."""

    band_hz: tuple[float, float]
    coherence: float
    J: float
    std: float
    r2: float
    delay_s: float

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready fields."""
        return {"band_hz": list(self.band_hz), "coherence": self.coherence, "J": self.J, "std": self.std,
                "r2": self.r2, "delay_s": self.delay_s}


@dataclass(frozen=True)
class AxisInertia:
    """The inertia of one axis as a flight determines it.

    Attributes
    ----------
    axis
        ``"x"``, ``"y"`` or ``"z"``.
    J
        The estimate [kg m^2] (``systematic`` = the band's effect), or
        ``None`` when not identified.
    band
        The chosen band's fit, or ``None`` when no band could be fitted.
    reason
        Why not identified (``None`` when identified).
    excitation
        In-band torque RMS [N m], in-band angular-acceleration RMS
        [rad/s^2] and the in-band share of the torque's variance.
    all_frequency
        ``J`` of the all-frequency least-squares fit of the same rows (with
        an intercept), the closed-loop-biased baseline [kg m^2], or ``None``.
    torque_model_effect
        Largest change of ``J`` in the chosen band over the alternative torques
        (the torque model's interval) [kg m^2]; part of the interval.
    bands
        Every candidate band's fit.
    """

    axis: str
    J: Estimate | None
    band: BandFit | None
    reason: str | None
    excitation: dict[str, float]
    all_frequency: float | None
    torque_model_effect: float = 0.0
    bands: tuple[BandFit, ...] = field(repr=False, default=())

    @property
    def identified(self) -> bool:
        """Whether the axis was identified."""
        return self.J is not None

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready summary."""
        return {"axis": self.axis, "identified": self.identified,
                "J": None if self.J is None else self.J.to_dict(),
                "band": None if self.band is None else self.band.to_dict(), "reason": self.reason,
                "excitation": self.excitation, "all_frequency_J": self.all_frequency,
                "torque_model_effect_J": self.torque_model_effect,
                "bands": [b.to_dict() for b in self.bands]}


@dataclass(frozen=True)
class InertiaEstimate:
    """The three axes of one flight, and the data they were fitted on."""

    axes: tuple[AxisInertia, AxisInertia, AxisInertia]
    rows: int
    segments: int
    rate_hz: float

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready summary."""
        return {"axes": [a.to_dict() for a in self.axes], "rows": self.rows, "segments": self.segments,
                "rate_hz": self.rate_hz}


def usable_segments(usable: np.ndarray, rate_hz: float, min_s: float = MIN_SEGMENT_S) -> list[slice]:
    """Contiguous runs of usable rows at least ``min_s`` long."""
    m = np.asarray(usable, dtype=bool)
    edges = np.flatnonzero(np.diff(np.r_[0, m.astype(np.int8), 0]))
    return [slice(a, b) for a, b in zip(edges[::2], edges[1::2]) if b - a >= min_s * rate_hz]


def _derivative(x: np.ndarray, rate_hz: float) -> np.ndarray:
    """Five-point central difference (second-order one-sided at the ends)."""
    d = np.gradient(x, 1.0 / rate_hz, axis=0)
    if len(x) >= 5:
        d[2:-2] = (-x[4:] + 8.0 * x[3:-1] - 8.0 * x[1:-3] + x[:-4]) * (rate_hz / 12.0)
    return d


def _coherence(tau: list[np.ndarray], acc: list[np.ndarray], rate_hz: float) -> tuple[np.ndarray, np.ndarray]:
    """Magnitude-squared coherence of torque and acceleration, spectra averaged over segments."""
    nper = int(round(COHERENCE_SEGMENT_S * rate_hz))
    sxy = sxx = syy = 0.0
    f = np.zeros(0)
    for t, a in zip(tau, acc):
        f, pxy = signal.csd(t, a, fs=rate_hz, nperseg=nper)
        _, pxx = signal.welch(t, fs=rate_hz, nperseg=nper)
        _, pyy = signal.welch(a, fs=rate_hz, nperseg=nper)
        w = len(t)
        sxy, sxx, syy = sxy + w * pxy, sxx + w * pxx, syy + w * pyy
    return f, np.abs(sxy) ** 2 / np.maximum(sxx * syy, 1e-300)


def _shifted(splines: list[CubicSpline], lengths: list[int], delay_rows: float, edge: int) -> np.ndarray:
    """The splined segments evaluated ``delay_rows`` earlier, trimmed by ``edge`` rows, concatenated."""
    return np.concatenate([s(np.arange(edge, n - edge) - delay_rows) for s, n in zip(splines, lengths)])


def _band_fit(segs_tau: list[np.ndarray], segs_rate: list[np.ndarray], segs_cpl: list[np.ndarray],
              band: tuple[float, float], coherence: float, rate_hz: float
              ) -> tuple[BandFit, np.ndarray, np.ndarray]:
    """Fit one axis in one band; also returns the band-passed torque (no delay) and acceleration."""
    sos = signal.butter(FILTER_ORDER, band, btype="bandpass", fs=rate_hz, output="sos")
    edge = int(round(EDGE_S * rate_hz))

    def bp(x: np.ndarray) -> np.ndarray:
        return signal.sosfiltfilt(sos, x, padtype="odd", padlen=min(len(x) - 1, int(rate_hz)))

    acc = np.concatenate([_derivative(bp(r), rate_hz)[edge:len(r) - edge] for r in segs_rate])
    cpl = np.concatenate([bp(c)[edge:len(c) - edge] for c in segs_cpl])
    splines = [CubicSpline(np.arange(len(t)), bp(t)) for t in segs_tau]
    lengths = [len(t) for t in segs_tau]
    sst = float(acc @ acc) or 1e-300

    def r2(delay_rows: float) -> float:
        x = np.column_stack([_shifted(splines, lengths, delay_rows, edge), cpl])
        coef, *_ = np.linalg.lstsq(x, acc, rcond=None)
        return 1.0 - float(np.sum((acc - x @ coef) ** 2)) / sst

    grid = np.arange(DELAY_RANGE[0], DELAY_RANGE[1] + 1e-12, DELAY_STEP) * rate_hz
    scores = np.array([r2(d) for d in grid])
    k = int(np.argmax(scores))
    delay = float(grid[k])
    if 0 < k < len(grid) - 1:  # parabola through the best three
        a, b, c = scores[k - 1:k + 2]
        denom = a - 2 * b + c
        if denom < 0:
            delay += float(np.clip(0.5 * (a - c) / denom, -1, 1)) * (grid[1] - grid[0])
    tau = _shifted(splines, lengths, delay, edge)
    coef, cov, e = hac_ols(np.column_stack([tau, cpl]), acc)
    slope, std_slope = float(coef[0]), float(np.sqrt(max(cov[0, 0], 0.0)))
    J = 1.0 / slope if slope != 0 else float("inf")
    fit = BandFit(band_hz=(float(band[0]), float(band[1])), coherence=float(coherence), J=float(J),
                  std=float(std_slope / slope**2) if slope != 0 else float("inf"),
                  r2=1.0 - float(e @ e) / sst, delay_s=delay / rate_hz)
    return fit, _shifted(splines, lengths, 0.0, edge), acc


def _all_frequency(tau: np.ndarray, acc: np.ndarray, cpl: np.ndarray) -> float | None:
    coef, *_ = np.linalg.lstsq(np.column_stack([tau, cpl, np.ones(len(tau))]), acc, rcond=None)
    return float(1.0 / coef[0]) if coef[0] != 0 else None


def estimate_inertia(rates: np.ndarray, torques: np.ndarray, usable: np.ndarray, *, rate_hz: float,
                     torque_scale_error: float = 0.0,
                     torque_alternatives: Sequence[np.ndarray] = (),
                     band_lows: tuple[float, ...] = BAND_LOWS) -> InertiaEstimate:
    """Band-limited inertia estimates of the three axes (see the module docstring).

    Parameters
    ----------
    rates
        Body rates ``(p, q, r)`` [rad/s], shape (n, 3).
    torques
        Body torques ``(tau_phi, tau_theta, tau_psi)`` [N m], shape (n, 3)
        (:func:`ident.vehicle.torque.body_torques`).
    usable
        Rows to use, shape (n,).
    rate_hz
        Sample rate.
    torque_scale_error
        Relative 95 % half-width of the torques' common scale (the thrust
        coefficient's or the thrust gains'); ``J`` scales with it, so it is
        added to each interval.
    torque_alternatives
        The torques (shape as ``torques``) at the ends of the torque model's
        uncertainty (e.g. the motor lag's 95 % interval); the largest change
        of ``J`` they give in the chosen band is added to each interval.
    band_lows
        Lower edges of the candidate one-octave bands [Hz].

    Raises
    ------
    FitError
        No usable segment of :data:`MIN_SEGMENT_S`.
    """
    rates = np.asarray(rates, dtype=float)
    torques = np.asarray(torques, dtype=float)
    alternatives = [np.asarray(t, dtype=float) for t in torque_alternatives]
    segs = usable_segments(usable, rate_hz)
    if not segs:
        raise FitError(f"no stretch of {MIN_SEGMENT_S:g} s of usable rows for the inertia estimate")
    nyquist_guard = 0.4 * rate_hz
    lows = [f for f in band_lows if 2 * f <= nyquist_guard]
    coupling = np.column_stack([rates[:, 1] * rates[:, 2], rates[:, 0] * rates[:, 2], rates[:, 0] * rates[:, 1]])
    edge = int(round(EDGE_S * rate_hz))
    axes = []
    for k, name in enumerate(AXES):
        seg_tau = [torques[s, k] for s in segs]
        seg_rate = [rates[s, k] for s in segs]
        seg_cpl = [coupling[s, k] for s in segs]
        seg_acc = [_derivative(r, rate_hz) for r in seg_rate]
        f, coh = _coherence(seg_tau, seg_acc, rate_hz)
        fits, band_tau, band_acc = [], [], []
        for lo in lows:
            inside = (f >= lo) & (f <= 2 * lo)
            fit, bt, ba = _band_fit(seg_tau, seg_rate, seg_cpl, (lo, 2 * lo), float(np.mean(coh[inside])), rate_hz)
            fits.append(fit)
            band_tau.append(bt)
            band_acc.append(ba)
        tau_all = np.concatenate([t[edge:len(t) - edge] for t in seg_tau])
        acc_all = np.concatenate([a[edge:len(a) - edge] for a in seg_acc])
        cpl_all = np.concatenate([c[edge:len(c) - edge] for c in seg_cpl])
        best = int(np.argmax([b.coherence for b in fits]))
        chosen = fits[best]
        centred = tau_all - tau_all.mean()
        excitation = {"torque_rms_nm": float(np.sqrt(np.mean(band_tau[best] ** 2))),
                      "acceleration_rms": float(np.sqrt(np.mean(band_acc[best] ** 2))),
                      "band_share_of_torque_variance": float(np.mean(band_tau[best] ** 2) / max(np.mean(centred**2),
                                                                                                  1e-300))}
        neighbours = [fits[j] for j in (best - 1, best + 1) if 0 <= j < len(fits)]
        model_effect = max((abs(_band_fit([alt[s, k] for s in segs], seg_rate, seg_cpl, chosen.band_hz,
                                          chosen.coherence, rate_hz)[0].J - chosen.J)
                            for alt in alternatives), default=0.0)
        systematic = (max((abs(n.J - chosen.J) for n in neighbours), default=0.0) + torque_scale_error * abs(chosen.J)
                      + model_effect)
        estimate = Estimate(chosen.J, chosen.std, "kg m^2", float(systematic))
        reason = None
        if not (np.isfinite(chosen.J) and chosen.J > 0):
            reason = f"the torque does not accelerate the {name} axis in any band (slope {1 / chosen.J:.3g})"
        elif chosen.coherence < MIN_COHERENCE:
            reason = (f"excitation too weak: the best band ({chosen.band_hz[0]:.1f}-{chosen.band_hz[1]:.1f} Hz) "
                      f"has coherence {chosen.coherence:.2f} < {MIN_COHERENCE}")
        elif chosen.r2 < MIN_R2:
            reason = (f"the torque explains only {chosen.r2:.0%} of the in-band acceleration "
                      f"({chosen.band_hz[0]:.1f}-{chosen.band_hz[1]:.1f} Hz; at least {MIN_R2:.0%} needed)")
        elif not DELAY_RANGE[0] + DELAY_STEP / 2 < chosen.delay_s < DELAY_RANGE[1] - DELAY_STEP / 2:
            reason = (f"the best delay ({chosen.delay_s * 1e3:.1f} ms) is at the end of the searched range: "
                      "the torque and the acceleration do not match by a delay")
        elif estimate.half_width > MAX_RELATIVE_HALF_WIDTH * chosen.J:
            reason = (f"not determined: the 95 % interval (band effect included) is +-"
                      f"{100 * estimate.half_width / chosen.J:.0f} % > {100 * MAX_RELATIVE_HALF_WIDTH:.0f} %")
        axes.append(AxisInertia(axis=name, J=None if reason else estimate, band=chosen, reason=reason,
                                excitation=excitation, all_frequency=_all_frequency(tau_all, acc_all, cpl_all),
                                torque_model_effect=float(model_effect), bands=tuple(fits)))
    rows = int(sum(s.stop - s.start - 2 * edge for s in segs))
    x, y, z = axes
    return InertiaEstimate(axes=(x, y, z), rows=rows, segments=len(segs), rate_hz=float(rate_hz))

