"""Parameter estimates with 95 % intervals, and least squares with autocorrelation-robust errors.

Residuals of a fit to a 500 Hz flight log are strongly autocorrelated (and
those of a band-limited fit by construction), so ordinary least-squares
standard errors are far too small. :func:`hac_ols` gives Newey-West (HAC)
standard errors instead; :class:`Estimate` carries a value with its standard
deviation and, optionally, a systematic half-width that the interval adds
(for instance the spread of a band-limited estimate over neighbouring bands).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.fft import next_fast_len

#: 95 % two-sided normal quantile.
Z95 = 1.959963984540054


@dataclass(frozen=True)
class Estimate:
    """A parameter estimate with its 95 % confidence interval.

    Attributes
    ----------
    value
        The estimate.
    std
        Its statistical standard deviation.
    unit
        Unit of ``value``.
    systematic
        A bound on systematic error, added to the statistical half-width
        ``Z95 * std`` of :attr:`ci` (0 for purely statistical intervals).
    """

    value: float
    std: float
    unit: str
    systematic: float = 0.0

    @property
    def half_width(self) -> float:
        """Half-width of the 95 % interval."""
        return Z95 * self.std + self.systematic

    @property
    def ci(self) -> tuple[float, float]:
        """95 % confidence interval."""
        return (self.value - self.half_width, self.value + self.half_width)

    def contains(self, x: float) -> bool:
        """Whether ``x`` lies in the 95 % interval."""
        lo, hi = self.ci
        return lo <= x <= hi

    def scaled(self, factor: float, unit: str) -> Estimate:
        """The estimate times a known constant."""
        return Estimate(self.value * factor, abs(self.std * factor), unit, abs(self.systematic * factor))

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready fields."""
        lo, hi = self.ci
        out: dict[str, Any] = {"value": self.value, "std": self.std, "ci95": [lo, hi], "unit": self.unit}
        if self.systematic:
            out["systematic"] = self.systematic
        return out


def pool(estimates: list[Estimate] | tuple[Estimate, ...]) -> Estimate:
    """Inverse-variance weighted mean of independent estimates of one quantity.

    The weights use each estimate's whole 95 % half-width (statistical and
    systematic) as its spread; the pooled systematic part is the weighted mean
    of the systematic parts (a bias shared by the estimates does not average out).
    """
    values = np.array([e.value for e in estimates])
    spreads = np.maximum(np.array([e.half_width for e in estimates]) / Z95, 1e-300)
    weights = 1.0 / spreads**2
    value = float(np.sum(weights * values) / np.sum(weights))
    systematic = float(np.sum(weights * np.array([e.systematic for e in estimates])) / np.sum(weights))
    stat = np.maximum(np.array([e.std for e in estimates]), 1e-300)
    std = float(np.sqrt(np.sum(weights**2 * stat**2)) / np.sum(weights))
    return Estimate(value, std, estimates[0].unit, systematic)


def hac_ols(x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """OLS coefficients, their Newey-West covariance and the residuals.

    The bandwidth is twice the first lag at which the residuals'
    autocorrelation falls below 0.1 (at most a tenth of the rows). The
    autocorrelation and the lagged cross-products are computed with FFTs, so
    the cost does not grow with the bandwidth.

    Parameters
    ----------
    x
        Regressors, shape (n, k).
    y
        Targets, shape (n,).
    """
    coef, *_ = np.linalg.lstsq(x, y, rcond=None)
    e = y - x @ coef
    n, k = x.shape
    nfft = next_fast_len(2 * n)
    centred = np.fft.rfft(e - e.mean(), nfft)
    acf = np.fft.irfft(centred * np.conj(centred), nfft)[: max(2, n // 10)]
    below = np.flatnonzero(acf[1:] < 0.1 * (acf[0] or 1.0))
    bandwidth = 2 * (int(below[0]) + 1) if below.size else max(n // 10, 1)
    bandwidth = min(bandwidth, n - 1)
    spectrum = np.fft.rfft(x * e[:, None], nfft, axis=0)
    # lagged cross-products G_l[a, b] = sum_t xe[t + l, a] xe[t, b], l = 0 .. bandwidth
    G = np.fft.irfft(spectrum[:, :, None] * np.conj(spectrum[:, None, :]), nfft, axis=0)[: bandwidth + 1]
    w = 1.0 - np.arange(1, bandwidth + 1) / (bandwidth + 1.0)
    lagged = np.tensordot(w, G[1:], axes=1)
    s = G[0] + lagged + lagged.T
    bread = np.linalg.inv(x.T @ x)
    cov = bread @ s @ bread * n / max(n - k, 1)
    return coef, cov, e
