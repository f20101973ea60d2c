"""``quadid run`` end to end on the shipped simulated flights, whose truth is known."""

from __future__ import annotations

import importlib.util
import json
import shutil
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from ident.pwa.block_shape import block_shape_names
from ident.modelio import load_model
from ident.logs.readers import read_log
from ident.vehicle.sim import simulate_flight, write_flight
from quadid.cli import main
from quadid.pipeline import rates
from reach.conformance import check_conformance

REPO = Path(__file__).resolve().parents[1]
LOGS = ("logs/cf21-chirp.usd", "logs/cf21-hover.usd", "logs/cf21-multisine.usd")


def _truth(name: str) -> dict:
    return json.loads((REPO / name).with_suffix(".truth.json").read_text())["vehicle"]


def _sample_vehicle():
    spec = importlib.util.spec_from_file_location("make_samples", REPO / "logs" / "make_samples.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module.sample_vehicle()


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("run") / "r1"
    args = ["run", *(str(REPO / p) for p in LOGS), "--out", str(out), "--json",
            "--nominal", str(REPO / "models/crazyflie21-nominal.json"),
            "--paper", str(REPO / "models/crazyflie1-paper.json")]
    assert main(args) == 0
    return out


@pytest.fixture(scope="module")
def doc(run_dir: Path) -> dict:
    return json.loads((run_dir / "run.json").read_text())


def test_run_folder_holds_every_artifact(run_dir: Path, doc: dict) -> None:
    for name in ("run.json", "report.html", "rotor/rotor-base.json", "vehicle/quadrotor-identified.json",
                 "vehicle/rotor-refined.json", "rates/pwa-rates.json", "conformance/pwa-refined.json",
                 "verify/verdicts.json"):
        assert (run_dir / name).is_file(), name
    for log in doc["logs"]:
        assert (run_dir / "ingest" / log["parquet"] / "meta.json").is_file()
    for name in ("rotor-base.json", "quadrotor-identified.json", "pwa-refined.json"):
        path = next(run_dir.rglob(name))
        prov = json.loads(path.read_text())["provenance"]
        assert prov["package_version"] and "inputs" in prov
    assert [s["name"] for s in doc["steps"]] == ["rotor", "ingest", "vehicle", "rates", "conformance",
                                                 "verify", "report"]


def test_identified_inertia_matches_the_truth(doc: dict) -> None:
    truth = _truth(LOGS[0])["params"]
    J_true = np.array([truth["Jx"], truth["Jy"], truth["Jz"]])
    v = doc["vehicle"]
    J = np.array(v["J"])
    np.testing.assert_allclose(J, J_true, rtol=0.03)
    # the deck's inertia change is seen: the identified model is not the nominal one
    assert np.all(np.array(v["J_ratio_to_nominal"]) > 1.05)
    # the uSD samples carry rotor speeds: per motor its lag, the thrust coefficient (F = a rpm^2: the motors'
    # mean a in N/(rad/s)^2) and the gains over the base map, the motors' efficiencies seen through their speeds
    # (times each motor's rpm constant over the mean, which the common k_f cannot tell apart)
    motors = _truth(LOGS[0])["motors"]
    a = np.array([m["rpm_coeff"] for m in motors])
    assert v["thrust_coefficient"]["value"] == pytest.approx(a.mean() * (60 / (2 * np.pi)) ** 2, rel=0.01)
    gains = np.array([g["value"] for g in v["thrust_gains"]])
    np.testing.assert_allclose(gains, np.array([m["thrust_scale"] for m in motors]) * a.mean() / a, rtol=0.01)
    for lag, motor in zip(v["motor_lags"], motors):
        assert lag["time_constant_s"]["value"] == pytest.approx(motor["time_constant"], rel=0.03)
    true_lag = np.mean([m["time_constant"] for m in motors])
    assert v["actuator_time_constant_s"] == pytest.approx(true_lag, rel=0.35)
    # no vehicle description: the nominal mass is used and the run says so
    assert v["mass_kg"] == pytest.approx(0.029) and v["mass_source"].startswith("not given")
    assert v["J_identified"] == [True, True, True]
    assert all(lo <= j <= hi for j, (lo, hi) in zip(J_true, v["J_ci95"]))


def test_each_log_carries_its_data_quality_and_identification(doc: dict, run_dir: Path) -> None:
    for entry in doc["logs"]:
        ident = entry["vehicle"]
        # the chirp and the multisine log the RPM deck's rotor speeds, the hover does not
        assert ident["path"] == ("PWM" if entry["path"].endswith("cf21-hover.usd") else "rotor speed")
        assert ident["quality"]["usable_fraction"] > 0.9
        assert entry["flight_fit"] is not None
    idents = {Path(e["path"]).name: e["vehicle"] for e in doc["logs"]}
    # the hover goes the PWM way: its lag from the thrust equation, which a position hold hardly determines, and its
    # inertias with intervals that include the lag's effect (none on the rotor-speed path): each holds the truth or
    # is not identified, with the reason
    truth = _truth(LOGS[1])["params"]
    hover, chirp = idents["cf21-hover.usd"], idents["cf21-chirp.usd"]
    assert all(lag["source"].startswith("thrust equation") for lag in hover["motor_lags"])
    for axis, j in zip(hover["inertia"]["axes"], (truth["Jx"], truth["Jy"], truth["Jz"])):
        assert axis["reason"] or (axis["torque_model_effect_J"] > 0 and
                                  axis["J"]["ci95"][0] <= j <= axis["J"]["ci95"][1]), axis
    assert all(a["torque_model_effect_J"] == 0 for a in chirp["inertia"]["axes"])
    html = (run_dir / "report.html").read_text()
    assert "Data quality" in html and "Vehicle identification per log" in html
    described = load_model(run_dir / "vehicle" / "vehicle.json")
    assert described.motor_gains is not None and described.rotor_map is not None


def test_rate_model_beats_the_baselines_and_conforms(doc: dict) -> None:
    rates_doc = doc["rates"]
    errors = rates_doc["errors"]
    assert rates_doc["errors_on"] == "validation" and errors["horizons"] == [1, 10, 50]
    models = {name: np.array(e["ratio_to_constant"]) for name, e in errors["models"].items()}
    # the samples' gyro is logged at 500 Hz: the block shape joins, and the constant predictor at the latest sample
    assert set(models) == {"constant", "arx", "physics", "physics_disturbance", "latest_sample", "quadid"}
    assert rates_doc["block_shape"] == list(block_shape_names(4))
    assert models["quadid"][0] < models["latest_sample"][0]
    assert "without its gyro block shape" in doc["conformance"]["model_note"]
    assert np.allclose(models["constant"], 1.0)
    # better than "the rates stay constant" at every horizon, and than the physics model (the linearised
    # hover model with the identified inertias plus the gyroscopic coupling)
    assert np.all(models["quadid"] < 1.0) and np.all(models["quadid"] < models["physics"])
    assert all(t["met"] and t["met_on_every_flight"] for t in errors["targets"].values())
    # one held-back log: its own ratios are those of all together
    (flight,) = errors["per_flight"].values()
    assert np.allclose(flight["ratio_to_constant"], models["quadid"]) and all(flight["met"])
    for mode in rates_doc["mode_physics"]:
        assert mode["stable"] and mode["torque_sign_ok"]
    conf = doc["conformance"]
    assert conf["worst_margin"] >= 0.0 and conf["samples"] > 1000
    assert np.all(np.array(conf["bound_after"]) >= np.array(conf["bound_before"]))


def test_conformance_holds_on_a_held_back_flight(run_dir: Path, tmp_path: Path) -> None:
    """A new flight of the same vehicle, never seen by the pipeline, lies inside the refined model's reach sets."""
    vehicle = replace(_sample_vehicle(), initial_soc=0.75)
    flight = simulate_flight("rate-steps", vehicle, seed=11, duration=8.0)
    path = write_flight(flight, tmp_path / "held-back.usd", "usd", variables="ident")[0]
    refined = load_model(run_dir / "conformance" / "pwa-refined.json")
    vehicle = load_model(run_dir / "vehicle" / "vehicle.json")
    delay = json.loads((run_dir / "run.json").read_text())["rates"]["torque_delay_s"]
    data = rates.design([read_log(path)], vehicle, torque_delay=delay)
    result = check_conformance(refined, data.X, data.Y, data.segment, horizon=rates.HORIZON)
    assert result.samples > 300
    assert result.worst_margin_before >= 0.0, result.to_dict()


def test_verdicts_match_what_the_truth_implies(doc: dict) -> None:
    verdicts = {(v["model"], v["controller"], v["monitor"]): v for v in doc["verify"]["verdicts"]}
    paper = next(v for k, v in verdicts.items() if k[0].startswith("paper") and k[2] == "bounded")
    assert paper["verdict"] == "proved"
    # the simulated vehicle flies stably with its controller: nothing may be reported violated
    assert all(v["verdict"] != "violated" for k, v in verdicts.items() if k[2] == "bounded")
    flown = [v for k, v in verdicts.items() if k[0].startswith("refined") and k[2] == "bounded"]
    assert len(flown) == 2 and all(v["vbat_range"] for v in flown)
    lo, hi = flown[0]["vbat_range"]
    assert 3.0 < lo < hi < 4.3
    # "as flown" is the firmware's rate PID, with the gains the logs carry or, as here, the firmware defaults
    as_flown = [v for k, v in verdicts.items() if k[1].startswith("as flown")]
    assert len(as_flown) == 2 and all(v["controller_spec"]["name"] == "firmware-pid" for v in as_flown)
    assert all("firmware defaults" in v["controller"] for v in as_flown)
    assert doc["verify"]["as_flown"]["gains"]["kp"] == [250.0, 250.0, 120.0]
    assert "no pid_rate parameters" in doc["verify"]["as_flown"]["gains_source"]
    assert next(v for v in as_flown if v["monitor"] == "bounded")["verdict"] == "proved"
    assert paper["controller_spec"]["name"] == "paper"


def test_resume_reuses_every_step(run_dir: Path, tmp_path: Path) -> None:
    copy = tmp_path / "again"
    shutil.copytree(run_dir, copy)
    args = ["run", *(str(REPO / p) for p in LOGS), "--out", str(copy), "--resume", "--json",
            "--nominal", str(REPO / "models/crazyflie21-nominal.json"),
            "--paper", str(REPO / "models/crazyflie1-paper.json")]
    assert main(args) == 0
    again = json.loads((copy / "run.json").read_text())
    assert all(s["reused"] for s in again["steps"] if s["name"] != "report")


def test_resume_after_reordering_the_logs_recomputes_the_rates_step(run_dir: Path, tmp_path: Path) -> None:
    """Another log is held back: the rate model and what depends on it are recomputed, the rest reused;
    a pickle planted in the run folder is never loaded."""
    copy = tmp_path / "reordered"
    shutil.copytree(run_dir, copy)
    planted = tmp_path / "UNPICKLED"
    payload = (b"cos\nsystem\n(V" + f"touch {planted}".encode() + b"\ntR.")
    (copy / "ingest" / "work.pkl").write_bytes(payload)
    reordered = (LOGS[0], LOGS[2], LOGS[1])
    args = ["run", *(str(REPO / p) for p in reordered), "--out", str(copy), "--resume", "--json",
            "--nominal", str(REPO / "models/crazyflie21-nominal.json"),
            "--paper", str(REPO / "models/crazyflie1-paper.json")]
    assert main(args) == 0
    again = json.loads((copy / "run.json").read_text())
    reused = {s["name"]: s["reused"] for s in again["steps"]}
    assert reused == {"rotor": True, "ingest": True, "vehicle": True, "rates": False, "conformance": False,
                      "verify": False, "report": False}
    assert [Path(p).name for p in again["rates"]["validation_logs"]] == ["cf21-hover.usd"]
    step = json.loads((copy / "rates" / "step.json").read_text())
    assert step["result"]["validation_logs"] == again["rates"]["validation_logs"]
    assert not planted.exists()


def test_pipeline_options_are_checked_before_any_step(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    base = ["run", *(str(REPO / p) for p in LOGS), "--out", str(tmp_path / "never")]
    for extra, message in ((["--x0", "junk"], "--x0"), (["--period", "0"], "--period"),
                           (["--period", "0.015"], "not a multiple"), (["--x0", "w=0:1"], "unknown variable"),
                           (["--seed", "-1"], "--seed"), (["--modes", "0"], "--modes")):
        assert main(base + extra) == 1
        err = capsys.readouterr().err
        assert message in err and len(err.splitlines()) == 1
    assert not (tmp_path / "never").exists()


def test_compare_prints_both_runs(run_dir: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["compare", str(run_dir), str(run_dir / "run.json"), "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)["rows"]
    assert rows and all(r["a"]["verdict"] == r["b"]["verdict"] for r in rows)


def test_report_opens_in_headless_chromium_with_every_image(run_dir: Path) -> None:
    chromium = shutil.which("chromium") or shutil.which("chromium-browser")
    if chromium is None:
        pytest.skip("Debian's chromium is not installed")
    sync_api = pytest.importorskip("playwright.sync_api")
    with sync_api.sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=chromium, args=[
            "--no-sandbox", "--disable-gpu", "--disable-background-networking", "--disable-component-update",
            "--disable-sync", "--no-first-run"])
        page = browser.new_page()
        page.goto((run_dir / "report.html").as_uri())
        page.wait_for_load_state("load")
        images = page.evaluate(
            "Array.from(document.images).map(i => ({src: i.getAttribute('src'), ok: i.complete && i.naturalWidth > 0}))")
        title = page.title()
        browser.close()
    assert title.startswith("quadid run")
    assert len(images) >= 6
    assert all(img["ok"] for img in images), [img for img in images if not img["ok"]]


def test_a_folder_of_logs_expands_to_its_flight_logs(tmp_path: Path) -> None:
    from ident.errors import IdentError
    from quadid.cli.run import _expand

    logs = _expand((str(REPO / "logs"),))
    assert [Path(p).name for p in logs] == ["cf21-chirp.usd", "cf21-hover.usd", "cf21-multisine.usd"]
    (tmp_path / "notes.txt").write_text("not a log")
    with pytest.raises(IdentError, match="no flight log"):
        _expand((str(tmp_path),))


def test_the_torque_path_from_a_run_s_vehicle_reproduces_the_true_torques(run_dir: Path) -> None:
    """``torque_path(log, vehicle.json)``: what the rate models read, from the rotor speeds and from the PWMs."""
    from scipy import signal

    from ident.vehicle.description import load_vehicle
    from ident.vehicle.sim import load_truth
    from ident.vehicle.torque import body_torques, flight_frame, torque_path

    vehicle = load_vehicle(str(run_dir / "vehicle" / "vehicle.json"))
    log = REPO / LOGS[2]
    _, truth = load_truth(log)   # every 5th tick: 100 Hz
    frame, path = torque_path(read_log(log), vehicle, rate_hz=100.0)
    assert path.torques.shape == (len(frame), 3) and path.usable.shape == (len(frame),)
    assert path.sources == ("measured rotor speed",) * 4
    # the PWM path of the same flight at its 500 Hz (the vehicle's refined map, gains and lags), seen at 100 Hz
    fine, rate, quality = flight_frame(read_log(log), vehicle.rotor_diameter)
    pwm = body_torques(fine, vehicle, quality, rate_hz=rate, speed_models=())
    assert all(s.startswith("PWM through the rotor map") for s in pwm.sources)
    slow = signal.butter(4, 15.0, fs=100.0, output="sos")
    for torques in (path.torques, pwm.torques[::5]):
        n = min(len(truth), len(torques))
        for k, name in enumerate(("tau_phi", "tau_theta", "tau_psi")):
            measured = signal.sosfiltfilt(slow, torques[:n, k])
            true = signal.sosfiltfilt(slow, truth[name].to_numpy()[:n])
            assert np.corrcoef(measured, true)[0, 1] > 0.98, name


def test_the_report_names_a_held_back_log_that_misses_a_target() -> None:
    from quadid.pipeline.run import _per_flight_text

    errors = {"horizons": [1, 10, 50], "per_flight": {
        "/logs/a.usd": {"ratio_to_constant": [0.6, 0.7, 0.8], "met": [True, True, True]},
        "/logs/b.usd": {"ratio_to_constant": [0.7, 1.2, 1.3], "met": [True, False, False]}}}
    text = _per_flight_text(errors)
    assert "a.usd 0.6 / 0.7 / 0.8;" in text and "b.usd 0.7 / 1.2 / 1.3 (NOT met at 10, 50 step(s))" in text
    assert _per_flight_text({**errors, "per_flight": dict(list(errors["per_flight"].items())[:1])}) == ""
