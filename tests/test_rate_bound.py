"""``benchmarks.rate_bound``: the simulator's truth drives Euler's equations, and an exact open-loop model loses to
"the rates stay constant" at 0.5 s on a spin flight where the controller holds a slow outside moment."""

from __future__ import annotations

import pytest

from benchmarks.rate_bound import bound_ratios
from benchmarks.sim_vs_real import jana_vehicle
from ident.vehicle.scenarios import make_scenario
from ident.vehicle.sim import simulate_flight


@pytest.fixture(scope="module")
def spin():
    vehicle = jana_vehicle()
    result = simulate_flight(make_scenario("yaw-spin", 10.0, seed=4), vehicle, seed=4, controller="firmware-pid")
    return bound_ratios(result.truth, vehicle)


def test_the_truths_torques_and_inertia_reproduce_its_rates(spin):
    assert max(spin["known along the window"]) < 0.1


def test_no_forecast_of_the_held_moment_lets_the_exact_model_beat_the_constant_predictor_at_half_a_second(spin):
    assert spin["best forecast"][2] > 2.0 and spin["held from the start"][2] > 2.0
    assert spin["none"][2] > spin["best forecast"][2]
    # at one step the exact model with the moment at the start is far better than constant
    assert spin["best forecast"][0] < 0.5
