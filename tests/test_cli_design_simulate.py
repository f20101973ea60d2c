"""Tests of ``quadid design`` and ``quadid simulate``."""

from __future__ import annotations

import json

import numpy as np
import pytest

from ident.logs.readers import read_log
from quadid.cli import main

TABLE1 = {"p": (3.6144e-3, 2.5557e-4), "q": (3.6507e-3, 2.5814e-4), "r": (7.7472e-3, 5.4781e-4)}


def _json(capsys, argv):
    code = main(argv)
    out = capsys.readouterr().out
    assert code == 0
    return json.loads(out)


def test_design_rate_json_reproduces_table1(capsys):
    doc = _json(capsys, ["design", "rate", "--json"])
    for axis, (K_I, K_f) in TABLE1.items():
        a = doc["axes"][axis]
        assert a["K_I"] == pytest.approx(K_I, rel=5e-4)
        assert a["K_f"] == pytest.approx(K_f, rel=5e-4)
        np.testing.assert_allclose(a["poles"], [[-14.142135623730951, 14.142135623730951], [-14.142135623730951, -14.142135623730951]])


def test_design_rate_other_poles_and_models(capsys, repo_root):
    doc = _json(capsys, ["design", "rate", "--json", "--poles=-10,-20"])
    assert doc["axes"]["p"]["K_I"] == pytest.approx(200 * 9.036e-6)
    assert doc["axes"]["p"]["K_f"] == pytest.approx(30 * 9.036e-6)
    doc2 = _json(capsys, ["design", "rate", "--json", "--wn", "20", "--zeta", str(np.sqrt(0.5))])
    assert doc2["axes"]["r"]["K_I"] == pytest.approx(7.7472e-3, rel=1e-9)
    cf21 = _json(capsys, ["design", "rate", "--json", "--model", str(repo_root / "models/crazyflie21-nominal.json")])
    assert cf21["axes"]["q"]["K_I"] == pytest.approx(400 * 16.66e-6)
    text_code = main(["design", "rate"])
    assert text_code == 0 and "3.61440e-03" in capsys.readouterr().out


def test_design_outer_json(capsys):
    doc = _json(capsys, ["design", "outer", "--ratio", "6", "--json"])
    assert doc["eigenvalues"]["attitude"] == pytest.approx(-20 / 6)
    assert doc["gains"]["k_h"] == pytest.approx(20 / 36)


@pytest.mark.parametrize(
    "argv",
    [
        ["design", "rate", "--poles=1,2"],
        ["design", "rate", "--poles=abc"],
        ["design", "rate", "--poles=-1,-2,-3"],
        ["design", "rate", "--wn", "20"],
        ["design", "outer", "--ratio", "3"],
        ["design", "rate", "--model", "no/such/model.json"],
    ],
)
def test_design_errors_are_one_line(capsys, argv):
    assert main(argv) == 1
    err = capsys.readouterr().err
    assert err.startswith("quadid design: error:") and err.count("\n") == 1


def test_simulate_paper_rates_json_and_plot(capsys, tmp_path):
    png = tmp_path / "fig8.png"
    doc = _json(capsys, ["simulate", "--scenario", "paper-rates", "--json", "--plot", str(png)])
    for axis in "pqr":
        assert doc["axes"][axis]["settling_s"] < 0.5
        assert 17 <= doc["axes"][axis]["overshoot_pct"] <= 24
    assert doc["linear_vs_nonlinear_max_abs"] < 0.02
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_simulate_flight_writes_a_log_that_ingest_reads(capsys, tmp_path):
    out = tmp_path / "x.usd"
    doc = _json(capsys, ["simulate", "--flight", "chirp", "-o", str(out), "--duration", "3", "--seed", "4", "--json"])
    assert out.exists() and (tmp_path / "x.truth.json").exists() and (tmp_path / "x.truth.parquet").exists()
    assert doc["rows"] == 1500 and doc["format"] == "usd"
    s = read_log(out).stream("fixedFrequency")
    assert s.rate_hz == pytest.approx(500.0)
    ingest = _json(capsys, ["ingest", str(out), "--json"])
    (stream,) = ingest["files"][0]["streams"]
    assert stream["rows"] == 1500 and stream["rate_hz"] == pytest.approx(500.0)
    units = {c["raw"]: c["unit"] for c in stream["columns"]}
    assert units["gyro.x"] == "rad/s" and units["acc.z"] == "m/s^2" and units["stabilizer.yaw"] == "rad"
    assert units["pm.vbat"] == "V" and units["motor.m1"] == "count" and units["rpm.m1"] == "rad/s"
    csv = tmp_path / "h.csv"
    doc = _json(capsys, ["simulate", "--flight", "hover", "-o", str(csv), "--duration", "1", "--json"])
    assert doc["format"] == "csv" and doc["rows"] == 100
    assert read_log(csv).find("gyro_x").rate_hz == pytest.approx(100.0)


def test_simulate_flight_at_the_papers_100_hz(capsys, tmp_path):
    doc = _json(capsys, ["simulate", "--flight", "hover", "-o", str(tmp_path / "h.usd"), "--duration", "1",
                         "--controller", "paper", "--controller-hz", "100", "--json"])
    assert doc["rows"] == 100
    assert read_log(tmp_path / "h.usd").stream("fixedFrequency").rate_hz == pytest.approx(100.0)


def test_simulate_flight_needs_an_output(capsys):
    assert main(["simulate", "--flight", "hover"]) == 1
    assert "-o" in capsys.readouterr().err


def test_simulate_flight_with_the_firmware_pid_by_default(capsys, tmp_path):
    out = tmp_path / "f.usd"
    doc = _json(capsys, ["simulate", "--flight", "hover", "-o", str(out), "--duration", "1", "--variables",
                         "ident-rpm", "--json"])
    assert doc["controller"] == "firmware-pid" and doc["rows"] == 500
    truth = json.loads((tmp_path / "f.truth.json").read_text())
    assert truth["controller"]["name"] == "firmware-pid"
    assert truth["controller"]["gains"]["rate"]["kp"] == [250.0, 250.0, 120.0]
    assert truth["controller"]["timing"] == {"estimate_every": 2, "estimate_correlation_s": 0.1, "setpoint_hz": 100.0}
    # the RPM deck's rotor speeds, as the real jana logs carry them (uint16 rev/min)
    raw = read_log(out).stream("fixedFrequency").columns
    assert {c.raw for c in raw} >= {f"rpm.m{i}" for i in range(1, 5)}
    for extra in (["--controller-hz", "100"], ["--config", "+"]):
        assert main(["simulate", "--flight", "hover", "-o", str(out), *extra]) == 1
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and "--controller paper" in err
