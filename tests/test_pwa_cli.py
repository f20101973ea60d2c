"""``quadid fit pwa`` on tables and on flight logs."""

from __future__ import annotations

import argparse
import json

import numpy as np
import pandas as pd
import pytest

from ident.errors import FitError
from ident.modelio import load_model
from ident.pwa.model import PWAModel
from ident.pwa.examples import three_mode
from quadid.cli import fit_pwa


def _run(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(prog="quadid fit")
    fit_pwa.register(parser.add_subparsers(dest="model", required=True))
    args = parser.parse_args(argv)
    return args.func(args)


@pytest.fixture()
def table(tmp_path):
    ex = three_mode(600, 0.05, 0)
    # a plain table of the signals y_k, u_k: the regressors are (y, u) at row k, the output y at row k + 1
    y = np.r_[ex.X[:, 0], ex.Y[-1, 0]]
    u = np.r_[ex.X[:, 1], 0.0]
    path = tmp_path / "data.csv"
    pd.DataFrame({"y": y, "u": u}).to_csv(path, index=False)
    return path


def test_fit_pwa_json_and_model_file(table, tmp_path, capsys):
    out = tmp_path / "models" / "pwa-test.json"
    plot = tmp_path / "fit.png"
    rc = _run(["pwa", str(table), "--output", "y", "--regressors", "y", "u", "--modes", "3",
               "--validate", str(table), "-o", str(out), "--json", "--plot", str(plot)])
    assert rc == 0
    doc = json.loads(capsys.readouterr().out)
    assert {"modes", "train_fit_pct", "validation_fit_pct", "fit_time_s"} <= set(doc)
    assert len(doc["modes"]) == 3 and doc["train_fit_pct"] > 95
    mode = doc["modes"][0]
    assert len(mode["theta"]) == 1 and len(mode["theta"][0]) == 3  # one output: y, u, constant
    assert np.array(mode["region"]["H"]).shape[1] == 2
    assert {"residual_max", "residual_rms"} <= set(mode)
    model = load_model(out)
    assert isinstance(model, PWAModel) and model.regressors == ("y", "u")
    assert plot.stat().st_size > 1000


def test_fit_pwa_rates_preset(repo_root, tmp_path, capsys):
    log = repo_root / "logs" / "cf21-chirp.usd"
    if not log.exists():
        pytest.skip("sample logs not generated")
    rc = _run(["pwa", str(log), "--preset", "rates", "--modes", "1", "--json"])
    assert rc == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["regressors"] == ["p", "q", "r", "tau_phi", "tau_theta", "tau_psi"] and doc["dt"] == 0.01
    assert len(doc["modes"][0]["theta"]) == 3
    # every prediction error next to the baselines, as ratios to the constant predictor
    pred = doc["prediction"]
    assert pred["horizons"] == [1, 10, 50]
    assert set(pred["models"]) == {"constant", "arx", "physics", "physics_disturbance", "pwa"}
    assert pred["models"]["constant"]["ratio_to_constant"] == [1.0, 1.0, 1.0]
    assert len(doc["mode_physics"]) == 1 and "spectral_radius" in doc["mode_physics"][0]
    # the vehicle identified on the log itself (the simulated CF2.1), its J and gyro delay plausible
    assert doc["vehicle"]["reference_J_from"] == "identified" and abs(doc["vehicle"]["torque_delay_s"]) < 0.01
    assert all(0.5 < j / j0 < 2.0 for j, j0 in zip(doc["vehicle"]["reference_J"], (16.57e-6, 16.66e-6, 29.26e-6)))


def test_fit_pwa_rates_refined_on_held_back_flight(repo_root, capsys):
    chirp, multi = repo_root / "logs" / "cf21-chirp.usd", repo_root / "logs" / "cf21-multisine.usd"
    if not chirp.exists():
        pytest.skip("sample logs not generated")
    hover = repo_root / "logs" / "cf21-hover.usd"
    assert _run(["pwa", str(chirp), "--preset", "rates", "--modes", "1", "--validate", str(multi), str(hover),
                 "--refine", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["refined"] and doc["prediction"]["on"] == "validation"
    assert doc["regressors"][-3:] == ["d_p", "d_q", "d_r"]
    mode = doc["mode_physics"][0]
    assert mode["stable"] and mode["torque_sign_ok"]
    pred = doc["prediction"]
    assert all(r < 1.0 for r in pred["models"]["pwa"]["ratio_to_constant"])
    # each held-back flight alone: the calm hover's constant predictor errs far less than the multisine's,
    # so the two together are the multisine's ratios and would hide the hover's
    flights = pred["per_flight"]
    assert set(flights) == {str(multi), str(hover)}
    assert flights[str(hover)]["constant_error"][0] < 0.1 * flights[str(multi)]["constant_error"][0]
    assert abs(flights[str(multi)]["ratio_to_constant"][0] - pred["models"]["pwa"]["ratio_to_constant"][0]) < 0.05
    for i, h in enumerate(pred["horizons"]):
        target = pred["targets"][str(h)]
        assert target["at_most"] == (0.75 if h == 1 else 1.0)  # the sample logs' gyro is logged at 500 Hz
        assert target["met"] == (target["ratio"] <= target["at_most"])
        assert target["met_on_every_flight"] == all(f["ratio_to_constant"][i] <= target["at_most"]
                                                    for f in flights.values())


def test_fit_pwa_rates_block_shape_serves_the_first_step_and_is_not_verified(repo_root, tmp_path, capsys):
    chirp, multi = repo_root / "logs" / "cf21-chirp.usd", repo_root / "logs" / "cf21-multisine.usd"
    if not chirp.exists():
        pytest.skip("sample logs not generated")
    with pytest.raises(FitError, match="--block-shape needs --refine"):
        _run(["pwa", str(chirp), "--preset", "rates", "--block-shape"])
    out = tmp_path / "shaped.json"
    assert _run(["pwa", str(chirp), "--preset", "rates", "--modes", "1", "--validate", str(multi), "--refine",
                 "--block-shape", "-o", str(out), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    # the 500 Hz gyro's four latest samples per axis, between the other regressors and the disturbance state
    assert doc["regressors"][6:18] == [f"{a}_b{i}" for a in "pqr" for i in range(4)]
    assert doc["regressors"][-3:] == ["d_p", "d_q", "d_r"]
    models = doc["prediction"]["models"]
    assert "latest_sample" in models
    assert all(a < b for a, b in zip(models["pwa"]["ratio_to_constant"], models["latest_sample"]["ratio_to_constant"]))
    # the regions never depend on the shape
    for mode in doc["modes"]:
        assert not np.any(np.array(mode["region"]["H"])[:, 6:18])
    from quadid.cli import main

    assert main(["verify", str(out)]) == 1
    assert "block's shape" in capsys.readouterr().err


def test_missing_column_is_a_fit_error(table):
    from ident.errors import FitError

    with pytest.raises(FitError, match="nope"):
        _run(["pwa", str(table), "--output", "nope", "--regressors", "y"])


def test_fit_pwa_static_table_with_comma_lists(tmp_path, capsys):
    """A plain regression table (y, x1, x2 a row, rows in no time order) fits as a static 3-mode PWA problem."""
    from ident.pwa.examples import THREE_MODE_THETA, parameter_error

    ex = three_mode(1500, 0.05, 3)
    order = np.random.default_rng(0).permutation(len(ex.Y))    # rows shuffled: no time series left
    path = tmp_path / "static.csv"
    pd.DataFrame({"y": ex.Y[order, 0], "x1": ex.X[order, 0], "x2": ex.X[order, 1]}).to_csv(path, index=False)
    rc = _run(["pwa", str(path), "--output", "y", "--regressors", "x1,x2", "--static", "--modes", "3", "--json"])
    assert rc == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["static"] is True and doc["regressors"] == ["x1", "x2"]
    theta = np.array([m["theta"][0] for m in doc["modes"]])
    assert parameter_error(theta, THREE_MODE_THETA) < 0.05
    assert doc["train_fit_pct"] > 95
    # the same table read as a time series (outputs at the next row) has nothing to fit
    rc = _run(["pwa", str(path), "--output", "y", "--regressors", "x1", "x2", "--modes", "3", "--json"])
    assert rc == 0 and json.loads(capsys.readouterr().out)["train_fit_pct"] < 30


def test_fit_pwa_static_refuses_the_rates_preset(repo_root, capsys):
    log = repo_root / "logs" / "cf21-hover.usd"
    with pytest.raises(FitError, match="--static"):
        _run(["pwa", str(log), "--preset", "rates", "--static"])
