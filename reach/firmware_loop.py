"""The firmware's rate PID closed around the nominal rigid body, sampled at 500 Hz, and its reach sets.

The controller is :mod:`ident.vehicle.firmware_pid` (the lines of the
Crazyflie firmware it follows are cited there); this module builds the
closed loop of one controller tick ``k -> k+1`` (``dt = 1/rate_hz``) over the
state ::

    w = (p, q, r)            body rates at the tick [rad/s]
    I = (I_roll, I_pitch, I_yaw)   the PIDs' integrals [deg], FRD-signed
    d = (dp, dq, dr)         w_k - w_(k-1), the firmware's prevMeasured [rad/s]
    s = (tau_phi_s, ...)     the lagged rotor torques [N m] (with a rotor lag)
    f1_*, f2_*               the D-term filter's delay elements (when enabled)

and computes its reach sets with affine forms (:mod:`reach.affine_forms`):
the PID and the mixer are linear; the integral clamp, the int16 output
saturation and the ``THRUST_MIN`` cut-off of the battery compensation are
piecewise-linear maps, exact while a reach set stays on one piece and
soundly enclosed (a secant plus a fresh error symbol) while it straddles a
corner. Integer truncations (the int16 casts of the outputs and of
``roll/2``, ``pitch/2``, the int32 motor commands) are errors below one count
each, as fresh symbols. The cap of ``powerDistributionCap`` and the
uint16 PWM rounding only lower a motor's thrust: by at most
``L (1 + R)`` with ``L`` the firmware map's largest slope per PWM count over
the voltage range and ``R`` the largest excess over 65535 the reach set's
commands can produce at the lowest voltage, and never below zero, so motor
``i`` gets ``h_i + e_i`` with ``e_i`` in ``[-min(h_i_max, L (1 + R)), 0]``.

Between ticks the torque ``s`` follows the applied torque ``tau`` by the
exact first-order lag (``a = exp(-dt/T)``, ``beta = (T/dt)(1 - a)``) and::

    w_k+1 = w_k + (dt/J) (beta s_k + (1 - beta) tau_k) + dt c_k,   s_k+1 = a s_k + (1 - a) tau_k

with ``c_k`` the mean gyroscopic acceleration ``a_j B_j`` over the tick,
bounded by the McCormick relaxation (:mod:`reach.relax`) on an enclosure
``R`` of the rates over the tick. ``R``: ``w(t) - w_k`` is
``alpha(t) tau/J + gamma(t) (s_k - tau)/J`` plus the coupling's integral,
with ``(alpha, gamma) = (t, T (1 - exp(-t/T)))`` on a concave curve inside the
triangle ``(0, 0), (dt, dt beta), (x, x)``, ``x = dt (beta - a)/(1 - a)``
(the tangents at both ends), so ``w(t)`` lies in the hull of the three
vertices' affine forms widened by ``dt [min(0, c_lo), max(0, c_hi)]``. It is
first computed with the couplings' bounds over the whole relaxation box
(valid while the rates stay in it, which is then checked: leaving the box is
an error), then again with the bounds over that enclosure.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ident.vehicle.firmware_pid import (
    AXES,
    DEG,
    INT16_LIMIT,
    MIXER,
    UINT16_MAX,
    FirmwareRateGains,
    MotorModel,
    hover_command,
)
from ident.vehicle.quadrotor import QuadrotorParams, allocation_matrix

from .affine_forms import AffineForms, Piece, clamp_pieces, cutoff_pieces
from .continuous import GridCachedBounds
from .errors import ModelDomainError, RelaxationBoxError, SpecificationError
from .relax import McCormickRelaxation
from .sets import Box, Zonotope, interval_hull, reduce_order

_IDENTITY: tuple[Piece, ...] = ((-np.inf, np.inf, 1.0, 0.0),)
_TORQUES = ("tau_phi_s", "tau_theta_s", "tau_psi_s")


@dataclass
class SaturationCount:
    """How many ticks the reach set met each of the loop's corners (where the enclosure is not exact)."""

    integral_clamp: int = 0
    output_int16: int = 0
    thrust_min: int = 0
    pwm_cap: int = 0

    def to_dict(self) -> dict[str, int]:
        return {"integral_clamp": self.integral_clamp, "output_int16": self.output_int16,
                "thrust_min": self.thrust_min, "pwm_cap": self.pwm_cap}


