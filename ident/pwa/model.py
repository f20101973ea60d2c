"""Piecewise-affine (PWARX) models: one affine map per polyhedral region.

A :class:`PWAModel` maps a regressor vector ``phi`` (``n_reg`` named entries, no
constant) to the outputs at the next step::

    y_{k+1} = theta_i^T [phi_k; 1]      for phi_k in X_i = {phi : H_i phi <= h_i},

where the regions ``X_i`` partition the domain box ``domain_lo <= phi <= domain_hi``
(no holes, no overlaps except on shared faces). Each mode carries bounds on its
residuals ``y - theta_i^T [phi; 1]`` measured on the training (and validation)
data, which the reachability analysis uses as a bounded disturbance.

Naming of regressors. An entry named ``"x"`` is the signal ``x`` at step ``k``; an
entry ``"x[-j]"`` is ``x`` at step ``k - j``. When ``x`` is also an output, the entry
is fed back from the model's own predictions by :meth:`PWAModel.simulate`;
every other entry is exogenous (an input) and is read from the rows given.

The identification procedure is in :mod:`ident.pwa.fit`.
"""

from __future__ import annotations

import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from ident.errors import IdentError
from ident.modelio import register_model

_LAG = re.compile(r"^(?P<base>.+?)\[-(?P<lag>[1-9][0-9]*)\]$")


def parse_regressor_name(name: str) -> tuple[str, int]:
    """Split a regressor name into its signal and lag: ``"y[-2]" -> ("y", 2)``, ``"p" -> ("p", 0)``."""
    match = _LAG.match(name)
    if match is None:
        return name, 0
    return match.group("base"), int(match.group("lag"))


def _array(values: Any, ndim: int, what: str) -> np.ndarray:
    arr = np.array(values, dtype=float)
    if arr.ndim != ndim:
        raise ValueError(f"{what}: expected {ndim}-D array, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{what}: non-finite values")
    arr.setflags(write=False)
    return arr


def simulation_inputs(phi0: ArrayLike, rows: ArrayLike, n_reg: int) -> tuple[np.ndarray, np.ndarray, bool]:
    """``(B, n_reg)`` initial regressors, ``(B, T - 1, n_reg)`` rows and whether one trajectory was given.

    The arguments of every model's ``simulate`` (``phi0`` of shape ``(n_reg,)``
    or ``(B, n_reg)``, ``rows`` of shape ``(T - 1, n_reg)`` or ``(B, T - 1, n_reg)``).

    Raises
    ------
    IdentError
        If the shapes do not match each other or ``n_reg``.
    """
    P0 = np.asarray(phi0, dtype=float)
    R = np.asarray(rows, dtype=float)
    single = P0.ndim == 1
    P0 = np.atleast_2d(P0)
    if R.ndim == 2:
        R = R[None]
    if R.ndim != 3 or R.shape[0] != P0.shape[0] or R.shape[2] != P0.shape[1] or P0.shape[1] != n_reg:
        raise IdentError(f"simulate: phi0 {P0.shape} and rows {R.shape} do not match {n_reg} regressors")
    return P0, R, single


def _optional(values: Any, what: str) -> np.ndarray | None:
    return None if values is None else _array(values, 1, what)


