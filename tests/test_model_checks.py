"""Every model is checked before use: PWA partitions without gap, overlap or empty region; bounds >= 0; physical ranges."""

from __future__ import annotations

import copy
import json
from pathlib import Path

import numpy as np
import pytest

from ident.errors import ModelFileError
from ident.modelio import load_model, model_defects, save_model
from ident.pwa.examples import slab_rate_model
from ident.pwa.model import PWAMode, PWAModel
from ident.pwa.partition import partition_defects
from ident.pwa.regions import polyhedral_partition
from ident.vehicle.control import design_rate
from quadid.cli import main
from reach.errors import ModelValidationError
from reach.solve import verify_nominal, verify_pwa

J = np.array([9.0360e-6, 9.1268e-6, 1.9368e-5])
SET2 = "p=0.5:0.7,q=-0.8:-0.6,r=0.7:0.9"


@pytest.fixture(scope="module")
def slab_doc(tmp_path_factory) -> dict:
    """The JSON document of a good 4-slab rate model (slabs in p: [-1.5, -0.75], [-0.75, 0], ...)."""
    path = tmp_path_factory.mktemp("slab") / "slab.json"
    save_model(slab_rate_model(4, J), path)
    return json.loads(path.read_text())


def _gap(model: dict) -> None:
    del model["modes"][1]


def _empty(model: dict) -> None:
    extra = copy.deepcopy(model["modes"][0])
    extra["region"]["h"] = [h - 10.0 for h in extra["region"]["h"]]
    model["modes"].append(extra)


def _overlap(model: dict) -> None:
    model["modes"][1]["region"]["h"][0] += 0.2      # slab 1 reaches into slab 2


def _negative_bound(model: dict) -> None:
    model["modes"][2]["residual_max"][1] = -0.01


@pytest.mark.parametrize("craft, message", [
    (_gap, "gap in the partition: no region covers the domain around p=-0.375"),
    (_empty, "mode 4: its region is empty inside the domain box"),
    (_overlap, "modes 1 and 2: their regions overlap around p=0.1"),
    (_negative_bound, "mode 2: residual_max of q is -0.01 < 0"),
], ids=["gap", "empty", "overlap", "negative-bound"])
def test_verify_refuses_a_malformed_pwa_model(slab_doc, craft, message, tmp_path, capsys, repo_root):
    doc = copy.deepcopy(slab_doc)
    craft(doc["model"])
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(doc))
    code = main(["verify", str(path), "--x0", SET2, "--period", "0.5", "--json",
                 "--controller", str(repo_root / "models" / "crazyflie1-paper.json")])
    captured = capsys.readouterr()
    assert code == 1 and captured.out == ""
    assert message in captured.err and str(path) in captured.err
    assert len(captured.err.splitlines()) == 1 and "Traceback" not in captured.err


def test_the_library_refuses_a_model_built_in_memory():
    good = slab_rate_model(4, J)
    gapped = PWAModel(good.regressors, good.outputs, good.dt, good.modes[:1] + good.modes[2:],
                      good.domain_lo, good.domain_hi)
    with pytest.raises(ModelValidationError, match="gap in the partition"):
        verify_pwa(gapped, design_rate(J), SET2, "bounded", period=0.5)
    with pytest.raises(ModelFileError, match="not written"):
        save_model(gapped, Path("/nonexistent/never.json"))
    lagged = PWAModel(("p", "q", "r", "p[-1]"), ("p", "q", "r"), 0.01,
                      (PWAMode(np.zeros((5, 3)), np.zeros((0, 4)), np.zeros(0), np.zeros(3), np.zeros(3)),),
                      -np.ones(4), np.ones(4))
    with pytest.raises(ModelValidationError, match="'p\\[-1\\]' is lagged"):
        verify_pwa(lagged, design_rate(J), None, "bounded", period=0.5)
    with pytest.raises(ModelValidationError, match="inertias"):
        verify_nominal([1e308, 1e-5, 1e-5])


@pytest.mark.parametrize("seed", range(6))
def test_partition_check_finds_a_witness_of_every_defect(seed):
    """Argmax partitions pass; a region removed or enlarged is caught, with a point that shows it."""
    rng = np.random.default_rng(seed)
    n, K = int(rng.integers(2, 5)), int(rng.integers(2, 6))
    lo, hi = -rng.uniform(0.5, 2, n), rng.uniform(0.5, 2, n)
    W, b = rng.normal(size=(K, n)), rng.normal(size=K) * 0.3
    regions = [(H, h) for _, H, h in polyhedral_partition(W, b, lo, hi, min_radius=1e-9)]
    assert partition_defects(regions, lo, hi) == []
    if len(regions) < 2:
        return
    drop = int(rng.integers(len(regions)))
    defects = partition_defects(regions[:drop] + regions[drop + 1:], lo, hi)
    assert [d.kind for d in defects] == ["gap"]
    x = defects[0].point
    assert np.all(x >= lo) and np.all(x <= hi)
    assert not any(np.all(H @ x <= h + 1e-9) for H, h in regions[:drop] + regions[drop + 1:])
    H, h = regions[drop]
    grown = regions[:drop] + [(H, h + 0.2 * np.abs(H) @ (hi - lo))] + regions[drop + 1:]
    overlaps = [d for d in partition_defects(grown, lo, hi) if d.kind == "overlap"]
    assert overlaps and all(drop in d.modes for d in overlaps)
    for d in overlaps:
        assert sum(np.all(Hk @ d.point <= hk + 1e-9) for Hk, hk in grown) >= 2


def test_quadrotor_and_rotor_files_out_of_range_are_refused(tmp_path, repo_root, capsys):
    doc = json.loads((repo_root / "models" / "crazyflie1-paper.json").read_text())
    for field, value, message in (("Jx", 1e308, "Jx = 1e+308 is outside"), ("m", -1.0, "m must be a positive"),
                                  ("arm", 0.0, "arm must be a positive")):
        bad = copy.deepcopy(doc)
        bad["model"][field] = value
        path = tmp_path / f"{field}.json"
        path.write_text(json.dumps(bad))
        assert main(["design", "rate", "--model", str(path)]) == 1
        err = capsys.readouterr().err
        assert message in err and len(err.splitlines()) == 1
    rotor = json.loads((repo_root / "models" / "rotor-cf21-bitcraze2021.json").read_text())
    rotor["model"]["residual"]["train_max_g"] = -1.0
    path = tmp_path / "rotor.json"
    path.write_text(json.dumps(rotor))
    with pytest.raises(ModelFileError, match="residual.train_max_g = -1.0 is not a finite bound"):
        load_model(path)
    assert model_defects(load_model(repo_root / "models" / "rotor-cf21-bitcraze2021.json")) == []


@pytest.mark.parametrize("text, message", [
    ('{"type": "quadrotor", "version": 1, "model": {"m": NaN}}', "NaN is not a number JSON allows"),
    ('{"type": "quadrotor", "version": 1, "model": {"m": 1e999}}', "number 1e999 is not finite"),
    ("[" * 100_000 + "]" * 100_000, "nested too deeply"),
    ('{"type": "quadrotor", "version": 1, "model": [1, 2]}', "malformed quadrotor model"),
    ('{"type": "pwa", "version": 1, "model": {"regressors": "p"}}', "malformed pwa model"),
], ids=["nan", "overflow", "deep", "list", "missing"])
def test_malformed_model_files_are_one_line_errors(text, message, tmp_path, capsys):
    path = tmp_path / "m.json"
    path.write_text(text)
    assert main(["verify", str(path)]) == 1
    err = capsys.readouterr().err
    assert message in err and len(err.splitlines()) == 1
