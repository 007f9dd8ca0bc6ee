"""Every validation check fails under its named mutation of the configuration
(dct_sim.analysis.checks.MUTATIONS), and the shipped configuration passes every check.

Runs are shared: the checks a mutation is named for are measured together, each with only the
runs they need (dct_sim.analysis.measurements). The convergence checks run the mean engine only
and the engagement check 6 landing positions (tools/validate.py: both engines, 12 positions): a
mutation that breaks convergence breaks it for one engine already.
"""
import pytest

from dct_sim.analysis import checks as ck
from dct_sim.analysis import measurements as ms
from dct_sim.config import load_config
from dct_sim.study.point import configure

CHEAP = {"engines": ("mean",), "landings": 6}


MUTATION_GROUPS = ck.mutation_groups()


def test_every_check_has_a_mutation():
    assert set(ck.MUTATIONS) == set(ms.check_inputs())


def test_the_shipped_configuration_passes_every_check():
    results = ms.run_checks(load_config(), **CHEAP)
    assert {c.key for c in results} == set(ck.MUTATIONS)
    assert all(c.passed for c in results), [(c.key, c.shown) for c in results if not c.passed]


@pytest.mark.parametrize("overrides", list(MUTATION_GROUPS), ids=[w for w, _k in MUTATION_GROUPS.values()])
def test_each_mutation_fails_its_checks(overrides):
    why, keys = MUTATION_GROUPS[overrides]
    results = ms.run_checks(configure(load_config(), dict(overrides)), keys, **CHEAP)
    assert {c.key for c in results} == set(keys)
    assert not any(c.passed for c in results), [(c.key, c.shown) for c in results if c.passed]


def test_r3_moves_no_mode_by_more_than_the_fitted_tolerance():
    """docs/POWERTRAIN.md: r3 (with gamma_FD1 = 4.55 / r3) is not fixed by Table 2."""
    base = load_config()
    p = base.powertrain
    for f in (0.95, 1.05):
        changed = configure(base, {"powertrain.ratio_gear3": p.ratio_gear3 * f,
                                   "powertrain.ratio_final_drive1": p.ratio_final_drive1 / f})
        a, b = ms.mode_errors(base), ms.mode_errors(changed)
        moved = max(abs(b[s][0][k] - a[s][0][k]) for s in a for k in a[s][0])
        assert 0.005 < moved < ck.FITTED_MODE_TOLERANCE, (f, moved)


def _validate(tmp_path, edit):
    import copy
    import subprocess
    import sys
    from pathlib import Path

    import yaml
    from dct_sim.config import config_dir
    for f in config_dir().glob("*.yaml"):
        data = yaml.safe_load(f.read_text())
        edit(f.name, data)
        (tmp_path / f.name).write_text(yaml.safe_dump(copy.deepcopy(data), sort_keys=False))
    tool = Path(__file__).resolve().parent.parent / "tools" / "validate.py"
    return subprocess.run([sys.executable, str(tool), "--config", str(tmp_path / "scenario_paper.yaml"),
                           "--check"], capture_output=True, text=True, timeout=120)


def test_validate_refuses_an_inconsistent_config_in_one_line(tmp_path):
    """ratio_gear3 changed alone breaks the 3rd-gear speed match: exit 2, one line, no traceback."""
    def edit(name, data):
        if name == "powertrain.yaml":
            data["ratio_gear3"] = 1.6
    proc = _validate(tmp_path, edit)
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "ratio_gear3" in lines[0] and "initial_engine_speed_rad_s" in lines[0], proc.stderr
    assert "Traceback" not in proc.stderr and proc.stdout == ""