@dataclass(frozen=True)
class PWAMode:
    """One mode: an affine map on a polyhedral region, with its residual bounds.

    Attributes
    ----------
    theta
        ``(n_reg + 1, n_out)``: ``y = theta.T @ [phi; 1]`` (column ``o`` lists one
        coefficient per regressor, then the constant, for output ``o``).
    H, h
        The region ``{phi : H phi <= h}`` in the regressors' original units.
    residual_max
        ``(n_out,)`` largest ``|y - y_hat|`` on the training data in this region.
    residual_rms
        ``(n_out,)`` RMS residual on the training data in this region.
    n_train
        Number of training samples that fell in the region (0 when the region
        holds no data; its residual bounds are then the largest of all modes).
    validation_residual_max, validation_residual_rms
        The same on validation data, when some fell in the region (else ``None``).
    conformance_residual_max
        ``(n_out,)`` disturbance bound grown by a reachset-conformance check
        (:func:`reach.conformance.check_conformance`) until the measured
        trajectories lie in the reach sets, when one was run (else ``None``).
    """

    theta: np.ndarray
    H: np.ndarray
    h: np.ndarray
    residual_max: np.ndarray
    residual_rms: np.ndarray
    n_train: int = 0
    validation_residual_max: np.ndarray | None = None
    validation_residual_rms: np.ndarray | None = None
    conformance_residual_max: np.ndarray | None = None

    def __post_init__(self) -> None:
        set_ = object.__setattr__
        set_(self, "theta", _array(self.theta, 2, "theta"))
        set_(self, "H", _array(self.H, 2, "H"))
        set_(self, "h", _array(self.h, 1, "h"))
        set_(self, "residual_max", _array(self.residual_max, 1, "residual_max"))
        set_(self, "residual_rms", _array(self.residual_rms, 1, "residual_rms"))
        set_(self, "validation_residual_max", _optional(self.validation_residual_max, "validation_residual_max"))
        set_(self, "validation_residual_rms", _optional(self.validation_residual_rms, "validation_residual_rms"))
        set_(self, "conformance_residual_max", _optional(self.conformance_residual_max, "conformance_residual_max"))
        n_out = self.theta.shape[1]
        if self.H.shape != (self.h.size, self.theta.shape[0] - 1):
            raise ValueError(f"H has shape {self.H.shape}, expected ({self.h.size}, {self.theta.shape[0] - 1})")
        for name in ("residual_max", "residual_rms", "validation_residual_max", "validation_residual_rms",
                     "conformance_residual_max"):
            value = getattr(self, name)
            if value is not None and value.shape != (n_out,):
                raise ValueError(f"{name} has shape {value.shape}, expected ({n_out},)")

    @property
    def residual_bound(self) -> np.ndarray:
        """``(n_out,)`` the disturbance bound to use: the largest of the training, validation and conformance bounds."""
        bound = self.residual_max
        for extra in (self.validation_residual_max, self.conformance_residual_max):
            if extra is not None:
                bound = np.maximum(bound, extra)
        return bound

    @property
    def A(self) -> np.ndarray:
        """``(n_out, n_reg)`` linear part: ``y = A phi + c``."""
        return self.theta[:-1].T

    @property
    def c(self) -> np.ndarray:
        """``(n_out,)`` constant part."""
        return self.theta[-1]

    def contains(self, phi: ArrayLike, tol: float = 1e-9) -> np.ndarray:
        """Whether each row of ``phi`` lies in the region (``H phi <= h + tol``)."""
        P = np.atleast_2d(np.asarray(phi, dtype=float))
        return np.all(P @ self.H.T <= self.h + tol, axis=1)

    def to_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {
            "theta": self.theta.T.tolist(),
            "region": {"H": self.H.tolist(), "h": self.h.tolist()},
            "residual_max": self.residual_max.tolist(),
            "residual_rms": self.residual_rms.tolist(),
            "n_train": int(self.n_train),
        }
        if self.validation_residual_max is not None:
            out["validation_residual_max"] = self.validation_residual_max.tolist()
        if self.validation_residual_rms is not None:
            out["validation_residual_rms"] = self.validation_residual_rms.tolist()
        if self.conformance_residual_max is not None:
            out["conformance_residual_max"] = self.conformance_residual_max.tolist()
        return out

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> "PWAMode":
        return cls(
            theta=np.array(data["theta"], dtype=float).T,
            H=np.array(data["region"]["H"], dtype=float),
            h=np.array(data["region"]["h"], dtype=float),
            residual_max=data["residual_max"],
            residual_rms=data["residual_rms"],
            n_train=int(data.get("n_train", 0)),
            validation_residual_max=data.get("validation_residual_max"),
            validation_residual_rms=data.get("validation_residual_rms"),
            conformance_residual_max=data.get("conformance_residual_max"),
        )


