"""SpaceEx networks in and out: the benchmark's rate loop as a hand-written fixture, and export-import round trips."""

from __future__ import annotations

import json
import xml.etree.ElementTree as ET

import numpy as np
import pytest

from ident.modelio import load_model
from ident.pwa.examples import slab_rate_model
from ident.vehicle.control import design_rate
from quadid.cli import main
from reach.controller import Actuator
from reach.errors import EmptyInitialSetError, SpecificationError
from reach.solve import verify_nominal, verify_pwa
from reach.spaceex import export_spaceex
from reach.spaceex_analysis import verify_spaceex
from reach.spaceex_read import SpaceExError, flatten, read_network
from reach.spec import parse_monitor

SET2 = "p=0.5:0.7,q=-0.8:-0.6,r=0.7:0.9"
NS = {"s": "http://www-verimag.imag.fr/xml-namespaces/sspaceex"}
J = np.array([9.0360e-6, 9.1268e-6, 1.9368e-5])


@pytest.fixture(scope="module")
def fixture(repo_root):
    data = repo_root / "tests" / "data"
    return data / "quadrotor_rate_loop.xml", data / "quadrotor_rate_loop.cfg", data / "quadrotor_rate_loop_published.cfg"


def _max_gap(a, b) -> float:
    return max(max(abs(x - y) for x, y in zip(a.bounds[k], b.bounds[k])) for k in a.bounds)


def test_fixture_flattens_to_the_rate_loop(fixture):
    net = flatten(read_network(fixture[0]), "rate_loop_mc1")
    assert len(net.locations) == 1 and len(net.transitions) == 1
    assert set(net.states) == {"p", "q", "r", "p_I", "q_I", "r_I", "t"}
    assert set(net.inputs) == {"tau_phi", "tau_theta", "tau_psi", "B1", "B2", "B3"}
    flow = net.locations[0].flow["p"]
    assert flow.coef["B1"] == pytest.approx((9.1268e-6 - 1.9368e-5) / 9.036e-6) and flow.coef["tau_phi"] == pytest.approx(
        1 / 9.036e-6)


def test_fixture_is_proved_with_the_bounds_of_the_json_model(fixture, repo_root):
    xml, good, _ = fixture
    imported = verify_spaceex(xml, good)
    own = verify_nominal(load_model(repo_root / "models" / "crazyflie1-paper.json"), "mc1", SET2)
    assert imported.verdict == own.verdict == "proved"
    assert imported.details["model"]["structure"] == "McCormick-relaxed continuous loop"
    assert list(imported.bounds) == list(own.bounds)
    assert _max_gap(imported, own) < 1e-9
    assert imported.fixpoint_index == own.fixpoint_index


def test_published_cfg_is_refused_with_the_constraints_that_empty_it(fixture, capsys):
    xml, _, published = fixture
    with pytest.raises(EmptyInitialSetError, match="Farkas"):
        verify_spaceex(xml, published)
    assert main(["verify", str(xml), "--cfg", str(published)]) == 1
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "initial set is empty against the invariants" in err
    assert ("B1 == 0" in err and "[mc1.envelope]" in err) or ("tau_phi == 0" in err and "[ctl.control]" in err)


