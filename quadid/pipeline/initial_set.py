"""The initial set the refined rate model is verified from: the paper's when it fits the model's domain, else scaled.

An identified PWA model says nothing outside the box of regressors its
training data covered (:attr:`ident.pwa.model.PWAModel.domain_lo`, ``domain_hi``):
the verification stops with "unknown" when an initial set or a reach set
leaves it. The paper's second initial set (``p = 0.5..0.7, q = -0.8..-0.6,
r = 0.7..0.9`` rad/s) is outside the rates most real flights reach (the jana
flights' yaw rate goes up to 0.29 rad/s), so on those flights the verdict would
say nothing about the measured vehicle.

:func:`initial_set_for` keeps the paper's set when its rate intervals lie in
the model's domain, and so do the torques the loops' controllers command
there; otherwise it scales the set toward hover (rates 0) by the largest
factor that puts every rate interval, and every commanded torque interval,
inside the domain with :data:`SPARE` of it to spare. The torques matter: the
loops start with their lagged and delayed torques at the initial command
(:func:`reach.solve.verify_pwa`), and on jana the yaw command of the paper's
set (0.2 rad/s of yaw rate) is below every yaw torque the flights logged. The
scaled set has the paper's shape and direction (a roll, pitch and yaw
excursion of the same signs) and lies where the flights went; the
verification checks every bound as for any initial set (the reach sets must
stay in the domain, the commands within the actuator's span). States other
than the rates are left as given.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from ident.pwa.model import PWAModel
from reach.spec import parse_intervals

#: Fraction of the distance from hover to the domain's edge left free by a scaled initial set.
SPARE = 0.2
_RATES = ("p", "q", "r")
_TORQUES = ("tau_phi", "tau_theta", "tau_psi")


@dataclass(frozen=True)
class InitialSet:
    """An initial set of the refined model's verification and where it comes from.

    Attributes
    ----------
    x0
        ``"name=lo:hi,..."`` as the verification takes it.
    scale
        Factor applied to the paper's rate intervals (1: the paper's set).
    source
        One sentence for ``run.json`` and the report.
    """

    x0: str
    scale: float
    source: str

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready fields."""
        return {"x0": self.x0, "scale": self.scale, "source": self.source}


def _format(intervals: dict[str, tuple[float, float]]) -> str:
    return ",".join(f"{name}={lo:.9g}:{hi:.9g}" for name, (lo, hi) in intervals.items())


def _interval_factor(lo: float, hi: float, base: float, a: float, b: float) -> float:
    """Largest ``s >= 0`` with ``base + s [a, b]`` inside ``[lo, hi]`` (``base`` inside; inf when unbounded)."""
    return min((hi - base) / b if b > 0 else np.inf, (lo - base) / a if a < 0 else np.inf)


def initial_set_for(model: PWAModel, x0: str, spare: float = SPARE,
                    commands: Sequence[tuple[ArrayLike, ArrayLike]] = ()) -> InitialSet:
    """The paper's initial set ``x0`` if it fits ``model``'s domain, else that set scaled toward hover.

    Parameters
    ----------
    model
        The refined rate model.
    x0
        The paper's initial set, ``"name=lo:hi,..."``.
    spare
        Fraction of the distance from hover to the domain's edge a scaled set leaves free.
    commands
        Per loop the torque regressors its controller and actuator command at
        the rates ``y`` (integrators at zero): ``(A, o)`` with ``tau = A y + o``,
        ``A`` (3, 3) over the torques ``tau_phi, tau_theta, tau_psi`` and the
        rates ``p, q, r``. A loop whose ``o`` lies outside the domain's torques
        is left out (no scale helps it; its verdict says so).

    Raises
    ------
    reach.errors.SpecificationError
        If ``x0`` cannot be read.
    """
    given = parse_intervals(x0, "--x0")
    limits = {}
    for name in _RATES:
        if name in given and name in model.regressors:
            j = model.regressors.index(name)
            limits[name] = (float(model.domain_lo[j]), float(model.domain_hi[j]))
    factors = []
    for name, (lo, hi) in limits.items():
        a, b = given[name]
        factors.append(_interval_factor(min(lo, 0.0), max(hi, 0.0), 0.0, a, b))
    y_lo = np.array([given[n][0] if n in limits else 0.0 for n in _RATES])
    y_hi = np.array([given[n][1] if n in limits else 0.0 for n in _RATES])
    for A, o in commands:
        A, o = np.asarray(A, dtype=float), np.asarray(o, dtype=float)
        t_lo = np.minimum(A * y_lo, A * y_hi).sum(axis=1)            # the torque interval over the rate box
        t_hi = np.maximum(A * y_lo, A * y_hi).sum(axis=1)
        for i, name in enumerate(_TORQUES):
            if name in model.regressors:
                j = model.regressors.index(name)
                lo, hi = float(model.domain_lo[j]), float(model.domain_hi[j])
                if lo <= o[i] <= hi:
                    factors.append(_interval_factor(lo, hi, float(o[i]), t_lo[i], t_hi[i]))
    if min(factors, default=np.inf) >= 1.0:
        return InitialSet(x0, 1.0, "the paper's initial set (inside the model's domain)")
    scale = float((1.0 - spare) * min(factors))
    scaled = {n: (scale * lo, scale * hi) if n in limits else (lo, hi) for n, (lo, hi) in given.items()}
    domain = ", ".join(f"{n} {lo:.3g}..{hi:.3g}" for n, (lo, hi) in limits.items())
    return InitialSet(_format(scaled), scale,
                      f"derived from the identified model's domain ({domain} rad/s, the training flights' range, and "
                      f"the torques the controllers command there): the paper's initial set {x0} does not fit it and "
                      f"is scaled toward hover by {scale:.3g} ({100 * spare:.0f} % of the domain to spare)")
