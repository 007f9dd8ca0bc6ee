"""Damped free vibration vs Table 2 and the `dct-sim eigen` command."""
from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

import numpy as np
import pytest

from dct_sim.analysis import eigen
from dct_sim.physics import powertrain as pt
from dct_sim.schema import ConfigError

ROOT = Path(__file__).resolve().parent.parent
PT_YAML = ROOT / "config" / "powertrain.yaml"


@pytest.fixture(scope="module")
def params():
    return eigen.load_powertrain(PT_YAML)[0]


@pytest.fixture(scope="module")
def results(params):
    return eigen.analyse(params)


def _args(**kw):
    ns = argparse.Namespace(config=str(PT_YAML), json=False, check=False)
    for k, v in kw.items():
        setattr(ns, k, v)
    return ns


def test_two_mass_analytic():
    """Two unit inertias, spring k, damper c in parallel: one rigid-body mode and
    w_n = sqrt(2k), zeta = c w_n / (2k)."""
    k, c = 1.0e4, 2.0
    K = k * np.array([[1.0, -1.0], [-1.0, 1.0]])
    m = pt.Matrices(J=np.eye(2), C=(c / k) * K, K=K, dof_names=("a", "b"))
    r = eigen.damped_modes(m)
    assert r["rigid_body_modes"] == 1 and len(r["modes"]) == 1
    wn = math.sqrt(2 * k)
    zeta = c * wn / (2 * k)
    assert r["modes"][0]["damping_ratio"] == pytest.approx(zeta, rel=1e-9)
    assert r["modes"][0]["freq_hz"] == pytest.approx(wn * math.sqrt(1 - zeta ** 2) / (2 * math.pi),
                                                     rel=1e-9)


@pytest.mark.parametrize("state,n_rb", [("open", 2), ("closed", 1)])
def test_rigid_body_and_mode_count(results, state, n_rb):
    r = results[state]
    assert r["rigid_body_modes"] == n_rb
    assert len(r["modes"]) == 13
    f = [d["freq_hz"] for d in r["modes"]]
    assert f == sorted(f) and f[0] > 1.0
    assert all(0.0 < d["damping_ratio"] < 0.05 for d in r["modes"])
    # the rigid-body eigenvalues are ~0, except the wet-clutch drag decay (real, negative)
    rb = np.array(r["rigid_body_eigenvalues"])
    assert len(rb) == 2 * n_rb and np.all(np.abs(rb.imag) < 1e-6)
    assert np.sum(np.abs(rb) < 1e-6) >= 2 * n_rb - 1


@pytest.mark.parametrize("state", ["open", "closed"])
def test_table2_target(results, state):
    cmp = eigen.compare(results[state], state)
    assert cmp["within"] >= 11
    assert cmp["median"] <= 0.03
    assert cmp["passed"]


def test_mode_identities(params, results):
    """The freewheeling clutch2/gear2 pair is the 1788 Hz open mode (Section 5.1); modes 13-15
    (propeller shaft) are the same in both states."""
    open_f = [d["freq_hz"] for d in results["open"]["modes"]]
    closed_f = [d["freq_hz"] for d in results["closed"]["modes"]]
    m = pt.build_matrices(params, False)
    J = np.diag(m.J)
    k = params.k_input_shaft2_nm_rad
    g2 = pt.gamma2(params)
    w_pair = math.sqrt(k * (1 / J[pt.CLUTCH2] + g2 ** 2 / J[pt.GEAR2]))
    assert open_f[8] == pytest.approx(1788, rel=0.02)
    assert open_f[8] == pytest.approx(w_pair / (2 * math.pi), rel=0.05)
    assert np.allclose(open_f[10:], closed_f[10:], rtol=1e-4)


def test_json_format(capsys):
    assert eigen.run(_args(json=True)) == 0
    data = json.loads(capsys.readouterr().out)
    assert set(data) == {"open", "closed"}
    for state, n_rb in (("open", 2), ("closed", 1)):
        assert set(data[state]) == {"rigid_body_modes", "modes"}
        assert data[state]["rigid_body_modes"] == n_rb
        modes = data[state]["modes"]
        assert len(modes) == 13
        assert all(set(d) == {"freq_hz", "damping_ratio"} for d in modes)
        f = [d["freq_hz"] for d in modes]
        assert f == sorted(f)
        assert all(0 < d["damping_ratio"] < 0.05 for d in modes)     # a fraction, not %
        errs = [abs(fo - fp) / fp for fo, (fp, _) in zip(f, eigen.PAPER_TABLE2[state])]
        assert sum(e <= 0.10 for e in errs) >= 11 and np.median(errs) <= 0.03


def test_human_report(capsys):
    assert eigen.run(_args(check=True)) == 0
    out = capsys.readouterr().out
    assert "rigid-body modes: 2" in out and "rigid-body modes: 1" in out
    assert "paper zeta %" in out and out.count("PASS") == 3
    assert "1788" in out and "4801" in out


def test_cli_registration(capsys):
    from dct_sim import cli
    assert cli.COMMANDS["eigen"][0] == "dct_sim.analysis.eigen"
    assert cli.main(["eigen", "--config", str(PT_YAML), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["closed"]["rigid_body_modes"] == 1


def test_config_from_scenario_or_powertrain_file(tmp_path):
    a, src_a = eigen.load_powertrain(ROOT / "config" / "scenario_paper.yaml")
    b, src_b = eigen.load_powertrain(PT_YAML)
    assert a == b and src_a.endswith("powertrain.yaml")
    bad = tmp_path / "pt.yaml"
    bad.write_text(PT_YAML.read_text().replace("k_tyre_nm_rad: 20000", "k_tyre_nm_rad: 0"))
    with pytest.raises(ConfigError, match="k_tyre_nm_rad"):
        eigen.load_powertrain(bad)
    scen = tmp_path / "scen.yaml"
    scen.write_text("include:\n  engine: engine.yaml\nscenario: {}\n")
    with pytest.raises(ConfigError, match="include.powertrain"):
        eigen.load_powertrain(scen)


def test_paper_table2_constant():
    for state in ("open", "closed"):
        rows = eigen.PAPER_TABLE2[state]
        assert len(rows) == 13
        assert [f for f, _ in rows] == sorted(f for f, _ in rows)
    assert eigen.PAPER_TABLE2["open"][8] == (1788, 0.02)
    assert eigen.PAPER_TABLE2["closed"][6] == (737, 0.01)
