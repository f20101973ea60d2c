"""Vehicle descriptions: geometry from motor order and spins, validation, files, and the command line."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from ident.errors import ModelFileError
from ident.modelio import load_model, save_model
from ident.rotor.map import published_map
from ident.vehicle.description import POSITIONS, VehicleDescription, load_vehicle
from ident.vehicle.quadrotor import QuadrotorParams, allocation_matrix
from quadid.cli import main

REPO = Path(__file__).resolve().parents[1]


@pytest.mark.parametrize("config", ["X", "+"])
def test_the_default_layout_is_the_crazyflie_mixer(config):
    nominal = replace(load_model(REPO / "models" / "crazyflie21-nominal.json"), config=config)
    description = VehicleDescription.from_nominal(nominal)
    assert description.crazyflie_layout
    np.testing.assert_allclose(description.allocation(), allocation_matrix(nominal))


def test_a_renumbered_mirrored_vehicle_permutes_the_columns_and_flips_yaw():
    base = VehicleDescription(name="cf")
    order = (3, 0, 1, 2)  # the log's motor 1 is the Crazyflie's M4, ...
    spin = tuple("cw" if s == "ccw" else "ccw" for s in base.spin)
    renumbered = VehicleDescription(name="other", motor_order=tuple(POSITIONS["X"][i] for i in order),
                                    spin=tuple(spin[i] for i in order))
    expected = base.allocation()[:, list(order)]
    expected[3] *= -1.0
    np.testing.assert_allclose(renumbered.allocation(), expected)
    assert not renumbered.crazyflie_layout


@pytest.mark.parametrize("kwargs, message", [
    ({"motor_order": ("front", "right", "back", "left")}, "motor_order"),
    ({"spin": ("ccw", "ccw", "cw", "cw")}, "opposite rotors"),
    ({"spin": ("ccw", "cw", "ccw", "up")}, "spin"),
    ({"mass": -0.03}, "mass"),
    ({"inertia": (1e-5, 1e-5)}, "inertia"),
    ({"motor_gains": (1.0, 1.0, 1.0)}, "motor_gains"),
    ({"config": "H"}, "config"),
])
def test_bad_descriptions_are_refused(kwargs, message):
    with pytest.raises(ValueError, match=message):
        VehicleDescription(name="bad", **kwargs)


def test_a_description_round_trips_with_its_rotor_map(tmp_path: Path):
    v = VehicleDescription(name="cf", mass=0.0347, rotor_map=published_map("forster2015"), inertia=(1e-5, 1.1e-5, 2e-5),
                           thrust_coefficient=2e-8, motor_time_constants=(0.08,) * 4, motor_gains=(1, 0.98, 1.01, 1.0),
                           sources={"mass": "weighed"})
    path = save_model(v, tmp_path / "v.json")
    back = load_vehicle(str(path))
    assert back.to_dict() == v.to_dict()
    assert back.rotor_map.thrust(40000.0, 3.7) == pytest.approx(v.rotor_map.thrust(40000.0, 3.7))
    with pytest.raises(ModelFileError, match="not a vehicle description"):
        load_vehicle(str(REPO / "models" / "crazyflie21-nominal.json"))


def test_the_shipped_descriptions_load():
    jana = load_vehicle(str(REPO / "models" / "vehicle-cf21-jana.json"))
    eckart = load_vehicle(str(REPO / "models" / "vehicle-cf21-brushless-eckart.json"))
    assert jana.mass == pytest.approx(0.0347) and jana.crazyflie_layout
    assert eckart.mass == pytest.approx(0.037) and eckart.rotor_diameter == pytest.approx(0.055)
    nominal: QuadrotorParams = load_model(REPO / "models" / "crazyflie21-nominal.json")
    assert jana.mass_or(nominal)[0] == pytest.approx(0.0347)
    mass, source = VehicleDescription.from_nominal(nominal).mass_or(nominal)
    assert mass == nominal.m and source.startswith("not given")


def test_run_refuses_a_bad_vehicle_or_mass_in_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]):
    bad = tmp_path / "v.json"
    bad.write_text(json.dumps({"type": "vehicle", "version": 1, "model": {"name": "x", "spin": ["cw"] * 4}}))
    log = str(REPO / "logs" / "cf21-hover.usd")
    assert main(["run", log, "--vehicle", str(bad), "--out", str(tmp_path / "r")]) == 1
    err = capsys.readouterr().err.strip()
    assert "v.json" in err and "\n" not in err and "Traceback" not in err
    assert main(["run", log, "--mass", "-0.03", "--out", str(tmp_path / "r2")]) == 1
    err = capsys.readouterr().err.strip()
    assert "--mass" in err and "\n" not in err
