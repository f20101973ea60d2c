"""Recover the simulator's true rotor constants from its simulated thrust-stand sweeps."""

from __future__ import annotations

import numpy as np
import pytest

from ident.rotor.motors import varied_motors
from ident.rotor.families import evaluate
from ident.rotor.fit import fit_rotor_stand
from ident.vehicle.sim import simulate_thrust_stand
from ident.rotor.stand import table_from_frame

SEED = 5


@pytest.fixture(scope="module")
def sweep():
    """Two sweeps (fresh and half-empty battery), PWM 0..65000 in steps of 5000, 0.6 s holds at 20 Hz."""
    frame = simulate_thrust_stand(
        seed=SEED, pwm_levels=range(0, 65001, 5000), initial_socs=(0.9, 0.4), hold_s=0.6
    )
    motors = varied_motors(np.random.default_rng([SEED, 7]))
    return table_from_frame(frame), motors


def _truth_error_n(rmap, table, motors) -> float:
    """Largest error [N per motor] of the shared map vs the mean true rotor, where the sweep went."""
    scale = np.mean([m.thrust_scale for m in motors])
    coeffs = np.array(motors[0].thrust_coeffs) * scale
    rows = table.pwm >= 10000
    pwm, vbat = table.pwm[rows], table.vbat[rows]
    return float(np.max(np.abs(rmap.thrust(pwm, vbat) - evaluate("cubic_vmotor", coeffs, pwm, vbat))))


def test_steady_fit_recovers_the_simulator_cubic(sweep):
    table, motors = sweep
    fit = fit_rotor_stand([table])
    assert fit.method == "steady"  # 12 samples per level, the last ones settled (window of 10 rows)
    assert fit.map.family == "cubic_vmotor"  # the simulator's own family is chosen by validation
    # Truth: F = s_i (c0 + c1 v + c2 v^2 + c3 v^3), the stand weighs sum_i s_i.
    assert _truth_error_n(fit.map, table, motors) < 0.3e-3  # N per motor (full thrust ~0.12 N)
    assert fit.map.residual.validation_rms_g < 0.5
    # Battery compensation: at a lower voltage the map asks for more PWM.
    assert fit.map.pwm_for_thrust(0.08, 3.4) > fit.map.pwm_for_thrust(0.08, 3.9)


def test_dynamic_fit_recovers_cubic_and_motor_time_constant(sweep):
    table, motors = sweep
    fit = fit_rotor_stand([table], method="dynamic", family="cubic_vmotor")
    assert _truth_error_n(fit.map, table, motors) < 0.3e-3
    dt = 1.0 / 20.0  # the stand's sampling
    alpha_true = np.mean([1.0 - np.exp(-dt / m.time_constant) for m in motors])
    assert fit.map.lag.alpha_per_row == pytest.approx(alpha_true, abs=0.1)
    assert fit.map.lag.delay_rows == 0