@register_model("pwa", version=1)
@dataclass(frozen=True)
class PWAModel:
    """A piecewise-affine model over a box of the regressor space.

    Attributes
    ----------
    regressors
        Names of the regressor entries ``phi`` (no constant); see the module
        docstring for lags.
    outputs
        Names of the outputs ``y`` (values at the next step).
    dt
        Sample time [s].
    modes
        The modes; their regions partition the domain box.
    domain_lo, domain_hi
        ``(n_reg,)`` the box the partition covers (the training data's range).

    In JSON (``to_dict``) each mode's ``theta`` is a list with one row per output,
    each row one coefficient per regressor in order, then the constant.
    """

    regressors: tuple[str, ...]
    outputs: tuple[str, ...]
    dt: float
    modes: tuple[PWAMode, ...]
    domain_lo: np.ndarray
    domain_hi: np.ndarray

    def __post_init__(self) -> None:
        set_ = object.__setattr__
        set_(self, "regressors", tuple(str(r) for r in self.regressors))
        set_(self, "outputs", tuple(str(o) for o in self.outputs))
        set_(self, "modes", tuple(self.modes))
        set_(self, "domain_lo", _array(self.domain_lo, 1, "domain_lo"))
        set_(self, "domain_hi", _array(self.domain_hi, 1, "domain_hi"))
        set_(self, "dt", float(self.dt))
        n_reg, n_out = len(self.regressors), len(self.outputs)
        if not self.modes:
            raise ValueError("a PWA model needs at least one mode")
        if len(set(self.regressors)) != n_reg or len(set(self.outputs)) != n_out:
            raise ValueError("regressor and output names must be unique")
        if self.domain_lo.shape != (n_reg,) or self.domain_hi.shape != (n_reg,):
            raise ValueError(f"domain box must have {n_reg} entries")
        if np.any(self.domain_lo > self.domain_hi):
            raise ValueError("domain_lo > domain_hi")
        for i, mode in enumerate(self.modes):
            if mode.theta.shape != (n_reg + 1, n_out):
                raise ValueError(f"mode {i}: theta shape {mode.theta.shape}, expected ({n_reg + 1}, {n_out})")
        if not self.dt > 0:
            raise ValueError("dt must be positive")

    # ------------------------------------------------------------------ queries
    @property
    def n_modes(self) -> int:
        """Number of modes (regions)."""
        return len(self.modes)

    @property
    def parameter_groups(self) -> tuple[int, ...]:
        """For each mode, the index of the first mode with identical ``theta``.

        Modes in separate regions that share one affine map (the identification
        merges them when the data cannot tell their parameters apart) have the
        same group.
        """
        groups: list[int] = []
        for i, mode in enumerate(self.modes):
            groups.append(next(j for j in range(i + 1) if np.array_equal(self.modes[j].theta, mode.theta)))
        return tuple(groups)

    def in_domain(self, phi: ArrayLike, tol: float = 1e-9) -> np.ndarray:
        """Whether each row of ``phi`` lies in the domain box."""
        P = np.atleast_2d(np.asarray(phi, dtype=float))
        return np.all((P >= self.domain_lo - tol) & (P <= self.domain_hi + tol), axis=1)

    def _violation(self, P: np.ndarray) -> np.ndarray:
        """``(N, K)`` largest constraint violation ``max(H phi - h)`` per mode."""
        out = np.empty((P.shape[0], self.n_modes))
        for i, mode in enumerate(self.modes):
            out[:, i] = np.max(P @ mode.H.T - mode.h, axis=1)
        return out

    def mode_of(self, phi: ArrayLike, *, extrapolate: bool = False, tol: float = 1e-9) -> np.ndarray:
        """Index of the region each row of ``phi`` falls in.

        Parameters
        ----------
        phi
            ``(n_reg,)`` or ``(N, n_reg)`` regressor values.
        extrapolate
            Outside the domain box, return the region whose constraints are
            least violated instead of ``-1``.
        tol
            Slack on the constraints.

        Returns
        -------
        numpy.ndarray
            ``(N,)`` int mode indices. Points on a shared face go to the region
            with the smallest violation, ties to the lowest index, so every
            point of the box gets exactly one mode.
        """
        P = np.atleast_2d(np.asarray(phi, dtype=float))
        viol = self._violation(P)
        idx = np.argmin(viol, axis=1)
        if not extrapolate:
            bad = (viol[np.arange(P.shape[0]), idx] > tol) | ~self.in_domain(P, tol)
            idx = np.where(bad, -1, idx)
        return idx

    def predict(self, phi: ArrayLike, *, extrapolate: bool = True) -> np.ndarray:
        """One-step prediction ``y_hat = theta_{mode(phi)}^T [phi; 1]``.

        Parameters
        ----------
        phi
            ``(n_reg,)`` or ``(N, n_reg)``.
        extrapolate
            Points outside the domain box use the nearest region (by constraint
            violation); with ``False`` such points raise :class:`IdentError`.

        Returns
        -------
        numpy.ndarray
            ``(N, n_out)`` (or ``(n_out,)`` for a single regressor vector).
        """
        P = np.asarray(phi, dtype=float)
        single = P.ndim == 1
        P = np.atleast_2d(P)
        if P.shape[1] != len(self.regressors):
            raise IdentError(f"regressor vectors have {P.shape[1]} entries, the model has {len(self.regressors)}")
        idx = self.mode_of(P, extrapolate=True)
        if not extrapolate and not np.all(self.in_domain(P)):
            first = int(np.flatnonzero(~self.in_domain(P))[0])
            raise IdentError(f"regressor row {first} lies outside the model's domain box")
        thetas = np.stack([m.theta for m in self.modes])  # (K, n_reg+1, n_out)
        Pa = np.hstack([P, np.ones((P.shape[0], 1))])
        Y = np.einsum("np,npo->no", Pa, thetas[idx])
        return Y[0] if single else Y

    def _feedback_plan(self) -> list[tuple[int, int, int]]:
        """``(column, output index, lag)`` for every regressor fed back from outputs."""
        plan = []
        for col, name in enumerate(self.regressors):
            base, lag = parse_regressor_name(name)
            if base in self.outputs:
                plan.append((col, self.outputs.index(base), lag))
        return plan

    def simulate(self, phi0: ArrayLike, rows: ArrayLike) -> np.ndarray:
        """Open-loop simulation from an initial regressor and the inputs.

        Parameters
        ----------
        phi0
            ``(n_reg,)`` or ``(B, n_reg)``: the regressor at step 0.
        rows
            ``(T - 1, n_reg)`` or ``(B, T - 1, n_reg)``: regressor rows for steps
            1 .. T-1. Only their exogenous entries (and output lags that reach
            back before step 1) are read; entries fed back from the outputs
            are replaced by the model's own predictions.

        Returns
        -------
        numpy.ndarray
            ``(T, n_out)`` or ``(B, T, n_out)``: predicted outputs for steps
            1 .. T (the output at step t+1 is predicted from the regressor at t).
        """
        P0, R, single = simulation_inputs(phi0, rows, len(self.regressors))
        B, steps = P0.shape[0], R.shape[1] + 1
        plan = self._feedback_plan()
        Y = np.empty((B, steps, len(self.outputs)))
        phi = P0.copy()
        for t in range(steps):
            Y[:, t] = self.predict(phi)
            if t + 1 < steps:
                phi = R[:, t].copy()
                for col, out, lag in plan:
                    src = t - lag  # the output at step t+1-lag was predicted at index t-lag
                    if src >= 0:
                        phi[:, col] = Y[:, src, out]
        return Y[0] if single else Y

    # ------------------------------------------------------------------ JSON
    def to_dict(self) -> dict[str, Any]:
        return {
            "regressors": list(self.regressors),
            "outputs": list(self.outputs),
            "dt": self.dt,
            "domain": {"lo": self.domain_lo.tolist(), "hi": self.domain_hi.tolist()},
            "modes": [m.to_dict() for m in self.modes],
        }

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> "PWAModel":
        return cls(
            regressors=tuple(data["regressors"]),
            outputs=tuple(data["outputs"]),
            dt=float(data["dt"]),
            modes=tuple(PWAMode.from_dict(m) for m in data["modes"]),
            domain_lo=data["domain"]["lo"],
            domain_hi=data["domain"]["hi"],
        )


def regressor_names(base: Sequence[str], lags: int) -> tuple[str, ...]:
    """Names for a signal and its lags: ``regressor_names(["y"], 2) -> ("y", "y[-1]")``."""
    return tuple(name if j == 0 else f"{name}[-{j}]" for name in base for j in range(lags))
