"""Specifications: the clock monitor (boundedness) and the target monitor of da Cunha 2015.

* :class:`BoundedMonitor` (Fig. 10): a clock ``t`` with guard ``t = T`` and reset
  ``t := t - T``. Each time the guard fires a new symbolic state is stored; if
  it is contained in one stored earlier, every later behaviour repeats one
  already covered, so the reach sets computed so far bound the system for all
  time (boundedness over an infinite horizon).
* :class:`TargetMonitor` (Fig. 11): additionally, the target box
  ``a <= x <= b`` must be reached by ``T`` and never left afterwards. The
  fixpoint must then be found among symbolic states from ``t >= T`` on.

What the monitors can show on the paper's loop: MC1 on ``[-1, 1]^3`` leaves each
coupling free in ``[-1, 1]`` near the origin (the envelope gap is
``(xU - xL)(yU - yL)/4`` on each side at the box centre), which acts like a
persistent disturbance: the relaxed loop is bounded (``|p|`` stays below about
0.08 after the transient), so ``target:p=-0.3:0.3`` after ``T = 1`` is proved,
but a target shrinking to zero is not: ``target:p=-0.01:0.01`` is *violated*
by a trajectory of the relaxed model with an admissible coupling (the
nonlinear model itself converges). MC4's cells meet at the origin, where
their envelopes are exact, and its bound shrinks to about 3e-4.

Interval lists are written ``p=0.5:0.7,q=-0.8:-0.6``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .errors import SpecificationError


def parse_intervals(text: str, what: str = "interval list") -> dict[str, tuple[float, float]]:
    """Parse ``name=lo:hi,name=lo:hi`` into ``{name: (lo, hi)}``."""
    out: dict[str, tuple[float, float]] = {}
    for item in filter(None, (s.strip() for s in text.split(","))):
        name, eq, rng = item.partition("=")
        lo_s, colon, hi_s = rng.partition(":")
        try:
            lo, hi = float(lo_s), float(hi_s) if colon else float(lo_s)
        except ValueError:
            raise SpecificationError(f"{what}: cannot read {item!r} (expected name=lo:hi)") from None
        if not eq or not name.strip():
            raise SpecificationError(f"{what}: cannot read {item!r} (expected name=lo:hi)")
        if not (math.isfinite(lo) and math.isfinite(hi)):
            raise SpecificationError(f"{what}: {name.strip()} has a bound that is not finite ({item!r})")
        if name.strip() in out:
            raise SpecificationError(f"{what}: {name.strip()} is given twice")
        if not lo <= hi:
            raise SpecificationError(f"{what}: {name.strip()} has lo > hi ({lo} > {hi})")
        out[name.strip()] = (lo, hi)
    if not out:
        raise SpecificationError(f"{what}: empty")
    return out


@dataclass(frozen=True)
class BoundedMonitor:
    """Boundedness by containment of the symbolic states at the clock's period ``T``."""

    period: float = 1.0

    def __post_init__(self) -> None:
        if not (self.period > 0 and math.isfinite(self.period)):
            raise SpecificationError(f"monitor period must be finite and > 0, got {self.period}")

    @property
    def name(self) -> str:
        return "bounded"

    @property
    def first_fixpoint_state(self) -> int:
        """The earliest stored symbolic state a fixpoint may be found in."""
        return 0

    def violation(self, names, t_lo, t_hi, lo, hi) -> None:
        return None


@dataclass(frozen=True)
class TargetMonitor:
    """Reach the box ``target`` by ``period`` and stay in it afterwards."""

    period: float
    target: dict[str, tuple[float, float]] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if not (self.period > 0 and math.isfinite(self.period)):
            raise SpecificationError(f"monitor period must be finite and > 0, got {self.period}")
        if not self.target:
            raise SpecificationError("target monitor needs at least one bounded variable")

    @property
    def name(self) -> str:
        return "target:" + ",".join(f"{k}={lo:g}:{hi:g}" for k, (lo, hi) in self.target.items())

    @property
    def first_fixpoint_state(self) -> int:
        return 1

    def indices(self, names) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        idx, lo, hi = [], [], []
        for k, (a, b) in self.target.items():
            if k not in names:
                raise SpecificationError(f"target variable {k!r} is not a state ({', '.join(names)})")
            idx.append(names.index(k))
            lo.append(a)
            hi.append(b)
        return np.array(idx, dtype=int), np.array(lo), np.array(hi)

    def violation(self, names, t_lo, t_hi, lo, hi) -> tuple[int, str] | None:
        """First row of the flowpipe from ``t = period`` on that is not inside the target.

        Returns ``(row, variable)`` or ``None``.
        """
        idx, a, b = self.indices(names)
        eps = 1e-12 * max(1.0, self.period)
        # interval sets that reach past T, and samples (t_lo == t_hi) at T or later
        after = (t_hi > self.period + eps) | ((t_lo == t_hi) & (t_hi >= self.period - eps))
        bad = after[:, None] & ((lo[:, idx] < a) | (hi[:, idx] > b))
        rows = np.flatnonzero(bad.any(axis=1))
        if rows.size == 0:
            return None
        r = rows[0]
        return int(r), names[idx[np.flatnonzero(bad[r])[0]]]

    def point_violation(self, names, t: np.ndarray, X: np.ndarray) -> np.ndarray:
        """Mask ``(K, N)`` of samples violating the spec; ``t`` is ``(K,)``, ``X`` is ``(K, N, n)``."""
        idx, a, b = self.indices(names)
        V = X[..., idx]
        outside = ((V < a) | (V > b)).any(axis=-1)
        return outside & (np.asarray(t) >= self.period - 1e-12)[:, None]


def parse_monitor(text: str, period: float | None = None):
    """``"bounded"`` or ``"target:p=-0.3:0.3,..."``; ``period`` defaults to 1 s."""
    T = 1.0 if period is None else float(period)
    t = text.strip()
    if t == "bounded":
        return BoundedMonitor(T)
    if t.startswith("target:"):
        return TargetMonitor(T, parse_intervals(t[len("target:"):], "--monitor target"))
    raise SpecificationError(f"--monitor: expected 'bounded' or 'target:VAR=lo:hi,...', got {text!r}")