def test_cfg_values_are_overridden_by_the_command_line(fixture, capsys):
    xml, good, _ = fixture
    assert main(["verify", str(xml), "--cfg", str(good), "--horizon", "0.5", "--json"]) == 3
    assert json.loads(capsys.readouterr().out)["periods"] == 1
    assert main(["verify", str(xml), "--cfg", str(good), "--x0", "p=-0.1:0.1", "--monitor", "target:p=-0.3:0.3",
                 "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["initial_set"]["p"] == [-0.1, 0.1] and doc["initial_set"]["q"] == [-0.8, -0.6]
    assert doc["monitor"] == "target:p=-0.3:0.3"
    assert main(["verify", str(xml), "--cfg", str(good), "--relax", "mc4"]) == 1
    assert "does not apply" in capsys.readouterr().err


def test_nonlinear_flow_is_an_error_naming_component_and_variable(fixture, tmp_path):
    xml, good, _ = fixture
    text = xml.read_text().replace("(Jy - Jz)/Jx*B1", "(Jy - Jz)/Jx*q*r")
    bad = tmp_path / "nonlinear.xml"
    bad.write_text(text)
    with pytest.raises(SpaceExError, match=r"component 'rotation'.*flow of p: nonlinear term q \* r"):
        verify_spaceex(bad, good)


def test_nested_networks_rename_and_bind(tmp_path):
    """A two-stage filter written as SpaceEx builds it: a template bound twice in a network bound in another."""
    path = tmp_path / "filters.xml"
    path.write_text("""<?xml version="1.0"?>
<sspaceex xmlns="http://www-verimag.imag.fr/xml-namespaces/sspaceex" version="0.2" math="SpaceEx">
  <component id="lag"><param name="u" type="real" local="false" dynamics="any" controlled="false"/>
    <param name="x" type="real" local="false" dynamics="any"/><param name="c" type="real" local="false" dynamics="const"/>
    <location id="1" name="on"><flow>x' == c*x - c*u</flow></location></component>
  <component id="two"><param name="u" type="real" local="false" dynamics="any"/>
    <param name="y" type="real" local="false" dynamics="any"/><param name="m" type="real" local="true" dynamics="any"/>
    <param name="c" type="real" local="false" dynamics="const"/>
    <bind component="lag" as="a"><map key="u">u</map><map key="x">m</map><map key="c">c</map></bind>
    <bind component="lag" as="b"><map key="u">m</map><map key="x">y</map><map key="c">c</map></bind></component>
  <component id="top"><param name="u" type="real" local="false" dynamics="any"/>
    <param name="z" type="real" local="false" dynamics="any"/>
    <bind component="two" as="f"><map key="u">u</map><map key="y">z</map><map key="c">-5</map></bind></component>
</sspaceex>""")
    net = flatten(read_network(path))
    assert net.states == ["f.m", "z"] and net.inputs == ["u"]
    assert net.locations[0].flow["z"].coef == {"z": -5.0, "f.m": 5.0}


def test_nominal_loop_round_trips(tmp_path, repo_root):
    paper = load_model(repo_root / "models" / "crazyflie1-paper.json")
    for relax, monitor in (("mc1", "bounded"), ("mc4", "target:p=-0.3:0.3,q=-0.3:0.3")):
        own = verify_nominal(paper, relax, SET2, monitor)
        xml, cfg = export_spaceex(own.automaton, own.initial, parse_monitor(monitor, 1.0), tmp_path / f"{relax}.xml",
                                  step=0.002)
        back = verify_spaceex(xml, cfg)
        assert back.verdict == own.verdict == "proved" and _max_gap(back, own) < 1e-9
        again = export_spaceex(back.automaton, back.initial, parse_monitor(monitor, 1.0), tmp_path / f"{relax}2.xml",
                               step=0.002)
        assert _max_gap(verify_spaceex(*again), own) < 1e-9


def test_pwa_loop_round_trips(tmp_path):
    model = slab_rate_model(4, J, 0.01, 1e-3)
    for actuator, monitor in ((None, "bounded"), (Actuator(time_constant=0.03), "target:p=-0.3:0.3")):
        own = verify_pwa(model, design_rate(J), SET2, monitor, period=0.5, actuator=actuator)
        xml, cfg = export_spaceex(own.automaton, own.initial, parse_monitor(monitor, 0.5), tmp_path / "pwa.xml")
        back = verify_spaceex(xml, cfg)
        assert back.details["model"]["structure"] == "sampled PWA loop"
        assert back.verdict == own.verdict and _max_gap(back, own) < 1e-9
    uncertain = verify_pwa(model, design_rate(J), SET2, period=0.5,
                           actuator=Actuator.from_gain_interval(0.9, 1.1))
    with pytest.raises(SpecificationError, match="uncertain actuator gain"):
        export_spaceex(uncertain.automaton, uncertain.initial, parse_monitor("bounded", 0.5), tmp_path / "u.xml")


def test_exported_files_are_labelled_and_keep_parameters(tmp_path, repo_root, capsys):
    paper = str(repo_root / "models" / "crazyflie1-paper.json")
    xml = tmp_path / "loop.xml"
    assert main(["verify", paper, "--relax", "mc4", "--x0", SET2, "--monitor", "target:p=-0.3:0.3",
                 "--spaceex", str(xml)]) == 0
    capsys.readouterr()
    root = ET.parse(xml).getroot()
    for comp in root.findall("s:component", NS):
        labels = {p.get("name") for p in comp.findall("s:param", NS) if p.get("type") == "label"}
        for tr in comp.findall("s:transition", NS):
            assert tr.find("s:label", NS).text in labels
    loop = root.find("s:component[@id='rate_loop']", NS)
    consts = {p.get("name") for p in loop.findall("s:param", NS) if p.get("dynamics") == "const"}
    assert {"Jx", "Jy", "Jz", "K_I_p", "K_f_r"} <= consts
    assert "K_f_p" in loop.find("s:location", NS).find("s:flow", NS).text
    maps = {m.get("key"): m.text for m in root.find("s:component[@id='system']", NS).iter(f"{{{NS['s']}}}map")}
    assert float(maps["Jx"]) == 9.036e-6 and float(maps["T"]) == 1.0
    cfg = xml.with_suffix(".cfg").read_text()
    assert "loc(mon)==reach" in cfg and 'forbidden = "loc(mon)==stay & p < -0.3' in cfg
    assert main(["verify", str(xml), "--cfg", str(xml.with_suffix(".cfg")), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["monitor"] == "target:p=-0.3:0.3"
