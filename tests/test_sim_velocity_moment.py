"""The simulator's velocity moment against the one the real jana flights' rotor speeds answer.

On the real figure eights (jana00, jana02, jana11) the roll, pitch and yaw torque from the rotor speeds at
0.1-1 Hz follow the body velocity (roll and yaw the side velocity v, pitch the forward velocity u; 96-99 %
of the roll and pitch torque's variance there): an outside moment the controller holds.
``benchmarks.sim_vs_real.velocity_moment`` reads its coefficients from a flight's uSD log; on a simulated
flight it must find the simulator's own, and the simulated jana vehicle must have the real ones.
"""

from __future__ import annotations

import numpy as np
import pytest

from ident.vehicle.sim import JANA_DISTURBANCES


@pytest.fixture(scope="module")
def simulated_figure_eight(tmp_path_factory):
    from benchmarks.sim_vs_real import simulate

    return simulate("jana02", {"controller": "firmware-pid"}, tmp_path_factory.mktemp("sim"))[0]


def test_the_velocity_moment_of_a_simulated_flight_is_read_back_from_its_log(simulated_figure_eight):
    found = np.array(simulated_figure_eight["velocity_moment_unm_per_mps"]) * 1e-6
    np.testing.assert_allclose(found, JANA_DISTURBANCES.aero_moment_coeff, rtol=0.15)


def test_the_simulated_jana_vehicle_has_the_real_figure_eights_velocity_moment(shared_data, simulated_figure_eight):
    from benchmarks.sim_vs_real import flight_statistics

    real = {name: flight_statistics(shared_data / "flights" / "usd" / name) for name in ("jana00", "jana02", "jana11")}
    k = np.array([r["velocity_moment_unm_per_mps"] for r in real.values()])
    # roll and pitch within 10 % on every flight; yaw, a twentieth of them and less steady (8-32 uN m s/m), the median
    coeffs = np.array(JANA_DISTURBANCES.aero_moment_coeff) * 1e6
    assert np.all(np.abs(k[:, :2] / coeffs[:2] - 1.0) < 0.1), k
    assert np.median(k[:, 2]) == pytest.approx(coeffs[2], rel=0.1), k
    # the slow torques it makes on the simulated figure eight: roll and pitch within 10 % of jana02's
    sim = np.array(simulated_figure_eight["slow_torque_rms_unm"])
    jana02 = np.array(real["jana02"]["slow_torque_rms_unm"])
    assert np.all(np.abs(sim[:2] / jana02[:2] - 1.0) < 0.1), (sim, jana02)
