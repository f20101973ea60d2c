"""``quadid verify`` on the nominal paper model."""

from __future__ import annotations

import json
import xml.etree.ElementTree as ET

import numpy as np
import pytest

from quadid.cli import main

SET2 = "p=0.5:0.7,q=-0.8:-0.6,r=0.7:0.9"


@pytest.fixture(scope="module")
def paper(repo_root):
    path = repo_root / "models" / "crazyflie1-paper.json"
    if not path.is_file():
        pytest.skip("models/crazyflie1-paper.json is not present")
    return str(path)


@pytest.mark.parametrize("x0", [None, SET2])
def test_verify_json_proves_boundedness(paper, capsys, x0):
    argv = ["verify", paper, "--relax", "mc1", "--monitor", "bounded", "--json"] + (["--x0", x0] if x0 else [])
    code = main(argv)
    out = capsys.readouterr().out
    doc = json.loads(out)  # exactly one JSON document
    assert code == 0
    assert doc["verdict"] == "proved" and doc["fixpoint_index"] is not None
    assert doc["time_s"] < 1.0
    assert set(doc["bounds"]) == {"p", "q", "r", "p_I", "q_I", "r_I"}
    assert doc["witness"] is None
    assert doc["model"]["J"] == pytest.approx([9.036e-6, 9.1268e-6, 1.9368e-5])
    assert doc["model"]["K_I"] == pytest.approx([400 * 9.036e-6, 400 * 9.1268e-6, 400 * 1.9368e-5])


def test_verify_outputs_flowpipe_plot_spaceex(paper, tmp_path, capsys):
    csv, png, xml = tmp_path / "fp.csv", tmp_path / "fp.png", tmp_path / "loop.xml"
    code = main(["verify", paper, "--relax", "mc4", "--x0", SET2, "--flowpipe", str(csv), "--plot", str(png),
                 "--spaceex", str(xml)])
    text = capsys.readouterr().out
    assert code == 0 and text.startswith("proved")
    data = np.genfromtxt(csv, delimiter=",", names=True)
    assert data.dtype.names[:4] == ("t_lo", "t_hi", "p_lo", "p_hi")
    assert data["t_lo"][0] == 0.0 and np.all(np.diff(data["t_lo"]) > 0)
    assert np.all(data["t_hi"] > data["t_lo"]) and np.all(data["p_hi"] >= data["p_lo"])
    assert data["p_hi"][0] == pytest.approx(0.7) and data["r_hi"][0] == pytest.approx(0.9)
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    ns = {"s": "http://www-verimag.imag.fr/xml-namespaces/sspaceex"}
    root = ET.parse(xml).getroot()
    loop = root.find("s:component[@id='rate_loop']", ns)
    assert len(loop.findall("s:location", ns)) == 8 and len(loop.findall("s:transition", ns)) == 24
    assert "B1" in loop.find("s:location", ns).find("s:invariant", ns).text
    cfg = xml.with_suffix(".cfg").read_text()
    init = next(line for line in cfg.splitlines() if line.startswith("initially"))
    assert "B1" not in init and "t == 0" in init  # couplings are not fixed at t = 0


def test_verify_target_verdicts_and_exit_codes(paper, capsys):
    assert main(["verify", paper, "--monitor", "target:p=-0.3:0.3", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["verdict"] == "proved"
    assert main(["verify", paper, "--x0", SET2, "--monitor", "target:p=-0.05:0.05", "--period", "0.05",
                 "--json"]) == 4
    doc = json.loads(capsys.readouterr().out)
    assert doc["verdict"] == "violated" and doc["witness"]["t"] >= 0.05


def test_verify_errors_are_one_line(paper, capsys):
    assert main(["verify", paper, "--x0", "p=0.5", "--box", "p=0.4:0.8,q=-0.9:-0.5,r=0.6:1"]) == 1
    err = capsys.readouterr().err
    assert "relaxation box" in err and "Traceback" not in err
    assert main(["verify", paper, "--x0", "w=0:1"]) == 1
    assert "unknown variable" in capsys.readouterr().err
    assert main(["verify", paper, "--monitor", "sometimes"]) == 1
    assert "--monitor" in capsys.readouterr().err