@dataclass(frozen=True, eq=False)
class FirmwareLoop:
    """The sampled closed loop of the firmware's rate PID on a rigid body (see the module docstring).

    Attributes
    ----------
    params
        The rigid body (inertias, geometry, yaw torque coefficient, mass).
    gains
        The firmware's rate PIDs.
    motors
        Battery compensation, motor gains, lag, voltage range.
    relax
        McCormick relaxation of the couplings, with its validity box.
    base_command
        Collective command per motor, ``(lo, hi)`` PWM-scale counts (time-varying within).
    """

    params: QuadrotorParams
    gains: FirmwareRateGains
    motors: MotorModel
    relax: McCormickRelaxation
    base_command: tuple[float, float]
    saturations: SaturationCount = field(default_factory=SaturationCount)

    def __post_init__(self) -> None:
        lo, hi = (float(v) for v in self.base_command)
        if not 0 <= lo <= hi:
            raise SpecificationError(f"base command must satisfy 0 <= lo <= hi, got {self.base_command}")
        object.__setattr__(self, "base_command", (lo, hi))
        object.__setattr__(self, "_bounds", GridCachedBounds(self.relax.input_bounds, self.relax.box_lo,
                                                             self.relax.box_hi))

    @property
    def dt(self) -> float:
        return self.gains.dt

    @property
    def lagged(self) -> bool:
        return self.motors.time_constant > 0

    @property
    def filtered(self) -> bool:
        return self.gains.d_filter_hz is not None

    @property
    def names(self) -> tuple[str, ...]:
        out = ("p", "q", "r") + tuple(f"I_{a}" for a in AXES) + ("dp", "dq", "dr")
        if self.lagged:
            out += _TORQUES
        if self.filtered:
            out += tuple(f"f1_{a}" for a in AXES) + tuple(f"f2_{a}" for a in AXES)
        return out

    def _slices(self) -> dict[str, np.ndarray]:
        out = {"w": np.arange(3), "I": np.arange(3, 6), "d": np.arange(6, 9)}
        n = 9
        if self.lagged:
            out["s"] = np.arange(n, n + 3)
            n += 3
        if self.filtered:
            out["f1"], out["f2"] = np.arange(n, n + 3), np.arange(n + 3, n + 6)
        return out

    def lag(self) -> tuple[float, float, float]:
        """``(a, beta, x)``: the lag over one tick and the third vertex of the intersample triangle."""
        T = self.motors.time_constant
        if T == 0:
            return 0.0, 0.0, 0.0
        r = self.dt / T
        one_minus_a = -np.expm1(-r)
        a = 1.0 - one_minus_a
        beta = one_minus_a / r
        return a, beta, self.dt * (beta - a) / one_minus_a

    # ------------------------------------------------------------------ one tick

    def _torque(self, F: AffineForms, ix: dict[str, np.ndarray], count: bool) -> dict[str, np.ndarray]:
        """The controller's update and the applied torque at a tick, as affine forms (indices)."""
        g = self.gains
        dt = self.dt
        eye = np.eye(3)
        e = F.linear(-DEG * eye, ix["w"])
        raw = F.linear(np.hstack([eye, dt * eye]), np.concatenate([ix["I"], e]))
        lim = g.array("i_limit")
        if count:
            lo, hi = F.interval(raw)
            self.saturations.integral_clamp += int(np.any((lim > 0) & ((lo <= -lim) | (hi >= lim))))
        I_new = F.piecewise(raw, [clamp_pieces(-L, L) if L > 0 else _IDENTITY for L in lim])
        deriv = F.linear(-DEG / dt * eye, ix["d"])
        out = {"I": I_new}
        if self.filtered:
            b0, b1, b2, a1, a2 = g.filter_coefficients()
            d0 = F.linear(np.hstack([eye, -a1 * eye, -a2 * eye]), np.concatenate([deriv, ix["f1"], ix["f2"]]))
            deriv = F.linear(np.hstack([b0 * eye, b1 * eye, b2 * eye]), np.concatenate([d0, ix["f1"], ix["f2"]]))
            out["f1"], out["f2"] = d0, ix["f1"]
        u = F.linear(np.hstack([np.diag(g.array("kp")), np.diag(g.array("ki")), np.diag(g.array("kd"))]),
                     np.concatenate([e, I_new, deriv]))
        if g.output_limit > 0:
            u = F.piecewise(u, [clamp_pieces(-g.output_limit, g.output_limit)] * 3)
        if count:
            lo, hi = F.interval(u)
            self.saturations.output_int16 += int(np.any((lo < -INT16_LIMIT) | (hi > INT16_LIMIT)))
        u = F.piecewise(u, [clamp_pieces(-INT16_LIMIT, INT16_LIMIT)] * 3)
        # int16 casts: the outputs, then r = roll/2 and p = pitch/2; the int32 motor commands
        cast = F.box(-np.ones(3), np.ones(3))
        halves = F.linear(np.hstack([np.diag([0.5, 0.5, 1.0]), np.diag([0.5, 0.5, 1.0]), np.diag([1.0, 1.0, 0.0])]),
                          np.concatenate([u, cast, F.box(-np.ones(3), np.ones(3))]))
        base = F.box([self.base_command[0]], [self.base_command[1]])
        command = F.linear(np.hstack([np.ones((4, 1)), MIXER, np.eye(4)]),
                           np.concatenate([base, halves, F.box(-np.ones(4), np.ones(4))]))
        m = self.motors
        f = F.linear(m.per_count * np.eye(4), command)
        lo, hi = F.interval(f)
        if count:
            self.saturations.thrust_min += int(np.any(lo < m.thrust_min))
        if m.enclosure != "exact" and (np.any(lo < m.thrust_min) or np.any(hi > m.thrust_max)):
            raise ModelDomainError(
                f"commanded thrusts [{lo.min():.4g}, {hi.max():.4g}] N leave [{m.thrust_min:g}, {m.thrust_max:g}] N, "
                f"where the motors' {m.enclosure} enclosure was established")
        h = F.piecewise(f, [cutoff_pieces(m.thrust_min)] * 4)
        # the cap lowers every motor by the same PWM excess R in [0, R_max]; motor i loses R sigma_i with
        # sigma_i its firmware map's mean slope over the lowered span; the uint16 rounding below one count
        pwm_lo, pwm_hi = m.pwm_range(*F.interval(h))
        excess = max(0.0, float(pwm_hi.max()) - UINT16_MAX)
        if count:
            self.saturations.pwm_cap += int(excess > 0)
        s_lo, s_hi = m.slope_range(pwm_lo - excess - 1.0, pwm_hi)
        parts = [h, F.box(-s_hi, np.zeros(4))]
        columns = [np.eye(4), np.eye(4)]
        if excess > 0:
            parts += [F.box([0.0], [excess]), F.box(-(s_hi - s_lo) / 2 * excess, (s_hi - s_lo) / 2 * excess)]
            columns += [-((s_lo + s_hi) / 2)[:, None], np.eye(4)]
        thrust = F.linear(np.hstack(columns), np.concatenate(parts))
        t_lo, t_hi = F.interval(thrust)
        spread = m.gain_radius * np.maximum(np.abs(t_lo), np.abs(t_hi)) + m.offset_radius
        applied = F.linear(np.hstack([np.diag(m.gain), np.eye(4)]),
                           np.concatenate([thrust, F.box(-spread, spread)]), m.offset)
        out["tau"] = F.linear(allocation_matrix(self.params)[1:], applied)
        return out

    def settled(self, X: Box) -> Zonotope:
        """The set ``X`` with its lagged torques replaced by the applied torque of the first command.

        The torques become affine forms of the other states (the lag settled
        at the command the initial state gives), so a rate and the torque its
        own command produces stay linked.
        """
        F = AffineForms(X.to_zonotope())
        ix = self._slices()
        tau = self._torque(F, ix, count=False)["tau"]
        rows = np.arange(X.dim)
        rows[ix["s"]] = tau
        return F.zonotope(rows)

    def _coupling(self, lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Bounds of ``a_j B_j`` over rates in ``[lo, hi]`` (inside the relaxation box)."""
        J = self.params.J
        a = np.array([(J[1] - J[2]) / J[0], (J[2] - J[0]) / J[1], (J[0] - J[1]) / J[2]])
        b_lo, b_hi = self._bounds(lo, hi)
        return np.minimum(a * b_lo, a * b_hi), np.maximum(a * b_lo, a * b_hi)

    def _inside(self, lo: np.ndarray, hi: np.ndarray, t: float) -> None:
        box_lo, box_hi = self.relax.box_lo, self.relax.box_hi
        for i, name in enumerate(("p", "q", "r")):
            if lo[i] < box_lo[i] or hi[i] > box_hi[i]:
                raise RelaxationBoxError(
                    f"in the tick from t = {t:.6g} s the rates reach {name} in [{lo[i]:.6g}, {hi[i]:.6g}], "
                    f"outside the relaxation box [{box_lo[i]:.6g}, {box_hi[i]:.6g}]")

    def step(self, Z: Zonotope, k: int) -> tuple[Zonotope, np.ndarray, np.ndarray]:
        """One tick from the reach set ``Z`` at tick ``k``.

        Returns
        -------
        Zonotope, lo, hi
            The reach set at tick ``k + 1`` and the interval hull of every
            state over ``[t_k, t_k+1]``.
        """
        F = AffineForms(Z)
        ix = self._slices()
        ctl = self._torque(F, ix, count=True)
        tau = ctl["tau"]
        J = self.params.J
        dt = self.dt
        a, beta, x = self.lag()
        eye = np.eye(3)
        if self.lagged:
            end = F.linear(np.hstack([eye, dt * beta * np.diag(1 / J), dt * (1 - beta) * np.diag(1 / J)]),
                           np.concatenate([ix["w"], ix["s"], tau]))
            corner = F.linear(np.hstack([eye, x * np.diag(1 / J)]), np.concatenate([ix["w"], ix["s"]]))
            vertices = [ix["w"], end, corner]
        else:
            end = F.linear(np.hstack([eye, dt * np.diag(1 / J)]), np.concatenate([ix["w"], tau]))
            vertices = [ix["w"], end]
        ranges = [F.interval(v) for v in vertices]
        v_lo = np.min([r[0] for r in ranges], axis=0)
        v_hi = np.max([r[1] for r in ranges], axis=0)
        t = k * dt
        c_lo, c_hi = self._coupling(self.relax.box_lo, self.relax.box_hi)
        R_lo, R_hi = v_lo + dt * np.minimum(c_lo, 0), v_hi + dt * np.maximum(c_hi, 0)
        self._inside(R_lo, R_hi, t)
        c_lo, c_hi = self._coupling(R_lo, R_hi)
        R_lo, R_hi = v_lo + dt * np.minimum(c_lo, 0), v_hi + dt * np.maximum(c_hi, 0)
        w_next = F.linear(np.hstack([eye, dt * eye]), np.concatenate([end, F.box(c_lo, c_hi)]))
        nxt = [w_next, ctl["I"], F.linear(np.hstack([eye, -eye]), np.concatenate([w_next, ix["w"]]))]
        if self.lagged:
            nxt.append(F.linear(np.hstack([a * eye, (1 - a) * eye]), np.concatenate([ix["s"], tau])))
        if self.filtered:
            nxt += [ctl["f1"], ctl["f2"]]
        Z_next = F.zonotope(np.concatenate(nxt))
        H0, H1 = interval_hull(Z), interval_hull(Z_next)
        lo, hi = np.minimum(H0.lo, H1.lo), np.maximum(H0.hi, H1.hi)
        lo[:3], hi[:3] = R_lo, R_hi
        return Z_next, lo, hi


def firmware_loop(params: QuadrotorParams, gains: FirmwareRateGains | None = None, motors: MotorModel | None = None,
                  relax: McCormickRelaxation | None = None,
                  base_command: tuple[float, float] | None = None) -> FirmwareLoop:
    """The firmware loop with defaults: the firmware's gains, its own rotor map, hover collective, MC1 on ``[-2, 2]^3``."""
    motors = motors or MotorModel()
    hover = hover_command(params, motors)
    return FirmwareLoop(params=params, gains=gains or FirmwareRateGains(), motors=motors,
                        relax=relax or McCormickRelaxation(-2.0 * np.ones(3), 2.0 * np.ones(3)),
                        base_command=base_command or (hover, hover))


def reach_ticks(loop: FirmwareLoop, X0: Box | Zonotope, k0: int, n: int, max_order: float):
    """Reach sets over ``n`` ticks from tick ``k0``: ``(t_lo, t_hi, lo, hi, end)`` (rows per tick, end a box)."""
    Z = X0.to_zonotope() if isinstance(X0, Box) else X0
    lo = np.empty((n, X0.dim))
    hi = np.empty((n, X0.dim))
    for j in range(n):
        Z, lo[j], hi[j] = loop.step(Z, k0 + j)
        if Z.generators.shape[1] > max_order * Z.dim:
            Z = reduce_order(Z, max_order)
    t_lo = (k0 + np.arange(n)) * loop.dt
    return t_lo, t_lo + loop.dt, lo, hi, interval_hull(Z)
