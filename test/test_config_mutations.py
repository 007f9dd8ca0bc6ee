"""Property-based: every invalid mutation of a valid config is refused with one clear line.

The mutations are drawn from the schema itself (dct_sim.schema field metadata), so each one is
invalid by construction: a missing key, an unknown key, a value of the wrong type, a non-finite
number, a non-positive value where a positive one is required, or a value out of range.
"""
from __future__ import annotations

import copy
import dataclasses
import math
import subprocess
import sys
import typing
from pathlib import Path

import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from dct_sim.config import SECTIONS, ScenarioParams, config_dir, load_config
from dct_sim.schema import ConfigError

SCENARIO_FILE = "scenario_paper.yaml"


def _leaves(cls, prefix=()):
    """(path, type, metadata) of every scalar or list field of a record, recursively."""
    hints = typing.get_type_hints(cls)
    for f in dataclasses.fields(cls):
        t = hints[f.name]
        if dataclasses.is_dataclass(t):
            yield from _leaves(t, prefix + (f.name,))
        else:
            yield prefix + (f.name,), t, f.metadata


def _targets():
    """(file, path in the file's YAML, type, metadata) for every parameter."""
    out = [(SCENARIO_FILE, ("scenario",) + p, t, m) for p, t, m in _leaves(ScenarioParams)]
    for section, cls in SECTIONS.items():
        out += [(f"{section}.yaml", p, t, m) for p, t, m in _leaves(cls)]
    return out


TARGETS = _targets()
ORIGINAL = {f.name: yaml.safe_load(f.read_text()) for f in config_dir().glob("*.yaml")}


def _invalid_values(ftype, meta):
    """Values this field must refuse."""
    bad = [None, [1, 2], {"a": 1}]
    origin = typing.get_origin(ftype)
    if origin in (list, tuple):
        return [None, "text", 3.0, {"a": 1}]
    if ftype is bool:
        return bad + ["yes please", 1.5]
    if ftype is str:
        return bad + [3.0, True] + (["not-a-choice"] if meta.get("choices") else [])
    bad += ["text", True, math.nan, math.inf, -math.inf]
    if ftype is int:
        bad.append(2.5)
    if meta.get("positive"):
        bad += [0, -1.0] if ftype is float else [0, -1]
    if meta.get("nonnegative"):
        bad.append(-1.0 if ftype is float else -1)
    if meta.get("minimum") is not None:
        bad.append(meta["minimum"] - 1.0 if ftype is float else int(meta["minimum"]) - 1)
    if meta.get("maximum") is not None:
        bad.append(meta["maximum"] * 2 + 1.0 if ftype is float else int(meta["maximum"]) + 1)
    return bad


def _get(data, path):
    for key in path[:-1]:
        data = data[key]
    return data


def _write_tree(tmp: Path, files: dict) -> Path:
    for name, data in files.items():
        (tmp / name).write_text(yaml.safe_dump(data, sort_keys=False))
    return tmp / SCENARIO_FILE


@st.composite
def mutations(draw):
    file, path, ftype, meta = draw(st.sampled_from(TARGETS))
    kind = draw(st.sampled_from(["missing", "unknown", "value"]))
    if kind == "value":
        value = draw(st.sampled_from(_invalid_values(ftype, meta)))
    else:
        value = None
    return file, path, kind, value


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(mutation=mutations())
def test_every_mutation_is_refused_with_one_line_naming_file_and_key(tmp_path_factory, mutation):
    file, path, kind, value = mutation
    files = copy.deepcopy(ORIGINAL)
    parent = _get(files[file], path)
    key = path[-1]
    if kind == "missing":
        del parent[key]
        expected_key = ".".join(p for p in path if p != "scenario" or file != SCENARIO_FILE)
    elif kind == "unknown":
        parent[key + "_typo"] = 1.0
        expected_key = key + "_typo"
    else:
        parent[key] = value
        expected_key = key
    scenario = _write_tree(tmp_path_factory.mktemp("cfg"), files)
    with pytest.raises(ConfigError) as info:
        load_config(scenario)
    msg = str(info.value)
    assert "\n" not in msg
    assert file in msg, msg
    assert expected_key.split(".")[-1] in msg, msg
    assert "expected" in msg


def test_inconsistent_scenario_is_refused(tmp_path):
    files = copy.deepcopy(ORIGINAL)
    files[SCENARIO_FILE]["scenario"]["end_time_s"] = 0.01      # before the shift command + delay?
    files[SCENARIO_FILE]["scenario"]["shift_command_time_s"] = 0.02
    with pytest.raises(ConfigError, match="end_time_s .*after shift_command_time_s"):
        load_config(_write_tree(tmp_path, files))


def test_cli_exits_2_with_one_line_and_no_traceback(tmp_path):
    files = copy.deepcopy(ORIGINAL)
    files["hydraulics.yaml"]["bulk_modulus_pa"] = -1.0
    scenario = _write_tree(tmp_path, files)
    proc = subprocess.run([sys.executable, "-m", "dct_sim.cli", "reference", "--config", str(scenario),
                           "--out", str(tmp_path / "out")], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr
    assert "hydraulics.yaml" in lines[0] and "bulk_modulus_pa" in lines[0] and "positive" in lines[0]
    assert "Traceback" not in proc.stderr
    assert not (tmp_path / "out").exists()
